"""Strict, typed inputs (issue 10): every config value is checked for type, finiteness and a
documented range, the error names the parameter; reset/step arguments likewise."""
import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded

import vservo_gym  # noqa: F401
from vservo_gym.envs.benchmark import make_env
from vservo_gym.envs.parking import ParkingEnv, ParkingGoalEnv
from vservo_gym.envs.vector import ParkingVectorEnv
from vservo_gym.sim import ParkingConfig
from vservo_gym.sim.kinematics import RobotLimits
from vservo_gym.sim.scenes import PAPER_CAMERA, RandomSceneSpec, Scene, make_scene
from vservo_gym.vision import checks

PTS = np.array([[2.0, 0.0, -0.3], [2.5, 0.1, -0.2]])
START = np.array([-1.0, 0.0, 0.0])


@pytest.mark.parametrize("name, value", [
    ("noise_px", "0.3"), ("noise_px", np.array([0.3])), ("noise_px", None), ("noise_px", True), ("dt", [0.1]),
    ("camera_offset", [1.0]), ("dropout", np.array(0.1)), ("desired_noise_px", "1"), ("heading_weight", {}),
    ("n_features", 4.0), ("n_features", True), ("latency_steps", True), ("lost_steps", 10.5), ("min_visible", "2"),
    ("terminate_on_success", "no"), ("terminate_on_success", 1), ("terminate_on_success", None),
    ("reward_mode", 1), ("scene", 5), ("scene", None), ("camera", "paper"), ("limits", None), ("random_spec", {}),
])
def test_wrong_types_raise_type_error_naming_the_field(name, value):
    with pytest.raises(TypeError, match=name):
        ParkingConfig(**{name: value})


@pytest.mark.parametrize("name, value", [
    ("min_distance", 1e300), ("camera_offset", 1e17), ("camera_offset", 1.5), ("n_features", 10**7), ("n_features", 65),
    ("dt", 2.0), ("dt", np.inf), ("noise_px", 1e9), ("heading_tol", 4.0), ("position_tol", 1e3), ("min_depth", 100.0),
    ("success_bonus", 1e7), ("failure_penalty", -1.0), ("lost_steps", 10**7), ("min_visible", 4), ("min_visible", -1),
    ("dt", 10**400), ("desired_noise_px", np.nan),
])
def test_out_of_range_raises_value_error_naming_the_field(name, value):
    with pytest.raises(ValueError, match=name):
        ParkingConfig(**{name: value})


def test_min_depth_must_leave_the_scene_visible():
    with pytest.raises(ValueError, match="min_depth"):  # the paper's points lie 2-3 m ahead
        ParkingConfig(min_depth=5.0)
    with pytest.raises(ValueError, match="min_depth"):  # no random draw could be seen
        ParkingConfig(scene="random", min_depth=3.5)
    assert ParkingConfig(min_depth=0.1).min_depth == 0.1


def test_values_are_stored_canonical():
    cfg = ParkingConfig(noise_px=np.float32(0.5), n_features=np.int64(5), terminate_on_success=np.bool_(False), dt=1)
    assert type(cfg.noise_px) is float and type(cfg.n_features) is int and cfg.terminate_on_success is False
    assert type(cfg.dt) is float
    assert dataclasses.replace(cfg, noise_px=np.float64(1.0)) == dataclasses.replace(cfg, noise_px=1)  # DR's draws


def test_random_scene_spec():
    with pytest.raises(TypeError, match="max_tries"):
        RandomSceneSpec(max_tries="10")
    with pytest.raises(TypeError, match="max_tries"):
        RandomSceneSpec(max_tries=2.5)
    with pytest.raises(ValueError, match="max_tries"):
        RandomSceneSpec(max_tries=0)
    with pytest.raises(ValueError, match="x_range"):
        RandomSceneSpec(x_range=5)
    with pytest.raises(TypeError, match="x_range"):
        RandomSceneSpec(x_range=(1, "a"))
    with pytest.raises(ValueError, match="x_range"):
        RandomSceneSpec(x_range=(1, 1e5))
    with pytest.raises(ValueError, match="start_h"):
        RandomSceneSpec(start_h=(-4.0, 0.0))
    with pytest.raises(TypeError, match="min_abs_height"):
        RandomSceneSpec(min_abs_height="0.1")
    spec = RandomSceneSpec(x_range=[2, 3], max_tries=np.int32(10))
    assert spec.x_range == (2.0, 3.0) and type(spec.max_tries) is int


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"camera": None}, TypeError, "camera"),
    ({"start_pose": np.array([1e200, 0.0, 0.0])}, ValueError, "start_pose"),
    ({"start_pose": np.array([0.0, 0.0, 7.0])}, ValueError, "heading"),
    ({"points": [["a", "b", "c"], ["d", "e", "f"]]}, TypeError, "points"),
    ({"points": np.full((2, 3), 1e4)}, ValueError, "points"),
    ({"points": np.tile(PTS, (40, 1))}, ValueError, "at most 64"),
    ({"start_jitter": (0.1, -0.1, 0.0)}, ValueError, "start_jitter"),
    ({"start_jitter": None}, TypeError, "start_jitter"),
    ({"name": 5}, TypeError, "name"),
])
def test_scene_fields(kwargs, exc, match):
    base = {"name": "s", "points": PTS, "start_pose": START}
    with pytest.raises(exc, match=match):
        Scene(**{**base, **kwargs})


