"""vservo_gym.sim.threads: the serial/parallel build choice is measured, validated, and never changes a result."""
import time

import gymnasium as gym
import numpy as np
import pytest

import vservo_gym  # noqa: F401
from vservo_gym.sim.threads import BuildChooser


def _slow(seconds):
    def f(x):
        time.sleep(seconds)
        return x
    return f


@pytest.mark.parametrize("serial_s, parallel_s, want", [(0.002, 0.0, True), (0.0, 0.002, False)])
def test_the_faster_build_is_kept_until_the_next_measurement(serial_s, parallel_s, want):
    calls = {"serial": 0, "parallel": 0}

    def serial(x):
        calls["serial"] += 1
        return _slow(serial_s)(x)

    def parallel(x):
        calls["parallel"] += 1
        return _slow(parallel_s)(x)

    ch = BuildChooser(True, period=40, trials=3)
    assert [ch(serial, parallel, k) for k in range(8)] == list(range(8))  # the window: 4 serial, 4 parallel
    assert calls == {"serial": 4, "parallel": 4} and ch.parallel is want
    for k in range(32):  # the rest of the period: the chosen build only
        ch(serial, parallel, k)
    assert calls["parallel" if want else "serial"] == 36 and calls["serial" if want else "parallel"] == 4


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
