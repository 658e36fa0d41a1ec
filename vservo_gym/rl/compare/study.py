"""Comparison study: the paper's analytic policy vs its oracle, PBVS and learned agents.

``vservo-gym compare [--grid default|small] [--episodes 100] [--policies all]
[--out results/compare] [--scene random] [--ray ADDRESS|local [--workers N]]`` evaluates every policy on every cell of a grid

* pixel noise ``noise_px`` in {0, 0.3, 1, 2} px  x  ``dropout`` in {0, 0.1, 0.3}
* x field of view: ``default`` (the scene's 680x420 image, f = 700 px, 52 deg) or
  ``narrow``: the same intrinsics with ``margin_px = (140, 60)``, i.e. a usable
  400x300 px window (32 deg x 24 deg).  A margin, not a longer focal length, so that
  a pixel of noise is the same angle in both FOVs (a longer lens would also shrink the
  noise in normalized coordinates and mix two effects).  Because the ``random`` scene
  is redrawn until every point is visible at the start and at the goal, the narrow
  cells also have points nearer the optical axis: the FOV changes the scene
  distribution as a real narrower camera would.

and writes to ``--out``: ``summary.csv`` (one row per policy x cell; every metric with
``_ci_low``/``_ci_high``), ``summary.md`` (tables and auto-generated findings), and PNG
plots (:mod:`vservo_gym.rl.compare.report`).  Before the grid runs, :func:`check_inputs` builds
every policy (agents loaded), checks that each can read the cells' observation (an agent's
feature count against the scene's) and probes ``--out`` with a write: a bad name or folder is
one line, not a traceback after the whole grid.  On Ray, a task whose worker dies runs again
(:data:`~vservo_gym.rl.compare.ray_tasks.RETRIES` times; the finished tasks are kept).

Episodes and seeds
------------------
Episode ``k`` of **every** cell and policy is ``reset(seed=20_000_000 + k)``
(:data:`SEED_BASE`; training uses seeds from 0, the RL eval callbacks from 10_000_000),
so that all policies face the same scenes, starts and noise draws (counter-based noise;
paired comparisons).  All cells of one policy run as **one batch** (one native vector env
per cell, their observations concatenated: the batched estimator costs ~linear in the
batch only beyond a few hundred envs), one episode per env.  With ``--ray`` (a cluster
address, or ``local`` for a Ray on this machine with ``--workers`` CPUs; :mod:`vservo_gym.rl.distributed`)
the grid runs as Ray tasks instead: one per cell for the built-in policies, one per learned agent
(the same batch as here); the per-episode numbers and the output files are the same as the
local run's, timings aside.

One pass gives both the task metrics and the final precision: each env runs with
``terminate_on_success=False`` up to ``max_episode_steps`` (1000 = 100 s) or a failure.
The env, its noise and the policies are deterministic given the seed, so the trajectory
up to the first success is exactly the episode that ``terminate_on_success=True`` would
have run (checked in ``tests/test_compare.py``).  Metrics (per cell and policy, each with a
95 % percentile-bootstrap CI over episodes, 1000 resamples, fixed seed):

==========================  =============================================================
``success_rate``            fraction of episodes successful before a failure or 100 s: parked
                            (5 cm / 2 deg and stopped for 1 s) on v1, reached on v0
``time_to_success_s``       median over successful episodes
``path_length_m``           median over successful episodes, path of the camera to success
``effort``                  median over successful episodes of the integral of
                            ``(v/v_max)^2 + (w/w_max)^2`` (applied commands) dt up to success (s)
``frac_lt3_visible``        mean over episodes of the fraction of steps with fewer than 3
                            features measured (after dropout), up to success or the end
``failure_rate``            fraction ending in ``features_lost`` or ``collision`` (before success)
``final_pos_err_m_*``       position error where the standard episode ends (success,
                            failure or 100 s): ``_median``, ``_p95``
``final_head_err_deg_*``    the same for |heading error| (deg)
``settled_pos_err_m_*``     final precision: position error after 100 s without
                            termination on success (or at a failure)
``settled_head_err_deg_*``  the same for |heading error| (deg)
==========================  =============================================================

Policies: ``analytic`` (:class:`vservo_gym.policies.AnalyticPolicy`), ``oracle`` (the same
controller on the true state, :class:`vservo_gym.policies.OraclePolicy`), ``pbvs``
(:class:`~vservo_gym.policies.PolarPBVSPolicy`), every agent shipped in
``vservo_gym/rl/agents`` (``<name>.zip`` + ``.json``, loaded by :func:`vservo_gym.rl.zoo.load`) and the
behaviour-cloned agents (``*.pt``, :mod:`vservo_gym.rl.bc`); ``agents_dir`` (``--agents-dir``)
takes them from another folder (0.6.0 ships none: ``baselines/candidates/``).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vservo_gym.envs.benchmark import NARROW_MARGIN_PX
from vservo_gym.rl.compare import grid as _grid, report  # module attributes: tests patch make_policy, run_policy there
from vservo_gym.rl.compare.grid import DEFAULT_POLICIES, GRIDS, SEED_BASE, CompareInputError, available_agents, grid_cells
from vservo_gym.rl.compare.ray_tasks import run_distributed
from vservo_gym.rl.compare.stats import cell_metrics
from vservo_gym.rl.distributed import DistributedError, add_ray_arguments, cli_check
from vservo_gym.rl.shipped import AGENTS_DIR

__all__ = ["run_comparison", "build_parser", "run_cli", "main"]


def run_comparison(
    policies: Sequence[str] | None = None,
    grid: str | dict = "default",
    episodes: int = 100,
    scene: str = "random",
    n_features: int = 4,
    max_steps: int = 1000,
    out: str | Path | None = "results/compare",
    n_boot: int = 1000,
    seed: int = SEED_BASE,
    plots: bool = True,
    progress: bool = True,
    trace_episodes: int = 2,
    agents_dir: str | Path = AGENTS_DIR,
    ray_address: str | None = None,
    num_cpus: int | None = None,
) -> dict[str, Any]:
    """Evaluate ``policies`` (default: built-ins + every shipped agent) over the grid;
    write the outputs to ``out`` (unless ``None``); return rows, per-episode data and timing.

    ``ray_address`` (``"local"`` with ``num_cpus`` workers, or a cluster address; see
    :mod:`vservo_gym.rl.distributed`) runs the grid as Ray tasks (:func:`vservo_gym.rl.compare.ray_tasks.distributed_units`) with
    the same per-episode numbers and output files as the local run (timings aside)."""
    import torch
    from vservo_gym.tools.progress import progress_bar

    torch.set_num_threads(1)
    if policies is None:
        policies = list(DEFAULT_POLICIES) + available_agents(agents_dir)
    cells = grid_cells(grid)
    _grid.check_inputs(policies, cells, scene, n_features, max_steps, agents_dir, out)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    episodes_by_policy: dict[str, dict[str, np.ndarray]] = {}
    timing: dict[str, float] = {}
    # trace the first episodes of a representative cell (noise 0.3 px, dropout 0.1, default FOV if present)
    ref = next((j for j, c in enumerate(cells) if (c.noise_px, c.dropout, c.fov) == (0.3, 0.1, "default")), 0)
    slots = [ref * episodes + k for k in range(min(trace_episodes, episodes))]
    if ray_address is None:
        bar = progress_bar(total=len(policies) * max_steps, desc="compare", unit="step", disable=not progress, file=sys.stderr)
        for name in policies:
            tp = time.perf_counter()
            batch = _grid.CellBatch(cells, episodes, scene, n_features, max_steps, seed)
            pol = _grid.make_policy(name, batch, agents_dir)
            bar.set_postfix_str(f"{name} ({batch.num_envs} envs)")
            before = bar.n
            ep = _grid.run_policy(pol, batch, slots, bar)
            batch.close()
            bar.update(before + max_steps - bar.n)
            episodes_by_policy[name] = ep
            timing[name] = time.perf_counter() - tp
        bar.close()
    else:
        episodes_by_policy, timing = run_distributed(policies, cells, (episodes, scene, n_features, max_steps, seed), slots,
                                                     agents_dir, ray_address, num_cpus, progress)
    for name in policies:
        for j, m in enumerate(cell_metrics(episodes_by_policy[name], n_boot)):
            c = cells[j]
            rows.append({"policy": name, "noise_px": c.noise_px, "dropout": c.dropout, "fov": c.fov, **m})
    runtime = time.perf_counter() - t0
    result = {"rows": rows, "episodes": episodes_by_policy, "cells": cells, "policies": list(policies),
              "timing": timing, "runtime_s": runtime, "trace_cell": cells[ref], "settings": {
                  "grid": grid if isinstance(grid, str) else "custom", "episodes": episodes, "scene": scene,
                  "n_features": n_features, "max_steps": max_steps, "n_boot": n_boot, "seed_base": seed,
                  "narrow_margin_px": list(NARROW_MARGIN_PX), "code_rev": _code_rev()}}
    if out is not None:
        result["files"] = report.write_all(result, out, plots=plots)
    return result


def _code_rev() -> str:
    """The git commit of the code (``VSERVO_CODE_REV`` overrides, e.g. for a snapshot)."""
    if os.environ.get("VSERVO_CODE_REV"):
        return os.environ["VSERVO_CODE_REV"]
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True,
                              text=True, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def build_parser(prog: str = "vservo-gym compare") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog,
                                description="Compare the analytic policy, its oracle, PBVS and learned agents over a noise x dropout x FOV grid")
    p.add_argument("--grid", default="default", choices=sorted(GRIDS),
                   help="the cells: default (noise x dropout x FOV), small (a quick subset), benchmark (the four benchmark settings)")
    p.add_argument("--episodes", type=int, default=100, help="episodes per cell (seeds 20_000_000 + k; default: 100)")
    p.add_argument("--policies", default="all", help=f"comma list, or 'all' = {','.join(DEFAULT_POLICIES)} + the shipped agents (default: all)")
    p.add_argument("--out", default="results/compare", help="output folder for summary.csv/md, meta.json and plots (default: results/compare)")
    p.add_argument("--scene", default="random", help="scene of every cell (default: random)")
    p.add_argument("--n-features", type=int, default=4, help="features of random scenes (default: 4)")
    p.add_argument("--max-steps", type=int, default=1000, help="episode length limit (1000 = 100 s; default: 1000)")
    p.add_argument("--boot", type=int, default=1000, help="bootstrap resamples of the confidence intervals (default: 1000)")
    p.add_argument("--no-plots", action="store_true", help="write the tables only")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.add_argument("--agents-dir", default=None, help="take the learned agents from this folder (default: the shipped ones, "
                                                      "vservo_gym/rl/agents)")
    add_ray_arguments(p)
    return p


def run_cli(argv: list[str] | None = None, prog: str = "vservo-gym compare") -> dict[str, Any]:
    """The command line of the comparison; returns :func:`run_comparison`'s result (exit 2 on bad options)."""
    p = build_parser(prog)
    a = p.parse_args(argv)
    if a.episodes < 1 or a.boot < 1 or a.max_steps < 1 or a.n_features < 2:
        p.error("--episodes, --boot and --max-steps must be >= 1, --n-features >= 2")
    if Path(a.out).exists() and not Path(a.out).is_dir():
        p.error(f"--out {a.out!r} exists and is not a folder")
    cli_check(a, p.prog)
    pols = None if a.policies == "all" else [s.strip() for s in a.policies.split(",") if s.strip()]
    if a.agents_dir is not None and not Path(a.agents_dir).is_dir():
        p.error(f"--agents-dir {a.agents_dir!r}: no such folder")
    try:
        res = run_comparison(pols, a.grid, a.episodes, a.scene, a.n_features, a.max_steps, a.out, a.boot,
                             plots=not a.no_plots, progress=not a.no_progress, ray_address=a.ray, num_cpus=a.workers,
                             agents_dir=AGENTS_DIR if a.agents_dir is None else Path(a.agents_dir))
    except (DistributedError, CompareInputError) as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    print(f"policies: {', '.join(res['policies'])}; {len(res['cells'])} cells x {a.episodes} episodes")
    for k, v in res["timing"].items():
        print(f"  {k:10s} {v:7.1f} s")
    print(f"total runtime {res['runtime_s']:.1f} s ({res['runtime_s'] / 60:.1f} min); wrote {', '.join(str(f) for f in res.get('files', []))}")
    return res


def main(argv: list[str] | None = None) -> int:
    """``vservo-gym compare``: see :func:`run_cli`."""
    run_cli(argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
