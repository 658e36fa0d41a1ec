"""Per-cell metrics of the comparison (:mod:`vservo_gym.rl.compare.grid`) with percentile-bootstrap
95 % confidence intervals."""
from __future__ import annotations

import numpy as np

from vservo_gym.tools.stats import bootstrap_ci, wilson_ci

__all__ = ["METRICS", "bootstrap_ci", "cell_metrics", "wilson_ci"]

#: (column, per-episode field, statistic, description)
METRICS: tuple[tuple[str, str, str, str], ...] = (
    ("success_rate", "success", "mean", "fraction successful (v1: parked at 5 cm / 2 deg; v0: reached)"),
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
