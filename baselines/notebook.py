"""The comparison notebook ``notebooks/02_rl_vs_analytic.ipynb``, built with nbformat
(``python -m baselines.notebook --notebook notebooks/02_rl_vs_analytic.ipynb``): its cells read
the committed results (``results/benchmark``, ``results/compare``) at run time."""
from __future__ import annotations

import argparse
from pathlib import Path

from vservo_gym.tools.atomic import write_text

__all__ = ["build_notebook", "main"]


# ----------------------------------------------------------------------------- notebook
_NB_INTRO = """# RL vs the analytic controller: where does learning help?

This notebook tells the story of the comparison of `vservo-gym compare` (`vservo_gym.rl.compare`):
the paper's motion-estimation-based controller (**analytic**: Zhang, Fang, Liu, T-RO 2011),
the same controller on the true state (**oracle**, an upper reference that cheats), a
classical polar position-based controller on the estimated pose (**pbvs**), the
visibility-aware receding-horizon planner on the paper's motion estimate (**planner**) and
on the true state (**planner_oracle**), and the learned agents.

**Benchmark v1** (0.6.0) counts a success only when the robot is *parked* (inside 5 cm / 2 deg
and stopped for 1 s); its leaderboard (`vservo-gym leaderboard --agents-dir
baselines/candidates`, `results/leaderboard/`) comes first. The studies after it were measured
on **v0** (success = reached at one step) with the agents of 0.5.0 (PPO on the image, `ppo`;
PPO with the paper's motion estimate as four more inputs, `ppo_motion`; a domain-randomized PPO
`ppo_dr`; SAC; behaviour cloning `bc`, `bc_clock`), which left the package in 0.6.0: none parks.

Two v0 studies, each committed under `results/`:

* **the benchmark** (`results/benchmark`, `vservo-gym compare --grid benchmark
  --episodes 200 --out results/benchmark`): the four named settings of
  `vservo_gym.envs.benchmark` (random 4-point scenes at 0.3 px; at 2 px; at dropout 0.3; in
  the narrow FOV), 200 held-out episodes each;
* **the grid** (`results/compare`, `vservo-gym compare`): pixel noise sigma in
  {0, 0.3, 1, 2} px x feature dropout in {0, 0.1, 0.3} x field of view (default 680x420 at
  f = 700 px, or *narrow*: a 140/60 px margin, i.e. 400x300 px usable), 100 episodes per cell.

Every policy sees the same episodes (seeds 20,000,000 + k, never used in training or
validation). By default the notebook reads the precomputed `summary.csv` files. With
`VSERVO_NOTEBOOK_SMALL=1` (CI), or when a file is missing, it runs a 2-cell grid with
a few short episodes instead, so that it always executes."""

_NB_SETUP = """import os, sys, json
from pathlib import Path
ROOT = Path.cwd()
while not (ROOT / "baselines").is_dir() and ROOT.parent != ROOT:
    ROOT = ROOT.parent
sys.path.insert(0, str(ROOT))
import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from IPython.display import Image, Markdown, display
from vservo_gym.rl.compare import report, study

SMALL = os.environ.get("VSERVO_NOTEBOOK_SMALL", "0") not in ("", "0")
RESULTS = ROOT / "results" / "compare"
if SMALL or not (RESULTS / "summary.csv").is_file():
    import tempfile
    RESULTS = Path(tempfile.mkdtemp(prefix="vservo_nb_"))
    res = study.run_comparison(["analytic", "oracle"], grid="small",
                               episodes=int(os.environ.get("VSERVO_NOTEBOOK_EPISODES", "3")),
                               max_steps=int(os.environ.get("VSERVO_NOTEBOOK_STEPS", "150")),
                               out=RESULTS, n_boot=200, progress=False)
    print(f"small run: {len(res['rows'])} rows in {res['runtime_s']:.1f} s -> {RESULTS}")
rows = report.read_csv(RESULTS / "summary.csv")
meta = json.loads((RESULTS / "meta.json").read_text())
print("policies:", sorted({r['policy'] for r in rows}), "| cells:", len({(r['noise_px'], r['dropout'], r['fov']) for r in rows}))
print("settings:", meta["settings"], "| runtime %.0f s" % meta["runtime_s"])"""

_NB_BOARD_MD = """## The v1 leaderboard: who parks

Parked rate with Wilson 95 % intervals over 200 held-out episodes per setting, the time to park
against its lower bound, and McNemar's exact test against the planner on the same seeds."""

_NB_BOARD = """BOARD = ROOT / "results" / "leaderboard"
if (BOARD / "leaderboard.md").is_file():
    display(Markdown("".join((BOARD / "leaderboard.md").read_text().splitlines(keepends=True)[1:])))
    display(Image(filename=str(BOARD / "leaderboard.png")))
else:
    print("results/leaderboard not found: run `vservo-gym leaderboard --agents-dir baselines/candidates`")"""

_NB_BENCH_MD = """## 0. The benchmark (v0): success on the four named settings

`success rate [95 % bootstrap CI]` over 200 held-out episodes per setting."""

_NB_BENCH = """BENCH = ROOT / "results" / "benchmark"
if not SMALL and (BENCH / "summary.csv").is_file():
    display(Markdown(report._table(report.read_csv(BENCH / "summary.csv"), "success_rate")))
    display(Markdown(report._table(report.read_csv(BENCH / "summary.csv"), "settled_pos_err_m_median", 3)))
else:
    print("results/benchmark not read (small run)")"""

_NB_TABLE_MD = """## 1. Success rate per cell of the grid

Each entry is `success rate [95 % bootstrap CI]`. The oracle ignores the image (it reads
the true pose), so it changes only through the field of view (features leaving the
image end an episode as `features_lost`)."""

