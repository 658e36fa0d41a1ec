"""The single env: Gymnasium and SB3 conformance, episode logic, measurement model."""
import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from helpers import rollout

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.vision.camera import normalize, points_in_camera
from vservo_gym.envs import ParkingEnv, ParkingGoalEnv
from vservo_gym.sim.scenes import make_scene


def random_run(env, seed, n=60, action_seed=0):
    """Features, rewards and poses of ``n`` random actions (episodes restart)."""
    actions = np.random.default_rng(action_seed).uniform(-1, 1, (n, 2)).astype(np.float32)
    ro = rollout(env, actions=actions, seed=seed, restart=True)
    return ro.obs["features"], ro.rewards, ro.stacked("pose")


def test_gymnasium_check_env_without_warnings():
    from gymnasium.utils.env_checker import check_env

    for env_id in ("vservo/Parking-v1", "vservo/ParkingGoal-v1"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(gym.make(env_id, scene="random").unwrapped)


def test_sb3_check_env_without_warnings():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # SB3 warns on any observation that is not 1-D or an image; the (N, 2) layout of
        # Parking-v0 goes through Gymnasium's FlattenObservation, as for SB3's MlpPolicy.
        sb3_checker.check_env(gym.wrappers.FlattenObservation(gym.make("vservo/Parking-v1")))
        sb3_checker.check_env(gym.wrappers.FlattenObservation(gym.make("vservo/Parking-v1", scene="random")))
        # SB3 calls env.compute_reward directly, which Gymnasium 1.x wrappers do not forward
        sb3_checker.check_env(gym.make("vservo/ParkingGoal-v1").unwrapped)


def test_make_in_fresh_subprocess():
    code = "import gymnasium as gym; e = gym.make('vservo_gym:vservo/Parking-v1'); print(e.reset(seed=0)[0]['features'].shape)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(3, 2)"


def test_spaces_and_observation_contents():
    env = gym.make("vservo/Parking-v1", noise_px=0.0)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert env.action_space.low.tolist() == [-1.0, -1.0] and env.action_space.high.tolist() == [1.0, 1.0]
    u = env.unwrapped
    m, _ = normalize(points_in_camera(u.scene_points, u.pose))
    np.testing.assert_allclose(obs["features"], m, atol=1e-6)
    m_star, _ = normalize(points_in_camera(u.scene_points, np.zeros(3)))
    np.testing.assert_allclose(obs["desired"], m_star, atol=1e-6)
    assert info["pose"].tolist() == [-3.8, -0.5, 0.0] and info["n_visible"] == 3


@pytest.mark.parametrize("scene", ["paper", "random"])
def test_same_seed_same_trajectory(scene):
    a = random_run(gym.make("vservo/Parking-v1", scene=scene, dropout=0.2), seed=7)
    b = random_run(gym.make("vservo/Parking-v1", scene=scene, dropout=0.2), seed=7)
    c = random_run(gym.make("vservo/Parking-v1", scene=scene, dropout=0.2), seed=8)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_pixel_noise_has_the_configured_sigma():
    env = ParkingEnv(noise_px=0.5, scene="floor")
    errs = []
    for seed in range(200):
        obs, _ = env.reset(seed=seed)
        m, _ = normalize(points_in_camera(env.scene_points, env.pose))
        cam = env.sim.camera
        errs.append(cam.to_pixels(obs["features"].astype(np.float64)) - cam.to_pixels(m))
    errs = np.concatenate(errs).ravel()
    assert abs(errs.std() - 0.5) < 0.03 and abs(errs.mean()) < 0.03


def test_dropout_rate_and_zeroed_features():
    ro = rollout(ParkingEnv(dropout=0.3, scene="floor"), action=np.zeros(2, np.float32), steps=300, seed=0)
    vis, features = ro.obs["visible"][1:], ro.obs["features"][1:]
    assert (features[vis == 0] == 0).all()
    assert abs(1 - np.mean(vis) - 0.3) < 0.04


def test_one_frame_latency():
    a = np.array([0.5, 0.2], np.float32)
    f0, f1 = (rollout(ParkingEnv(latency_steps=n), action=a, steps=5, seed=3).obs["features"] for n in (0, 1))
    np.testing.assert_array_equal(f0[0], f1[0])
    np.testing.assert_array_equal(f1[1:], f0[:-1])  # the frame of step k is the latency-free frame of step k - 1


def test_action_clipping_and_nan_rejected():
    env = ParkingEnv(a_v_max=np.inf, a_w_max=np.inf)
    env.reset(seed=0)
    env.step(np.array([10.0, -10.0], np.float32))
    np.testing.assert_allclose(env.sim.command[0], [1.0, -1.0])
    for bad in ([np.nan, 0.0], [0.0, np.inf]):
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array(bad, np.float32))


def test_success_termination_and_precision_mode():
    # start at the goal: success at the first step
    at_goal = make_scene("paper", start_pose=np.array([0.01, 0.0, 0.0]))
    env = ParkingEnv(scene=at_goal, noise_px=0.0, success_rule="reached")  # v0: one step inside succeeds
    env.reset(seed=0)
    _, r, term, trunc, info = env.step(np.zeros(2, np.float32))
    assert term and info["is_success"] and r > 5
    env2 = ParkingEnv(terminate_on_success=False, noise_px=0.0, scene=at_goal)  # v1: parked after the 1 s dwell
    ro = rollout(env2, action=np.zeros(2, np.float32), steps=12, seed=0)
    assert not ro.terminated.any() and ro.stacked("reached").all()
    np.testing.assert_array_equal(ro.stacked("is_success"), np.arange(12) >= 9)
    np.testing.assert_array_equal(ro.stacked("parked"), np.arange(12) >= 9)


