"""Property-based tests of the env's inputs (issue 10), with hypothesis.

1. any value of any type for a config field: a valid, canonical config or a TypeError /
   ValueError naming the field -- never another exception;
2. valid configs and any finite actions: finite observations in the observation space,
   finite rewards and errors;
3. the vector env of B envs equals B single envs seeded s + i;
4. any action, seed or options: accepted exactly when valid, else TypeError / ValueError.

The ranges below are the documented ones (ParkingConfig's docstring), written out again
so that a change of the code's table shows up here.
"""
import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from helpers import VALID_ENV_KWARGS, autoresetting, rollout

import vservo_gym  # noqa: F401
from vservo_gym.envs.parking import ParkingEnv
from vservo_gym.envs.vector import ParkingVectorEnv
from vservo_gym.sim import ParkingConfig
from vservo_gym.sim.kinematics import RobotLimits
from vservo_gym.sim.scenes import SCENE_NAMES, RandomSceneSpec, Scene
from vservo_gym.vision.camera import CameraIntrinsics

FAST = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])

FIELDS = [f.name for f in dataclasses.fields(ParkingConfig)]
PI = math.pi
# documented ranges: name -> (low, high, low open)
REAL = {"noise_px": (0, 100, False), "dropout": (0, 1, False), "dt": (0, 1, True), "camera_offset": (-1, 1, False),
        "min_depth": (0, 10, True), "position_tol": (0, 10, True), "heading_tol": (0, PI, True),
        "min_distance": (0, 10, False), **{w: (0, 1e6, False) for w in (
            "heading_weight", "effort_weight", "visibility_weight", "success_bonus", "failure_penalty")}}
INT = {"n_features": (2, 64), "latency_steps": (0, 1), "lost_steps": (1, 10**6)}

# a mix of types: numbers (huge, nan, inf, numpy scalars), bools, strings, None, containers, arrays
ANY = st.one_of(
    st.integers(-5, 70), st.integers(), st.floats(), st.floats(-2, 12), st.booleans(), st.text(max_size=4), st.none(),
    st.lists(st.floats(-3, 3), max_size=3), st.tuples(st.floats(-3, 3), st.floats(-3, 3)),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=1),
    arrays(np.float64, st.integers(0, 3)), st.builds(np.float32, st.floats(-2, 2, width=32)), st.builds(np.int64, st.integers(-3, 70)),
    st.builds(np.bool_, st.booleans()), st.sampled_from(["paper", "random", "floor", "dense", "sparse", "1.0"]),
    st.sampled_from([RobotLimits(), RandomSceneSpec(), CameraIntrinsics(700.0, 700.0, 340.0, 210.0, 680, 420)]),
)


def assert_valid(cfg: ParkingConfig) -> None:
    """Every field of a constructed config is of its canonical type and in its documented range."""
    for name, (low, high, low_open) in REAL.items():
        x = getattr(cfg, name)
        assert type(x) is float and math.isfinite(x), (name, x)
        assert (x > low if low_open else x >= low) and x <= high, (name, x)
    assert cfg.desired_noise_px is None or (type(cfg.desired_noise_px) is float and 0 <= cfg.desired_noise_px <= 100)
    for name, (low, high) in INT.items():
        x = getattr(cfg, name)
        assert type(x) is int and low <= x <= high, (name, x)
    assert type(cfg.min_visible) is int and 0 <= cfg.min_visible <= cfg.num_features
    assert type(cfg.terminate_on_success) is bool
    assert cfg.reward_mode in ("dense", "sparse")
    assert (isinstance(cfg.scene, str) and cfg.scene in SCENE_NAMES) or isinstance(cfg.scene, Scene)
    assert cfg.camera is None or isinstance(cfg.camera, CameraIntrinsics)
    assert isinstance(cfg.limits, RobotLimits) and isinstance(cfg.random_spec, RandomSceneSpec)
    lim = cfg.limits
    assert 0 < lim.v_max <= 10 and 0 < lim.w_max <= 20 and 0 < lim.a_v_max and 0 < lim.a_w_max


def build(kwargs: dict):
    """The config, or the TypeError / ValueError raised (any other exception propagates)."""
    try:
        return ParkingConfig(**kwargs)
    except (TypeError, ValueError) as e:
        return e


@FAST
@given(name=st.sampled_from(FIELDS), value=ANY)
def test_any_value_of_one_field_is_valid_or_named(name, value):
    out = build({name: value})
    if isinstance(out, Exception):
        assert name in str(out), (name, value, out)
    else:
        assert_valid(out)


@FAST
@given(kwargs=st.dictionaries(st.sampled_from(FIELDS), ANY, min_size=2, max_size=4))
def test_any_values_of_several_fields_are_valid_or_named(kwargs):
    out = build(kwargs)
    if isinstance(out, Exception):
        assert any(name in str(out) for name in kwargs), (kwargs, out)
    else:
        assert_valid(out)


@FAST
@given(name=st.sampled_from(["v_max", "w_max", "a_v_max", "a_w_max"]), value=ANY)
def test_any_limit_via_the_env_kwargs_is_valid_or_named(name, value):
    try:
        cfg = ParkingConfig.from_kwargs(**{name: value})
    except (TypeError, ValueError) as e:
        assert name in str(e)
    else:
        assert_valid(cfg)


# ---------------------------------------------------------------- valid configs: finite outputs
VALID = VALID_ENV_KWARGS  # valid env keywords on the documented ranges (tests/helpers.py)
ACTIONS = arrays(np.float64, (12, 2), elements=st.floats(-1e12, 1e12))


