"""Outputs of the comparison study (:mod:`vservo_gym.rl.compare.study`): CSV, markdown summary and plots.

Every file is written atomically (a temporary file in the same folder, then
``os.replace``).  The comparison notebook is built by ``python -m baselines.notebook
--notebook notebooks/02_rl_vs_analytic.ipynb`` (repository only).
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vservo_gym.rl.compare.grid import BUILTIN_POLICIES
from vservo_gym.rl.compare.stats import METRICS
from vservo_gym.tools.atomic import save_figure, write_text

__all__ = ["CSV_COLUMNS", "write_all", "rows_to_csv", "read_csv", "markdown_summary", "findings",
           "plot_success", "plot_trajectories", "plot_precision"]

KEY = ("policy", "noise_px", "dropout", "fov")
CSV_COLUMNS = list(KEY) + ["n_episodes"] + [c for m in METRICS for c in (m[0], f"{m[0]}_ci_low", f"{m[0]}_ci_high")] \
    + ["n_features_lost", "n_collision", "n_timeout"]
LEARNED_HINT = "learned"  # any policy not in BUILTIN_POLICIES is a learned agent


def is_learned(name: str) -> bool:
    """A learned agent (a file), not a policy of the registry (the zero and random floors included)."""
    return name not in BUILTIN_POLICIES


# ----------------------------------------------------------------------------- CSV
def rows_to_csv(rows: Sequence[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def read_csv(path: str | Path) -> list[dict[str, Any]]:
    """Rows of ``summary.csv`` with numbers parsed (``nan`` stays NaN)."""
    out = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = {}
            for k, v in r.items():
                if k in ("policy", "fov"):
                    row[k] = v
                else:
                    try:
                        row[k] = float(v)
                    except ValueError:
                        row[k] = v
            out.append(row)
    return out


# ----------------------------------------------------------------------------- markdown
def _fmt(v: float, digits: int = 2) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _ci(r: dict[str, Any], col: str, digits: int = 2) -> str:
    return f"{_fmt(r[col], digits)} [{_fmt(r[col + '_ci_low'], digits)}, {_fmt(r[col + '_ci_high'], digits)}]"


def _cells(rows: Sequence[dict[str, Any]]) -> list[tuple[float, float, str]]:
    seen: list[tuple[float, float, str]] = []
    for r in rows:
        c = (float(r["noise_px"]), float(r["dropout"]), str(r["fov"]))
        if c not in seen:
            seen.append(c)
    return seen


def _policies(rows: Sequence[dict[str, Any]]) -> list[str]:
    out: list[str] = []
    for r in rows:
        if r["policy"] not in out:
            out.append(r["policy"])
    return out


def _index(rows: Sequence[dict[str, Any]]) -> dict[tuple, dict[str, Any]]:
    return {(r["policy"], float(r["noise_px"]), float(r["dropout"]), str(r["fov"])): r for r in rows}


def _table(rows: Sequence[dict[str, Any]], col: str, digits: int = 2) -> str:
    pols, idx = _policies(rows), _index(rows)
    lines = ["| noise px | dropout | FOV | " + " | ".join(pols) + " |", "|---|---|---|" + "---|" * len(pols)]
    for n, d, f in _cells(rows):
        vals = [(_ci(idx[(p, n, d, f)], col, digits) if (p, n, d, f) in idx else "") for p in pols]
        lines.append(f"| {n:g} | {d:g} | {f} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def findings(rows: Sequence[dict[str, Any]], reference: str = "analytic") -> list[str]:
    """Plain sentences: for each other policy, the cells where its success rate is above or
    below ``reference``'s with disjoint 95 % CIs, its mean success over the grid, and the
    same for the settled (final-precision) position error."""
    idx, pols, cells = _index(rows), _policies(rows), _cells(rows)
    if reference not in pols:
        return [f"No `{reference}` rows: nothing to compare against."]
    out = []
    learned = [p for p in pols if is_learned(p)]
    if not learned:
        out.append("No learned agent was evaluated (none shipped in `vservo_gym/rl/agents`).")
    for p in [q for q in pols if q != reference]:
        better, worse, same = [], [], []
        s_p, s_r, prec_b, prec_w = [], [], [], []
        for c in cells:
            a, b = idx.get((p,) + c), idx.get((reference,) + c)
            if a is None or b is None:
                continue
            lab = f"{c[0]:g} px/{c[1]:g}/{c[2]}"
            s_p.append(a["success_rate"])
            s_r.append(b["success_rate"])
            if a["success_rate_ci_low"] > b["success_rate_ci_high"]:
                better.append(lab)
            elif a["success_rate_ci_high"] < b["success_rate_ci_low"]:
                worse.append(lab)
            else:
                same.append(lab)
            pa, pb = a["settled_pos_err_m_median"], b["settled_pos_err_m_median"]
            if np.isfinite(pa) and np.isfinite(pb):
                if a["settled_pos_err_m_median_ci_high"] < b["settled_pos_err_m_median_ci_low"]:
                    prec_b.append(lab)
                elif a["settled_pos_err_m_median_ci_low"] > b["settled_pos_err_m_median_ci_high"]:
                    prec_w.append(lab)
        kind = "learned agent" if is_learned(p) else "baseline"
        s = (f"**{p}** ({kind}) vs **{reference}**: mean success over the grid {np.mean(s_p):.2f} vs {np.mean(s_r):.2f}; "
             f"higher success (disjoint 95 % CIs) in {len(better)}/{len(s_p)} cells"
             + (f" ({', '.join(better)})" if better else "")
             + f", lower in {len(worse)}" + (f" ({', '.join(worse)})" if worse else "")
             + f", no clear difference in {len(same)}.")
        s += (f" Settled position error (at the time limit, no stop on success): smaller in {len(prec_b)} cells, "
              f"larger in {len(prec_w)} cells.")
        out.append(s)
    return out


def markdown_summary(result: dict[str, Any]) -> str:
    rows, st = result["rows"], result["settings"]
    lines = [
        "# RL vs analytic: comparison grid",
        "",
        f"Generated by `vservo-gym compare --grid {st['grid']} --episodes {st['episodes']} --scene {st['scene']}`"
        f" ({st['episodes']} episodes per cell, seeds {st['seed_base']} + k shared by all cells and policies; "
        f"{st['max_steps']} steps max = {st['max_steps'] / 10:g} s; narrow FOV = margin {tuple(st['narrow_margin_px'])} px "
        "on the 680x420 image).",
        f"Runtime {result['runtime_s']:.0f} s ({result['runtime_s'] / 60:.1f} min) on this machine: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in result.get("timing", {}).items()) + ".",
        "",
        "Values are `estimate [95 % CI]`, percentile bootstrap over episodes "
        f"({st['n_boot']} resamples, fixed seed). Success: 5 cm and 2 deg before a failure or the time limit.",
        "",
        "## Findings (auto-generated from the numbers)",
        "",
        *[f"- {s}" for s in findings(rows)],
        "",
        "## Success rate",
        "",
        _table(rows, "success_rate"),
        "",
        "## Final precision: settled position error (m), median, at the time limit without stopping on success",
        "",
        _table(rows, "settled_pos_err_m_median", 3),
        "",
        "## Settled |heading error| (deg), median",
        "",
        _table(rows, "settled_head_err_deg_median", 2),
        "",
        "## Time to success (s), median over successes",
        "",
        _table(rows, "time_to_success_s", 1),
        "",
        "## Fraction of steps with fewer than 3 features measured",
        "",
        _table(rows, "frac_lt3_visible", 2),
        "",
        "## Metric definitions",
        "",
        *[f"- `{c}`: {desc}" for c, _, _, desc in METRICS],
        "",
        "All metrics with CIs (and p95 columns, path length, effort, failure counts) are in `summary.csv`.",
        "",
    ]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- plots
def plot_success(rows: Sequence[dict[str, Any]], out_dir: str | Path, x: str = "noise_px") -> Path:
    """Success rate vs ``x`` (``noise_px`` or ``dropout``) per policy with 95 % CI bars; one
    panel per value of the other factor and FOV."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    other = "dropout" if x == "noise_px" else "noise_px"
    fovs = sorted({r["fov"] for r in rows}, key=lambda f: f != "default")
    others = sorted({float(r[other]) for r in rows})
    pols = _policies(rows)
    fig, axes = plt.subplots(len(fovs), len(others), figsize=(3.2 * len(others), 2.8 * len(fovs)),
                             squeeze=False, sharey=True)
    offs = np.linspace(-0.015, 0.015, len(pols)) * (1 if x == "dropout" else 3)
    for i, f in enumerate(fovs):
        for j, o in enumerate(others):
            ax = axes[i, j]
            for k, p in enumerate(pols):
                sel = sorted((r for r in rows if r["policy"] == p and r["fov"] == f and float(r[other]) == o),
                             key=lambda r: float(r[x]))
                if not sel:
                    continue
                xs = np.array([float(r[x]) for r in sel]) + offs[k]
                ys = np.array([r["success_rate"] for r in sel])
                err = np.array([[y - r["success_rate_ci_low"] for y, r in zip(ys, sel)],
                                [r["success_rate_ci_high"] - y for y, r in zip(ys, sel)]])
                ax.errorbar(xs, ys, yerr=np.clip(err, 0, None), marker="o", ms=3, capsize=2, label=p,
                            ls="--" if is_learned(p) else "-")
            ax.set_title(f"{f} FOV, {other.replace('_px', '')}={o:g}", fontsize=9)
            ax.set_ylim(-0.03, 1.03)
            ax.grid(alpha=0.3)
            if i == len(fovs) - 1:
                ax.set_xlabel("pixel noise sigma (px)" if x == "noise_px" else "dropout probability")
            if j == 0:
                ax.set_ylabel("success rate")
    axes[0, -1].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    path = save_figure(fig, Path(out_dir) / f"success_vs_{'noise' if x == 'noise_px' else 'dropout'}.png", dpi=90)
    plt.close(fig)
    return path


