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
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

import gymnasium as gym
import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.envs.benchmark import NARROW_MARGIN_PX, TEST_SEED, camera_with_margin
from vservo_gym.rl.zoo import AGENTS_DIR
from vservo_gym.tools.rollout import Recorder, run

from vservo_gym.rl.distributed import DistributedError, add_ray_arguments, cli_check
from vservo_gym.rl.compare.stats import METRICS, bootstrap_ci, cell_metrics

__all__ = [
    "SEED_BASE", "NARROW_MARGIN_PX", "GRIDS", "BUILTIN_POLICIES", "METRICS", "Cell", "grid_cells",
    "CellBatch", "available_agents", "make_policy", "run_policy", "bootstrap_ci",
    "cell_metrics", "CompareInputError", "check_inputs", "run_comparison", "build_parser", "run_cli", "main",
]

SEED_BASE = TEST_SEED  #: episode k of every cell uses seed SEED_BASE + k (no training used these)
GRIDS: dict[str, dict[str, tuple]] = {
    "default": {"noise_px": (0.0, 0.3, 1.0, 2.0), "dropout": (0.0, 0.1, 0.3), "fov": ("default", "narrow")},
    "small": {"noise_px": (0.3,), "dropout": (0.0, 0.3), "fov": ("default",)},
    # the named benchmark settings (vservo_gym.envs.benchmark): benchmark, noise_2px, dropout_0.3, narrow_fov
    "benchmark": {"cells": ((0.3, 0.0, "default"), (2.0, 0.0, "default"), (0.3, 0.3, "default"), (0.3, 0.0, "narrow"))},
}
BUILTIN_POLICIES = ("analytic", "oracle", "pbvs", "planner", "planner_oracle")

# ----------------------------------------------------------------------------- grid
@dataclass(frozen=True)
class Cell:
    """One condition of the grid."""

    noise_px: float
    dropout: float
    fov: str = "default"

    def __post_init__(self) -> None:
        if self.fov not in ("default", "narrow"):
            raise ValueError(f"fov must be 'default' or 'narrow', got {self.fov!r}")

    @property
    def label(self) -> str:
        return f"noise={self.noise_px:g}px dropout={self.dropout:g} fov={self.fov}"

    def env_kwargs(self, scene: str = "random", n_features: int = 4, max_steps: int = 1000) -> dict[str, Any]:
        kw: dict[str, Any] = {"scene": scene, "noise_px": float(self.noise_px), "dropout": float(self.dropout),
                              "terminate_on_success": False, "max_episode_steps": int(max_steps)}
        if scene == "random":
            kw["n_features"] = int(n_features)
        if self.fov == "narrow":
            kw["camera"] = camera_with_margin(kw, NARROW_MARGIN_PX)
        return kw


def grid_cells(grid: str | dict[str, Sequence]) -> list[Cell]:
    """The cells of a named grid (:data:`GRIDS`) or of a dict with the same keys."""
    g = GRIDS[grid] if isinstance(grid, str) else grid
    if "cells" in g:  # an explicit list of (noise_px, dropout, fov)
        return [Cell(float(n), float(d), f) for n, d, f in g["cells"]]
    return [Cell(float(n), float(d), f) for f in g["fov"] for d in g["dropout"] for n in g["noise_px"]]