def assert_finite_step(env, obs, reward, info) -> None:
    assert env.observation_space.contains(obs)
    assert math.isfinite(reward)
    for k in ("position_error", "heading_error", "time", "effort"):
        assert math.isfinite(info[k]), (k, info[k])
    assert np.isfinite(info["pose"]).all() and np.isfinite(info["command"]).all()
    assert abs(info["command"][0]) <= env.config.limits.v_max and abs(info["command"][1]) <= env.config.limits.w_max


@SLOW
@given(kwargs=VALID, seed=st.integers(0, 2**32), actions=ACTIONS)
def test_valid_configs_give_finite_steps_in_the_space(kwargs, seed, actions):
    env = ParkingEnv(**kwargs)
    ro = rollout(env, actions=actions, seed=seed, restart=True)  # out-of-bounds actions are clipped
    assert env.observation_space.contains({k: v[0] for k, v in ro.obs.items()})
    for t, (reward, info) in enumerate(zip(ro.rewards, ro.infos)):
        assert_finite_step(env, {k: v[t + 1] for k, v in ro.obs.items()}, reward, info)


@settings(max_examples=10, deadline=None)
@given(kwargs=VALID, seed=st.integers(0, 2**31), B=st.integers(1, 3), actions=arrays(np.float32, (25, 3, 2), elements=st.floats(-2, 2, width=32)))
def test_vector_env_equals_single_envs_seeded_s_plus_i(kwargs, seed, B, actions):
    kwargs = {**kwargs, "lost_steps": 3}  # short episodes: the comparison goes through autoresets
    vec = rollout(ParkingVectorEnv(num_envs=B, max_episode_steps=10, **kwargs), actions=actions[:, :B], seed=seed)
    for i in range(B):  # the single env, autoreset (next step) by Gymnasium's SyncVectorEnv
        single = rollout(autoresetting(gym.make("vservo/Parking-v1", max_episode_steps=10, **kwargs)), actions=actions[:, i:i + 1],
                         seed=seed + i)
        for k in single.obs:
            np.testing.assert_array_equal(vec.obs[k][:, i], single.obs[k][:, 0], err_msg=f"{k} env {i}")
        for got, want in ((vec.rewards, single.rewards), (vec.terminated, single.terminated), (vec.truncated, single.truncated)):
            np.testing.assert_array_equal(got[:, i], want[:, 0], err_msg=f"env {i}")


# ---------------------------------------------------------------- step / reset input fuzz
DTYPES = st.sampled_from([np.float64, np.float32, np.float16, np.int32, np.int64, np.uint8, np.bool_, np.complex128, "U3", object])


@st.composite
def any_action(draw):
    shape = draw(st.sampled_from([(2,), (2,), (2,), (), (1,), (3,), (2, 1), (1, 2), (0,), (2, 2)]))
    dtype = draw(DTYPES)
    if dtype == "U3":
        return np.array(draw(arrays("U3", shape)), dtype="U3")
    if dtype is object:
        return draw(st.sampled_from([None, "ab", {"v": 1}, [0.1, None], [[0.1], [0.2, 0.3]], (0.1, "x"), [0.1, 0.2]]))
    kind = np.dtype(dtype).kind
    width = {np.float16: 16, np.float32: 32}.get(dtype, 64)
    elements = st.floats(width=width) if kind in "fc" else None
    return draw(arrays(dtype, shape, elements=elements))


def _valid_action(a, shape) -> bool:
    try:
        arr = np.asarray(a)
    except ValueError:
        return False
    return arr.dtype.kind in "iuf" and arr.shape == shape and bool(np.isfinite(arr.astype(np.float64)).all())


@pytest.fixture(scope="module")
def envs():
    single, vector = ParkingEnv(scene="random"), ParkingVectorEnv(num_envs=2, scene="random")
    single.reset(seed=0)
    vector.reset(seed=0)
    return single, vector


@FAST
@given(action=any_action())
def test_any_action_steps_or_raises_type_or_value_error(envs, action):
    single, vector = envs
    for env, act, shape in ((single, action, (2,)), (vector, np.stack([np.asarray(action)] * 2) if _valid_action(action, (2,)) else action,
                                                     (2, 2))):
        try:
            out = env.step(act)
        except (TypeError, ValueError) as e:
            assert not _valid_action(act, shape), (act, e)
            assert "action" in str(e)
        else:
            assert _valid_action(act, shape), act
            if np.any(out[2]) or np.any(out[3]):
                env.reset()


SEEDS = st.one_of(st.none(), st.integers(-5, 2**70), st.floats(), st.booleans(), st.text(max_size=3), st.builds(np.int64, st.integers(0, 10)),
                  st.builds(np.float64, st.floats(0, 10)), st.lists(st.one_of(st.integers(-1, 9), st.none(), st.floats(0, 3)), max_size=3))


def _valid_seed(s, n: int | None) -> bool:
    """None or an int >= 0; for the vector env (``n`` envs) also a list of ``n`` of them."""
    if isinstance(s, list):
        return n is not None and len(s) == n and all(_valid_seed(x, None) for x in s)
    return s is None or (isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 0)


@FAST
@given(seed=SEEDS, options=st.one_of(st.none(), st.just({}), st.dictionaries(st.text(max_size=3), st.integers(), min_size=1, max_size=2),
                                     st.lists(st.integers(), max_size=2), st.text(max_size=2)))
def test_any_seed_and_options_reset_or_raise_naming_them(envs, seed, options):
    for env, n in ((envs[0], None), (envs[1], 2)):
        ok = _valid_seed(seed, n) and options in (None, {})
        try:
            env.reset(seed=seed, options=options)
        except (TypeError, ValueError) as e:
            assert not ok, (seed, options, e)
            assert "seed" in str(e) or "options" in str(e)
        else:
            assert ok, (seed, options)
