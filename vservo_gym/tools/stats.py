"""Statistics of reported rates and paired comparisons: the one home of the project's
confidence intervals and tests.

* :func:`wilson_ci`: Wilson score interval of a rate (every rate the project reports);
* :func:`bootstrap_ci`: percentile-bootstrap interval of a mean, median or p95 over episodes;
* :func:`mcnemar_exact`: McNemar's exact test of two policies' success on the *same* seeds
  (paired: only the discordant episodes count);
* :func:`paired_bootstrap_diff`: a bootstrap interval of the paired difference of a statistic.
"""
from __future__ import annotations

import math
import warnings
from typing import Sequence

import numpy as np

__all__ = ["bootstrap_ci", "wilson_ci", "mcnemar_exact", "paired_bootstrap_diff"]


def _stat(x: np.ndarray, stat: str) -> np.ndarray:
    """Statistic along the last axis, ignoring NaN (NaN where all are NaN)."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        if stat == "mean":
            return np.nanmean(x, axis=-1)
        if stat == "median":
            return np.nanmedian(x, axis=-1)
        if stat == "p95":
            return np.nanpercentile(x, 95, axis=-1)
    raise ValueError(f"unknown statistic {stat!r}")


def bootstrap_ci(values: Sequence[float], stat: str = "mean", n_boot: int = 1000, seed: int = 0,
                 level: float = 0.95) -> tuple[float, float, float]:
    """``(value, ci_low, ci_high)``: the statistic (``mean``/``median``/``p95``, NaN ignored) and
    its percentile-bootstrap CI (``n_boot`` resamples of the episodes with replacement, with a
    fixed ``seed``).  The interval is widened to contain the point estimate when (rarely, for
    a skewed quantile) it does not.  All NaN (e.g. time to success without a success): NaNs.

    >>> bootstrap_ci([1.0] * 10)
    (1.0, 1.0, 1.0)
    """
    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0 or np.isnan(x).all():
        return float("nan"), float("nan"), float("nan")
    value = float(_stat(x, stat))
    rng = np.random.default_rng(seed)
    boots = _stat(x[rng.integers(0, x.size, size=(int(n_boot), x.size))], stat)
    boots = boots[np.isfinite(boots)]
    a = (1.0 - level) / 2.0
    lo, hi = np.percentile(boots, [100 * a, 100 * (1 - a)]) if boots.size else (value, value)
    return value, float(min(lo, value)), float(max(hi, value))


def wilson_ci(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial rate (95 % by default).

    >>> [round(x, 3) for x in wilson_ci(98, 100)]
    [0.93, 0.994]
    """
    if n <= 0:
        raise ValueError(f"n must be > 0, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes must lie in [0, n = {n}], got {successes}")
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # the bounds at p = 0 and p = 1 are 0 and 1 exactly (rounding would leave 1 - 1e-16)
    return (0.0 if successes == 0 else float(centre - half)), (1.0 if successes == n else float(centre + half))


def mcnemar_exact(a: Sequence[bool], b: Sequence[bool]) -> dict[str, float]:
    """McNemar's exact test of paired binary outcomes ``a`` and ``b`` (episode ``k`` of both on
    the same seed): ``n01`` episodes where only ``b`` succeeds, ``n10`` only ``a``, and the
    two-sided exact binomial p-value ``min(1, 2 P(X <= min(n01, n10)))`` with ``X ~ Bin(n01 +
    n10, 1/2)`` (1 when no episode is discordant).

    >>> r = mcnemar_exact([True] * 10 + [False] * 10, [True] * 10 + [True] * 10)
    >>> r["n10"], r["n01"], round(r["p_value"], 5)
    (0, 10, 0.00195)
    """
    x, y = np.asarray(a, dtype=bool).ravel(), np.asarray(b, dtype=bool).ravel()
    if x.shape != y.shape or x.size == 0:
        raise ValueError(f"mcnemar_exact needs two non-empty outcome arrays of one length, got {x.size} and {y.size}")
    n10, n01 = int(np.sum(x & ~y)), int(np.sum(~x & y))
    n = n10 + n01
    k = min(n10, n01)
    p = 1.0 if n == 0 else min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n)
    return {"n10": n10, "n01": n01, "p_value": float(p), "difference": float(y.mean() - x.mean())}


def paired_bootstrap_diff(a: Sequence[float], b: Sequence[float], stat: str = "mean", n_boot: int = 2000, seed: int = 0,
                          level: float = 0.95) -> tuple[float, float, float]:
    """``(value, low, high)`` of ``stat(b) - stat(a)`` for paired episodes (the same seeds), with
    a percentile-bootstrap interval that resamples the *pairs* (NaN ignored within each)."""
    x, y = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    if x.shape != y.shape or x.size == 0:
        raise ValueError(f"paired_bootstrap_diff needs two non-empty arrays of one length, got {x.size} and {y.size}")
    value = float(_stat(y, stat) - _stat(x, stat))
    idx = np.random.default_rng(seed).integers(0, x.size, size=(int(n_boot), x.size))
    boots = _stat(y[idx], stat) - _stat(x[idx], stat)
    boots = boots[np.isfinite(boots)]
    if not boots.size or not math.isfinite(value):
        return value, float("nan"), float("nan")
    q = (1.0 - level) / 2.0
    lo, hi = np.percentile(boots, [100 * q, 100 * (1 - q)])
    return value, float(min(lo, value)), float(max(hi, value))
