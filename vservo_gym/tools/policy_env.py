"""Which env a policy can act in, checked before the first episode (``evaluate``, ``demo``).

* :func:`agent_settings` -- the env a trained agent was made on: its sidecar's ``env_id`` and
  ``env_kwargs`` (a one-line warning of what is assumed when an older file lacks them);
* :func:`resolve_env_kwargs` -- those as ``vservo/Parking-v1`` keyword arguments (a benchmark
  id becomes its setting's kwargs), what the commands run;
* :func:`check_fits` -- a one-line ``ValueError`` when the env's observation cannot feed the
  policy: keys it does not give (the planner on ``observation="image"``), another number of
  features than the agent's network takes (4 against the paper scene's 3), another image size.

The tools layer does not import :mod:`vservo_gym.rl`: agents are read by their attributes
(``meta``, ``env_kwargs``, ``spec`` with ``n_features``, or ``width``/``height`` for pixel agents).
"""
from __future__ import annotations

import sys
from typing import Any, Mapping

__all__ = ["FEATURE_KEYS", "IMAGE_KEYS", "SENSOR_KEYS", "agent_settings", "resolve_env_kwargs", "agent_env_kwargs",
           "required_keys", "check_fits", "describe"]

FEATURE_KEYS = ("desired", "features", "visible")  #: what the feature policies and agents read
IMAGE_KEYS = ("desired_image", "image")  #: what the pixel agents read
SENSOR_KEYS = ("observation", "image_size", "image_options")  #: an agent's sensor, kept under --benchmark
PIXEL_TRAIN_ID = "vservo/ParkingBenchmark-v1"  #: baselines/pixels.py trained every pixel agent on this id


def _short(v: Any) -> str:
    """A value for one line: an options dataclass by its fields that differ from the defaults."""
    import dataclasses

    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        try:
            ref = type(v)()
        except (TypeError, ValueError):
            return repr(v)
        diff = [f"{f.name}={getattr(v, f.name)!r}" for f in dataclasses.fields(v) if getattr(v, f.name) != getattr(ref, f.name)]
        return f"{type(v).__name__}({', '.join(diff)})"
    return repr(v) if isinstance(v, str) else str(v)


def describe(kwargs: Mapping[str, Any]) -> str:
    """``k=v, ...`` of env kwargs, for headers and warnings."""
    return ", ".join(f"{k}={_short(v)}" for k, v in kwargs.items()) or "its defaults"


def agent_settings(agent: Any, label: str) -> tuple[str, dict[str, Any], str | None]:
    """``(env_id, env_kwargs, warning)`` of the env ``agent`` was trained on; ``warning`` (one
    line, or ``None``) says what is assumed for a sidecar without ``env_id`` or ``env_kwargs``."""
    meta = getattr(agent, "meta", None) or {}
    kwargs = dict(getattr(agent, "env_kwargs", None) or meta.get("env_kwargs") or {})  # the loader's (rebuilt image options)
    missing = [k for k in ("env_id", "env_kwargs") if not isinstance(meta.get(k), (str, dict))]
    pixels = meta.get("kind") == "pixels"
    env_id = meta.get("env_id") if isinstance(meta.get("env_id"), str) else (PIXEL_TRAIN_ID if pixels else "vservo/Parking-v1")
    warning = None
    if missing:
        why = " (what baselines/pixels.py trained on)" if pixels and "env_id" in missing else ""
        warning = (f"warning: agent {label} stores no {' or '.join(missing)} (an older file); assuming {env_id}{why} "
                   f"with {describe(kwargs)}")
    return env_id, kwargs, warning