def test_failure_when_features_lost():
    # spin in place: the features leave the image
    ro = rollout(ParkingEnv(lost_steps=5, a_w_max=np.inf), action=np.array([0.0, 1.0], np.float32), steps=200, seed=0, until_done=True)
    info = ro.info
    assert ro.terminated[-1] and info["failure"] == "features_lost" and not info["is_success"] and ro.rewards[-1] < -5


def test_failure_on_collision():
    # drive straight through the landmarks
    ro = rollout(ParkingEnv(a_v_max=np.inf, noise_px=0.0), action=np.array([1.0, 0.0], np.float32), steps=200, seed=0, until_done=True)
    assert ro.terminated[-1] and ro.info["failure"] == "collision"


def test_truncation_by_time_limit():
    ro = rollout(gym.make("vservo/Parking-v1", max_episode_steps=7), action=np.zeros(2, np.float32), steps=7, seed=0)
    assert ro.truncated.tolist() == [False] * 6 + [True] and not ro.terminated.any()


def test_dense_reward_is_progress():
    env = ParkingEnv(noise_px=0.0, effort_weight=0.0, visibility_weight=0.0)
    _, info0 = env.reset(seed=0)
    _, r, _, _, info1 = env.step(np.array([0.5, 0.0], np.float32))
    phi = lambda i: i["position_error"] + 0.5 * abs(i["heading_error"])  # noqa: E731
    assert r == pytest.approx(phi(info0) - phi(info1)) and r > 0
    sparse = ParkingEnv(reward_mode="sparse")
    sparse.reset(seed=0)
    assert sparse.step(np.zeros(2, np.float32))[1] == -1.0


def test_goal_env_compute_reward_equals_step_reward():
    for mode in ("sparse", "dense"):
        env = gym.make("vservo/ParkingGoal-v1", reward_mode=mode, lost_steps=3, dropout=0.3)
        actions = np.random.default_rng(0).uniform(-1, 1, (80, 2)).astype(np.float32)
        ro = rollout(env, actions=actions, seed=1, until_done=True)
        ach, des = ro.obs["achieved_goal"][1:], ro.obs["desired_goal"][1:]
        for a, d, info, r in zip(ach, des, ro.infos, ro.rewards):
            assert env.unwrapped.compute_reward(a, d, info) == r
        batched = env.unwrapped.compute_reward(ach, des, ro.infos)
        np.testing.assert_array_equal(batched, ro.rewards)


def test_goal_env_penalty_included():
    env = ParkingGoalEnv(lost_steps=2, a_w_max=np.inf)
    ro = rollout(env, action=np.array([0.0, 1.0], np.float32), steps=100, seed=0, until_done=True)
    r = ro.rewards[-1]
    assert ro.info["failure"] == "features_lost" and r <= -10
    assert env.compute_reward(ro.obs["achieved_goal"][-1], ro.obs["desired_goal"][-1], ro.info) == r


def test_record_video_writes_a_file(tmp_path):
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make("vservo/Parking-v1", render_mode="rgb_array", max_episode_steps=15), str(tmp_path / "videos"), disable_logger=True)
    rollout(env, action=np.array([0.3, 0.1], np.float32), seed=0, until_done=True)
    env.close()
    files = list((tmp_path / "videos").glob("*.mp4"))
    assert files and files[0].stat().st_size > 1000
    frame = gym.make("vservo/Parking-v1", render_mode="rgb_array")
    frame.reset(seed=0)
    img = frame.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3


def test_desired_noise_can_differ_from_frame_noise():
    clean = ParkingEnv(noise_px=0.3, desired_noise_px=0.0)
    obs, _ = clean.reset(seed=0)
    m_star, _ = normalize(points_in_camera(clean.scene_points, np.zeros(3)))
    np.testing.assert_allclose(obs["desired"], m_star, atol=1e-7)
    noisy = ParkingEnv(noise_px=0.3)
    assert np.abs(noisy.reset(seed=0)[0]["desired"] - m_star).max() > 1e-5
    with pytest.raises(ValueError, match="desired_noise_px"):
        ParkingEnv(desired_noise_px=-1.0)


def test_goal_env_compute_reward_without_penalty_in_info():
    env = ParkingGoalEnv()
    obs, _ = env.reset(seed=0)
    goal = obs["desired_goal"][None].repeat(3, 0)
    r = env.compute_reward(goal, goal, [{}, {}, {}])
    np.testing.assert_array_equal(r, [0.0, 0.0, 0.0])  # sparse: goal reached, no penalty


def test_numba_disable_jit_runs_the_same_model():
    """NUMBA_DISABLE_JIT=1 (debugging) runs the kernel as Python: the same trajectory up to
    float32 rounding of the noise."""
    code = ("import gymnasium as gym, numpy as np, vservo_gym\n"
            "e = gym.make('vservo/Parking-v1', scene='random', dropout=0.2, latency_steps=1)\n"
            "o, _ = e.reset(seed=3)\n"
            "for _ in range(8): o, r, te, tr, i = e.step(np.array([0.3, 0.1], np.float32))\n"
            "print(*i['pose'], *o['features'].ravel(), r)\n")
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env={**os.environ, "NUMBA_DISABLE_JIT": flag}).stdout.split()
            for flag in ("0", "1")]
    np.testing.assert_allclose(np.array(runs[0], float), np.array(runs[1], float), atol=1e-5)
