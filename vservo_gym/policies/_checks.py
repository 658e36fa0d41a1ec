"""The checks of the policies' settings, shared by every policy and options class.

Each check is ``check(value, name) -> canonical value`` and raises ``TypeError`` /
``ValueError`` starting with ``name``, in the wording of :mod:`vservo_gym.core.checks`.  The
options dataclasses declare their fields as specs (:mod:`vservo_gym.core.fields`); the
policies' shared arguments (``dt``, the speed limits) read the env's specs
(:class:`~vservo_gym.sim.ParkingConfig`, :class:`~vservo_gym.sim.kinematics.RobotLimits`).
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Sequence

import numpy as np

from vservo_gym.control import Gains
from vservo_gym.core import fields as F
from vservo_gym.core.checks import _got, boolean, instance
from vservo_gym.sim.kinematics import RobotLimits
from vservo_gym.sim.simulator import ParkingConfig

Check = Callable[[Any, str], Any]  #: ``check(value, name)``: the canonical value, or TypeError / ValueError naming ``name``


def _spec(spec: F.Spec) -> Check:
    """The check of a field spec, as ``check(value, name)``."""
    return lambda value, name: F.check(spec, value, name)


def _real(low: float, high: float, flags: str = "", unit: str = "") -> Check:
    """A check of a real number in ``[low, high]`` (a float); ``flags``: ``(`` the low end
    open, ``N`` None allowed, ``i`` inf allowed."""
    return _spec(F.Spec("real", low, high, low_open="(" in flags, none_ok="N" in flags, inf_ok="i" in flags, unit=unit))


def _callable(value: Any, name: str) -> Any:
    """``value`` if it is callable (or None)."""
    if value is None or callable(value):
        return value
    raise TypeError(f"{name} must be a callable or None, got {_got(value)}")


def _box(space: Any, name: str) -> Any:
    """``space`` (None, or a Box with ``low``/``high`` of shape ``(2,)`` and ``low <= 0 <= high``, ``low < high``)."""
    if space is None:
        return None
    try:
        low, high = np.asarray(space.low, dtype=float), np.asarray(space.high, dtype=float)
    except (AttributeError, TypeError, ValueError):
        raise TypeError(f"{name} must be None or a Box with low and high, got {_got(space)}") from None
    if low.shape != (2,) or high.shape != (2,) or not ((low <= 0) & (0 <= high) & (low < high)).all():
        raise ValueError(f"{name} must be a (v, w) Box of shape (2,) with low <= 0 <= high and low < high, "
                         f"got low {low.tolist()} and high {high.tolist()}")
    return space


def _limit(name: str) -> Check:
    """The env's speed limit ``name``, or None or inf (no limit)."""
    return _spec(dataclasses.replace(F.spec_of(RobotLimits, name), none_ok=True, inf_ok=True))


#: the checks of the policies' shared arguments: dt and the limits as the env's (ParkingConfig, RobotLimits)
_ARGS: dict[str, Check] = {"dt": _spec(F.spec_of(ParkingConfig, "dt")), "v_max": _limit("v_max"),
                           "w_max": _limit("w_max"), "action_space": _box, "eps": _real(0.0, 1.0),
                           "gains": lambda v, n: instance(v, n, Gains, none_ok=True), "estimator": _callable,
                           "magnitudes": lambda v, n: instance(v, n, Gains, none_ok=True), "paper_plain": boolean}


def _checked(**args: Any) -> list[Any]:
    """The arguments of a policy (names of ``_ARGS``), checked, in their canonical types, in order."""
    return [_ARGS[name](value, name) for name, value in args.items()]


def _unknown(names: Sequence[str], known: Sequence[str], what: str) -> None:
    """TypeError naming the first of ``names`` not in ``known``."""
    bad = [n for n in names if n not in known]
    if bad:
        raise TypeError(f"{bad[0]} is not {what}; valid: {', '.join(sorted(known))}")
