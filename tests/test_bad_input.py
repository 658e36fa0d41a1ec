"""Invalid parameters raise ValueError naming the parameter and its allowed range."""
import gymnasium as gym
import numpy as np
import pytest

import vservo_gym  # noqa: F401
from vservo_gym.sim.scenes import Scene, make_scene


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"noise_px": -0.1}, r"noise_px must be in \[0, 100\] \(pixels\)"),
        ({"noise_px": np.nan}, "noise_px"),
        ({"dropout": 1.5}, r"dropout must be in \[0, 1\]"),
        ({"dropout": -0.1}, "dropout"),
        ({"dt": 0.0}, r"dt must be in \(0, 1\] \(seconds\)"),
        ({"latency_steps": 2}, "latency_steps must be 0 or 1"),
        ({"scene": "nowhere"}, "unknown scene 'nowhere'"),
        ({"n_features": 1, "scene": "random"}, r"n_features must be in \[2, 64\]"),
        ({"v_max": -1.0}, r"v_max must be in \(0, 10\] \(m/s\)"),
        ({"reward_mode": "shaped"}, "reward_mode"),
        ({"position_tol": 0.0}, "position_tol"),
        ({"lost_steps": 0}, "lost_steps"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("vservo/Parking-v1", **kwargs)
    with pytest.raises(ValueError, match=match):
        gym.make_vec("vservo/Parking-v1", num_envs=2, **kwargs)


def test_unknown_keyword_lists_valid_ones():
    with pytest.raises(TypeError, match="noise_px"):
        gym.make("vservo/Parking-v1", noise=0.3)


def test_bad_scenes():
    pts = np.array([[2.0, 0.0, -0.3], [2.5, 0.1, -0.2]])
    start = np.array([-1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="at least 2 features"):
        make_scene(Scene("one", pts[:1], start))
    with pytest.raises(ValueError, match="behind the camera at the goal"):
        make_scene(Scene("behind", np.array([[2.0, 0.0, -0.3], [-1.0, 0.0, 0.2]]), start))
    with pytest.raises(ValueError, match="outside the image at the goal"):
        make_scene(Scene("wide", np.array([[2.0, 0.0, -0.3], [1.0, 3.0, 0.2]]), start))
    import gymnasium as gym

    from vservo_gym.vision.camera import CameraIntrinsics

    with pytest.raises(ValueError, match=r"outside the image at the goal .*width=680, height=40 px"):  # names the fields
        gym.make("vservo/Parking-v1", scene="paper", camera=CameraIntrinsics(fu=700, fv=700, u0=340, v0=20, width=680, height=40))
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        make_scene(Scene("shape", pts[:, :2], start))
    with pytest.raises(ValueError, match="start_pose"):
        make_scene(Scene("start", pts, np.array([0.0, 0.0])))
    with pytest.raises(ValueError, match="finite"):
        make_scene(Scene("nan", np.array([[2.0, np.nan, -0.3], [2.5, 0.1, -0.2]]), start))


def test_bad_vector_sizes():
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("vservo/Parking-v1", num_envs=0)
    envs = gym.make_vec("vservo/Parking-v1", num_envs=3)
    with pytest.raises(ValueError, match="3 seeds"):
        envs.reset(seed=[1, 2])
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        envs.step(np.array([[0, 0], [np.nan, 0], [0, 0]], np.float32))


def test_action_of_wrong_shape():
    env = gym.make("vservo/Parking-v1")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\) = \(v, w\), got shape \(3,\)"):
        env.step(np.zeros(3, np.float32))


def test_actions_are_checked_by_shape_not_size():
    """A (2, B) stack of (v, w) has the right size but would apply v[1] as env 0's yaw rate:
    only (B, 2) is accepted by the vector env, only (2,) by the single env."""
    venv = gym.make_vec("vservo/Parking-v1", num_envs=3, vectorization_mode="vector_entry_point", scene="random")
    venv.reset(seed=0)
    v, w = np.array([0.1, 0.2, 0.3]), np.array([0.3, 0.4, 0.5])
    for bad in (np.stack([v, w]), np.zeros(6), np.zeros((3, 2, 1))):
        with pytest.raises(ValueError, match=r"shape \(3, 2\), one \(v, w\) row per env"):
            venv.step(bad)
    venv.step(np.stack([v, w], axis=1))  # (B, 2): the one accepted layout
    env = gym.make("vservo/Parking-v1")
    env.reset(seed=0)
    for bad in ((2, 1), (1, 2), (3,)):
        with pytest.raises(ValueError, match=r"shape \(2,\) = \(v, w\)"):
            env.step(np.zeros(bad, np.float32))
    env.step([0.1, 0.0])  # a list of two numbers is an action


@pytest.mark.parametrize("env_id", ["vservo/Parking-v1", "vservo/ParkingGoal-v1", "vservo/ParkingBenchmark-v1", "vservo/Parking-v0"])
def test_a_render_mode_of_the_wrong_type_is_one_line_naming_it(env_id):
    """Gymnasium calls ``render_mode.endswith`` on a class entry point's modes (AttributeError on 5);
    the ids' entry points are functions, so the env's own check answers, and the render wrappers remain."""
    import gymnasium as gym
    from gymnasium.wrappers import HumanRendering, RenderCollection

    with pytest.raises(TypeError, match=r"render_mode must be one of \('rgb_array',\), got int 5") as exc:
        gym.make(env_id, render_mode=5)
    assert "\n" not in str(exc.value)
    with pytest.raises(TypeError, match=r"render_mode must be one of .*got ndarray"):
        gym.make(env_id, render_mode=np.array(["a", "b"]))
    with pytest.raises(ValueError, match="render_mode must be one of"):
        gym.make(env_id, render_mode="nope")

    def chain(env):
        while True:
            yield type(env)
            if not hasattr(env, "env"):
                return
            env = env.env
    assert HumanRendering in chain(gym.make(env_id, render_mode="human"))
    env = gym.make(env_id, render_mode="rgb_array_list")
    assert RenderCollection in chain(env) and env.unwrapped.render_mode == "rgb_array"
