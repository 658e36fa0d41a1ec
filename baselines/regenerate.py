"""Regenerate every committed result of the comparison with one command:

    python -m baselines.regenerate [--episodes-benchmark 200] [--episodes-grid 100]

runs the benchmark (``--grid benchmark``, 200 episodes per setting -> ``results/benchmark``),
the full grid (100 episodes per cell -> ``results/compare``), the training curves
(``results/training/curves.md``) and rebuilds ``notebooks/02_rl_vs_analytic.ipynb``.  About
20 minutes on the 2-core machine.  The README's tables are copied from the two
``summary.md`` files.
"""
from __future__ import annotations

import argparse

from baselines import curves, notebook
from vservo_gym.rl.compare.study import run_comparison


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes-benchmark", type=int, default=200)
    p.add_argument("--episodes-grid", type=int, default=100)
    a = p.parse_args(argv)
    run_comparison(grid="benchmark", episodes=a.episodes_benchmark, out="results/benchmark", progress=False)
    run_comparison(grid="default", episodes=a.episodes_grid, out="results/compare", progress=False)
    curves.write_curves("results/training")
    print(notebook.build_notebook("notebooks/02_rl_vs_analytic.ipynb"))


if __name__ == "__main__":
    main()
