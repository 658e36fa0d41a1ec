"""What the compiled kernel costs at start-up: the first ``gym.make`` + ``reset`` + ``step``.

    python benchmarks/jit_cost.py [--runs 2]

Each measurement runs in a fresh Python process with its own numba cache directory
(``NUMBA_CACHE_DIR``): *cold* is the first process on an empty cache (numba compiles the
kernels), *warm* a later process on the filled cache (numba loads them).  The time covers
``import vservo_gym``, ``gym.make``, ``reset`` and one ``step`` of the single env, then one
``gym.make_vec`` (16 envs, the parallel build) + ``reset`` + ``step``.  Target: warm <= 1 s.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

CODE = r"""
import time
t0 = time.perf_counter()
import gymnasium as gym
import numpy as np
import vservo_gym
env = gym.make("vservo/Parking-v1", scene="random")
env.reset(seed=0)
env.step(np.zeros(2, np.float32))
t1 = time.perf_counter()
envs = gym.make_vec("vservo/Parking-v1", num_envs=64, scene="random")
envs.reset(seed=0)
envs.step(np.zeros((64, 2), np.float32))
t2 = time.perf_counter()
print(t1 - t0, t2 - t0)
"""


def measure(cache_dir: str) -> tuple[float, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    out = subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True, check=True)
    single, both = map(float, out.stdout.split())
    return single, both


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=2, help="warm runs after the cold one")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        cold = measure(d)
        warm = [measure(d) for _ in range(max(1, args.runs))]
    best = min(warm, key=lambda r: r[1])
    print("| numba cache | single env: import + make + reset + step (s) | + vector env 64 (s) |")
    print("|---|---|---|")
    print(f"| cold (compiles) | {cold[0]:.2f} | {cold[1]:.2f} |")
    print(f"| warm (loads; best of {len(warm)}) | {best[0]:.2f} | {best[1]:.2f} |")
    print(f"target warm single <= 1 s: {'met' if best[0] <= 1.0 else 'MISSED'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
