"""Per-cell metrics of the comparison (:mod:`vservo_gym.rl.compare.grid`) with percentile-bootstrap
95 % confidence intervals."""
from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np

__all__ = ["METRICS", "bootstrap_ci", "cell_metrics", "wilson_ci"]

#: (column, per-episode field, statistic, description)
METRICS: tuple[tuple[str, str, str, str], ...] = (
    ("success_rate", "success", "mean", "fraction reaching 5 cm / 2 deg"),
    ("time_to_success_s", "t_success", "median", "median time to success (successes), s"),
    ("path_length_m", "path_success", "median", "median path length to success (successes), m"),
    ("effort", "effort_success", "median", "median integral of (v/vmax)^2+(w/wmax)^2 dt to success (successes), s"),
    ("frac_lt3_visible", "frac_lt3", "mean", "mean fraction of steps with < 3 features measured"),
    ("failure_rate", "failed", "mean", "fraction ending in features_lost or collision"),
    ("final_pos_err_m_median", "final_pos", "median", "position error at episode end (m), median"),
    ("final_pos_err_m_p95", "final_pos", "p95", "position error at episode end (m), p95"),
    ("final_head_err_deg_median", "final_head", "median", "|heading error| at episode end (deg), median"),
    ("final_head_err_deg_p95", "final_head", "p95", "|heading error| at episode end (deg), p95"),
    ("settled_pos_err_m_median", "settled_pos", "median", "position error after 100 s, no stop on success (m), median"),
    ("settled_pos_err_m_p95", "settled_pos", "p95", "position error after 100 s, no stop on success (m), p95"),
    ("settled_head_err_deg_median", "settled_head", "median", "|heading error| after 100 s (deg), median"),
    ("settled_head_err_deg_p95", "settled_head", "p95", "|heading error| after 100 s (deg), p95"),
)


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


def cell_metrics(ep: dict[str, np.ndarray], n_boot: int = 1000, seed: int = 0) -> list[dict[str, float]]:
    """One dict per cell index in ``ep["cell"]``: every metric of :data:`METRICS` with CI."""
    rows = []
    for j in np.unique(ep["cell"]):
        sel = ep["cell"] == j
        row: dict[str, float] = {"n_episodes": int(sel.sum())}
        for col, field, stat, _ in METRICS:
            v, lo, hi = bootstrap_ci(ep[field][sel], stat, n_boot, seed)
            row[col], row[f"{col}_ci_low"], row[f"{col}_ci_high"] = v, lo, hi
        for name in ("features_lost", "collision", "timeout"):
            row[f"n_{name}"] = int(np.sum(ep["failure"][sel] == name))
        rows.append(row)
    return rows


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
    return float(centre - half), float(centre + half)