# ----------------------------------------------------------------------------- batch of cells
class CellBatch:
    """One native vector env per cell, ``episodes`` envs each, stepped as one batch.

    Slot ``j * episodes + k`` is episode ``k`` (seed ``seed + k``) of cell ``j``.  Exposes the
    true state for the oracle and the metrics (``pose``, ``points``, ``command``, ``uv``).
    """

    def __init__(self, cells: Sequence[Cell], episodes: int, scene: str = "random", n_features: int = 4,
                 max_steps: int = 1000, seed: int = SEED_BASE) -> None:
        self.cells, self.episodes, self.seed = list(cells), int(episodes), int(seed)
        self.envs = [gym.make_vec("vservo/Parking-v1", num_envs=self.episodes, vectorization_mode="vector_entry_point",
                                  **c.env_kwargs(scene, n_features, max_steps)) for c in self.cells]
        self.sims = [e.unwrapped.sim for e in self.envs]
        self.num_envs = self.episodes * len(self.cells)
        self.single_action_space = self.envs[0].single_action_space
        self.dt = self.sims[0].cfg.dt
        lim = self.sims[0].cfg.limits
        self.v_max, self.w_max = lim.v_max, lim.w_max
        self.cell_index = np.repeat(np.arange(len(self.cells)), self.episodes)
        self.cameras = [s.camera for s in self.sims]
        # what the rollout runner reads of a vector env
        self.metadata, self.max_episode_steps = self.envs[0].metadata, int(max_steps)

    @staticmethod
    def _cat_obs(obs: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return {k: np.concatenate([o[k] for o in obs]) for k in obs[0]}

    @staticmethod
    def _cat_info(infos: list[dict[str, Any]]) -> dict[str, np.ndarray]:
        keys = ("position_error", "heading_error", "is_success", "failure", "n_visible", "time")
        return {k: np.concatenate([np.asarray(i[k]) for i in infos]) for k in keys}

    @property
    def seeds(self) -> list[int]:
        """The seed of every slot: episode ``k`` of each cell has seed ``seed + k``."""
        return [self.seed + k for _ in self.cells for k in range(self.episodes)]

    def reset(self, seed: Sequence[int] | None = None) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        seeds = self.seeds if seed is None else [int(s) for s in seed]
        E = self.episodes
        out = [e.reset(seed=seeds[j * E:(j + 1) * E]) for j, e in enumerate(self.envs)]
        return self._cat_obs([o for o, _ in out]), self._cat_info([i for _, i in out])

    def step(self, actions: np.ndarray):
        """Gymnasium's vector step over all cells: ``obs, reward, terminated, truncated, info``."""
        a = np.asarray(actions, dtype=np.float32).reshape(len(self.cells), self.episodes, 2)
        out = [e.step(a[j]) for j, e in enumerate(self.envs)]
        cat = lambda k: np.concatenate([o[k] for o in out])  # noqa: E731
        return self._cat_obs([o[0] for o in out]), cat(1), cat(2), cat(3), self._cat_info([o[4] for o in out])

    def _cat(self, name: str) -> np.ndarray:
        return np.concatenate([getattr(s, name) for s in self.sims])

    @property
    def pose(self) -> np.ndarray:
        return self._cat("pose")

    @property
    def points(self) -> np.ndarray:
        return self._cat("points")

    @property
    def command(self) -> np.ndarray:
        return self._cat("command")

    @property
    def uv(self) -> np.ndarray:
        """Observed pixels ``(B, N, 2)``, NaN where not measured."""
        return np.concatenate([s.pixels(s.features, s.visible) for s in self.sims])

    @property
    def desired_uv(self) -> np.ndarray:
        return np.concatenate([s.pixels(s.desired, np.ones(s.desired.shape[:2], bool)) for s in self.sims])

    def close(self) -> None:
        for e in self.envs:
            e.close()


# ----------------------------------------------------------------------------- policies
def _pixel_agent(sidecar: Path) -> bool:
    """A CNN agent on camera images (``"kind": "pixels"``): not run on the features grid."""
    import json

    try:
        return json.loads(sidecar.read_text()).get("kind") == "pixels"
    except (OSError, ValueError, AttributeError, RecursionError):  # a bad sidecar: zoo.load names it
        return False


def available_agents(agents_dir: str | Path = AGENTS_DIR) -> list[str]:
    """Learned agents shipped in ``agents_dir``: SB3 ``<name>.zip`` with a ``<name>.json``
    sidecar (loaded by :func:`vservo_gym.rl.zoo.load`) and ``*.pt`` (:mod:`vservo_gym.rl.bc`);
    the pixel agents are left out (they need ``observation="image"``: ``baselines/pixels_compare.py``)."""
    d = Path(agents_dir)
    if not d.is_dir():
        return []
    sb3 = [p.stem for p in sorted(d.glob("*.zip")) if p.with_suffix(".json").is_file() and not _pixel_agent(p.with_suffix(".json"))]
    bc = [p.stem for p in sorted(d.glob("*.pt"))]
    return sb3 + [b for b in bc if b not in sb3]


def make_policy(name: str, batch: CellBatch, agents_dir: str | Path = AGENTS_DIR) -> Any:
    """A policy with SB3's ``predict`` on the raw batched observation of ``batch``."""
    space = batch.single_action_space
    if name in ("analytic", "pbvs"):
        from vservo_gym.tools.evaluation import make_policy as make_reference

        return make_reference(name, dt=batch.dt, action_space=space)
    if name in ("planner", "planner_oracle"):
        from vservo_gym.policies import PlannerOracle, VisibilityPlanner

        sim = batch.sims[0]
        common = {"dt": batch.dt, "action_space": space, "camera": [batch.cameras[c] for c in batch.cell_index],
                  "min_depth": sim.cfg.min_depth, "limits": sim.cfg.limits}
        if name == "planner":
            return VisibilityPlanner(**common)
        return PlannerOracle(lambda: batch.points, lambda: batch.pose, **common)
    if name == "oracle":
        from vservo_gym.policies import OraclePolicy

        # per-env scenes (B, N, 3) and poses (B, 3), read live from the batch
        return OraclePolicy(lambda: batch.points, lambda: batch.pose, dt=batch.dt, action_space=space)
    from vservo_gym.rl.zoo import load_agent

    return load_agent(name, agents_dir)


def run_policy(policy: Any, batch: CellBatch, trace_slots: Sequence[int] = (), progress: Any = None) -> dict[str, np.ndarray]:
    """Run one episode in every slot of ``batch`` by :func:`vservo_gym.tools.rollout.run`
    (see the module docstring for the metric definitions); returns per-episode arrays
    ``(B,)`` and ``trace`` (dict slot -> arrays)."""
    rec = _CellMetrics(batch, trace_slots, progress)
    run(policy, batch, batch.seeds, [rec])
    return rec.result()


class _CellMetrics(Recorder):
    """The comparison's metrics of the first episode of every slot (module docstring)."""

    def __init__(self, batch: CellBatch, trace_slots: Sequence[int], progress: Any) -> None:
        self.batch, self.trace_slots, self.progress = batch, trace_slots, progress

    def on_reset(self, envs, obs, info) -> None:
        B, b = envs.num_envs, self.batch
        self.n = 0
        self.succ = np.zeros(B, bool)
        self.t_succ = np.full(B, np.nan)
        self.path, self.effort = np.zeros(B), np.zeros(B)
        self.steps_std, self.lt3 = np.zeros(B), np.zeros(B)
        self.final_pos, self.final_head = np.full(B, np.nan), np.full(B, np.nan)
        self.settled_pos, self.settled_head = np.full(B, np.nan), np.full(B, np.nan)
        self.failure = np.full(B, "", dtype=object)
        self.pose = b.pose
        self.traces = {int(s): {"pose": [self.pose[s].copy()], "uv": [b.uv[s].copy()], "points": b.points[s].copy(),
                                "desired_uv": b.desired_uv[s].copy(), "camera": b.cameras[b.cell_index[s]]}
                       for s in self.trace_slots}

    def on_step(self, envs, obs, action, reward, term, trunc, info, live) -> None:
        b, dt = self.batch, self.batch.dt
        self.n += 1
        new_pose = b.pose
        std = live & ~self.succ  # still inside the terminate_on_success=True episode
        cmd = b.command
        self.path += np.where(std, np.hypot(*(new_pose[:, :2] - self.pose[:, :2]).T), 0.0)
        self.effort += np.where(std, ((cmd[:, 0] / b.v_max) ** 2 + (cmd[:, 1] / b.w_max) ** 2) * dt, 0.0)
        self.steps_std += std
        self.lt3 += std & (info["n_visible"] < 3)
        hit = std & info["is_success"].astype(bool)
        self.t_succ[hit] = self.n * dt
        self.final_pos[hit], self.final_head[hit] = info["position_error"][hit], np.abs(info["heading_error"][hit])
        self.succ |= hit
        ended = live & (term | trunc)
        fail_name = np.where(trunc, "timeout", info["failure"].astype(object))
        std_end = ended & ~self.succ
        self.final_pos[std_end] = info["position_error"][std_end]
        self.final_head[std_end] = np.abs(info["heading_error"][std_end])
        self.failure[std_end] = fail_name[std_end]
        self.failure[hit] = "none"
        self.settled_pos[ended] = info["position_error"][ended]
        self.settled_head[ended] = np.abs(info["heading_error"][ended])
        for s, tr in self.traces.items():
            if live[s]:
                tr["pose"].append(new_pose[s].copy())
                tr["uv"].append(b.uv[s].copy())
        self.pose = new_pose
        if self.progress is not None:
            self.progress.update(1)

    def result(self) -> dict[str, np.ndarray]:
        for tr in self.traces.values():
            tr["pose"], tr["uv"] = np.array(tr["pose"]), np.array(tr["uv"])
        succ, B = self.succ, self.batch.num_envs
        return {
            "cell": self.batch.cell_index.copy(),
            "success": succ.astype(float),
            "t_success": self.t_succ,
            "path_success": np.where(succ, self.path, np.nan),
            "effort_success": np.where(succ, self.effort, np.nan),
            "path": self.path,
            "effort": self.effort,
            "frac_lt3": self.lt3 / np.maximum(self.steps_std, 1),
            "failed": np.isin(self.failure, ("features_lost", "collision")).astype(float),
            "failure": self.failure,
            "final_pos": self.final_pos,
            "final_head": np.rad2deg(self.final_head),
            "settled_pos": self.settled_pos,
            "settled_head": np.rad2deg(self.settled_head),
            "steps": np.full(B, self.n),
            "trace": self.traces,
        }


# ----------------------------------------------------------------------------- driver
class CompareInputError(ValueError):
    """A policy, an agent or the output folder of a comparison is unusable (found before the grid runs)."""


OUTPUT_FILES = ("summary.csv", "summary.md", "meta.json")


def check_inputs(policies: Sequence[str], cells: Sequence[Cell], scene: str, n_features: int, max_steps: int,
                 agents_dir: str | Path, out: str | Path | None) -> None:
    """Before the grid: every policy is built (agents loaded) on a one-episode batch of the cells and
    can read its observation (:func:`vservo_gym.tools.policy_env.check_fits`: an agent's feature
    count against the scene's), and ``out`` takes a probe write; else one-line :class:`CompareInputError`."""
    from vservo_gym.tools.outputs import check_folder
    from vservo_gym.tools.policy_env import check_fits

    if not policies:
        raise CompareInputError("--policies: no policy given")
    batch = CellBatch(cells, 1, scene, n_features, max_steps)
    try:
        for name in policies:
            try:
                check_fits(make_policy(name, batch, agents_dir), batch.envs[0], f"policy {name}")
            except (FileNotFoundError, ImportError, ValueError) as exc:
                known = (f"; built-in: {', '.join(BUILTIN_POLICIES)}; agents in {agents_dir}: {available_agents(agents_dir)}"
                         if isinstance(exc, FileNotFoundError) else "")
                raise CompareInputError(f"--policies {name!r}: {str(exc).strip().splitlines()[0]}{known}") from None
    finally:
        batch.close()
    if out is not None:
        try:
            check_folder(out, "--out", OUTPUT_FILES)
        except ValueError as exc:
            raise CompareInputError(str(exc)) from None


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
    from tqdm.auto import tqdm

    torch.set_num_threads(1)
    if policies is None:
        policies = list(BUILTIN_POLICIES) + available_agents(agents_dir)
    cells = grid_cells(grid)
    check_inputs(policies, cells, scene, n_features, max_steps, agents_dir, out)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    episodes_by_policy: dict[str, dict[str, np.ndarray]] = {}
    timing: dict[str, float] = {}
    # trace the first episodes of a representative cell (noise 0.3 px, dropout 0.1, default FOV if present)
    ref = next((j for j, c in enumerate(cells) if (c.noise_px, c.dropout, c.fov) == (0.3, 0.1, "default")), 0)
    slots = [ref * episodes + k for k in range(min(trace_episodes, episodes))]
    if ray_address is None:
        bar = tqdm(total=len(policies) * max_steps, desc="compare", unit="step", disable=not progress, file=sys.stderr)
        for name in policies:
            tp = time.perf_counter()
            batch = CellBatch(cells, episodes, scene, n_features, max_steps, seed)
            pol = make_policy(name, batch, agents_dir)
            bar.set_postfix_str(f"{name} ({batch.num_envs} envs)")
            before = bar.n
            ep = run_policy(pol, batch, slots, bar)
            batch.close()
            bar.update(before + max_steps - bar.n)
            episodes_by_policy[name] = ep
            timing[name] = time.perf_counter() - tp
        bar.close()
    else:
        from vservo_gym.rl.compare.ray_tasks import run_distributed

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
        from vservo_gym.rl.compare import report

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
    p.add_argument("--policies", default="all", help=f"comma list, or 'all' = {','.join(BUILTIN_POLICIES)} + the shipped agents (default: all)")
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
