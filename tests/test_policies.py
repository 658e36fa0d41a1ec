"""Closed-loop tests of the reference policies on ``vservo/Parking-v1``."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from helpers import rollout

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.control import PAPER_GAINS
from vservo_gym.policies import AnalyticPolicy, OraclePolicy, PolarPBVSPolicy, select_point


def make_env(noise_px=0.3, **kw):
    kw.setdefault("terminate_on_success", False)
    return gym.make("vservo/Parking-v1", scene="paper", noise_px=noise_px, dropout=0.0, **kw)


def closed_loop(env, policy, seed=0, steps=1000):
    """The last info and the first time (s) with ``is_success`` (None if never)."""
    ro = rollout(env, policy=policy, seed=seed, steps=steps, until_done=True)
    assert all(env.action_space.contains(a) for a in ro.actions)
    success = ro.stacked("is_success")
    return ro.info, (int(np.argmax(success)) + 1) * 0.1 if success.any() else None


def test_analytic_noise_free_converges():
    env = make_env(0.0)
    info, first = closed_loop(env, AnalyticPolicy(action_space=env.action_space))
    assert info["position_error"] < 0.01 and abs(np.rad2deg(info["heading_error"])) < 0.5
    assert first is not None and first < 80


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_analytic_with_estimator_under_noise_reaches_goal(seed):
    """0.3 px: reaches the env's success region (5 cm, 2 deg).  The final error is not
    asserted: with eps = 0.01 below the noise floor of ||e|| the stop can fire late and
    r2 = e1 e^{alpha t} then amplifies noise (Remark 3); see the AnalyticPolicy docstring."""
    env = make_env(0.3)
    info, first = closed_loop(env, AnalyticPolicy(action_space=env.action_space), seed=seed)
    assert first is not None and first < 100


def test_oracle_converges_under_noise():
    env = make_env(0.3)
    info, _ = closed_loop(env, OraclePolicy.from_env(env))
    assert info["position_error"] < 0.01 and abs(np.rad2deg(info["heading_error"])) < 0.5


def test_polar_pbvs_reaches_goal_under_noise():
    env = make_env(0.3)
    _, first = closed_loop(env, PolarPBVSPolicy(action_space=env.action_space))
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


@pytest.mark.slow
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
    env = gym.make_vec("vservo/Parking-v1", num_envs=2, vectorization_mode="vector_entry_point", noise_px=0.3)
    ro = rollout(env, policy=AnalyticPolicy(action_space=env.single_action_space), seed=0, steps=30)
    assert ro.actions.shape == (30, 2, 2) and np.all(np.abs(ro.actions) <= env.single_action_space.high)


# ----------------------------------------------------------------- Remark 3 mechanisms
from vservo_gym.policies import refine_known_structure  # noqa: E402
from vservo_gym.tools.precision import run_precision_batch  # noqa: E402


def test_plain_law_matches_paper_without_noise():
    """paper_plain=True: image-based e of one point, no filters, no latch -- the paper's
    printed behaviour (Sec. VI-A): converges from (-3.8, -0.5, 0) to mm / sub-degree."""
    r = run_precision_batch(n=2, noise_px=0.0, policy_kwargs={"paper_plain": True})
    assert np.all(r["position_error"] < 0.01) and np.all(np.rad2deg(np.abs(r["heading_error"])) < 0.5)
    assert np.all(r["converged_time"] < 90)
    pol = AnalyticPolicy(paper_plain=True)
    assert not (pol.error_from_motion or pol.structure_refine or pol.latch_stop)
    assert pol.theta_gain == pol.t_gain == pol.rho_gain == 1.0
    assert pol.stop_heading is None and pol.accel_limits is None and pol.clock_cap is None


def test_motion_error_equals_image_error_noise_free():
    """Mechanism 1: rho - R(-theta) rho* = (t_y, t_x)/z_i* with t = T/X_i* (exact)."""
    from vservo_gym.vision.camera import normalize, points_in_camera, rot_z
    from vservo_gym.control import rho_from_image, servo_errors

    P = np.array([[2.0, 0.55, -0.30], [2.6, -0.25, -0.40], [3.0, 0.20, -0.22]])
    ms, Xs = normalize(points_in_camera(P, np.zeros(3)))
    rng = np.random.default_rng(0)
    for _ in range(10):
        pose = np.array([rng.uniform(-2, 0), rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4)])
        m, _ = normalize(points_in_camera(P, pose))
        T = -(rot_z(pose[2]).T @ np.array([pose[0], pose[1], 0.0]))[:2]
        for i in range(3):
            e = servo_errors(pose[2], rho_from_image(m[i]), rho_from_image(ms[i]))
            t = T / Xs[i]
            np.testing.assert_allclose(e[1:], [t[1] / ms[i, 1], t[0] / ms[i, 1]], atol=1e-12)


def test_refine_known_structure_recovers_motion():
    from vservo_gym.vision.estimation import predict_image

    rng = np.random.default_rng(1)
    B = 6
    ms = np.stack([np.c_[rng.uniform(-0.2, 0.2, 4), rng.uniform(-0.2, -0.08, 4)] for _ in range(B)])
    k = np.c_[np.ones(B), rng.uniform(0.7, 1.3, (B, 3))]
    th, t = rng.uniform(-0.3, 0.3, B), rng.uniform(-0.5, 0.5, (B, 2))
    m = predict_image(th, t, k, ms)
    th2, t2 = refine_known_structure(m, ms, np.ones((B, 4), bool), k, th + 0.02, t + 0.05, iters=6)
    np.testing.assert_allclose(th2, th, atol=1e-8)
    np.testing.assert_allclose(t2, t, atol=1e-8)
    # unknown depth ratios everywhere but the reference: inputs returned unchanged
    kn = k.copy()
    kn[:, 1:] = np.nan
    th3, _ = refine_known_structure(m, ms, np.ones((B, 4), bool), kn, th + 0.02, t)
    np.testing.assert_allclose(th3, th + 0.02)


def test_estimator_called_once_per_step_for_all_envs():
    calls = []
    from vservo_gym.vision import estimation

    def est(m, ms, vis, prev):
        calls.append(m.shape)
        return estimation.estimate_motion_batch(m, ms, vis, prev)

    env = gym.make_vec("vservo/Parking-v1", num_envs=5, vectorization_mode="vector_entry_point", noise_px=0.3)
    obs, _ = env.reset(seed=0)
    pol = AnalyticPolicy(action_space=env.single_action_space, estimator=est)
    for k in range(3):
        pol.predict(obs, episode_start=np.full(5, k == 0))
    assert calls == [(5, 3, 2)] * 3


def test_next_step_episode_start_convention():
    """NEXT_STEP autoreset: env.step returns done with the old episode's last obs and the
    *following* env.step returns the new episode's first obs; the episode start of a call is
    therefore the done flags of the step before the one that produced its obs."""
    env = gym.make_vec("vservo/Parking-v1", num_envs=2, vectorization_mode="vector_entry_point",
                       scene="paper", noise_px=0.0, max_episode_steps=5)
    obs, _ = env.reset(seed=0)
    reset_obs = obs
    pol = AnalyticPolicy(action_space=env.single_action_space)
    start, pending = np.ones(2, dtype=bool), np.zeros(2, dtype=bool)
    clocks, starts_obs = [], []
    for k in range(14):
        if start.all():
            starts_obs.append(obs)
        pol.predict(obs, episode_start=start)
        clocks.append(pol.t[0])
        obs, _, term, trunc, _ = env.step(np.full((2, 2), 0.5, np.float32))
        start, pending = pending, term | trunc
    # 6 obs per episode (reset + 5 steps, the 5th truncates): clock restarts at calls 0, 6, 12
    np.testing.assert_allclose(clocks, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6] * 2 + [0.1, 0.2], atol=1e-9)
    # every restart happened on a reset obs: the paper's start image (noise-free), not the
    # last obs of the previous episode (which was driven away from the start)
    assert len(starts_obs) == 3
    for o in starts_obs:
        np.testing.assert_allclose(o["features"], reset_obs["features"], atol=1e-6)


def test_oracle_on_vector_env():
    env = gym.make_vec("vservo/Parking-v1", num_envs=3, vectorization_mode="vector_entry_point",
                       scene="paper", noise_px=0.3, terminate_on_success=False)
    ro = rollout(env, policy=OraclePolicy.from_env(env), seed=0, steps=1000)
    assert ro.actions.shape == (1000, 3, 2)
    info = ro.info
    assert np.all(info["position_error"] < 0.01) and np.all(np.rad2deg(np.abs(info["heading_error"])) < 0.5)


@pytest.mark.slow
def test_analytic_final_precision_under_noise_batched():
    """Paper scene, 0.3 px, 16 seeds, full 100 s with terminate_on_success=False, noise-free
    desired image (the off-line reference of the paper statistics target): 100/100 on seeds
    0-99 (benchmarks/analytic_precision.py --desired-noise 0), so all 16 here."""
    import time

    t0 = time.perf_counter()
    r = run_precision_batch(n=16, seed=0, noise_px=0.3, desired_noise_px=0.0)
    assert time.perf_counter() - t0 < 60
    assert r["success"].sum() >= 15
    assert np.isfinite(r["stop_time"]).sum() >= 15  # the stop fires
    assert np.median(r["position_error"]) < 0.004


@pytest.mark.slow
def test_analytic_final_precision_noisy_desired_image():
    """With the desired image measured once with 0.3 px, the goal itself moves: the pose that
    best fits it is within 1 cm / 0.5 deg for 14 of seeds 0-15 (seeds 14, 15 are 10.9 and
    11.0 mm off), so 14/16 is the bound; 94/100 on seeds 0-99 (bound 94)."""
    r = run_precision_batch(n=16, seed=0, noise_px=0.3)
    assert r["success"].sum() >= 13
    assert np.median(r["position_error"]) < 0.01


def test_terminal_mechanisms_and_plain_switch():
    """Docking / hold / stop: off under paper_plain; the stop rule validates its windows."""
    pol = AnalyticPolicy()
    assert pol.pos_hold == 0.002 and pol.dock_lateral == 0.003 and pol.stop_heading == 0.003
    plain = AnalyticPolicy(paper_plain=True)
    assert plain.pos_hold is None and plain.dock_lateral is None and plain.freeze_band is None
    assert not plain.hold_excitation
    with pytest.raises(ValueError, match="hold_window"):
        AnalyticPolicy(hold_window=0)
    with pytest.raises(ValueError, match="release_factor"):
        AnalyticPolicy(release_factor=1.0)


def test_hold_keeps_position_and_aligns_heading():
    """Held (v = 0) the robot only turns with w = -k0 e0; stopped, both commands are zero."""
    from vservo_gym.control import Gains, gains_for_sign

    pol = AnalyticPolicy(dt=0.1)
    pol._alloc(2, 3)
    from vservo_gym.policies import Motion

    pol.phase.motion[:] = Motion.HOLDING
    pol.phase.motion[1] = Motion.STOPPED
    e = np.array([[0.01, 0.0, 0.0], [0.01, 0.0, 0.0]])
    pol.filter.t_f = np.zeros((2, 2))
    G = Gains.stack([gains_for_sign(-1)] * 2)
    u = pol._held_command(e, np.ones(2, bool), -e[:, 0], np.full(2, 80.0), G)
    np.testing.assert_allclose(u[0], [0.0, -0.13 * 0.01])
    np.testing.assert_allclose(u[1], [0.0, 0.0])


def test_docking_switches_amplification_off_and_restart_resets_clock():
    """Docked: v = k1 e2 + k2 e1 (no e^{alpha t}); a lateral error far beyond the band for
    release_window frames restarts the law with its clock at 0."""
    from vservo_gym.control import Gains, gains_for_sign, servo_command

    pol = AnalyticPolicy(dt=0.1)
    pol._alloc(1, 3)
    G = Gains.stack([gains_for_sign(-1)])
    pol.filter.scale_num[:], pol.filter.scale_den[:] = 0.5, 1.0  # 1/X_i* = 0.5 -> X_i* = 2 m
    pol.filter.t_f = np.array([[0.1, 0.0005]])                      # T = (0.2, 0.001) m: lateral 1 mm
    e = np.array([[0.001, 0.003, 0.6]])
    pol.t[:] = 80.0
    for _ in range(3):
        u = pol._held_command(e, np.ones(1, bool), -e[:, 0], np.full(1, 80.0), G)
    assert pol.docked[0]
    np.testing.assert_allclose(u, servo_command(e, 80.0, G, 0.0, t_amp=0.0), atol=1e-12)
    pol.filter.t_f = np.array([[0.1, 0.02]])                        # lateral 4 cm > 10 x 3 mm
    for _ in range(pol.release_window):
        pol._held_command(e, np.ones(1, bool), -e[:, 0], np.full(1, 80.0), G)
    assert pol.restarts[0] == 1 and not pol.docked[0] and pol.phase.t_ctrl0[0] == 80.0


def test_refine_known_structure_survives_singular_rows():
    from vservo_gym.policies.base import _solve_batched, refine_known_structure

    H = np.stack([np.eye(3) * 2.0, np.zeros((3, 3)), np.full((3, 3), np.nan)])
    x = _solve_batched(H, np.ones((3, 3)))
    np.testing.assert_allclose(x[0], 0.5)
    assert np.isfinite(x).all()
    # a batch where one env has its depth ratios all zero (singular normal equations)
    ms = np.array([[[0.1, -0.15], [-0.1, -0.2], [0.05, -0.08]]] * 2)
    k = np.array([[1.0, 0.8, 0.7], [0.0, 0.0, 0.0]])
    from vservo_gym.vision.estimation import predict_image
    m = predict_image(np.array([0.2, 0.2]), np.array([[0.3, -0.1], [0.3, -0.1]]), k, ms)
    th, t = refine_known_structure(m, ms, np.ones((2, 3), bool), k, np.array([0.15, 0.15]), np.array([[0.2, 0.0]] * 2))
    assert np.isfinite(th).all() and np.isfinite(t).all()
    assert abs(th[0] - 0.2) < 1e-6
