"""Agents from pixels: the camera image and the desired image (``observation="image"``) as one
6-channel, channels-first uint8 array for SB3's ``CnnPolicy``.

* :class:`PixelSpec` -- the observation of a pixel agent: :class:`~vservo_gym.rl.obs.ObsSpec`'s
  interface (``space``, ``flatten``, ``scale``), so that :class:`~vservo_gym.rl.sb3.SB3VecEnv`
  serves the native vector env to SB3 unchanged;
* :func:`pixel_vec_env` -- that adapter over ``gym.make_vec(id, observation="image")``;
* :class:`PixelAgent`, :func:`load_pixel_agent` -- a trained agent with ``predict`` on the raw
  env observation (single or batched), loaded without unpickling (:mod:`vservo_gym.rl.safe_io`).

``baselines/pixels.py`` trains one (``ppo_pixels`` in ``vservo_gym/rl/agents``).

Example::

    >>> import numpy as np
    >>> spec = PixelSpec(n_features=4, width=32, height=24)
    >>> obs = {"image": np.zeros((2, 24, 32, 3), np.uint8), "desired_image": np.full((2, 24, 32, 3), 9, np.uint8)}
    >>> x = spec.flatten(obs)
    >>> x.shape, int(x[0, 3, 0, 0]), spec.space().shape
    ((2, 6, 24, 32), 9, (6, 24, 32))
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from vservo_gym.rl.obs import ObsSpec
from vservo_gym.rl.shipped import is_shipped
from vservo_gym.vision import checks

__all__ = ["PixelSpec", "pixel_vec_env", "PixelAgent", "load_pixel_agent", "PIXEL_ENV_ID", "PIXEL_ENV_KWARGS", "sidecar"]

PIXEL_ENV_ID = "vservo/ParkingBenchmark-v1"  #: the env of the pixel agents (pixel_vec_env's default)
#: the benchmark from pixels: the benchmark's scenes, the 84x84 camera view (no kernel noise: the image's own)
PIXEL_ENV_KWARGS: dict[str, Any] = {"observation": "image", "image_size": (84, 84)}


@dataclass(frozen=True)
class PixelSpec(ObsSpec):
    """``(6, height, width)`` uint8: the image's RGB, then the desired image's."""

    width: int = 84
    height: int = 84

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.put(self, "width", checks.integer(self.width, "width", 8, 1024, "pixels"))
        checks.put(self, "height", checks.integer(self.height, "height", 8, 1024, "pixels"))

    @property
    def dim(self) -> int:
        return 6 * self.width * self.height

    def space(self) -> spaces.Box:
        return spaces.Box(0, 255, (6, self.height, self.width), np.uint8)

    def flatten(self, obs: dict[str, np.ndarray], command: Any = None, motion: Any = None, state: Any = None) -> np.ndarray:
        """The raw ``image``/``desired_image`` (``(h, w, 3)`` or ``(B, h, w, 3)``) stacked channels-first."""
        img, des = np.asarray(obs["image"]), np.asarray(obs["desired_image"])
        x = np.concatenate([img, des], axis=-1)
        return np.ascontiguousarray(np.moveaxis(x, -1, -3))

    def mirror_sign(self) -> np.ndarray:  # pragma: no cover - a mirror of an image is a flip, not a sign
        raise NotImplementedError("PixelSpec has no mirror sign (use a horizontal flip)")


def pixel_vec_env(num_envs: int, env_id: str = PIXEL_ENV_ID, **env_kwargs: Any):
    """:class:`~vservo_gym.rl.sb3.SB3VecEnv` with a :class:`PixelSpec` over the native vector env
    of ``env_id`` in ``observation="image"`` (``env_kwargs`` on top of :data:`PIXEL_ENV_KWARGS`)."""
    import gymnasium as gym

    from vservo_gym.rl.sb3 import SB3VecEnv

    kw = {**PIXEL_ENV_KWARGS, **env_kwargs}
    envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", autoreset_mode="same_step", **kw)
    native = envs.unwrapped
    cfg, (w, h) = native.config, native.observation_config.image_size
    lim = cfg.limits
    spec = PixelSpec(cfg.num_features, False, lim.v_max, lim.w_max, lim.a_v_max, lim.a_w_max, cfg.dt, width=w, height=h)
    return SB3VecEnv(envs, spec)


class PixelAgent:
    """A trained pixel model with ``predict`` on raw env observations, returning ``(v, w)``."""

    def __init__(self, model: Any, spec: PixelSpec, meta: dict[str, Any]) -> None:
        self.model, self.spec, self.meta = model, spec, dict(meta)
        self.name = self.meta.get("name", "ppo_pixels")
        self.env_kwargs = dict(self.meta.get("env_kwargs", {}))

    def reset(self) -> None:
        """No memory."""

    def _check(self, obs: dict[str, np.ndarray]) -> None:
        """One line instead of a KeyError or SB3's shape error: the keys and the image size the network takes."""
        missing = [k for k in ("image", "desired_image") if k not in obs]
        if missing:
            raise ValueError(f"pixel agent {self.name} reads the observation keys ['desired_image', 'image']; missing {missing} "
                             f"in the keys given {sorted(map(str, obs))} (make the env with observation='image')")
        w, h = self.spec.width, self.spec.height
        for k in ("image", "desired_image"):
            shape = np.shape(obs[k])
            if len(shape) not in (3, 4) or tuple(shape[-3:]) != (h, w, 3):
                raise ValueError(f"pixel agent {self.name} takes {w}x{h} RGB images (its obs_spec), but {k} has shape "
                                 f"{tuple(shape)}; make the env with image_size=({w}, {h})")

    def predict(self, obs: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        self._check(obs)
        x = self.spec.flatten(obs)
        single = x.ndim == 3
        act, _ = self.model.predict(x[None] if single else x, deterministic=deterministic)
        act = self.spec.to_command(np.asarray(act, np.float32))
        return (act[0] if single else act), state


def load_pixel_agent(path: str | Path, device: str = "cpu", trust: bool = False) -> PixelAgent:
    """A :class:`PixelAgent` from ``<name>.zip`` and its ``<name>.json`` sidecar (no unpickling
    unless ``trust``; shipped files checked against ``SHA256SUMS``).  :func:`vservo_gym.rl.zoo.load`
    comes here for a sidecar of ``"kind": "pixels"``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import ActorCriticCnnPolicy

    from vservo_gym.rl.safe_io import load_model, verify_checksum
    from vservo_gym.rl.safe_zip import read_json

    zip_path = Path(path).with_suffix(".zip")
    meta_path = zip_path.with_suffix(".json")
    if not zip_path.is_file() or not meta_path.is_file():
        raise FileNotFoundError(f"pixel agent: need {zip_path} and {meta_path}")
    for p in (zip_path, meta_path):
        verify_checksum(p, required=is_shipped(zip_path))
    try:
        meta = read_json(meta_path.read_bytes(), str(meta_path))
        spec = PixelSpec(**meta["obs_spec"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{meta_path}: not a pixel agent's sidecar ({type(exc).__name__}: {exc})") from None
    model = load_model(PPO, zip_path, observation_space=spec.space(), action_space=spaces.Box(-1.0, 1.0, (2,), np.float32),
                       rebuild={"policy_class": ActorCriticCnnPolicy}, trust=trust, device=device)
    meta.setdefault("name", zip_path.stem)
    kw = dict(meta.get("env_kwargs", {}))
    if isinstance(kw.get("image_options"), dict):  # stored as JSON: rebuilt (and validated) here
        from vservo_gym.vision.pixels import ImageOptions

        try:
            kw["image_options"] = ImageOptions(**{k: (tuple(map(tuple, v)) if k == "colours" else v) for k, v in kw["image_options"].items()})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{meta_path}: bad image_options ({exc})") from None
    meta["env_kwargs"] = kw
    return PixelAgent(model, spec, meta)


def sidecar(spec: PixelSpec, env_kwargs: dict[str, Any], env_id: str = PIXEL_ENV_ID, **extra: Any) -> dict[str, Any]:
    """The JSON sidecar of a pixel agent (written by ``baselines/pixels.py``): its complete env,
    ``env_id`` and the ``env_kwargs`` on top of it (what :func:`pixel_vec_env` was given), so that
    ``vservo-gym evaluate`` runs it on that env and not on the default scene."""
    kw = {k: (asdict(v) if hasattr(v, "__dataclass_fields__") else list(v) if isinstance(v, tuple) else v) for k, v in env_kwargs.items()}
    return {"kind": "pixels", "algo": "ppo", "env_id": env_id, "obs_spec": asdict(spec), "env_kwargs": kw, **extra}
