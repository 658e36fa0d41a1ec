"""One reward (vservo_gym.sim.reward): ``info["reward_terms"]`` sums to the reward in the
single env, the vector env and the goal env, dense and sparse, and each term means what it says."""
import gymnasium as gym
import numpy as np
import pytest

import vservo_gym  # noqa: F401
from vservo_gym.sim.reward import goal_penalty, potential, reward_terms, step_reward

TERMS = ("progress", "effort", "visibility", "bonus", "penalty")
KW = dict(scene="random", n_features=4, lost_steps=3)  # random actions: collisions and lost features


def _random_steps(env, steps, seed=0):
    """Random actions; yields (previous info, reward, info) of each step; resets as episodes end."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        prev = info
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        yield prev, r, info
        if term or trunc:
            obs, info = env.reset()


@pytest.mark.parametrize("mode", ["dense", "sparse"])
def test_single_env_terms_sum_to_the_reward(mode):
    env = gym.make("vservo/Parking-v1", reward_mode=mode, **KW)
    cfg, failed = env.unwrapped.config, 0
    for prev, r, info in _random_steps(env, 300):
        t = info["reward_terms"]
        assert set(t) == set(TERMS)
        assert sum(t[k] for k in TERMS) == pytest.approx(r, rel=1e-12, abs=1e-12)
        fail = info["failure"] != "none"
        failed += fail
        assert t["penalty"] == (-cfg.failure_penalty if fail else 0.0)
        assert t["bonus"] == (cfg.success_bonus if info["is_success"] else 0.0)
        if mode == "dense":  # progress: the potential's decrease; effort: -dt * weight * effort
            phi = [potential(i["position_error"], i["heading_error"], cfg.heading_weight) for i in (prev, info)]
            assert t["progress"] == pytest.approx(phi[0] - phi[1], abs=1e-12)
            assert t["effort"] == pytest.approx(-cfg.dt * cfg.effort_weight * info["effort"], abs=1e-15)
            assert t["visibility"] <= 0.0
        else:
            assert t["progress"] == (0.0 if info["is_success"] else -1.0) and t["effort"] == t["visibility"] == 0.0
    assert failed >= 3  # the penalty term was exercised


@pytest.mark.parametrize("mode", ["dense", "sparse"])
def test_vector_env_terms_sum_to_the_reward(mode):
    envs = gym.make_vec("vservo/Parking-v1", num_envs=6, reward_mode=mode, **KW)
    envs.reset(seed=3)
    rng, failed = np.random.default_rng(3), 0
    for _ in range(150):
        _, r, term, trunc, info = envs.step(rng.uniform(-1, 1, (6, 2)).astype(np.float32))
        t = info["reward_terms"]
        assert t["_progress"].all() and info["_reward_terms"].all()
        np.testing.assert_allclose(sum(t[k] for k in TERMS), r, rtol=1e-12, atol=1e-12)
        failed += int((t["penalty"] != 0).sum())
        assert ((t["penalty"] != 0) == (info["failure"] != "none")).all()
    assert failed >= 3


def test_vector_same_step_final_info_has_the_terms():
    envs = gym.make_vec("vservo/Parking-v1", num_envs=4, autoreset_mode="same_step", **KW)
    envs.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(200):
        _, r, term, trunc, info = envs.step(rng.uniform(-1, 1, (4, 2)).astype(np.float32))
        for i in np.flatnonzero(term | trunc):
            fi = info["final_info"][i]["reward_terms"]
            assert set(fi) == set(TERMS) and sum(fi.values()) == pytest.approx(r[i], abs=1e-12)
            return
    pytest.fail("no episode ended")


@pytest.mark.parametrize("mode", ["dense", "sparse"])
def test_goal_env_terms_sum_to_the_reward(mode):
    env = gym.make("vservo/ParkingGoal-v1", reward_mode=mode, **KW)
    cfg, failed = env.unwrapped.config, 0
    for _, r, info in _random_steps(env, 300):
        t = info["reward_terms"]
        assert sum(t[k] for k in TERMS) == pytest.approx(r, rel=1e-12, abs=1e-12)
        assert t["effort"] + t["penalty"] == pytest.approx(-info["penalty"], abs=1e-12)
        fail = info["failure"] != "none"
        failed += fail
        assert info["penalty"] == goal_penalty(fail, info["effort"], cfg.dt, cfg.effort_weight, cfg.failure_penalty)
    assert failed >= 3


@pytest.mark.parametrize("dense", [True, False])
@pytest.mark.parametrize("success, failed", [(False, False), (True, False), (False, True)])
def test_reward_terms_function(dense, success, failed):
    args = (1.0, 0.9, 0.4, 0.75, success, failed, 0.1, dense, 0.05, 0.5, 10.0, 7.0)
    r, progress, effort, visibility, bonus, penalty = reward_terms(*args)
    assert r == step_reward(*args) and r == pytest.approx(progress + effort + visibility + bonus + penalty, abs=1e-15)
    assert bonus == (10.0 if success else 0.0) and penalty == (-7.0 if failed else 0.0)
    if dense:
        assert (progress, effort, visibility) == pytest.approx((0.1, -0.1 * 0.05 * 0.4, -0.1 * 0.5 * 0.25))
    else:
        assert (progress, effort, visibility) == ((0.0 if success else -1.0), 0.0, 0.0)
