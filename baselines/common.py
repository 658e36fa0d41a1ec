"""Training pieces of the RL baselines: domain randomization, the training-only reward
shaping, the training env of a config (:func:`make_train_env`; validation: :mod:`baselines.validation`)
and the seeds.  The agents' observation, the SB3 adapter and the policy are in the installed
package (:mod:`vservo_gym.rl.obs`, :mod:`vservo_gym.rl.sb3`); :class:`SB3VecEnv` here is
:class:`vservo_gym.rl.sb3.SB3VecEnv` plus ``reward_shaping``.

Actions: the agent acts in ``[-1, 1]^2``; ``(v, w) = action * (v_max, w_max)``.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.envs.benchmark import TEST_SEED, TRAIN_SEED as BENCH_TRAIN_SEED, VALIDATION_SEED
from vservo_gym.rl.obs import ObsSpec
from vservo_gym.sim import ParkingConfig
from vservo_gym.sim.reward import parking_potential, pose_potential

try:  # the SB3 pieces need the rl extra; the rest of this module does not
    from vservo_gym.rl import sb3 as _sb3

    _AdapterBase = _sb3.SB3VecEnv
except ImportError:  # pragma: no cover
    _sb3 = None
    _AdapterBase = object  # type: ignore[assignment,misc]

__all__ = [
    "DomainRandomization",
    "SB3VecEnv",
    "parking_potential",
    "single_env_fn",
    "make_vec_env",
    "make_train_env",
    "TRAIN_SEED",
    "EVAL_SEED",
    "TEST_SEED",
]

TRAIN_SEED = BENCH_TRAIN_SEED  #: training envs are seeded ``seed + i``
EVAL_SEED = VALIDATION_SEED  #: validation during training (checkpoint selection); reports use TEST_SEED


class DomainRandomization(gym.Wrapper):
    """Draw config fields uniformly per episode, e.g. ``{"noise_px": (0, 1), "dropout": (0, 0.2)}``.

    At each reset the frozen :class:`~vservo_gym.sim.ParkingConfig` is rebuilt with
    ``dataclasses.replace`` and assigned to ``env.unwrapped.config`` (the simulator's ``cfg``:
    it reads ``noise_px``/``dropout``/... from it
    at every measurement).  Only fields that do not change shapes are allowed (not
    ``scene``, ``n_features``, ``camera``).  Training uses it only for integer fields: the
    real-valued ones run in the native vector env's ``randomize=`` (:func:`make_vec_env`).
    """

    FORBIDDEN = ("scene", "n_features", "camera", "random_spec")

    def __init__(self, env: gym.Env, ranges: dict[str, Sequence[float]]) -> None:
        super().__init__(env)
        valid = {f.name for f in dataclasses.fields(ParkingConfig)}
        for k, rng in ranges.items():
            if k not in valid or k in self.FORBIDDEN:
                raise ValueError(f"domain randomization of {k!r} not supported; use fields of ParkingConfig except {self.FORBIDDEN}")
            if len(rng) != 2 or not rng[0] <= rng[1]:
                raise ValueError(f"range of {k!r} must be (low, high) with low <= high, got {rng!r}")
        self.ranges = {k: (float(a), float(b)) for k, (a, b) in ranges.items()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        base = self.env.unwrapped
        if seed is not None:
            self._dr_rng = np.random.default_rng([seed, 0xD0])
        elif not hasattr(self, "_dr_rng"):
            self._dr_rng = np.random.default_rng()
        values = {k: self._dr_rng.uniform(a, b) for k, (a, b) in self.ranges.items()}
        for k in ("latency_steps", "lost_steps", "min_visible"):
            if k in values:
                values[k] = int(round(values[k]))
        cfg = dataclasses.replace(base.config, **values)
        base.config = cfg
        return self.env.reset(seed=seed, options=options)


class SB3VecEnv(_AdapterBase):  # type: ignore[misc,valid-type]
    """:class:`vservo_gym.rl.sb3.SB3VecEnv` (``venv``: a number of envs or a native vector env)
    with training-only reward shaping: ``reward_shaping={"k": 0.5, "r0": 0.1, "step_cost": 0.0}``
    swaps the env's dense potential for :func:`parking_potential` (from the true pose in info)."""

    def __init__(self, venv: Any, spec: ObsSpec | None = None, env_id: str = "vservo/Parking-v1",
                 reward_shaping: dict[str, float] | None = None, **env_kwargs: Any) -> None:
        self.reward_shaping = dict(reward_shaping) if reward_shaping else None
        self._pose = None
        super().__init__(venv, spec, env_id, **env_kwargs)

    def _on_reset(self, info: dict[str, Any]) -> None:
        self._pose = np.array(info["pose"], dtype=np.float64)

    def _reward(self, reward: np.ndarray, info: dict[str, Any], done: np.ndarray) -> np.ndarray:
        """``r - (phi_env' - phi_env) ... `` : remove the env's potential difference, add the
        parking potential's, minus ``step_cost``; the success bonus and penalties stay."""
        if self.reward_shaping is None:
            return reward
        sh, cfg = self.reward_shaping, self.venv.unwrapped.config
        new_pose = np.array(info["pose"], dtype=np.float64)
        end_pose = new_pose.copy()
        for i in np.flatnonzero(done):
            end_pose[i] = info["final_info"][i]["pose"]
        prev = self._pose if self._pose is not None else end_pose
        if cfg.reward_mode == "dense":
            k, r0, hw = float(sh.get("k", 0.5)), float(sh.get("r0", 0.1)), cfg.heading_weight
            reward = (reward + (pose_potential(end_pose, hw) - pose_potential(prev, hw))
                      - (parking_potential(end_pose, k, r0) - parking_potential(prev, k, r0)))
        reward = reward - float(sh.get("step_cost", 0.0))
        self._pose = new_pose
        return reward


