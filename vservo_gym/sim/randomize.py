"""Per-env configs and native domain randomization for :class:`~vservo_gym.sim.ParkingSim`.

Every env of a simulator has its own row of kernel parameters (:data:`vservo_gym.sim.params.PARAMS`),
packed from its own :class:`~vservo_gym.sim.ParkingConfig`.  What every env must share is
refused per env (:data:`FIXED_PER_ENV`: the scene, the number of features and the camera fix
the observation space, ``v_max``/``w_max`` the action space).

Domain randomization: ``randomize={"noise_px": (0.0, 1.0), "dropout": (0.0, 0.2)}`` draws each
randomized field of an env, at each episode start, uniformly in ``[low, high]`` from the
counter-based stream of that episode's key (:data:`vservo_gym.sim.noise.RANDOMIZE_COUNTER`, slot
:func:`slot_of` the field's name), so an env's draws depend only on its seed and episode count:
vector env ``i`` draws what the single env seeded ``s + i`` draws.

Example::

    >>> from vservo_gym.sim import ParkingConfig
    >>> spec = check_randomize({"noise_px": (0, 1)}, ParkingConfig())
    >>> spec
    {'noise_px': (0.0, 1.0)}
    >>> config_with(ParkingConfig(), noise_px=0.5, a_v_max=2.0).limits.a_v_max
    2.0
"""
from __future__ import annotations

import copy
import math
import zlib
from dataclasses import fields
from typing import Any, Mapping

import numpy as np

__all__ = ["FIXED_PER_ENV", "LIMIT_FIELDS", "config_with", "drawn_config", "check_overrides", "check_randomize", "randomizable",
           "field_value", "slot_of"]

#: fields that cannot differ per env, and why
FIXED_PER_ENV: Mapping[str, str] = {
    "scene": "the scene's points and kind are shared",
    "n_features": "the observation space is shared",
    "camera": "the observation space and the image are shared",
    "v_max": "the action space is shared",
    "w_max": "the action space is shared",
}
#: the :class:`~vservo_gym.sim.kinematics.RobotLimits` fields a config takes as keywords
LIMIT_FIELDS = ("v_max", "w_max", "a_v_max", "a_w_max")


def config_with(cfg: Any, **overrides: Any) -> Any:
    """``cfg`` with ``overrides`` (config fields, or ``v_max``/``w_max``/``a_v_max``/``a_w_max``
    of its limits), checked as :meth:`ParkingConfig.from_kwargs` checks them."""
    base = {f.name: getattr(cfg, f.name) for f in fields(cfg)}
    return type(cfg).from_kwargs(**{**base, **overrides})


def drawn_config(cfg: Any, **values: float) -> Any:
    """``cfg`` with the drawn real ``values`` set, skipping the checks: each draw lies between
    the two ends of its range, and :func:`check_randomize` checked both ends as full configs
    (every real field's valid set is an interval, and the cross-field rule on ``min_depth`` is
    monotone), so every draw is a valid config.  ~10x cheaper than :func:`config_with`, which
    matters when thousands of envs start an episode at once."""
    new = copy.copy(cfg)
    lim = {k: float(values.pop(k)) for k in LIMIT_FIELDS if k in values}
    if lim:
        limits = copy.copy(cfg.limits)
        for k, v in lim.items():
            object.__setattr__(limits, k, v)
        object.__setattr__(new, "limits", limits)
    for k, v in values.items():
        object.__setattr__(new, k, float(v))
    return new


def field_value(cfg: Any, name: str) -> Any:
    """The value of config field ``name`` (a limit for :data:`LIMIT_FIELDS`)."""
    return getattr(cfg.limits, name) if name in LIMIT_FIELDS else getattr(cfg, name)


def check_overrides(overrides: Mapping[str, Any], what: str = "set_env_config") -> None:
    """Refuse, in one line naming it, a field of :data:`FIXED_PER_ENV`."""
    for name in overrides:
        if name in FIXED_PER_ENV:
            raise ValueError(f"{what}: {name!r} cannot differ per env ({FIXED_PER_ENV[name]}); set it for all envs "
                             "when the env is made")


def randomizable(cfg: Any) -> tuple[str, ...]:
    """The real-valued fields that may differ per env: those declared ``float`` (or
    ``float | None``), and the acceleration limits."""
    real = tuple(f.name for f in fields(cfg) if str(f.type).startswith("float") and f.name not in FIXED_PER_ENV)
    return real + ("a_v_max", "a_w_max")


def check_randomize(spec: Any, cfg: Any) -> dict[str, tuple[float, float]]:
    """``randomize`` as ``{field: (low, high)}`` of floats, checked: a dict, known real-valued
    per-env fields, finite ``low <= high``, both ends valid values of the field in ``cfg``
    (one-line ``TypeError``/``ValueError`` naming the field)."""
    if not isinstance(spec, Mapping):
        raise TypeError(f"randomize must be None or a dict {{field: (low, high)}}, got {type(spec).__name__}")
    allowed = randomizable(cfg)
    out: dict[str, tuple[float, float]] = {}
    for name, bounds in spec.items():
        if not isinstance(name, str):
            raise TypeError(f"randomize: field names must be strings, got {name!r}")
        check_overrides({name: None}, "randomize")
        if name not in allowed:
            raise ValueError(f"randomize: {name!r} is not a real-valued per-env field; randomizable: {list(allowed)}")
        if not (isinstance(bounds, (tuple, list)) and len(bounds) == 2 and all(map(_is_real, bounds))):
            raise TypeError(f"randomize[{name!r}] must be a pair (low, high) of real numbers, got {bounds!r}")
        lo, hi = float(bounds[0]), float(bounds[1])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"randomize[{name!r}] must be finite (low, high) with low <= high, got {bounds!r}")
        for end in (lo, hi):
            try:
                config_with(cfg, **{name: end})
            except (TypeError, ValueError) as e:
                raise ValueError(f"randomize[{name!r}] = {bounds!r}: {e}") from None
        out[name] = (lo, hi)
    return out


def _is_real(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def slot_of(name: str) -> int:
    """The hash slot of a randomized field: its name's CRC-32, so that a field's draws do
    not depend on which other fields are randomized."""
    return zlib.crc32(name.encode())
