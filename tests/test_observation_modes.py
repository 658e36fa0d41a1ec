"""The env's observation modes (vservo_gym.envs.observation): the camera image, features from
the front-end, both; spaces, determinism (vector env i == single env seeded s + i), the desired
image, dropout, autoreset and bad keywords."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from helpers import rollout

import vservo_gym  # noqa: F401
from vservo_gym.envs.observation import OBSERVATION_MODES, ObservationConfig
from vservo_gym.vision.pixels import ImageOptions

PIXEL_MODES = [m for m in OBSERVATION_MODES if m != "features"]
BENCH = "vservo/ParkingBenchmark-v1"


def _actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.6, 0.6, (n, 2)).astype(np.float32)


@pytest.mark.parametrize("mode", OBSERVATION_MODES)
def test_observation_is_in_its_space_single_and_vector(mode):
    env = gym.make(BENCH, observation=mode)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs), {k: (v.shape, v.dtype) for k, v in obs.items()}
    obs, *_ = env.step(np.array([0.2, 0.1], np.float32))
    assert env.observation_space.contains(obs)
    envs = gym.make_vec(BENCH, num_envs=3, vectorization_mode="vector_entry_point", observation=mode)
    obs, _ = envs.reset(seed=1)
    assert envs.observation_space.contains(obs)
    expected = {"features", "visible", "desired"} if mode in ("features", "frontend", "image+frontend") else set()
    expected |= {"image", "desired_image"} if mode.startswith("image") else set()
    assert set(obs) == expected


@pytest.mark.parametrize("mode", ["image", "frontend"])
def test_vector_env_i_equals_single_env_seeded_s_plus_i(mode):
    kw = dict(observation=mode, image_options=ImageOptions(noise_std=4.0, blur_sigma=0.7), dropout=0.2)
    envs = gym.make_vec(BENCH, num_envs=3, vectorization_mode="vector_entry_point", **kw)
    acts = _actions(12)
    vseq = rollout(envs, actions=acts, seed=40).obs  # every env gets the same actions
    for i in range(3):
        single = rollout(gym.make(BENCH, **kw), actions=acts, seed=40 + i).obs
        for k in vseq:
            np.testing.assert_array_equal(vseq[k][:, i], single[k], err_msg=f"{mode} {k} env {i}")
    # and the noise does change from frame to frame
    key = "image" if mode == "image" else "features"
    assert not np.array_equal(vseq[key][1], vseq[key][2])


def test_frontend_features_match_the_exact_projections():
    """On the paper's scene without noise, the front-end's features are the exact image of
    the points to a fraction of a pixel (normalized units x focal length)."""
    exact = gym.make("vservo/Parking-v1", scene="paper", noise_px=0.0)
    front = gym.make("vservo/Parking-v1", scene="paper", noise_px=0.0, observation="frontend")
    act = np.array([-0.3, 0.05], np.float32)
    a, b = (rollout(e, action=act, steps=29, seed=0).obs for e in (exact, front))  # 30 frames
    f = exact.unwrapped.sim.camera.fu
    np.testing.assert_array_equal(b["visible"], a["visible"])
    err_px = np.abs(a["features"] - b["features"]).max() * f
    assert err_px < 0.3, err_px
    assert np.abs(a["desired"] - b["desired"]).max() * f < 0.3


def test_desired_image_is_the_goal_view_and_noise_free_with_desired_noise_zero():
    from vservo_gym.vision.pixels import render_batch

    noisy = ImageOptions(noise_std=5.0)
    env = gym.make(BENCH, observation="image", image_options=noisy, desired_noise_px=0.0)
    obs, _ = env.reset(seed=3)
    sim = env.unwrapped.sim
    P, n = env.unwrapped.observer._view(np.array([0]), np.zeros((1, 3)))
    clean = render_batch(P, n, sim.camera, ImageOptions(noise_std=0.0))[0]
    np.testing.assert_array_equal(obs["desired_image"], clean)
    env2 = gym.make(BENCH, observation="image", image_options=noisy)  # desired noise = noise_px > 0: a noisy goal view
    obs2, _ = env2.reset(seed=3)
    assert not np.array_equal(obs2["desired_image"], clean) and np.abs(obs2["desired_image"].astype(int) - clean).mean() < 8


def test_dropout_one_leaves_no_frontend_feature_visible():
    obs = rollout(gym.make(BENCH, observation="frontend", dropout=1.0), action=np.zeros(2, np.float32), steps=3, seed=0).obs
    assert obs["visible"][1:].sum() == 0 and not obs["features"][1:].any()


def test_same_step_autoreset_keeps_the_last_image_and_restarts_like_a_single_env():
    kw = dict(observation="image", max_episode_steps=3)
    envs = gym.make_vec(BENCH, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    ro = rollout(envs, action=np.zeros((2, 2), np.float32), steps=3, seed=5)
    obs, trunc, info = {k: v[-1] for k, v in ro.obs.items()}, ro.truncated[-1], ro.info
    assert trunc.all() and info["_final_obs"].all()
    last = info["final_obs"][0]["image"]
    assert last.shape == (84, 84, 3) and not np.array_equal(last, obs["image"][0])
    # the restarted env 0 shows the first frame of its next episode: the desired image is its goal view
    single = gym.make(BENCH, observation="image")
    single.unwrapped.reset(seed=5)
    single.unwrapped.reset()  # the second episode of the same stream
    s_obs = single.unwrapped._obs(single.unwrapped.sim.last)
    np.testing.assert_array_equal(obs["desired_image"][0], s_obs["desired_image"])


def test_render_shows_what_the_policy_sees():
    env = gym.make("vservo/Parking-v1", scene="paper", observation="frontend", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    frame = env.render()
    cam = env.unwrapped.sim.camera
    assert frame.shape == (cam.height, cam.width, 3) and frame.dtype == np.uint8
    env = gym.make(BENCH, observation="image", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    frame = env.render()
    np.testing.assert_array_equal(frame[::4, ::4], obs["image"])


@pytest.mark.parametrize("kwargs, error, match", [
    ({"observation": "pixels"}, ValueError, "observation"),
    ({"observation": 3}, TypeError, "observation"),
    ({"observation": "image", "image_size": (84,)}, TypeError, "image_size"),
    ({"observation": "image", "image_size": (4, 84)}, ValueError, "image_size"),
    ({"observation": "image", "image_options": {"radius": 0.03}}, TypeError, "image_options"),
    ({"observation": "frontend", "latency_steps": 1}, ValueError, "latency_steps"),
])
def test_bad_observation_keywords_are_named(kwargs, error, match):
    with pytest.raises(error, match=match):
        gym.make(BENCH, **kwargs)


def test_goal_env_takes_only_feature_observations():
    with pytest.raises(ValueError, match="observation"):
        gym.make("vservo/ParkingGoal-v1", observation="image")
    env = gym.make("vservo/ParkingGoal-v1", scene="paper", observation="frontend")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_observation_config_defaults_and_pop():
    kw = {"observation": "image", "noise_px": 1.0}
    cfg = ObservationConfig.pop_from(kw)
    assert cfg.observation == "image" and cfg.image_size == (84, 84) and kw == {"noise_px": 1.0}
    assert ObservationConfig().pixels is False and ObservationConfig("image+frontend").frontend


def test_an_observation_kept_by_the_caller_never_changes():
    """Fresh image arrays every step, and a desired image copied on write when an env restarts."""
    envs = gym.make_vec(BENCH, num_envs=2, vectorization_mode="vector_entry_point", observation="image", max_episode_steps=2)
    kept, _ = envs.reset(seed=0)
    snapshot = {k: v.copy() for k, v in kept.items()}
    for _ in range(4):  # two autoresets of both envs
        obs, *_ = envs.step(np.full((2, 2), 0.3, np.float32))
        assert all(not np.shares_memory(obs[k], kept[k]) or np.array_equal(obs[k], kept[k]) for k in obs)
    for k in kept:
        np.testing.assert_array_equal(kept[k], snapshot[k])
    assert not np.array_equal(obs["desired_image"], snapshot["desired_image"])  # new episodes, new goal views


@pytest.mark.parametrize("policy", ["analytic", "oracle", "pbvs", "planner"])
def test_every_reference_policy_runs_on_the_frontend_features(policy):
    """The front-end mode is a drop-in: the same policy objects, the same keys and shapes."""
    from vservo_gym.tools.evaluation import evaluate

    res = evaluate(policy, {**dict(scene="random", n_features=4), "observation": "frontend"}, episodes=2, seed=7, num_envs=2,
                   progress=False, max_episode_steps=30)
    assert len(res.records) == 2 and all(np.isfinite(r.final_position_error) for r in res.records)
    moved = evaluate(policy, {**dict(scene="random", n_features=4), "observation": "frontend"}, episodes=1, seed=7, num_envs=1,
                     progress=False, max_episode_steps=30)
    assert moved.records[0].path_length > 0.01  # it acted on what the front-end measured