def test_scene_is_copied_and_usable():
    pts = PTS.copy()
    s = make_scene(Scene("s", pts.tolist(), START.tolist(), start_jitter=[0.1, 0.1, 0.05]))
    assert s.points.dtype == np.float64 and s.start_jitter == (0.1, 0.1, 0.05)
    ParkingEnv(scene=s).reset(seed=0)


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"fu": 1e-300}, ValueError, "fu"), ({"fv": 0.5}, ValueError, "fv"), ({"fu": "700"}, TypeError, "fu"),
    ({"width": 680.5}, TypeError, "width"), ({"height": "420"}, TypeError, "height"), ({"u0": 1e4}, ValueError, "u0"),
    ({"margin_px": (1.0,)}, ValueError, "margin_px"), ({"margin_px": 3}, ValueError, "margin_px"),
    ({"margin_px": (400.0, 0.0)}, ValueError, "margin_px"),
])
def test_camera_fields(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        dataclasses.replace(PAPER_CAMERA, **kwargs)


def test_robot_limits():
    with pytest.raises(TypeError, match="v_max"):
        RobotLimits(v_max="1")
    with pytest.raises(TypeError, match="w_max"):
        RobotLimits(w_max=True)
    with pytest.raises(ValueError, match="v_max"):
        RobotLimits(v_max=np.inf)  # inf is only "no limit" for accelerations
    with pytest.raises(ValueError, match="a_w_max"):
        RobotLimits(a_w_max=1e300)
    assert RobotLimits(a_v_max=np.inf).a_v_max == np.inf
    with pytest.raises(TypeError, match="v_max"):
        gym.make("vservo/Parking-v1", v_max=[1.0])


def test_from_kwargs_limits_on_top_of_passed_limits():
    cfg = ParkingConfig.from_kwargs(limits=RobotLimits(w_max=0.5), v_max=0.7)
    assert (cfg.limits.v_max, cfg.limits.w_max) == (0.7, 0.5)


def test_step_before_reset_raises():
    """Before the first reset the state is all zeros: a step used to report is_success=True
    with failure='collision'."""
    with pytest.raises(ResetNeeded, match="reset"):
        ParkingEnv().step(np.zeros(2, np.float32))
    with pytest.raises(ResetNeeded, match="reset"):
        ParkingVectorEnv(num_envs=2).step(np.zeros((2, 2), np.float32))


@pytest.mark.parametrize("seed, exc", [(1.5, TypeError), ("3", TypeError), (-1, ValueError), (True, TypeError),
                                       (np.float64(2.0), TypeError)])
def test_bad_seeds_name_seed(seed, exc):
    with pytest.raises(exc, match="seed"):
        ParkingEnv().reset(seed=seed)
    with pytest.raises(exc, match="seed"):
        ParkingVectorEnv(num_envs=2).reset(seed=seed)


def test_vector_seed_lists():
    envs = ParkingVectorEnv(num_envs=3)
    with pytest.raises(ValueError, match="3 seeds"):
        envs.reset(seed=[1, 2])
    with pytest.raises(TypeError, match=r"seed\[1\]"):
        envs.reset(seed=[1, 2.0, 3])
    with pytest.raises(ValueError, match=r"seed\[2\]"):
        envs.reset(seed=[1, 2, -3])
    a = envs.reset(seed=np.array([4, 5, 6]))[0]["features"]
    b = envs.reset(seed=(4, 5, 6))[0]["features"]
    c = envs.reset(seed=np.int64(4))[0]["features"]
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    envs.reset(seed=[None, 1, None])
    single = ParkingEnv()
    np.testing.assert_array_equal(single.reset(seed=np.uint32(5))[0]["features"], a[1])


@pytest.mark.parametrize("num_envs, exc", [(1.5, TypeError), ("2", TypeError), (0, ValueError), (True, TypeError),
                                           (10**6, ValueError)])
def test_bad_num_envs(num_envs, exc):
    with pytest.raises(exc, match="num_envs"):
        ParkingVectorEnv(num_envs=num_envs)


def test_bad_max_episode_steps():
    with pytest.raises(TypeError, match="max_episode_steps"):
        ParkingVectorEnv(num_envs=2, max_episode_steps=10.5)
    with pytest.raises(ValueError, match="max_episode_steps"):
        ParkingVectorEnv(num_envs=2, max_episode_steps=0)


@pytest.mark.parametrize("make", [ParkingEnv, lambda: ParkingVectorEnv(num_envs=2)], ids=["single", "vector"])
def test_reset_options(make):
    env = make()
    env.reset(seed=0, options=None)
    env.reset(seed=0, options={})
    with pytest.raises(TypeError, match="options"):
        env.reset(options=[("foo", 1)])
    with pytest.raises(ValueError, match="'foo'"):
        env.reset(options={"foo": 1})


@pytest.mark.parametrize("action", [np.array(["0.1", "0.0"]), [True, False], np.zeros(2, complex), None, {"v": 1.0}])
def test_actions_must_be_real_numbers(action):
    """``'0.1'`` used to be cast to 0.1 by the vector env and crash numba's typing in the
    single env."""
    env = ParkingEnv()
    env.reset(seed=0)
    with pytest.raises(TypeError, match="action"):
        env.step(action)
    envs = ParkingVectorEnv(num_envs=1)
    envs.reset(seed=0)
    with pytest.raises(TypeError, match="action"):
        envs.step(None if action is None else np.asarray(action)[None])


def test_integer_and_half_precision_actions_step_like_floats():
    a, b = ParkingEnv(), ParkingEnv()
    a.reset(seed=0)
    b.reset(seed=0)
    for act in ([1, 0], np.array([1, 0], np.int32), np.array([1, 0], np.float16)):
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(np.array([1.0, 0.0]))
        assert ra == rb
        np.testing.assert_array_equal(oa["features"], ob["features"])


def test_env_level_arguments():
    with pytest.raises(TypeError, match="image_tol"):
        ParkingGoalEnv(image_tol="0.01")
    with pytest.raises(ValueError, match="image_scale"):
        ParkingGoalEnv(image_scale=np.inf)
    with pytest.raises(TypeError, match="render_mode"):
        ParkingEnv(render_mode=1)
    with pytest.raises(ValueError, match="render_mode"):
        ParkingVectorEnv(num_envs=2, render_mode="human")
    with pytest.raises(TypeError, match="benchmark setting"):
        make_env(setting=["benchmark"])
    env = ParkingEnv()
    with pytest.raises(TypeError, match="config"):
        env.config = {"noise_px": 0.3}


def test_checks_helpers():
    assert checks.real(3, "x", 0, 5) == 3.0 and type(checks.real(3, "x", 0, 5)) is float
    assert checks.integer(np.uint8(3), "n", 0, 5) == 3
    with pytest.raises(ValueError, match=r"x must be in \(0, 1\] \(s\), got 0"):
        checks.real(0, "x", 0, 1, low_open=True, unit="s")
    with pytest.raises(ValueError, match="x must be finite"):
        checks.real(np.nan, "x")
    with pytest.raises(TypeError, match="got ndarray"):
        checks.real(np.zeros(10**5), "x")  # the message stays short
    assert len(str(pytest.raises(TypeError, checks.real, np.zeros(10**5), "x").value)) < 200


@pytest.mark.parametrize("spec_kw", [dict(z_range=(1.0, 2.0)), dict(start_h=(1.0, 2.0))])
def test_infeasible_random_scene_spec_is_refused_when_the_env_is_made(spec_kw):
    """Was: accepted, then "no draw in 1000 tries" at the first reset."""
    from vservo_gym.sim.scenes import RandomSceneSpec

    with pytest.raises(ValueError, match=r"^random_spec RandomSceneSpec\(.*\): about 100 % of seeds give no valid scene"):
        gym.make("vservo/Parking-v1", scene="random", random_spec=RandomSceneSpec(**spec_kw))
    with pytest.raises(ValueError, match="^random_spec RandomSceneSpec"):
        gym.make_vec("vservo/Parking-v1", num_envs=2, vectorization_mode="vector_entry_point", scene="random",
                     random_spec=RandomSceneSpec(**spec_kw))
