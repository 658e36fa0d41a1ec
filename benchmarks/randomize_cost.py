"""What native domain randomization costs at an episode start, against the same reset without it.

    python benchmarks/randomize_cost.py [--envs 1024] [--rounds 5]

``randomize=`` draws each env's values from its episode key and rebuilds that env's parameter
row (:meth:`vservo_gym.sim.ParkingSim._apply_draws`); this prints the median time of a
reset of ``--envs`` random-scene envs with and without it, measured alternately in one process,
and their ratio.
"""
from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import vservo_gym  # noqa: F401

RANDOMIZE = {"noise_px": (0.0, 1.0), "dropout": (0.0, 0.2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    envs = {name: gym.make_vec("vservo/Parking-v1", num_envs=args.envs, vectorization_mode="vector_entry_point",
                               scene="random", randomize=rz).unwrapped
            for name, rz in (("plain", None), ("randomize", RANDOMIZE))}
    times: dict[str, list[float]] = {name: [] for name in envs}
    for r in range(args.rounds + 1):  # the first round compiles and warms up
        for name, e in envs.items():
            t = time.perf_counter()
            e.reset(seed=r)
            if r:
                times[name].append(time.perf_counter() - t)
    med = {k: float(np.median(v)) for k, v in times.items()}
    print(f"reset of {args.envs} envs: plain {med['plain'] * 1e3:.1f} ms, randomize {med['randomize'] * 1e3:.1f} ms "
          f"({med['randomize'] / med['plain']:.2f}x; {(med['randomize'] - med['plain']) / args.envs * 1e6:.0f} us per env)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