# --------------------------------------------------------------------------- factories
def single_env_fn(
    env_id: str, env_kwargs: dict[str, Any], spec: ObsSpec, dr: dict[str, Sequence[float]] | None = None
) -> Callable[[], gym.Env]:
    """A thunk for ``DummyVecEnv``: ``gym.make`` + optional DR + :class:`ParkingRLWrapper`."""
    return _sb3.single_env_fn(env_id, env_kwargs, spec, (lambda env: DomainRandomization(env, dr)) if dr else None)


def _native_randomization(ranges: dict[str, Sequence[float]] | None) -> bool:
    """Whether the native vector env draws ``ranges`` itself (``randomize=``): its real-valued
    per-env fields; integer fields (``latency_steps``, ``lost_steps``, ...) still need
    :class:`DomainRandomization` on single envs."""
    from vservo_gym.sim.randomize import randomizable

    return not ranges or all(k in randomizable(ParkingConfig) for k in ranges)


def make_vec_env(
    n_envs: int,
    env_kwargs: dict[str, Any] | None = None,
    seed: int = TRAIN_SEED,
    env_id: str = "vservo/Parking-v1",
    native: bool = True,
    command: bool = True,
    domain_randomization: dict[str, Sequence[float]] | None = None,
    log_diff: float = 0.0,
    reward_shaping: dict[str, float] | None = None,
    motion: bool = False,
    spec: ObsSpec | None = None,
    num_threads: int | None = None,
):
    """``VecMonitor(SB3VecEnv)`` (native; domain randomization of real-valued fields as the
    vector env's ``randomize=``) or ``VecMonitor(DummyVecEnv)`` (fallback, and domain
    randomization of integer fields), seeded ``seed + i`` on the first reset; ``spec``
    (default: from ``env_kwargs``, ``command``, ``log_diff``, ``motion``) is the agent's I/O;
    ``num_threads``: the native vector env's (None: measured, :mod:`vservo_gym.sim.threads`)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    env_kwargs = dict(env_kwargs or {})
    if spec is None:
        spec = ObsSpec.from_env_kwargs(env_kwargs, command=command, log_diff=log_diff, motion=motion)
    if native and env_id in vservo_gym.PARKING_IDS and _native_randomization(domain_randomization):
        # the draws run in the native vector env (per-env parameter rows, from each episode's key)
        extra = {"randomize": dict(domain_randomization)} if domain_randomization else {}
        if num_threads is not None:
            extra["num_threads"] = num_threads
        venv = SB3VecEnv(n_envs, spec, env_id, reward_shaping=reward_shaping, **env_kwargs, **extra)
    else:
        if reward_shaping:
            raise ValueError("reward_shaping needs the native vector env (no domain randomization)")
        venv = DummyVecEnv([single_env_fn(env_id, env_kwargs, spec, domain_randomization) for _ in range(n_envs)])
    venv.seed(seed)
    return VecMonitor(venv, info_keywords=("is_success",))


def _normalize_kwargs(normalize: bool | dict[str, Any]) -> dict[str, Any] | None:
    if not normalize:
        return None
    kw = {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0, "gamma": 0.99}
    if isinstance(normalize, dict):
        kw.update(normalize)
    return kw


def make_train_env(config: dict[str, Any], seed: int = TRAIN_SEED, env_id: str = "vservo/Parking-v1",
                   num_threads: int | None = None):
    """Training VecEnv from one RL-Zoo-style hyperparameter block (keys ``n_envs``,
    ``normalize``, ``env_kwargs``, ``native_vec_env``, ``command_obs``,
    ``domain_randomization``); wrapped in ``VecNormalize`` when ``normalize`` is set;
    ``num_threads``: the native vector env's (training passes torch's: ``--threads``)."""
    from stable_baselines3.common.vec_env import VecNormalize

    venv = make_vec_env(
        int(config.get("n_envs", 1)),
        config.get("env_kwargs"),
        seed,
        env_id,
        bool(config.get("native_vec_env", True)),
        domain_randomization=config.get("domain_randomization"),
        reward_shaping=config.get("reward_shaping"),
        spec=ObsSpec.from_config(config),  # the one spec of the config (command, log_diff, motion, dead band): the sidecar's
        num_threads=num_threads,
    )
    kw = _normalize_kwargs(config.get("normalize", False))
    if kw is not None:
        kw.setdefault("gamma", config.get("gamma", 0.99))
        venv = VecNormalize(venv, **kw)
    return venv
