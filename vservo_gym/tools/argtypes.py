"""Argument types of the command lines (``vservo-gym`` and the training scripts): one home for
the range checks, so that ``--episodes 0`` or ``--dropout nan`` is the same one-line argparse
error everywhere, before any work.  An option that sets a config field takes its range from
the field's spec (:func:`spec_float`), so the command line and the config cannot disagree."""
from __future__ import annotations

import argparse
import math
from typing import Callable

from vservo_gym.core import fields as F

__all__ = ["int_at_least", "float_in", "spec_float", "positive_int", "nonneg_int"]


def int_at_least(lo: int) -> Callable[[str], int]:
    """An ``int`` >= ``lo`` (``1.5``, ``x`` and ``-1`` for ``lo=0`` are refused)."""
    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {s!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {s!r}")
        return v

    return parse


def float_in(lo: float, hi: float | None) -> Callable[[str], float]:
    """A finite ``float`` in ``[lo, hi]`` (``hi=None``: no upper bound)."""
    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
        if not math.isfinite(v) or v < lo or (hi is not None and v > hi):
            rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"expected a number {rng}, got {s!r}")
        return v

    return parse


def spec_float(cls: type, name: str) -> Callable[[str], float]:
    """:func:`float_in` over the range of field ``name`` of the config dataclass ``cls``
    (a real field with closed ends, neither None nor inf allowed)."""
    spec = F.spec_of(cls, name)
    if spec.kind != "real" or spec.low_open or spec.high_open or spec.none_ok or spec.inf_ok or math.isinf(spec.low):
        raise ValueError(f"spec_float needs a closed real range, {cls.__name__}.{name} is {spec}")
    return float_in(spec.low, None if math.isinf(spec.high) else spec.high)


positive_int = int_at_least(1)
nonneg_int = int_at_least(0)