_NB_TABLE = """display(Markdown(report._table(rows, "success_rate")))"""

_NB_FIND_MD = """## 2. Where does RL win, where does it lose?

Sentences generated from the numbers: a cell counts as a win (loss) only when the two 95 %
confidence intervals of the success rate do not overlap."""

_NB_FIND = """for s in report.findings(rows):
    display(Markdown("- " + s))"""

_NB_PLOTS_MD = """## 3. Success vs noise and vs dropout

Solid lines: hand-designed controllers; dashed: learned agents."""

_NB_PLOTS = """for name in ("success_vs_noise.png", "success_vs_dropout.png"):
    if (RESULTS / name).is_file():
        display(Image(filename=str(RESULTS / name)))"""

_NB_PREC_MD = """## 4. Final precision

The success criterion (5 cm, 2 deg) says nothing about how well a policy *settles*. The
same episodes, run for 100 s without stopping at success, give the settled error: the
analytic controller latches its command to zero once its image error is below eps
(Remark 3 of the paper), so its precision is set by the estimator's noise; a learned
policy has no such stop and may keep dithering around the goal."""

_NB_PREC = """display(Markdown(report._table(rows, "settled_pos_err_m_median", 3)))
if (RESULTS / "precision_vs_noise.png").is_file():
    display(Image(filename=str(RESULTS / "precision_vs_noise.png")))"""

_NB_TRAJ_MD = """## 5. The same episode, analytic vs learned

Top-down path in the goal frame (left of each pair) and the feature trajectories in the
image (right; x = desired image, dashed box = usable image)."""

_NB_TRAJ = """if (RESULTS / "trajectories.png").is_file():
    display(Image(filename=str(RESULTS / "trajectories.png")))"""

_NB_OTHER_MD = """## 6. Cost of success and visibility

Time to success, and the fraction of steps in which fewer than 3 features were measured
(the estimator needs 3 for its closed form; with 2 it falls back on motion continuity)."""

_NB_OTHER = """display(Markdown(report._table(rows, "time_to_success_s", 1)))
display(Markdown(report._table(rows, "frac_lt3_visible", 2)))"""

_NB_READ_MD = """## 7. Reading (of the committed v0 results: `results/benchmark`, 200 episodes per setting, and `results/compare`, 100 per cell)

* **The paper's law is limited by visibility, not by its estimate.** The oracle (the same
  controller on the true pose) succeeds 0.75 at every noise level and 0.13 in the narrow
  FOV; all its failures are `features_lost`: the time-varying law has no visibility
  constraint.
* **A planner that keeps the features in view solves the clean task.** `planner` (the
  receding-horizon search of `vservo_gym.policies.planner` on the paper's estimate) parks
  0.98-1.00 in the default FOV at 0-0.3 px with or without dropout, 0.79-0.95 in the narrow
  FOV, in about 10 s instead of 68 s, and settles to 7-9 mm. On the true state
  (`planner_oracle`) it parks 0.96-1.00 in every cell: the ceiling of the approach.
* **RL wins where the estimate is poor.** `ppo_motion` (PPO given the paper's motion
  estimate as four inputs) parks 0.51-0.77 at 2 px against the planner's 0.30-0.47, and
  0.96 against 0.79 in the narrow FOV with dropout 0.3. The planner's limit at 2 px is the
  estimate (`benchmarks/estimate_bias.py`: a 17 cm / 4 deg per-frame spread along the
  lateral/heading ambiguity, biased towards zero translation), not its planning.
* **The reference wins on precision.** `ppo_motion` keeps moving after it arrives (11-21 cm
  after 100 s); `ppo_motion_settle`, fine-tuned to stay parked, settles to about 3 cm but
  gives up task success, most under dropout.
* **The motion inputs are what the image-only agents lacked.** Without them the same PPO
  (`ppo`) parks 0.53 and collapses under dropout (0.00); `ppo_dr` (domain randomization)
  bought dropout robustness with half the clean success; SAC and behaviour cloning fail
  (SAC with motion inputs: 0.23 after 18 min; BC cannot imitate a teacher whose action
  depends on its internal filter state and clock)."""


def build_notebook(path: str | Path = "notebooks/02_rl_vs_analytic.ipynb") -> Path:
    """Write the notebook (nbformat v4, no outputs) atomically."""
    import nbformat
    from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

    cells = []
    for md, code in ((_NB_INTRO, _NB_SETUP), (_NB_BOARD_MD, _NB_BOARD), (_NB_BENCH_MD, _NB_BENCH), (_NB_TABLE_MD, _NB_TABLE), (_NB_FIND_MD, _NB_FIND),
                     (_NB_PLOTS_MD, _NB_PLOTS), (_NB_PREC_MD, _NB_PREC), (_NB_TRAJ_MD, _NB_TRAJ),
                     (_NB_OTHER_MD, _NB_OTHER), (_NB_READ_MD, None)):
        cells.append(new_markdown_cell(md))
        if code:
            cells.append(new_code_cell(code))
    for i, c in enumerate(cells):
        c["id"] = f"cell-{i:02d}"  # fixed ids: the build is reproducible byte for byte
    nb = new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
                                              "language_info": {"name": "python"}})
    return write_text(path, nbformat.writes(nb))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m baselines.notebook", description="Build the comparison notebook")
    p.add_argument("--notebook", default="notebooks/02_rl_vs_analytic.ipynb", help="write the notebook here (default: %(default)s)")
    print(build_notebook(p.parse_args(argv).notebook))


if __name__ == "__main__":
    main()