def plot_trajectories(result: dict[str, Any], out_dir: str | Path, policies: Sequence[str] | None = None) -> Path | None:
    """Top-down paths and image trajectories of the same traced episodes (same seeds) for
    the analytic policy and the learned agents (or PBVS when no agent ran)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eps = result["episodes"]
    if policies is None:
        learned = [p for p in eps if is_learned(p)]
        policies = [p for p in ["analytic"] + (learned[:2] or ["pbvs"]) if p in eps]
    policies = [p for p in policies if eps[p]["trace"]]
    if not policies:
        return None
    slots = sorted(eps[policies[0]]["trace"])
    fig, axes = plt.subplots(len(slots), 2 * len(policies), figsize=(3.6 * 2 * len(policies), 3.0 * len(slots)), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    cell = result.get("trace_cell")
    for i, s in enumerate(slots):
        for k, p in enumerate(policies):
            tr, ep = eps[p]["trace"][s], eps[p]
            ok = "success" if ep["success"][s] else (ep["failure"][s] or "?")
            ax = axes[i, 2 * k]
            pose, pts = tr["pose"], tr["points"]
            ax.plot(pose[:, 0], pose[:, 1], "-", color="C0", lw=1.2)
            ax.plot(*pose[0, :2], "o", color="C2", ms=4, label="start")
            ax.quiver(pose[0, 0], pose[0, 1], np.cos(pose[0, 2]), np.sin(pose[0, 2]), scale=12, width=0.006, color="C2")
            ax.plot(0, 0, "*", color="k", ms=9, label="goal")
            ax.scatter(pts[:, 0], pts[:, 1], c=colors[: len(pts)], marker="s", s=14, label="features")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
            ax.set_title(f"{p}, seed +{s % result['settings']['episodes']}: {ok}", fontsize=9)
            ax.set_xlabel("x* (m)")
            ax.set_ylabel("y* (m)")
            if i == 0 and k == 0:
                ax.legend(fontsize=6, loc="best")
            ax = axes[i, 2 * k + 1]
            cam = tr["camera"]
            uv = tr["uv"]
            for j in range(uv.shape[1]):
                c = colors[j % len(colors)]
                ax.plot(uv[:, j, 0], uv[:, j, 1], "-", color=c, lw=0.8)
                ax.plot(*tr["desired_uv"][j], "x", color=c, ms=7, mew=2)
            mu, mv = cam.margin_px
            ax.add_patch(plt.Rectangle((mu, mv), cam.width - 2 * mu, cam.height - 2 * mv, fill=False, ls="--", lw=0.8))
            ax.set_xlim(0, cam.width)
            ax.set_ylim(cam.height, 0)
            ax.set_aspect("equal")
            ax.set_title(f"{p}: image (x = desired)", fontsize=9)
            ax.set_xlabel("u (px)")
            ax.set_ylabel("v (px)")
    if cell is not None:
        fig.suptitle(f"Same episodes, {cell.label}", fontsize=10)
    fig.tight_layout()
    path = save_figure(fig, Path(out_dir) / "trajectories.png", dpi=90)
    plt.close(fig)
    return path


def plot_precision(rows: Sequence[dict[str, Any]], out_dir: str | Path) -> Path:
    """Settled position error (median, CI) vs pixel noise per policy, dropout 0, per FOV."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fovs = sorted({r["fov"] for r in rows}, key=lambda f: f != "default")
    d0 = min(float(r["dropout"]) for r in rows)
    fig, axes = plt.subplots(1, len(fovs), figsize=(4.2 * len(fovs), 3.2), squeeze=False)
    for i, f in enumerate(fovs):
        ax = axes[0, i]
        for p in _policies(rows):
            sel = sorted((r for r in rows if r["policy"] == p and r["fov"] == f and float(r["dropout"]) == d0),
                         key=lambda r: float(r["noise_px"]))
            xs = [float(r["noise_px"]) for r in sel]
            ys = np.array([r["settled_pos_err_m_median"] for r in sel])
            lo = np.array([r["settled_pos_err_m_median_ci_low"] for r in sel])
            hi = np.array([r["settled_pos_err_m_median_ci_high"] for r in sel])
            ax.errorbar(xs, ys, yerr=np.clip([ys - lo, hi - ys], 0, None), marker="o", ms=3, capsize=2, label=p)
        ax.set_yscale("log")
        ax.set_title(f"{f} FOV, dropout {d0:g}", fontsize=9)
        ax.set_xlabel("pixel noise sigma (px)")
        ax.set_ylabel("settled position error (m), median")
        ax.grid(alpha=0.3, which="both")
    axes[0, -1].legend(fontsize=7)
    fig.tight_layout()
    path = save_figure(fig, Path(out_dir) / "precision_vs_noise.png", dpi=90)
    plt.close(fig)
    return path


def write_all(result: dict[str, Any], out: str | Path, plots: bool = True) -> list[Path]:
    """``summary.csv``, ``summary.md``, ``meta.json`` and (``plots``) the PNGs in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = [write_text(out / "summary.csv", rows_to_csv(result["rows"])),
             write_text(out / "summary.md", markdown_summary(result))]
    meta = {"settings": result["settings"], "policies": result["policies"], "runtime_s": result["runtime_s"],
            "timing_s": result.get("timing", {}), "cells": [c.label for c in result["cells"]]}
    files.append(write_text(out / "meta.json", json.dumps(meta, indent=1) + "\n"))
    if plots:
        files += [plot_success(result["rows"], out, "noise_px"), plot_success(result["rows"], out, "dropout"),
                  plot_precision(result["rows"], out)]
        t = plot_trajectories(result, out)
        if t is not None:
            files.append(t)
    return files
