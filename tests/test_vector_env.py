"""The native vector env equals the single env for the same seeds and actions."""
import gymnasium as gym
import numpy as np
import pytest
from helpers import autoresetting, rollout

import vservo_gym  # noqa: F401
from vservo_gym.envs.vector import ParkingVectorEnv


@pytest.mark.parametrize(
    "kwargs",
    [
        {"scene": "paper"},
        {"scene": "random", "n_features": 5, "dropout": 0.2, "latency_steps": 1, "lost_steps": 3},
        {"scene": "experiment", "reward_mode": "sparse", "camera_offset": 0.13},
    ],
)
def test_vector_trajectories_equal_single_env(kwargs):
    B, T, seed = 4, 120, 11
    envs = gym.make_vec("vservo/Parking-v1", num_envs=B, max_episode_steps=40, **kwargs)
    assert isinstance(envs, ParkingVectorEnv)
    actions = np.random.default_rng(0).uniform(-1, 1, (T, B, 2)).astype(np.float32)
    vec = rollout(envs, actions=actions, seed=seed)
    n_resets = 0
    for i in range(B):
        # the single env, autoreset by Gymnasium's SyncVectorEnv as the native env does (next step)
        single = rollout(autoresetting(gym.make("vservo/Parking-v1", max_episode_steps=40, **kwargs)), actions=actions[:, i:i + 1],
                         seed=seed + i)
        for k in single.obs:
            np.testing.assert_array_equal(vec.obs[k][:, i], single.obs[k][:, 0], err_msg=f"{k} env {i}")
        np.testing.assert_array_equal(vec.rewards[:, i], single.rewards[:, 0])
        np.testing.assert_array_equal(vec.terminated[:, i], single.terminated[:, 0])
        np.testing.assert_array_equal(vec.truncated[:, i], single.truncated[:, 0])
        stepped = np.r_[True, ~single.done[:-1, 0]]  # not an autoreset step
        np.testing.assert_array_equal(vec.stacked("pose")[stepped, i], single.stacked("pose")[stepped, 0])
        n_resets += int(single.done[:-1, 0].sum())
    assert n_resets >= B  # the comparison went through autoresets


def test_vector_env_spaces_and_info():
    envs = gym.make_vec("vservo/Parking-v1", num_envs=5)
    obs, info = envs.reset(seed=0)
    assert envs.observation_space.contains(obs)
    assert obs["features"].shape == (5, 3, 2) and obs["visible"].dtype == np.int8
    obs, r, term, trunc, info = envs.step(envs.action_space.sample())
    assert r.shape == (5,) and info["position_error"].shape == (5,) and info["_pose"].all()
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP


def test_vector_reset_seed_none_continues_streams():
    envs = gym.make_vec("vservo/Parking-v1", num_envs=2, scene="random")
    a, _ = envs.reset(seed=0)
    b, _ = envs.reset()
    c, _ = envs.reset(seed=0)
    assert not np.array_equal(a["desired"], b["desired"])
    np.testing.assert_array_equal(a["desired"], c["desired"])


def test_same_step_autoreset_keeps_final_obs():
    kw = dict(num_envs=3, max_episode_steps=5)
    nxt = gym.make_vec("vservo/Parking-v1", **kw)
    same = gym.make_vec("vservo/Parking-v1", autoreset_mode="same_step", **kw)
    assert same.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    a = np.full((3, 2), 0.2, np.float32)
    n, s = rollout(nxt, action=a, steps=6, seed=0), rollout(same, action=a, steps=5, seed=0)
    np.testing.assert_array_equal(n.obs["features"][1:5], s.obs["features"][1:5])
    assert n.truncated[4].all() and s.truncated[4].all() and not s.truncated[:4].any() and s.info["_final_obs"].all()
    info = s.info
    np.testing.assert_array_equal(np.stack([f["features"] for f in info["final_obs"]]), n.obs["features"][5])
    np.testing.assert_array_equal(s.obs["features"][5], n.obs["features"][6])  # next-step mode resets one step later
    assert info["final_info"][0]["pose"].shape == (3,)
