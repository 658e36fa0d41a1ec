"""Argument types of the command lines (``vservo-gym`` and the training scripts): one home for
the range checks, so that ``--episodes 0`` or ``--dropout nan`` is the same one-line argparse
error everywhere, before any work."""
from __future__ import annotations

import argparse
import math
from typing import Callable

__all__ = ["int_at_least", "float_in", "positive_int", "nonneg_int"]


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


positive_int = int_at_least(1)
nonneg_int = int_at_least(0)