def resolve_env_kwargs(env_id: str, kwargs: Mapping[str, Any], label: str) -> dict[str, Any]:
    """The ``vservo/Parking-v1`` kwargs of ``env_id`` with ``kwargs`` on top (``max_episode_steps``
    dropped).  Only this package's parking ids are looked up (in the registry, importing nothing)."""
    import gymnasium as gym

    import vservo_gym  # registers the ids

    spec = gym.registry.get(env_id) if env_id.startswith("vservo/") else None
    if spec is None:
        raise ValueError(f"agent {label}: its env_id {env_id!r} is not one of vservo_gym's envs")
    merged = {**kwargs, **{k: v for k, v in spec.kwargs.items() if k not in kwargs}}  # the stored ones first (headers)
    merged.pop("max_episode_steps", None)
    if spec.entry_point == vservo_gym.BENCHMARK_ENTRY_POINT:
        from vservo_gym.envs.benchmark import SETTINGS

        return SETTINGS[merged.pop("setting", "benchmark")].kwargs(**merged)
    if spec.entry_point == vservo_gym.PARKING_ENTRY_POINT:
        return merged
    raise ValueError(f"agent {label}: its env_id {env_id!r} is not a vservo/Parking env (a goal env's agent takes another observation)")


def agent_env_kwargs(agent: Any, label: str, benchmark: str | None = None) -> dict[str, Any]:
    """The ``vservo/Parking-v1`` kwargs ``agent`` runs on in ``evaluate`` and ``demo``: its own env
    (a header line on stdout; the warning of :func:`agent_settings` on stderr), or with ``benchmark``
    that setting's kwargs and the agent's sensor (:data:`SENSOR_KEYS`).  ``ValueError`` as
    :func:`resolve_env_kwargs`."""
    env_id, stored, warning = agent_settings(agent, label)
    if warning:
        print(warning, file=sys.stderr)
    print(f"agent {label}: trained on {env_id} ({describe(stored)})")
    own = resolve_env_kwargs(env_id, stored, label)
    if benchmark is None:
        return own
    from vservo_gym.envs.benchmark import SETTINGS

    return {**SETTINGS[benchmark].kwargs(), **{k: own[k] for k in SENSOR_KEYS if k in own}}


def required_keys(policy: Any) -> tuple[str, ...]:
    """The observation keys ``policy`` reads (``()``: unknown, not checked)."""
    spec = getattr(policy, "spec", None)
    if spec is not None and hasattr(spec, "width") and hasattr(spec, "height"):
        return IMAGE_KEYS
    if spec is not None and hasattr(spec, "n_features"):
        return FEATURE_KEYS
    keys = getattr(policy, "observation_keys", None)  # a policy that declares what it reads (zero, random: nothing)
    if keys is not None:
        return tuple(keys)
    if type(policy).__module__.startswith("vservo_gym.policies"):
        return FEATURE_KEYS
    return ()


def check_fits(policy: Any, env: Any, label: str) -> None:
    """``ValueError`` (one line, naming both sides) unless ``env`` (a single or a native vector
    env) gives ``policy`` the observation it reads; see the module docstring."""
    space = getattr(env, "single_observation_space", None) or env.observation_space
    have = sorted(getattr(space, "spaces", {}))
    need = required_keys(policy)
    native = env.unwrapped
    mode = getattr(getattr(native, "observation_config", None), "observation", None)
    missing = [k for k in need if k not in have]
    if missing:
        hint = "--observation image" if need == IMAGE_KEYS else "the feature observation (--observation features or frontend)"
        raise ValueError(f"{label} reads the observation keys {list(need)}, but observation={mode!r} gives {have} "
                         f"(missing {missing}); it needs {hint}")
    spec = getattr(policy, "spec", None)
    if spec is None:
        return
    if need == IMAGE_KEYS:
        size = tuple(native.observation_config.image_size)
        if size != (spec.width, spec.height):
            raise ValueError(f"{label}'s network takes {spec.width}x{spec.height} images, but this env renders "
                             f"{size[0]}x{size[1]} (image_size); use the agent's image_size {(spec.width, spec.height)}")
    elif need == FEATURE_KEYS:
        n = int(native.config.num_features)
        if n != int(spec.n_features):
            scene = getattr(native.config, "scene", None)
            raise ValueError(f"{label}'s network takes n_features={spec.n_features}, but this env has {n} features"
                             + (f" (scene {scene!r})" if isinstance(scene, str) else "")
                             + f"; use its own scene or one with {spec.n_features} features")
