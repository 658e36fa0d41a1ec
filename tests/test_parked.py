"""Benchmark v1: success means parked (inside the tolerance and stopped for park_steps), the
v0 ids keep the old rule, and the info keys, the lower bound and the version checks."""
from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from helpers import rollout

import vservo_gym
from vservo_gym.envs import ParkingEnv, ParkingGoalEnv
from vservo_gym.envs.vector import ParkingVectorEnv
from vservo_gym.envs.benchmark import BENCHMARK, SETTINGS
from vservo_gym.sim import ParkingConfig
from vservo_gym.sim.kinematics import RobotLimits, min_steps_to_cover, park_time_bound
from vservo_gym.sim.scenes import Scene, make_scene  # noqa: F401

# the paper's scene started 30 cm behind the goal: a straight drive forward reaches it
NEAR = dataclasses.replace(make_scene("paper", 0.2), start_pose=(-0.3, 0.0, 0.0), start_jitter=(0.0, 0.0, 0.0))


def _drive(env, speeds):
    """Step ``env`` with forward speeds ``speeds`` (w = 0); returns the infos and termination flags."""
    ro = rollout(env, actions=np.c_[speeds, np.zeros(len(speeds))].astype(np.float32), reset=False, until_done=True)
    return ro.infos, ro.terminated.tolist()


def _speeds_through_goal():
    """0.3 m covered at 0.3 m/s after a ramp: the camera passes x = 0 without stopping."""
    return [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3]


def test_a_pass_through_the_goal_is_success_in_v0_and_not_in_v1():
    v0 = ParkingEnv(scene=NEAR, noise_px=0.0, success_rule="reached")
    v1 = ParkingEnv(scene=NEAR, noise_px=0.0)
    v0.reset(seed=0)
    v1.reset(seed=0)
    i0, t0 = _drive(v0, _speeds_through_goal())
    i1, t1 = _drive(v1, _speeds_through_goal())
    assert t0[-1] and i0[-1]["is_success"] and i0[-1]["reached"] and not i0[-1]["parked"]
    assert not any(t1) and not any(i["is_success"] for i in i1)
    assert any(i["reached"] for i in i1) and not any(i["parked"] for i in i1)
    first = next(k for k, i in enumerate(i1) if i["reached"])
    assert i1[-1]["time_to_reach"] == pytest.approx(0.1 * (first + 1)) and np.isinf(i1[-1]["time_to_park"])


def test_stopping_inside_parks_after_exactly_park_steps():
    env = ParkingEnv(scene=NEAR, noise_px=0.0, park_steps=7)
    env.reset(seed=0)
    # ramp up, drive, brake to 0 inside the tolerance (x from -0.3 to -0.03)
    plan = [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.3, 0.3, 0.3, 0.25, 0.2, 0.15, 0.1, 0.05]
    infos, terms = _drive(env, plan + [0.0] * 20)
    stop = len(plan)  # the first step with a zero command
    assert abs(infos[stop]["pose"][0]) < 0.05 and abs(infos[stop]["command"][0]) < 1e-6
    parked_at = next(k for k, i in enumerate(infos) if i["parked"])
    assert parked_at == stop + 6 and terms[parked_at] and infos[parked_at]["is_success"]
    assert infos[parked_at]["time_to_park"] == pytest.approx(0.1 * (parked_at + 1))
    assert not any(i["is_success"] for i in infos[:parked_at])


def test_creeping_above_the_stop_speed_never_parks():
    env = ParkingEnv(scene=NEAR, noise_px=0.0, stop_speed=0.02)
    env.reset(seed=0)
    plan = [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.3, 0.3, 0.3, 0.25, 0.2, 0.15, 0.1, 0.05] + [0.025] * 15  # 2.5 cm/s: inside, not stopped
    infos, terms = _drive(env, plan)
    assert any(i["reached"] for i in infos) and not any(terms) and not any(i["parked"] for i in infos)


