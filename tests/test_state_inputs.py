"""The planner's state estimate as agent inputs (``ObsSpec.state``, :class:`StateTracker`), the
dead band's inverse (``ObsSpec.to_action``), the applied-command hook of the reference policies
(``executed``) and the fine-tuning start of an agent whose inputs gain the state entries."""
import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import vservo_gym
from vservo_gym.envs.benchmark import BENCHMARK
from vservo_gym.policies import VisibilityPlanner
from vservo_gym.rl.obs import AgentInputs, ObsSpec
from vservo_gym.rl.state import STATE_DIM, StateTracker
from vservo_gym.tools.evaluation import make_policy

KW = BENCHMARK.kwargs(dropout=0.2)


def _envs(n=6):
    return gym.make_vec(vservo_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **KW)


def test_tracker_is_the_planners_own_estimate_while_the_planner_drives():
    envs = _envs()
    planner = VisibilityPlanner.from_env(envs.unwrapped)
    spec = ObsSpec.from_env_kwargs(KW)
    tracker = StateTracker(6, spec.dt, spec.limits)
    obs, _ = envs.reset(seed=[11 + i for i in range(6)])
    start = np.ones(6, bool)
    for _ in range(60):
        action, _ = planner.predict(obs, episode_start=start)
        if start.any():
            tracker.reset(start)
        value = tracker.update(obs)
        pose = np.nan_to_num(planner.last_pose)
        np.testing.assert_array_equal(value[:, 0], np.clip(pose[:, 0], -5, 5))
        np.testing.assert_array_equal(value[:, 1], np.clip(pose[:, 1], -5, 5))
        np.testing.assert_array_equal(value[:, 2], np.sin(pose[:, 2]))
        np.testing.assert_array_equal(value[:, 5], 30.0 * planner.last_band)
        tracker.executed(planner.u_prev)
        obs, _, term, trunc, _ = envs.step(action)
        start = term | trunc
    assert np.abs(value[:, 0]).max() > 0.05  # the robots moved: the entries are not the start's zeros
    envs.close()


def test_estimate_then_plan_is_predict():
    """``predict`` is ``estimate`` followed by the plan: two planners, one driving by predict and
    one by estimate + _plan + _limit, command the same."""
    envs = _envs(4)
    a, b = VisibilityPlanner.from_env(envs.unwrapped), VisibilityPlanner.from_env(envs.unwrapped)
    obs, _ = envs.reset(seed=[3, 4, 5, 6])
    for k in range(40):
        ua, _ = a.predict(obs, episode_start=k == 0)
        pose, points, ok, band, _ = b.estimate(obs, episode_start=k == 0)
        ub = b._limit(b._plan(pose, points, b.u_prev, ok, band), b.u_prev)
        b.u_prev = ub
        np.testing.assert_array_equal(ua, ub.astype(np.float32))
        obs, *_ = envs.step(ua)
    envs.close()


@pytest.mark.parametrize("teacher", ["planner", "analytic", "planner_oracle"])
def test_executed_sets_the_odometry_a_reference_policy_starts_from(teacher):
    envs = _envs(3)
    pol = make_policy(teacher, envs.unwrapped)
    obs, _ = envs.reset(seed=[1, 2, 3])
    pol.predict(obs, episode_start=True)
    applied = np.array([[0.05, -0.1], [0.0, 0.0], [-0.05, 0.17]])
    pol.executed(applied)
    np.testing.assert_array_equal(pol.u_prev, applied)
    with pytest.raises(ValueError, match="executed: expected 3 finite"):
        pol.executed(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="executed: expected 3 finite"):
        pol.executed(np.full((3, 2), np.nan))
    with pytest.raises(ValueError, match="executed: expected 3 finite"):
        pol.executed(np.zeros((2, 3)))
    obs, *_ = envs.step(applied.astype(np.float32))
    u, _ = pol.predict(obs)
    # the next command is within one step of the acceleration limits of what was applied, not of its own
    step = np.array([0.5, np.deg2rad(100.0)]) * 0.1
    assert np.all(np.abs(u - applied) <= step + 1e-6)
    envs.close()


def test_spec_with_state_entries():
    spec = dataclasses.replace(ObsSpec.from_env_kwargs(KW, log_diff=0.01, motion=True), state=True)
    base = dataclasses.replace(spec, state=False)
    assert spec.dim == base.dim + STATE_DIM
    sign = spec.mirror_sign()
    np.testing.assert_array_equal(sign[: base.dim], base.mirror_sign())
    np.testing.assert_array_equal(sign[base.dim:], [1, -1, -1, 1, 1, 1, 1, -1])  # y, sin h, direction y flip
    envs = _envs(2)
    obs, _ = envs.reset(seed=[0, 1])
    with pytest.raises(ValueError, match="state=True.*StateTracker"):
        spec.flatten(obs, motion=np.zeros((2, 4)))
    inputs = AgentInputs(spec, 2)
    flat = inputs(obs, episode_start=True)
    assert flat.shape == (2, spec.dim)
    np.testing.assert_array_equal(flat[:, : base.dim], AgentInputs(base, 2)(obs, episode_start=True))
    envs.close()
    with pytest.raises(TypeError, match="state"):
        ObsSpec(n_features=4, state="yes")
    assert ObsSpec.from_config({"env_kwargs": {"n_features": 4}, "state_obs": True}).state
    with pytest.raises(TypeError, match="state_obs"):
        ObsSpec.from_config({"env_kwargs": {"n_features": 4}, "state_obs": 1.5})


