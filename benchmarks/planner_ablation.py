"""What each mechanism of the visibility-aware planner buys (vservo_gym.policies.planner).

    python benchmarks/planner_ablation.py [--episodes 200] [--settings benchmark,narrow_fov] [--oracle]

Runs :class:`~vservo_gym.policies.VisibilityPlanner` (or, with ``--oracle``, the true-state
:class:`~vservo_gym.policies.PlannerOracle`) with one mechanism switched off at a time, on
held-out benchmark episodes (seeds from 20,000,000), and prints success with a Wilson 95 %
interval, the failures and the median time to success.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vservo_gym.rl.compare.stats import wilson_ci  # noqa: E402
from vservo_gym.envs.benchmark import SETTINGS, TEST_SEED  # noqa: E402
from vservo_gym.policies import PlannerOptions, PlannerOracle, VisibilityPlanner  # noqa: E402
from vservo_gym.tools.evaluation import evaluate  # noqa: E402

BASE = PlannerOptions()
VARIANTS = {
    "default": BASE,
    "blind (no visibility terms)": dataclasses.replace(BASE, visibility_weight=0.0, lost_weight=0.0),
    "one 1 s first segment": dataclasses.replace(BASE, segments_s=(1.0,)),
    "no grace before 'lost'": dataclasses.replace(BASE, lost_grace_s=0.0),
    "no commitment (switch_cost 0)": dataclasses.replace(BASE, switch_cost=0.0),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--settings", default="benchmark,narrow_fov")
    p.add_argument("--oracle", action="store_true", help="ablate the true-state planner instead")
    a = p.parse_args()
    cls = PlannerOracle if a.oracle else VisibilityPlanner
    print(f"{cls.__name__}, {a.episodes} episodes per row, seeds {TEST_SEED}..")
    for setting in a.settings.split(","):
        for name, opts in VARIANTS.items():
            t0 = time.perf_counter()
            s = evaluate(lambda envs, o=opts: cls.from_env(envs, options=o), SETTINGS[setting].kwargs(), episodes=a.episodes,
                         seed=TEST_SEED, num_envs=min(a.episodes, 100), progress=False).summary()
            lo, hi = wilson_ci(s["successes"], a.episodes)
            print(f"  {setting:12s} {name:32s} success {s['success_rate']:.3f} [{lo:.3f}, {hi:.3f}]  failures {s['failures']}"
                  f"  timeouts {s['truncated']}  median time {s['time_to_success_s']['median']:.1f} s  ({time.perf_counter() - t0:.0f} s)",
                  flush=True)


if __name__ == "__main__":
    main()
