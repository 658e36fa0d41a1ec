"""The comparison's outputs (:mod:`vservo_gym.rl.compare.report`, re-exported) and the
comparison notebook: ``python -m baselines.report --notebook notebooks/02_rl_vs_analytic.ipynb``
(re)builds it with nbformat (:mod:`baselines.notebook`)."""
from __future__ import annotations

import argparse

from vservo_gym.rl.compare.report import *  # noqa: F401,F403
from vservo_gym.rl.compare.report import __all__ as _report_all

from baselines.notebook import build_notebook

__all__ = list(_report_all) + ["build_notebook", "main"]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m baselines.report", description="Build the comparison notebook")
    p.add_argument("--notebook", default=None, help="write the notebook here (e.g. notebooks/02_rl_vs_analytic.ipynb)")
    a = p.parse_args(argv)
    if a.notebook:
        print(build_notebook(a.notebook))


if __name__ == "__main__":
    main()
