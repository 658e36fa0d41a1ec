"""The shared test helpers (tests/helpers.py) record what a hand-written loop sees."""
import gymnasium as gym
import numpy as np
import pytest
from helpers import VALID_SCENES, autoresetting, rollout, sample_env_kwargs

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.policies import AnalyticPolicy


def _by_hand(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    seen, rewards, infos = [obs["features"].copy()], [], []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        seen.append(obs["features"].copy()), rewards.append(r), infos.append(info)
        if term or trunc:
            break
    return np.array(seen), np.array(rewards), infos


def test_single_env_rollout_equals_a_loop_by_hand():
    kw = dict(scene="random", dropout=0.2, lost_steps=3)
    actions = np.random.default_rng(1).uniform(-1, 1, (80, 2)).astype(np.float32)
    feats, rewards, infos = _by_hand(gym.make("vservo/Parking-v1", **kw), actions, seed=4)
    ro = rollout(gym.make("vservo/Parking-v1", **kw), actions=actions, seed=4, until_done=True)
    np.testing.assert_array_equal(ro.obs["features"], feats)
    np.testing.assert_array_equal(ro.rewards, rewards)
    np.testing.assert_array_equal(ro.stacked("pose"), [i["pose"] for i in infos])
    assert len(ro) == len(infos) < 80 and ro.done[-1] and not ro.done[:-1].any()  # stopped at the episode's end


def test_policy_on_the_vector_env_goes_through_run_and_equals_the_plain_loop(config):
    envs = gym.make_vec("vservo/Parking-v1", num_envs=3, noise_px=0.3, max_episode_steps=30)
    pol = AnalyticPolicy(dt=config.dt, action_space=envs.single_action_space)
    via_run = rollout(envs, policy=pol, seed=2, steps=70)  # tools.rollout.run
    plain = rollout(envs, policy=pol, seed=2, steps=70, until_done=False, options={})  # the helper's own loop
    np.testing.assert_array_equal(via_run.actions, plain.actions)
    np.testing.assert_array_equal(via_run.obs["features"], plain.obs["features"])
    assert via_run.actions.shape == (70, 3, 2) and via_run.done.sum() == 6  # two episode ends per env


def test_restart_and_the_sync_reference():
    env = gym.make("vservo/Parking-v1", max_episode_steps=5)
    ro = rollout(env, action=np.zeros(2, np.float32), steps=12, seed=0, restart=True)
    assert ro.truncated.tolist() == ([False] * 4 + [True]) * 2 + [False] * 2
    ref = rollout(autoresetting(gym.make("vservo/Parking-v1", max_episode_steps=5)), action=np.zeros((1, 2), np.float32), steps=12, seed=0)
    assert ref.truncated[:, 0].tolist() == ([False] * 4 + [True, False]) * 2  # next-step autoreset: one step later


def test_bad_calls_are_named():
    env = gym.make("vservo/Parking-v1")
    with pytest.raises(ValueError, match="exactly one"):
        rollout(env, action=np.zeros(2), actions=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="steps="):
        rollout(env, action=np.zeros(2))


def test_sampled_scenes_are_valid_and_reproducible():
    draws = sample_env_kwargs(4, seed=3)
    assert draws == sample_env_kwargs(4, seed=3) and draws != sample_env_kwargs(4, seed=4)
    for kw, seed in draws:
        env = gym.make("vservo/Parking-v1", **kw)
        obs, _ = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        assert obs["features"].shape == (kw.get("n_features", len(env.unwrapped.scene_points)), 2)
    assert {kw["scene"] for kw, _ in sample_env_kwargs(40)} == set(VALID_SCENES)
