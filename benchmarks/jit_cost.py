"""What the compiled kernels cost at start-up: the first ``gym.make`` + ``reset`` + ``step``.

    python benchmarks/jit_cost.py [--runs 2] [--fresh-install]

Each measurement runs in a fresh Python process: *cold* is the first process on an empty
numba cache (numba compiles the kernels), *warm* a later process on the filled cache (numba
loads them).  The time covers ``import vservo_gym``, ``gym.make("vservo/ParkingBenchmark-v1")``,
``reset`` and one ``step`` of the single env, then one ``gym.make_vec`` (64 envs: the serial
and the parallel build of the step) + ``reset`` + steps.  The cold run must show the
compile notice (:mod:`vservo_gym.core.jit`) on stderr.

By default the processes use this checkout with their own cache folder (``NUMBA_CACHE_DIR``).
``--fresh-install`` measures what a new user gets instead: the wheel built from this checkout,
installed (non-editable) into a new venv outside the repository (the dependencies borrowed
from this environment, as ``tests/test_clean_install.py`` does), numba's cache in the
installed package's ``__pycache__`` folders.

Targets: cold single <= 20 s with the notice shown; warm single <= 1 s.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CODE = r"""
import time
t0 = time.perf_counter()
import gymnasium as gym
import numpy as np
import vservo_gym
env = gym.make("vservo/ParkingBenchmark-v1")
env.reset(seed=0)
env.step(np.zeros(2, np.float32))
t1 = time.perf_counter()
envs = gym.make_vec("vservo/ParkingBenchmark-v1", num_envs=64)
envs.reset(seed=0)
envs.step(np.zeros((64, 2), np.float32))
while envs.unwrapped.sim.threads.measurements == 0:  # until the build chooser has run (and loaded) both builds
    envs.step(np.zeros((64, 2), np.float32))
t2 = time.perf_counter()
print(t1 - t0, t2 - t0)
"""
NOTICE = "vservo-gym: compiling the simulation kernels"


def measure(python: str, env: dict[str, str], cwd: str) -> tuple[float, float, bool]:
    out = subprocess.run([python, "-c", CODE], env=env, cwd=cwd, capture_output=True, text=True, check=True)
    single, both = map(float, out.stdout.split())
    return single, both, NOTICE in out.stderr


def _fresh_install(tmp: Path) -> tuple[str, dict[str, str]]:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_clean_install import build_wheel, make_venv

    py, env = make_venv(tmp / "venv", build_wheel(tmp), pypi=False)
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("VSERVO_GYM_QUIET", None)
    return str(py), env


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=2, help="warm runs after the cold one")
    ap.add_argument("--fresh-install", action="store_true", help="the wheel in a new venv, not this checkout")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        if args.fresh_install:
            python, env = _fresh_install(Path(d))
            where = "fresh non-editable install"
        else:
            python = sys.executable
            env = {k: v for k, v in os.environ.items() if k != "VSERVO_GYM_QUIET"}
            env["NUMBA_CACHE_DIR"] = str(Path(d) / "cache")
            where = "this checkout, empty NUMBA_CACHE_DIR"
        cold = measure(python, env, d)
        warm = [measure(python, env, d) for _ in range(max(1, args.runs))]
    best = min(warm, key=lambda r: r[1])
    print(f"start-up cost ({where}):")
    print("| numba cache | single env: import + make + reset + step (s) | + vector env 64 (s) | notice shown |")
    print("|---|---|---|---|")
    print(f"| cold (compiles) | {cold[0]:.2f} | {cold[1]:.2f} | {'yes' if cold[2] else 'NO'} |")
    print(f"| warm (loads; best of {len(warm)}) | {best[0]:.2f} | {best[1]:.2f} | {'yes' if best[2] else 'no'} |")
    print(f"target cold single <= 20 s with the notice: {'met' if cold[0] <= 20.0 and cold[2] else 'MISSED'}")
    print(f"target warm single <= 1 s: {'met' if best[0] <= 1.0 else 'MISSED'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
