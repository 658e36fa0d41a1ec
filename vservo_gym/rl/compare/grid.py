"""The cells of the comparison study (:mod:`vservo_gym.rl.compare.study`, ``vservo-gym compare``),
its policies by name (:func:`make_policy`) and the batched runner (:func:`run_policy`): all cells of
one policy as one batch of native vector envs, one episode per env, seeds ``SEED_BASE + k``.
:mod:`~vservo_gym.rl.compare.ray_tasks` and :mod:`~vservo_gym.rl.compare.report` build on this
module; the study composes them.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

import gymnasium as gym
import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.envs.benchmark import NARROW_MARGIN_PX, TEST_SEED, camera_with_margin
from vservo_gym.policies import EnvParts, make_policy as make_registered, policy_names
from vservo_gym.rl.zoo import AGENTS_DIR
from vservo_gym.tools.rollout import Recorder, run

from vservo_gym.rl.compare.stats import METRICS, bootstrap_ci, cell_metrics

__all__ = [
    "SEED_BASE", "NARROW_MARGIN_PX", "GRIDS", "BUILTIN_POLICIES", "DEFAULT_POLICIES", "METRICS", "Cell", "grid_cells",
    "CellBatch", "available_agents", "make_policy", "run_policy", "bootstrap_ci",
    "cell_metrics", "CompareInputError", "check_inputs",
]

SEED_BASE = TEST_SEED  #: episode k of every cell uses seed SEED_BASE + k (no training used these)
GRIDS: dict[str, dict[str, tuple]] = {
    "default": {"noise_px": (0.0, 0.3, 1.0, 2.0), "dropout": (0.0, 0.1, 0.3), "fov": ("default", "narrow")},
    "small": {"noise_px": (0.3,), "dropout": (0.0, 0.3), "fov": ("default",)},
    # the named benchmark settings (vservo_gym.envs.benchmark): benchmark, noise_2px, dropout_0.3, narrow_fov
    "benchmark": {"cells": ((0.3, 0.0, "default"), (2.0, 0.0, "default"), (0.3, 0.3, "default"), (0.3, 0.0, "narrow"))},
}
#: every policy of the registry (a name not among them is a learned agent)
BUILTIN_POLICIES = tuple(policy_names())
#: those compare runs by default (the zero and random floors on request: --policies zero)
DEFAULT_POLICIES = tuple(n for n in BUILTIN_POLICIES if n not in ("random", "zero"))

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
    """A policy with SB3's ``predict`` on the raw batched observation of ``batch``: a name of the
    policy registry (:func:`vservo_gym.policies.make_policy`, on the batch's
    :class:`~vservo_gym.policies.EnvParts`: one camera per slot, the true state read live),
    else a learned agent of ``agents_dir``."""
    if name in policy_names():
        sim = batch.sims[0]
        parts = EnvParts(dt=batch.dt, action_space=batch.single_action_space, limits=sim.cfg.limits,
                         camera=[batch.cameras[c] for c in batch.cell_index], min_depth=sim.cfg.min_depth,
                         pose_fn=lambda: batch.pose, points_fn=lambda: batch.points,
                         observation_space=batch.envs[0].single_observation_space)
        return make_registered(name, parts)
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
