"""vservo_gym.sim.threads: the serial/parallel build choice is measured, validated, and never changes a result."""

import gymnasium as gym
import numpy as np
import pytest

import vservo_gym  # noqa: F401
from vservo_gym.sim import threads
from vservo_gym.sim.threads import BuildChooser


class FakeClock:
    """``time.perf_counter_ns`` of vservo_gym.sim.threads, advanced only by the two fake builds,
    ``serial`` and ``parallel``: a call of build ``b`` counts in ``calls[b]`` and takes ``us[b]``
    microseconds (set, and changed mid-test, by the test)."""

    def __init__(self) -> None:
        self.ns = 0
        self.us = {"serial": 0, "parallel": 0}
        self.calls = {"serial": 0, "parallel": 0}
        self.serial, self.parallel = self._build("serial"), self._build("parallel")

    def __call__(self) -> int:
        return self.ns

    def _build(self, name: str):
        def f(x):
            self.calls[name] += 1
            self.ns += int(self.us[name] * 1000)
            return x
        return f

    def step(self, ch: BuildChooser, n: int = 1) -> None:
        for k in range(n):
            assert ch(self.serial, self.parallel, k) == k


@pytest.fixture
def clock(monkeypatch) -> FakeClock:
    c = FakeClock()
    monkeypatch.setattr(threads.time, "perf_counter_ns", c)
    return c


def _per_block(us: float, trials: int = 2, block_us: float = 1000.0) -> int:
    """Calls of one block: one untimed, then timed ones until >= ``trials`` and >= ``block_us``."""
    return 1 + max(trials, -(-int(block_us) // int(us)))


@pytest.mark.parametrize("serial_us, parallel_us, want, rounds", [(200, 100, True, 1), (100, 200, False, 1),
                                                                  (100, 90, False, 2)])  # 1.11x: not clear, under the margin
def test_the_faster_build_is_kept_until_the_next_measurement(clock, serial_us, parallel_us, want, rounds):
    clock.us.update(serial=serial_us, parallel=parallel_us)
    ch = BuildChooser(True, period=100, trials=2, block_ms=1.0, rounds=2, spacing=1)  # period (10+ ms) comes first
    # rounds of a serial and a parallel block; a clear answer (2x) after the first round stops it
    want_calls = {"serial": rounds * _per_block(serial_us), "parallel": rounds * _per_block(parallel_us)}
    clock.step(ch, sum(want_calls.values()))
    assert clock.calls == want_calls and ch.parallel is want and ch.measurements == 1
    clock.step(ch, 100)  # until the next measurement (period): the chosen build only
    chosen = "parallel" if want else "serial"
    assert clock.calls[chosen] == want_calls[chosen] + 100
    clock.step(ch)  # the next measurement starts with a serial block
    assert clock.calls["serial"] == want_calls["serial"] + (0 if want else 100) + 1


def test_load_that_slows_the_parallel_build_sends_it_back_to_serial_at_once(clock):
    """Parallel chosen (100 vs 200 us); then it slows to 300 us (load arrived): after three
    calls in a row slower than the serial build was, the next call is serial, without a
    measurement; long before ``period``."""
    clock.us.update(serial=200, parallel=100)
    ch = BuildChooser(True, period=10_000, trials=2, block_ms=1.0, rounds=2, spacing=5)
    clock.step(ch, _per_block(200) + _per_block(100))
    assert ch.parallel and clock.calls == {"serial": _per_block(200), "parallel": _per_block(100)}
    clock.step(ch, 5)  # quiet: it stays parallel
    clock.us["parallel"] = 300
    clock.step(ch, 3)
    assert not ch.parallel and ch.measurements == 1
    clock.step(ch)
    assert clock.calls == {"serial": _per_block(200) + 1, "parallel": _per_block(100) + 8}


def test_a_slowed_serial_build_is_measured_again_after_the_spacing(clock):
    """Serial chosen (100 vs 200 us); then it slows to 400 us: its smoothed time passes the
    parallel build's 200 us x margin, and once the spacing (5x the measurement's 2.3 ms) has
    passed the next call starts a measurement, long before ``period``."""
    clock.us.update(serial=100, parallel=200)
    ch = BuildChooser(True, period=10_000, trials=2, block_ms=1.0, rounds=2, spacing=5)
    clock.step(ch, _per_block(100) + _per_block(200))
    assert not ch.parallel and clock.calls["parallel"] == _per_block(200)
    clock.us["serial"] = 400
    k = 0
    while clock.calls["parallel"] == _per_block(200):
        clock.step(ch)
        k += 1
    assert _per_block(400) < k < 100  # ~30 calls of 400 us: the 11.5 ms spacing, then a serial block


def test_a_measurement_spans_the_block_time_not_a_few_calls(clock):
    """Fast calls (10 us serial, 9 us parallel: not clear) under a 4 ms block: each block runs
    hundreds of calls, spanning the scheduler's time slices, instead of the few calls of one
    slice, which may favour either build; three rounds."""
    clock.us.update(serial=10, parallel=9)
    ch = BuildChooser(True)
    per = {"serial": _per_block(10, 3, 4000), "parallel": _per_block(9, 3, 4000)}
    clock.step(ch, 3 * sum(per.values()))
    assert clock.calls == {"serial": 3 * per["serial"], "parallel": 3 * per["parallel"]}
    assert ch.measurements == 1 and not ch.parallel  # 1.11x faster: under the margin


def test_small_batches_and_one_thread_always_run_serial():
    for ch in (BuildChooser(False), BuildChooser(True, num_threads=1)):
        assert all(ch(lambda: "s", lambda: "p") == "s" for _ in range(30))


@pytest.mark.parametrize("bad, err", [(0, ValueError), (10**6, ValueError), (1.5, TypeError), ("2", TypeError)])
def test_bad_num_threads_is_one_line_naming_it(bad, err):
    with pytest.raises(err, match="^num_threads must be"):
        gym.make_vec("vservo/Parking-v1", num_envs=2, vectorization_mode="vector_entry_point", num_threads=bad)


def test_the_choice_never_changes_a_trajectory():
    """256 envs (the parallel build's size) stepped serial, on 2 threads and measured: the same bits."""
    runs = []
    for nt in (1, 2, None):
        envs = gym.make_vec("vservo/Parking-v1", num_envs=256, vectorization_mode="vector_entry_point", scene="random",
                            noise_px=1.0, dropout=0.2, num_threads=nt).unwrapped
        obs, _ = envs.reset(seed=3)
        rng = np.random.default_rng(0)
        rows = []
        for _ in range(40):
            obs, r, term, trunc, info = envs.step(rng.uniform(-1, 1, (256, 2)).astype(np.float32))
            rows.append(np.concatenate([obs["features"].ravel(), r, info["pose"].ravel()]))
        runs.append(np.array(rows))
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])


