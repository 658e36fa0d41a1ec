"""The comparison study: every policy on every cell of a noise x dropout x FOV grid, paired
episodes, bootstrap confidence intervals, tables and plots (``vservo-gym compare``).

* :mod:`vservo_gym.rl.compare.grid`: the cells, the policies by name and the batched runner;
* :mod:`vservo_gym.rl.compare.stats`: per-cell metrics with percentile-bootstrap CIs;
* :mod:`vservo_gym.rl.compare.report`: ``summary.csv``, ``summary.md``, ``meta.json``, plots;
* :mod:`vservo_gym.rl.compare.ray_tasks`: the grid as Ray tasks (``--ray``), same numbers;
* :mod:`vservo_gym.rl.compare.study`: :func:`run_comparison` and the command line, on top of the three.

Needs the ``rl`` extra (the learned agents; torch is imported when the grid runs), and
``ray`` for ``--ray``.
"""
from __future__ import annotations

from vservo_gym.rl.compare.grid import BUILTIN_POLICIES, DEFAULT_POLICIES, GRIDS, SEED_BASE, Cell, CellBatch, grid_cells
from vservo_gym.rl.compare.stats import METRICS, bootstrap_ci, cell_metrics
from vservo_gym.rl.compare.study import main, run_comparison

__all__ = ["BUILTIN_POLICIES", "DEFAULT_POLICIES", "GRIDS", "SEED_BASE", "Cell", "CellBatch", "grid_cells", "run_comparison", "main",
           "METRICS", "bootstrap_ci", "cell_metrics"]
