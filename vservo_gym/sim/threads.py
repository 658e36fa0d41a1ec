"""Which build of the kernel steps a batch: serial or parallel, chosen by measuring both.

On a quiet 2-core machine the parallel build steps 256 to 4096 envs 1.2-1.8x faster than one
thread; when other processes share the cores (a test run, a training run, torch's own threads),
its OpenMP workers busy-wait for each other and a call can take 10-60x the serial one's time.
No fixed batch-size threshold is right for both, so :class:`BuildChooser` times the two builds
on the batch itself and keeps the faster:

* **A measurement** alternates blocks of serial and parallel calls (up to ``rounds`` of each),
  each block at least ``block_ms`` long, so that it spans several of the OS scheduler's time
  slices (a block of a few calls falls inside one slice, where a contended parallel build can
  look fast by luck); it stops after a round when one build is twice as fast, and a block
  stops after ``trials`` calls when it is already twice as slow as the other build's block.
* **The parallel build must win by** ``margin``: a wrong parallel choice costs far more than a
  wrong serial one (at most the parallel speed-up).
* **Between measurements every call is timed** (~0.1 us): when the parallel build in use takes
  longer than the serial one did, three calls in a row (load arrived), it goes back to serial
  at once; when the serial build becomes slower than the parallel one was, it measures again;
  otherwise after ``period`` calls, doubling while the choice holds (up to 64x: a steady load
  is not re-measured every second), and always at least ``spacing`` times the time the last
  measurement's calls took later, so that measuring takes at most ~1/``spacing`` of the time.

The two builds run the same per-env code (:func:`vservo_gym.sim.kernel.step_envs`), so the
choice never changes a result, only the time.  ``num_threads`` fixes the choice instead: 1 is
the serial build; ``k > 1`` the parallel build on ``k`` threads (at most ``NUMBA_NUM_THREADS``).
"""
from __future__ import annotations

