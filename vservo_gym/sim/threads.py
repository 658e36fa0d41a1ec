"""Which build of the kernel steps a batch: serial or parallel, chosen by measuring both.

On a quiet 2-core machine the parallel build steps 256 to 4096 envs 1.2-1.8x faster than one
thread; when other processes share the cores (a test run, a training run, torch's own threads),
its OpenMP workers busy-wait for each other and it runs up to 4x *slower* than one thread
(0.27 against 1.13 M env-steps/s at 256 envs).  No fixed batch-size threshold is right for
both, so :class:`BuildChooser` times the two builds on the batch itself, a few calls each,
keeps the faster, and measures again every ``period`` calls, because the load changes.  The
two builds run the same per-env code (:func:`vservo_gym.sim.kernel.step_env`), so the choice
never changes a result, only the time.

``num_threads`` fixes the choice instead: 1 is the serial build; ``k > 1`` the parallel build
on ``k`` threads (at most numba's ``NUMBA_NUM_THREADS``).
"""
from __future__ import annotations

import time
from typing import Any, Callable

import numba

from vservo_gym.core import checks

__all__ = ["BuildChooser", "check_num_threads"]


def check_num_threads(value: Any) -> int | None:
    """``None`` (measure) or an int in [1, ``numba.config.NUMBA_NUM_THREADS``], else a one-line
    ``TypeError``/``ValueError`` naming ``num_threads``."""
    if value is None:
        return None
    return checks.integer(value, "num_threads", 1, int(numba.config.NUMBA_NUM_THREADS),
                          unit="or None, at most NUMBA_NUM_THREADS")


class BuildChooser:
    """Calls the serial or the parallel build of a batched kernel, whichever is faster here.

    :param parallel_ok: False for batches too small for the thread pool (always serial).
    :param num_threads: see :func:`check_num_threads`.
    :param period: calls between two measurements.
    :param trials: timed calls of each build per measurement (after one untimed call each).
    """

    def __init__(self, parallel_ok: bool, num_threads: int | None = None, period: int = 2000, trials: int = 8) -> None:
        self.num_threads = check_num_threads(num_threads)
        #: the build always used (False: serial, True: parallel), or None: measured
        self.fixed: bool | None
        if not parallel_ok or self.num_threads == 1:
            self.fixed = False
        else:
            self.fixed = None if self.num_threads is None else True
        self.parallel = True  #: the build in use between measurements
        self.period, self.trials = int(period), int(trials)
        self._calls = 0
        self._times: dict[bool, list[int]] = {False: [], True: []}

    def __call__(self, serial: Callable, parallel: Callable, *args: Any) -> Any:
        if self.fixed is not None:
            if not self.fixed:
                return serial(*args)
            before = numba.get_num_threads()
            numba.set_num_threads(self.num_threads)
            try:
                return parallel(*args)
            finally:
                numba.set_num_threads(before)
        phase = self._calls % self.period
        self._calls += 1
        window = 2 * (self.trials + 1)
        if phase >= window:
            return (parallel if self.parallel else serial)(*args)
        # a block of serial calls, then one of parallel calls, back to back (both see about the
        # same load); the first call of each block is not timed: the parallel build's first call
        # after serial ones wakes its sleeping threads, and timing that would count a cost that
        # steady stepping does not pay
        use = phase > self.trials
        t = time.perf_counter_ns()
        out = (parallel if use else serial)(*args)
        if phase not in (0, self.trials + 1):
            self._times[use].append(time.perf_counter_ns() - t)
        if phase == window - 1:
            # the total, not the median: under load the parallel build's cost is its occasional long stalls
            self.parallel = sum(self._times[True]) < sum(self._times[False])
            self._times = {False: [], True: []}
        return out