@pytest.mark.parametrize("num_threads", [1, 2])
def test_an_autoreset_that_finds_no_scene_is_an_error_in_both_builds(num_threads):
    """The step's builds flag an env whose next-episode scene draw fails in its failure row
    (no reduction in the parallel loop) and scan the flags after the loop: the step raises."""
    from vservo_gym.sim import kernel as K

    envs = gym.make_vec("vservo/Parking-v1", num_envs=80, vectorization_mode="vector_entry_point", scene="random",
                        num_threads=num_threads).unwrapped
    envs.reset(seed=0)
    envs.step(np.zeros((80, 2), np.float32))
    envs.sim.params[:, K.I.scene_rounds] = 0.0  # no candidate is drawn: every scene draw fails
    envs.sim.needs_reset[37] = True
    with pytest.raises(ValueError, match="^random scene: no draw"):
        envs.sim.step(np.zeros((80, 2)))


@pytest.mark.parametrize("kw", [dict(trials=0), dict(rounds=0), dict(period=0), dict(block_ms=-1.0), dict(margin=0.5),
                                dict(spacing=-1)])
def test_bad_chooser_settings_are_one_line_errors(kw):
    with pytest.raises((ValueError, TypeError), match=r"^(trials|rounds|period|spacing|block_ms)"):
        BuildChooser(True, **kw)


def test_the_spacing_counts_the_measured_calls_not_the_callers_pauses(clock):
    """A 5 s pause of the caller inside a measurement does not push the next one 100 s away:
    the spacing is 20x the time spent in the measured calls."""
    clock.us.update(serial=100, parallel=200)
    ch = BuildChooser(True, period=1, trials=2, block_ms=1.0, rounds=1, spacing=20)
    clock.step(ch)
    clock.ns += 5 * 10**9  # the caller's work between two steps
    clock.step(ch, _per_block(100) + _per_block(200) - 1)
    assert ch.measurements == 1 and not ch.parallel
    measured = (_per_block(100) * 100 + _per_block(200) * 200) * 1000  # ns in the calls
    assert ch._not_before - clock.ns <= 20 * measured


def test_a_measurement_clears_the_stall_count(clock):
    """Two slow parallel calls before a measurement that keeps the parallel build do not count
    after it: three new slow calls are needed to go back to serial."""
    clock.us.update(serial=200, parallel=100)
    ch = BuildChooser(True, period=4, trials=2, block_ms=1.0, rounds=1, spacing=0)
    clock.step(ch, _per_block(200) + _per_block(100))
    assert ch.parallel
    clock.us["parallel"] = 300
    clock.step(ch, 2)  # two slow calls (a third would switch)
    ch._wait = 0  # the next call starts the periodic measurement
    clock.us["parallel"] = 100
    clock.step(ch, _per_block(200) + _per_block(100))
    assert ch.parallel and ch.measurements == 2
    clock.us["parallel"] = 300
    clock.step(ch)
    assert ch.parallel  # one slow call after the measurement: still parallel