import math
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
    """Calls the serial or the parallel build of a batched kernel, whichever is faster here
    (module docstring).

    :param parallel_ok: False for batches too small for the thread pool (always serial).
    :param num_threads: see :func:`check_num_threads`.
    :param period: calls between two measurements at first (doubling while the choice holds).
    :param trials: timed calls per block, at least (after one untimed call, which wakes the
        parallel build's sleeping threads: steady stepping does not pay that).
    :param block_ms: a block's timed calls last at least this long.
    :param rounds: blocks of each build per measurement at most, alternating.
    :param margin: the parallel build must be this many times faster per call.
    :param spacing: measurements are at least this many times their own duration apart.
    """

    MAX_BACKOFF = 64
    STALLS = 3  #: parallel calls in a row slower than the serial build that send it back to serial

    def __init__(self, parallel_ok: bool, num_threads: int | None = None, period: int = 2000, trials: int = 3,
                 block_ms: float = 4.0, rounds: int = 3, margin: float = 1.15, spacing: int = 20) -> None:
        self.num_threads = check_num_threads(num_threads)
        #: the build always used (False: serial, True: parallel), or None: measured
        self.fixed: bool | None
        if not parallel_ok or self.num_threads == 1:
            self.fixed = False
        else:
            self.fixed = None if self.num_threads is None else True
        self.parallel = False  #: the build in use between measurements
        self.period, self.trials, self.rounds = (checks.integer(v, k, 1, 10**9) for k, v in
                                                  (("period", period), ("trials", trials), ("rounds", rounds)))
        self.spacing = checks.integer(spacing, "spacing", 0, 10**6)
        if not (math.isfinite(block_ms) and block_ms >= 0.0 and math.isfinite(margin) and margin >= 1.0):
            raise ValueError(f"block_ms must be >= 0 and margin >= 1, got block_ms={block_ms!r}, margin={margin!r}")
        self.margin, self.block_ns = float(margin), int(block_ms * 1e6)
        self.measurements = 0  #: measurements so far
        self._backoff = 1
        self._wait = 0  # calls until the next measurement: the first call starts one
        self._not_before = 0  # the clock (ns) before which no measurement starts, whatever the trigger
        self._blocks: list[bool] = []  # the blocks still to run in the measurement under way
        self._block_calls = self._block_ns = self._measure_ns = 0
        self._sums: dict[bool, list[int]] = {False: [0, 0], True: [0, 0]}  # build -> [ns, timed calls]
        self._other_ns = 0.0  # per call, the build not in use, at the last measurement
        self._ema_ns = 0.0  # per call, the build in use, since
        self._slow = self._slow_ns = 0  # parallel calls in a row slower than the serial build was, their time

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
        if not self._blocks:
            if self._wait > 0 or time.perf_counter_ns() < self._not_before:
                return self._run(serial, parallel, args)
            self._blocks = [False, True] * self.rounds
            self._sums = {False: [0, 0], True: [0, 0]}
            self._block_calls = self._block_ns = self._measure_ns = 0
        return self._measure(serial, parallel, args)

    def _run(self, serial: Callable, parallel: Callable, args: tuple) -> Any:
        """A call of the build in use, timed.  The parallel build slower than the serial one
        was, ``STALLS`` calls in a row (load arrived): back to serial at once, no measurement
        needed.  The serial build slower than the parallel one was by ``margin`` (smoothed):
        measure again (after the spacing)."""
        t = time.perf_counter_ns()
        out = (parallel if self.parallel else serial)(*args)
        now = time.perf_counter_ns()
        dt = now - t
        self._ema_ns += 0.2 * (dt - self._ema_ns)
        self._wait -= 1
        if self.parallel:
            slow = dt > self._other_ns
            self._slow, self._slow_ns = (self._slow + 1, self._slow_ns + dt) if slow else (0, 0)
            if self._slow >= self.STALLS:  # the stalled calls' mean is what the parallel build costs now
                self.parallel, self._backoff = False, 1
                self._other_ns, self._ema_ns = self._slow_ns / self._slow, self._other_ns
                self._slow = self._slow_ns = 0
                self._wait = self.period
        elif self._ema_ns > self._other_ns * self.margin and now >= self._not_before:
            self._wait, self._backoff = 0, 1
        return out

    def _measure(self, serial: Callable, parallel: Callable, args: tuple) -> Any:
        use = self._blocks[0]
        t = time.perf_counter_ns()
        out = (parallel if use else serial)(*args)
        dt = time.perf_counter_ns() - t
        self._block_calls += 1
        self._measure_ns += dt
        if self._block_calls > 1:
            self._sums[use][0] += dt
            self._sums[use][1] += 1
            self._block_ns += dt
        other_sum, other_calls = self._sums[not use]
        clear = other_calls > 0 and self._block_ns > 2 * (self._block_calls - 1) * other_sum / other_calls  # 2x slower already
        if self._block_calls > self.trials and (self._block_ns >= self.block_ns or clear):
            self._blocks.pop(0)
            self._block_calls = self._block_ns = 0
            if len(self._blocks) % 2 == 0:  # a round done: stop when the answer is clear, or at the last
                self._decide()
        return out

    def _decide(self) -> None:
        (sn, sc), (pn, pc) = self._sums[False], self._sums[True]
        serial_ns, parallel_ns = sn / sc, pn / pc
        if self._blocks and max(serial_ns, parallel_ns) < 2.0 * min(serial_ns, parallel_ns):
            return  # not clear yet: another round
        self._blocks = []
        choice = parallel_ns * self.margin < serial_ns
        self._backoff = min(2 * self._backoff, self.MAX_BACKOFF) if choice == self.parallel and self.measurements else 1
        self.parallel, self.measurements = choice, self.measurements + 1
        self._other_ns, self._ema_ns = (serial_ns, parallel_ns) if choice else (parallel_ns, serial_ns)
        self._slow = self._slow_ns = 0
        # spaced by the time spent in the measured calls (not by the caller's work between them)
        self._not_before = time.perf_counter_ns() + self.spacing * self._measure_ns
        self._wait = self.period * self._backoff
