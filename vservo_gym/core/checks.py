"""Strict checks of configuration values, shared by every layer (the one home; the field specs
of :mod:`vservo_gym.core.fields` call them).

Each check returns the value in its canonical Python type (``float``, ``int``, ``bool``,
a tuple of floats) or raises: ``TypeError`` for a value of the wrong type, ``ValueError``
for one out of range, both in the form ``"<name> must be <what>, got <value>"``.

* a real number is an ``int``, ``float`` or numpy scalar -- not a bool, a string or an
  array (a 0-d array included: ``np.float64(1)`` is a number, ``np.array(1.0)`` is not);
* an integer is an ``int`` or numpy integer -- not a bool and not ``2.0``;
* a bool is ``True``/``False`` or a numpy bool -- not ``1`` and not ``'no'``.

Example::

    >>> from vservo_gym.core.checks import real
    >>> real(0.1, "dt", 0, 1, low_open=True, unit="seconds")
    0.1
    >>> real("0.1", "dt", 0, 1, low_open=True, unit="seconds")
    Traceback (most recent call last):
    ...
    TypeError: dt must be a real number in (0, 1] (seconds), got str '0.1'
"""
from __future__ import annotations

import math
import numbers
from typing import Any, Sequence

import numpy as np

__all__ = ["real", "integer", "boolean", "choice", "instance", "real_pair", "real_array", "seed", "interval", "put"]


def _show(value: Any) -> str:
    """``repr`` of a value, cut short (an array of a million numbers is not a message)."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _got(value: Any) -> str:
    return f"{type(value).__name__} {_show(value)}"


def _suffix(unit: str) -> str:
    return f" ({unit})" if unit else ""


def interval(low: float, high: float, low_open: bool = False, high_open: bool = False, *, num: Any = "{:g}".format,
             unbounded: str = "finite", prefix: str = "in ") -> str:
    """``"in [0, 1]"``, ``"in (0, 1]"``, ``">= 0"``... for the error messages (``"finite"``
    when unbounded); the tables of :mod:`vservo_gym.core.fields` pass their own number format,
    word and prefix."""
    if math.isinf(low) and math.isinf(high):
        return unbounded
    if math.isinf(high):
        return f"{'>' if low_open else '>='} {num(low)}"
    if math.isinf(low):
        return f"{'<' if high_open else '<='} {num(high)}"
    return f"{prefix}{'(' if low_open else '['}{num(low)}, {num(high)}{')' if high_open else ']'}"


def _is_bool(value: Any) -> bool:
    return isinstance(value, (bool, np.bool_))


def real(value: Any, name: str, low: float = -math.inf, high: float = math.inf, *, low_open: bool = False,
         high_open: bool = False, unit: str = "", inf_ok: bool = False) -> float:
    """``value`` as a float, finite (or ``+inf`` with ``inf_ok``) and in the interval."""
    if _is_bool(value) or not isinstance(value, numbers.Real):
        what = interval(low, high, low_open, high_open).replace("finite", "(finite)")
        raise TypeError(f"{name} must be a real number {what}{' or inf' if inf_ok else ''}{_suffix(unit)}, got {_got(value)}")
    try:
        if isinstance(value, np.longdouble):
            with np.errstate(over="ignore"):  # beyond float64 it becomes inf, rejected below
                x = float(value)
        else:
            x = float(value)
    except OverflowError:  # an int beyond float64
        x = math.inf if value > 0 else -math.inf
    if (x > low if low_open else x >= low) and (x < high if high_open else x <= high) and math.isfinite(x):
        return x
    if inf_ok and x == math.inf:
        return x
    rng = interval(low, high, low_open, high_open)
    finite = "finite and " if not math.isfinite(x) and rng != "finite" else ""
    raise ValueError(f"{name} must be {finite}{rng}{' or inf' if inf_ok else ''}{_suffix(unit)}, got {_show(value)}")


def integer(value: Any, name: str, low: int, high: int, unit: str = "") -> int:
    """``value`` as an int in ``[low, high]``."""
    rng = f"in [{low}, {high}]" if low != high - 1 else f"{low} or {high}"
    if _is_bool(value) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an int {rng}{_suffix(unit)}, got {_got(value)}")
    x = int(value)
    if not low <= x <= high:
        raise ValueError(f"{name} must be {rng}{_suffix(unit)}, got {_show(value)}")
    return x


def boolean(value: Any, name: str) -> bool:
    """``value`` as a bool; only a real bool (numpy's included): ``'no'`` is not False."""
    if not _is_bool(value):
        raise TypeError(f"{name} must be a bool (True or False), got {_got(value)}")
    return bool(value)


def choice(value: Any, name: str, options: Sequence[str]) -> str:
    """``value``, a string among ``options``."""
    if not isinstance(value, str):
        raise TypeError(f"{name} must be one of {tuple(options)}, got {_got(value)}")
    if value not in options:
        raise ValueError(f"{name} must be one of {tuple(options)}, got {_show(value)}")
    return str(value)


def instance(value: Any, name: str, cls: type, none_ok: bool = False) -> Any:
    """``value``, an instance of ``cls`` (or None with ``none_ok``)."""
    if (value is None and none_ok) or isinstance(value, cls):
        return value
    raise TypeError(f"{name} must be a {cls.__name__}{' or None' if none_ok else ''}, got {_got(value)}")


def real_array(value: Any, name: str, shape: tuple[int | None, ...], low: float, high: float, unit: str = "") -> np.ndarray:
    """``value`` as a float64 array of ``shape`` (``None``: any length), every entry finite
    and in ``[low, high]``; a list or an array of real numbers (no bools, no strings)."""
    dims = ", ".join("N" if s is None else str(s) for s in shape)
    what = f"an array of shape ({dims}{',' if len(shape) == 1 else ''}) of finite reals in [{low:g}, {high:g}]{_suffix(unit)}"
    try:
        a = np.asarray(value)
    except ValueError:  # ragged nested lists
        raise TypeError(f"{name} must be {what}, got {_got(value)}") from None
    if a.dtype.kind not in "iuf":  # bools, strings, objects (None, nested junk), complex
        raise TypeError(f"{name} must be {what}, got {_got(value)}")
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        raise ValueError(f"{name} must be {what}, got shape {a.shape}")
    with np.errstate(over="ignore"):  # a longdouble beyond float64 becomes inf, rejected below
        a = a.astype(np.float64)  # a copy: the caller's array may change later
    if not (np.isfinite(a).all() and (a >= low).all() and (a <= high).all()):
        raise ValueError(f"{name} must be {what}, got {_show(value)}")
    return a


def real_pair(value: Any, name: str, low: float, high: float, unit: str = "", ordered: bool = True) -> tuple[float, float]:
    """``value`` as a tuple of two floats in ``[low, high]`` (``first <= second`` if ``ordered``)."""
    a, b = real_array(value, name, (2,), low, high, unit).tolist()
    if ordered and a > b:
        raise ValueError(f"{name} must be a (low, high) pair with low <= high, got {_show(value)}")
    return a, b


def put(obj: Any, name: str, value: Any) -> None:
    """Store a checked value's canonical form in a field of a frozen dataclass."""
    object.__setattr__(obj, name, value)


def seed(value: Any, name: str = "seed", what: str = "None or an int >= 0") -> int | None:
    """A seed: None or a non-negative int (numpy ints too; not a bool, not ``1.5``)."""
    if value is None:
        return None
    if _is_bool(value) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be {what}, got {_got(value)}")
    if value < 0:
        raise ValueError(f"{name} must be {what}, got {_show(value)}")
    return int(value)
