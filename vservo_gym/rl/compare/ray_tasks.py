"""The comparison grid (:mod:`vservo_gym.rl.compare.grid`; run by :mod:`vservo_gym.rl.compare.study`) as Ray tasks (:mod:`vservo_gym.rl.distributed`):
the same per-episode numbers and output files as the local run, timings aside."""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vservo_gym.rl.compare.grid import DEFAULT_POLICIES, Cell, CellBatch, make_policy, run_policy

__all__ = ["RETRIES", "distributed_units", "policy_task", "merge_parts", "run_distributed"]

RETRIES = 2  #: runs again of a task whose Ray worker died (a task is deterministic given its seeds)


def distributed_units(policies: Sequence[str], n_cells: int) -> list[tuple[str, list[int]]]:
    """The Ray tasks of the grid: ``(policy, cell indices)``.  A built-in policy runs one task per
    cell: its per-episode numbers do not depend on the batch (numpy per row; checked in
    ``tests/test_ray.py``).  A learned agent runs all its cells as one task, the same batch as
    the local run, because a network's floating point depends on the batch size; so do the
    ``random`` floor's draws (one generator per batch), and ``zero`` and ``random`` run as one task."""
    units: list[tuple[str, list[int]]] = []
    for name in policies:
        units += [(name, [j]) for j in range(n_cells)] if name in DEFAULT_POLICIES else [(name, list(range(n_cells)))]
    return units


def policy_task(name: str, cells: Sequence[Cell], setup: tuple, trace_slots: Sequence[int],
                agents_dir: str | Path) -> tuple[dict[str, np.ndarray], float]:
    """One policy on ``cells`` as one batch (the body of the local loop): ``(episodes, seconds)``.
    ``setup`` is ``(episodes, scene, n_features, max_steps, seed)``.  A Ray task (top level, picklable)."""
    import torch

    torch.set_num_threads(1)
    tp = time.perf_counter()
    batch = CellBatch(cells, *setup)
    ep = run_policy(make_policy(name, batch, agents_dir), batch, trace_slots)
    batch.close()
    return ep, time.perf_counter() - tp


def merge_parts(parts: Sequence[tuple[list[int], dict[str, Any]]], episodes: int) -> dict[str, Any]:
    """The per-episode dict of the whole grid from ``(cell indices, episodes)`` parts in cell
    order: what one batch over all cells returns (``steps``: the longest part's)."""
    out: dict[str, Any] = {}
    for k in parts[0][1]:
        if k == "cell":
            out[k] = np.concatenate([np.asarray(ids)[ep["cell"]] for ids, ep in parts])
        elif k == "steps":
            n = sum(len(ep["steps"]) for _, ep in parts)
            out[k] = np.full(n, max(int(ep["steps"].max()) for _, ep in parts))
        elif k == "trace":
            out[k] = {ids[s // episodes] * episodes + s % episodes: tr for ids, ep in parts for s, tr in ep["trace"].items()}
        else:
            out[k] = np.concatenate([ep[k] for _, ep in parts])
    return out


def run_distributed(policies: Sequence[str], cells: Sequence[Cell], setup: tuple, slots: Sequence[int], agents_dir: str | Path,
                     ray_address: str, num_cpus: int | None, progress: bool) -> tuple[dict[str, dict[str, Any]], dict[str, float]]:
    """The grid as Ray tasks (:func:`distributed_units`); ``(episodes by policy, seconds by policy)``
    (a policy's seconds: the sum over its tasks)."""
    from tqdm.auto import tqdm

    from vservo_gym.rl.distributed import map_tasks

    E = setup[0]
    units = distributed_units(policies, len(cells))
    args = [(name, [cells[j] for j in ids], setup, [ids.index(s // E) * E + s % E for s in slots if s // E in ids], str(agents_dir))
            for name, ids in units]
    bar = tqdm(total=len(units), desc="compare (ray)", unit="task", disable=not progress, file=sys.stderr)
    labels = [f"policy {name}, " + (f"cell {cells[ids[0]].label}" if len(ids) == 1 else f"all {len(ids)} cells") for name, ids in units]
    try:  # a killed worker's task runs again (deterministic given its seeds); the finished ones are kept
        results = map_tasks(policy_task, args, ray_address, num_cpus, on_done=lambda i, r: bar.update(1),
                            retries=RETRIES, labels=labels)
    finally:
        bar.close()
    episodes_by_policy, timing = {}, {}
    for name in policies:
        mine = [(ids, res) for (n, ids), res in zip(units, results) if n == name]
        episodes_by_policy[name] = merge_parts([(ids, ep) for ids, (ep, _) in mine], E)
        timing[name] = float(sum(sec for _, (_, sec) in mine))
    return episodes_by_policy, timing