def test_registered_versions():
    for setting, bench in SETTINGS.items():
        assert gym.make(bench.id).unwrapped.config.success_rule == "parked"
        assert gym.make(bench.id_of(0)).unwrapped.config.success_rule == "reached"
        assert bench.id.endswith("-v1") and bench.id_of(0) == vservo_gym.BENCHMARK_IDS_V0[setting]
        goal = bench.id.replace("ParkingBenchmark", "ParkingGoalBenchmark")
        assert gym.make(goal).unwrapped.config.success_rule == "parked"
    for mode, env_id in vservo_gym.PIXEL_IDS.items():
        assert gym.spec(env_id).kwargs["success_rule"] == "parked"
        assert gym.spec(vservo_gym.PIXEL_IDS_V0[mode]).kwargs["success_rule"] == "reached"
    assert gym.make("vservo/Parking-v0").unwrapped.config.success_rule == "reached"
    assert gym.make("vservo/Parking-v1").unwrapped.config.success_rule == "parked"
    envs = gym.make_vec("vservo/ParkingBenchmark-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert envs.unwrapped.config.success_rule == "reached"
    assert BENCHMARK.kwargs()["success_rule"] == "parked" and BENCHMARK.kwargs(version=0)["success_rule"] == "reached"
    with pytest.raises(ValueError, match="version"):
        BENCHMARK.kwargs(version=2)


def test_v0_ids_give_the_published_trajectories():
    """Scenes, noise and dynamics do not depend on the version: the same seed, the same steps."""
    actions = np.random.default_rng(0).uniform(-1, 1, (50, 2)).astype(np.float32)
    a, b = (rollout(gym.make(f"vservo/ParkingBenchmark-v{v}"), actions=actions, seed=5) for v in (0, 1))
    np.testing.assert_array_equal(a.obs["features"], b.obs["features"])
    np.testing.assert_array_equal(a.stacked("pose"), b.stacked("pose"))
    np.testing.assert_array_equal(a.rewards, b.rewards)  # nothing reached: the rewards are the same too


def test_vector_env_reports_the_same_as_the_single_env():
    single = ParkingEnv(scene=NEAR, noise_px=0.0)
    envs = ParkingVectorEnv(num_envs=2, scene=NEAR, noise_px=0.0)
    plan = [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.3, 0.3, 0.3, 0.25, 0.2, 0.15, 0.1, 0.05] + [0.0] * 12
    actions = np.c_[plan, np.zeros(len(plan))].astype(np.float32)
    one = rollout(single, actions=actions, seed=3, until_done=True)
    vec = rollout(envs, actions=actions, steps=len(one), seed=3)  # every env gets the same actions
    for k in ("reached", "parked", "is_success"):
        np.testing.assert_array_equal(vec.stacked(k)[:, 0], one.stacked(k), err_msg=k)
    for k in ("time_to_reach", "time_to_park"):
        np.testing.assert_equal(vec.stacked(k)[:, 0], one.stacked(k))
    assert one.info["parked"] and vec.terminated[-1, 0]


@pytest.mark.parametrize("field,value,error", [
    ("success_rule", "stopped", ValueError), ("success_rule", 1, TypeError),
    ("park_steps", 0, ValueError), ("park_steps", 2.0, TypeError), ("park_steps", True, TypeError),
    ("stop_speed", -0.1, ValueError), ("stop_speed", float("nan"), ValueError), ("stop_speed", "0.02", TypeError),
    ("stop_yaw_rate", 21.0, ValueError), ("stop_yaw_rate", float("inf"), ValueError),
])
def test_new_fields_are_checked(field, value, error):
    with pytest.raises(error, match=field):
        ParkingConfig(**{field: value})


def test_min_steps_to_cover_is_exact():
    # from rest, +0.05 per step, at most 0.3, ending at <= 0.02: brute-force the best speed profile
    dt, dv, vmax, end = 0.1, 0.05, 0.3, 0.02
    for d in (0.0, 0.004, 0.05, 0.2, 1.0, 3.0):
        n = int(min_steps_to_cover(np.array([d]), vmax, dv, end, dt)[0])
        best = lambda m: dt * sum(min(vmax, k * dv, (m - k) * dv + end) for k in range(1, m + 1))  # noqa: E731
        assert (n == 0 and d == 0) or (best(n) >= d > (best(n - 1) if n > 1 else 0.0))


def test_park_time_bound_is_below_every_parked_episode():
    from vservo_gym.tools.evaluation import evaluate

    res = evaluate("planner_oracle", BENCHMARK.kwargs(), episodes=24, seed=20_000_000, num_envs=24, progress=False)
    parked = [r for r in res.records if r.parked]
    assert len(parked) >= 20
    assert all(r.park_time_bound <= r.time_to_park for r in parked)
    assert all(r.park_time_bound >= 0.9 for r in parked)  # at least the 1 s dwell less one step
    s = res.summary()
    assert s["version"] == 1 and 1.0 <= s["park_time_ratio_to_bound"]["median"] < 10
    lo, hi = s["parked_rate_ci95"]
    assert lo <= s["parked_rate"] <= hi and hi - lo < 0.5


def test_bound_at_the_goal_is_the_dwell():
    lim = RobotLimits()
    b = park_time_bound(np.zeros((1, 3)), lim, 0.1, 0.05, 0.035, 0.02, 0.035, 10)
    assert b[0] == pytest.approx(0.9)
    far = park_time_bound(np.array([[-3.0, 0.0, 0.0]]), lim, 0.1, 0.05, 0.035, 0.02, 0.035, 10)
    # 2.95 m at <= 1 m/s with 0.5 m/s^2 ramps: at least 2.95 / 1 + 1 / 0.5 (ramp losses) ~ 4.9 s
    assert 4.5 < far[0] < 6.5


def test_goal_env_takes_the_v0_rule():
    env = ParkingGoalEnv(scene=NEAR, noise_px=0.0, success_rule="reached")
    env.reset(seed=0)
    assert isinstance(NEAR, Scene)
    infos, terms = _drive(env, _speeds_through_goal())
    assert terms[-1] and infos[-1]["is_success"]
