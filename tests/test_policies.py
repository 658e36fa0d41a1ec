"""Closed-loop tests of the reference policies on ``vservo/Parking-v0``."""
from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
import vservo_gym  # noqa: F401,E402  (registers the envs)
from vservo_gym.control import PAPER_GAINS  # noqa: E402
from vservo_gym.policies import AnalyticPolicy, OraclePolicy, PolarPBVSPolicy, select_point  # noqa: E402


def make_env(noise_px=0.3, **kw):
    kw.setdefault("terminate_on_success", False)
    return gym.make("vservo/Parking-v0", scene="paper", noise_px=noise_px, dropout=0.0, **kw)


def rollout(env, policy, seed=0, steps=1000):
    obs, info = env.reset(seed=seed)
    policy.reset()
    first = None
    for k in range(steps):
        a, _ = policy.predict(obs)
        assert env.action_space.contains(a)
        obs, _, term, trunc, info = env.step(a)
        if first is None and info["is_success"]:
            first = (k + 1) * 0.1
        if term or trunc:
            break
    return info, first


def test_analytic_noise_free_converges():
    env = make_env(0.0)
    info, first = rollout(env, AnalyticPolicy(action_space=env.action_space))
    assert info["position_error"] < 0.01 and abs(np.rad2deg(info["heading_error"])) < 0.5
    assert first is not None and first < 80


@pytest.mark.parametrize("seed", [0, 1])
def test_analytic_with_estimator_under_noise_reaches_goal(seed):
    """0.3 px: reaches the env's success region (5 cm, 2 deg).  The final error is not
    asserted: with eps = 0.01 below the noise floor of ||e|| the stop can fire late and
    r2 = e1 e^{alpha t} then amplifies noise (Remark 3); see the AnalyticPolicy docstring."""
    env = make_env(0.3)
    info, first = rollout(env, AnalyticPolicy(action_space=env.action_space), seed=seed)
    assert first is not None and first < 100


def test_oracle_converges_under_noise():
    env = make_env(0.3)
    info, _ = rollout(env, OraclePolicy.from_env(env))
    assert info["position_error"] < 0.01 and abs(np.rad2deg(info["heading_error"])) < 0.5


def test_polar_pbvs_reaches_goal_under_noise():
    env = make_env(0.3)
    _, first = rollout(env, PolarPBVSPolicy(action_space=env.action_space))
    assert first is not None and first < 100


def test_printed_gains_are_refused_by_the_policy():
    env = make_env(0.0)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="condition"):
        AnalyticPolicy(gains=PAPER_GAINS).predict(obs)


def test_batched_predict_equals_single_per_env():
    envs = [make_env(0.3) for _ in range(3)]
    obs = [e.reset(seed=s)[0] for s, e in enumerate(envs)]
    batch_pol = AnalyticPolicy(action_space=envs[0].action_space)
    singles = [AnalyticPolicy(action_space=envs[0].action_space) for _ in envs]
    for k in range(60):
        stacked = {key: np.stack([o[key] for o in obs]) for key in obs[0]}
        a_b, _ = batch_pol.predict(stacked, episode_start=np.full(3, k == 0))
        a_s = np.stack([p.predict(o)[0] for p, o in zip(singles, obs)])
        np.testing.assert_allclose(a_b, a_s, rtol=1e-5, atol=1e-6)
        obs = [e.step(a)[0] for e, a in zip(envs, a_b)]


def test_episode_start_resets_the_clock():
    env = make_env(0.0)
    obs, _ = env.reset(seed=0)
    pol = AnalyticPolicy(action_space=env.action_space)
    a0, _ = pol.predict(obs)
    for _ in range(5):
        pol.predict(obs)
    np.testing.assert_allclose(pol.predict(obs, episode_start=np.array([True]))[0], a0, atol=1e-6)


def test_select_point_prefers_large_z():
    m = np.array([[0.1, -0.05], [0.0, -0.2], [0.3, -0.4]])
    assert select_point(m, m, np.array([1, 1, 0])) == 1


def test_sb3_evaluate_policy_runs():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(make_env(0.3, terminate_on_success=True))
    pol = AnalyticPolicy(action_space=env.action_space)
    rewards, lengths = evaluate_policy(pol, env, n_eval_episodes=2, return_episode_rewards=True)
    assert len(rewards) == 2 and all(np.isfinite(rewards))
    assert all(n < 1000 for n in lengths)  # both episodes ended by success


def test_runs_on_the_vector_env():
    env = gym.make_vec("vservo/Parking-v0", num_envs=2, vectorization_mode="vector_entry_point", noise_px=0.3)
    obs, _ = env.reset(seed=0)
    pol = AnalyticPolicy(action_space=env.single_action_space)
    for k in range(30):
        a, _ = pol.predict(obs, episode_start=np.full(2, k == 0))
        assert a.shape == (2, 2) and np.all(np.abs(a) <= env.single_action_space.high)
        obs, *_ = env.step(a)
