"""The motion-estimate inputs of the RL agents (vservo_gym.rl.motion.MotionTracker, ObsSpec.motion)."""
import numpy as np
from helpers import rollout

from vservo_gym.rl.motion import MotionTracker
from vservo_gym.rl.obs import ObsSpec
from vservo_gym.vision.camera import normalize, points_in_camera


def _scene(rng, B=16):
    P = np.stack([rng.uniform(2, 3, (B, 4)), rng.uniform(-0.6, 0.6, (B, 4)), rng.choice([-1, 1], (B, 4)) * rng.uniform(0.15, 0.6, (B, 4))], -1)
    pose = np.column_stack([rng.uniform(-2, 0.5, B), rng.uniform(-0.5, 0.5, B), rng.uniform(-0.4, 0.4, B)])
    return P, pose


def _obs(P, pose):
    B, N = P.shape[:2]
    return {"features": normalize(points_in_camera(P, pose))[0], "visible": np.ones((B, N), np.int8),
            "desired": normalize(points_in_camera(P, np.zeros((B, 3))))[0]}


def test_noise_free_entries_are_the_true_heading_and_direction():
    P, pose = _scene(np.random.default_rng(1))
    m = MotionTracker(len(P)).update(_obs(P, pose))
    np.testing.assert_allclose(m[:, 0], pose[:, 2], atol=1e-6)
    d = pose[:, :2] / np.hypot(pose[:, 0], pose[:, 1])[:, None]
    np.testing.assert_allclose(m[:, 1:3], d, atol=1e-5)
    assert (m[:, 3] == 1).all()


def test_mirror_sign_maps_the_observation_of_the_mirrored_scene():
    """MirrorPolicy relies on flat(mirrored scene) == flat(scene) * mirror_sign, motion entries included."""
    rng = np.random.default_rng(2)
    P, pose = _scene(rng)
    flip = np.array([1.0, -1.0, 1.0])
    spec = ObsSpec(4, command=True, log_diff=0.01, motion=True)
    cmd = rng.uniform(-1, 1, (len(P), 2))
    flats = []
    for p, q, c in ((P, pose, cmd), (P * flip, pose * [1.0, -1.0, -1.0], cmd * [1.0, -1.0])):
        o = _obs(p, q)
        flats.append(spec.flatten(o, c, MotionTracker(len(P)).update(o)))
    np.testing.assert_allclose(flats[1], flats[0] * spec.mirror_sign(), atol=1e-5)


def test_entries_are_held_and_marked_stale_without_features():
    P, pose = _scene(np.random.default_rng(3), B=4)
    tr = MotionTracker(4)
    first = tr.update(_obs(P, pose)).copy()
    o = _obs(P, pose)
    o["visible"][:2] = 0  # envs 0, 1 see nothing
    again = tr.update(o)
    np.testing.assert_array_equal(again[:2, :3], first[:2, :3])
    assert again[:2, 3].tolist() == [0.0, 0.0] and again[2:, 3].tolist() == [1.0, 1.0]
    tr.reset(np.array([True, False, False, False]))
    assert (tr.value[0] == 0).all() and np.isnan(tr.prev[0])
    assert np.isfinite(tr.update(o)).all()


def test_ppo_park_parks_and_its_single_env_path_agrees():
    """The shipped agent with motion inputs parks on held-out benchmark episodes, and its
    batched run matches its single-env run on the same seed (the MotionTracker's memory is
    per env and reset at episode starts)."""
    import gymnasium as gym

    from vservo_gym.rl.zoo import evaluate, load
    from vservo_gym.envs.benchmark import BENCHMARK, TEST_SEED

    from pathlib import Path

    agent = load("ppo_park", Path(__file__).resolve().parents[1] / "baselines" / "candidates" / "ppo_park.zip")
    assert agent.spec.motion and agent.spec.dim == 9 * 4 + 2 + 4 and agent.spec.deadband == 0.1
    res = evaluate(agent, 10, TEST_SEED, BENCHMARK.kwargs(), n_envs=5)
    assert sum(res["is_success"]) >= 6, res["failures"]  # parked (v1); about 0.8 on the test seeds
    env = gym.make(BENCHMARK.id)
    agent.reset()
    start = iter([True])  # episode_start on the first call only
    info = rollout(env, policy=lambda obs: agent.predict(obs, episode_start=next(start, False))[0], seed=TEST_SEED + 1,
                   until_done=True).info
    assert info["is_success"] == res["is_success"][1]
    # the network's float32 arithmetic depends a little on the batch size (BLAS), nothing else
    assert abs(info["position_error"] - res["position_error"][1]) < 1e-3