def test_state_inputs_follow_the_commands_applied():
    """The tracker's odometry is the command the robot applied (through the limits), so the
    estimate of the pose moves with the robot; with no command it stays at the prior's scale."""
    spec = dataclasses.replace(ObsSpec.from_env_kwargs(KW), state=True)
    envs = _envs(2)
    obs, _ = envs.reset(seed=[5, 6])
    inputs = AgentInputs(spec, 2)
    start = np.ones(2, bool)
    for _ in range(25):  # 0.5 m, straight on
        flat = inputs(obs, episode_start=start)
        cmd = np.array([[0.2, 0.0], [-0.2, 0.0]], np.float32)
        inputs.act(cmd)
        obs, _, term, trunc, _ = envs.step(cmd)
        start = term | trunc
    assert not start.any()
    flat = inputs(obs)
    true = envs.unwrapped.sim.pose[:, :2]
    est = flat[:, -STATE_DIM:-STATE_DIM + 2]
    assert np.all(np.abs(est - true) < 0.25), (est, true)  # metric: the scale came from the odometry
    envs.close()


@pytest.mark.parametrize("deadband", [0.0, 0.05, 0.1])
def test_to_action_inverts_to_command(deadband):
    spec = dataclasses.replace(ObsSpec.from_env_kwargs(KW), deadband=deadband)
    a = np.random.default_rng(1).uniform(-1, 1, (500, 2)).astype(np.float32)
    cmd = spec.to_command(a)
    np.testing.assert_allclose(spec.to_command(spec.to_action(cmd)), cmd, atol=1e-6)
    assert np.all(spec.to_action(np.zeros((1, 2))) == 0)
    if deadband:  # a small non-zero command lies just outside the band
        assert np.all(np.abs(spec.to_action(np.array([[1e-3, -1e-3]]))) > deadband)


def test_with_inputs_keeps_the_policy_until_the_new_entries_are_used():
    torch = pytest.importorskip("torch")
    from baselines.train import _with_inputs

    torch.manual_seed(0)
    old = torch.nn.Sequential(torch.nn.Linear(5, 8), torch.nn.Tanh(), torch.nn.Linear(8, 2))
    new = torch.nn.Sequential(torch.nn.Linear(7, 8), torch.nn.Tanh(), torch.nn.Linear(8, 2))
    new.load_state_dict(_with_inputs(old.state_dict(), new.state_dict(), 5, 7))
    x = torch.randn(10, 5)
    extra = torch.randn(10, 2)
    torch.testing.assert_close(new(torch.cat([x, extra], 1)), old(x))
    assert new[0].weight[:, 5:].abs().sum() == 0 and new[0].weight.requires_grad
    wider = torch.nn.Sequential(torch.nn.Linear(7, 9), torch.nn.Tanh(), torch.nn.Linear(9, 2))  # not only more inputs
    with pytest.raises(RuntimeError, match="size mismatch"):
        wider.load_state_dict(_with_inputs(old.state_dict(), wider.state_dict(), 5, 7))


def test_reset_of_one_env_leaves_the_others_estimate():
    spec = ObsSpec.from_env_kwargs(KW)
    envs = _envs(3)
    tracker = StateTracker(3, spec.dt, spec.limits)
    obs, _ = envs.reset(seed=[21, 22, 23])
    for _ in range(15):
        before = tracker.update(obs).copy()
        cmd = np.tile([[0.2, 0.1]], (3, 1))
        tracker.executed(cmd)
        obs, *_ = envs.step(cmd.astype(np.float32))
    filt = tracker.planner.filter
    scale_before = filt.scale_num.copy()
    tracker.reset(np.array([True, False, False]))
    np.testing.assert_array_equal(tracker.value[1:], before[1:])
    np.testing.assert_array_equal(tracker.value[0], [0, 0, 0, 1, np.log(0.01), 0, 0, 0])
    after = tracker.update(obs)
    assert filt.scale_num[0] == 0.0 and np.all(filt.scale_num[1:] >= scale_before[1:])  # env 0's odometry forgotten only
    assert np.all(np.abs(after[1:, :2] - before[1:, :2]) < 0.1)  # the others continue from their estimate
    envs.close()
