"""``vservo-gym warmup``: compile the package's kernels now, once per install.

numba compiles each kernel at its first call and keeps the machine code in its cache
(:mod:`vservo_gym.core.jit`), so the first ``gym.make`` + ``reset`` + ``step`` of a fresh
install waits for the compile and later processes load it in well under a second.
:func:`warmup` runs what a first session runs, on throwaway envs: the single env, the vector
env's serial and parallel builds, and one short episode of each reference policy of
``policies`` (the analytic policy's estimator, the planner); ``pixels=True`` adds the camera
image and the OpenCV front-end.  Nothing it runs changes what a seed produces.

Command line::

    vservo-gym warmup [--pixels] [--policies analytic,planner]
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence

import numba
import numpy as np

from vservo_gym.core.jit import cache_dir, compile_seconds

__all__ = ["warmup", "main", "build_parser", "DEFAULT_POLICIES"]

DEFAULT_POLICIES = ("analytic", "planner")  #: the reference policies a first session evaluates


def _step_a_few(env, n: int = 3) -> None:
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, env.action_space.dtype)
    for _ in range(n):
        env.step(zero)
    env.close()


def warmup(policies: Sequence[str] = DEFAULT_POLICIES, pixels: bool = False) -> dict[str, float]:
    """Compile (or load from the cache) the kernels a session uses; returns the wall time
    ``seconds`` and the part of it spent compiling, ``compile_seconds`` (0 on a warm cache).

    :raises ValueError: a policy name that is not a registered reference policy.
    """
    import gymnasium as gym

    from vservo_gym import ENV_ID, PIXEL_IDS
    from vservo_gym.envs.vector import ParkingVectorEnv
    from vservo_gym.policies import registry
    from vservo_gym.sim.kernel import PARALLEL_MIN_ENVS
    from vservo_gym.tools.evaluation import evaluate

    unknown = [p for p in policies if p not in registry.names()]
    if unknown:
        raise ValueError(f"warmup: unknown policies {unknown}; choose from {sorted(registry.names())}")
    t0, c0 = time.perf_counter(), compile_seconds()
    _step_a_few(gym.make(ENV_ID, scene="random"))
    builds = [1] + ([int(numba.config.NUMBA_NUM_THREADS)] if numba.config.NUMBA_NUM_THREADS > 1 else [])
    for threads in builds:  # the serial build, then the parallel one
        _step_a_few(ParkingVectorEnv(num_envs=PARALLEL_MIN_ENVS, scene="random", num_threads=threads))
    for name in policies:
        evaluate(name, {"scene": "random"}, episodes=2, num_envs=2, progress=False, max_episode_steps=20)
    if pixels:
        _step_a_few(gym.make(PIXEL_IDS["image+frontend"]))
    return {"seconds": time.perf_counter() - t0, "compile_seconds": compile_seconds() - c0}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vservo-gym warmup", description=__doc__.split("\n\n")[0])
    p.add_argument("--policies", default=",".join(DEFAULT_POLICIES),
                   help="comma-separated reference policies to run one short episode of (default: %(default)s; '' for none)")
    p.add_argument("--pixels", action="store_true", help="also the camera image and the OpenCV front-end")
    return p


def main(argv: list[str] | None = None) -> int:
    """``vservo-gym warmup``: prints the time taken and the part spent compiling."""
    args = build_parser().parse_args(argv)
    names = [s for s in args.policies.split(",") if s.strip()]
    try:
        out = warmup([s.strip() for s in names], pixels=args.pixels)
    except ValueError as exc:
        print(f"vservo-gym warmup: error: {exc}", file=sys.stderr)
        return 2
    what = "compiled" if out["compile_seconds"] > 0.05 else "all loaded from the cache, nothing compiled"
    print(f"vservo-gym warmup: {out['seconds']:.1f} s ({what}; {out['compile_seconds']:.1f} s compiling); cache: {cache_dir()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
