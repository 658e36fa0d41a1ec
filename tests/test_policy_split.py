"""AnalyticPolicy split into its parts (issue 18, item 6): the motion filter, the paper's law and the
terminal-phase state machine, each alone; the composed policies bit-identical to 0.6.1; one polar law."""
import hashlib
import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.control import TimeVaryingLaw, gains_for_sign, polar_law, rho_from_image, rho_from_motion, servo_errors
from vservo_gym.policies import (AnalyticOptions, AnalyticPolicy, Approach, Motion, MotionFilter, OraclePolicy,
                                 PlannerOracle, PolarPBVSPolicy, TerminalPhase, VisibilityPlanner, polar_command)

A, F, D = Approach.AMPLIFIED, Approach.FROZEN, Approach.DOCKED
MOV, HOLD, STOP = Motion.MOVING, Motion.HOLDING, Motion.STOPPED
GOOD = np.ones(1, bool)


def _phase(**fields):
    ph = TerminalPhase(0.01, AnalyticOptions(**fields))
    ph.alloc(1)
    ph.start(np.array([0]))
    return ph


# --------------------------------------------------------------------------- the terminal phase alone
def test_hold_then_stop_then_release():
    """MOVING -> HOLDING after hold_window frames inside pos_hold, -> STOPPED after stop_window
    frames with the heading aligned, -> MOVING after release_window frames beyond release_factor * pos_hold."""
    ph = _phase()  # pos_hold 2 mm, hold_window 3, stop_heading 0.003, stop_window 5, release 3 x, 10 frames
    e = np.array([[0.001, 0.0, 0.0]])
    seen = []
    for _ in range(7):
        ph.advance_motion(e, GOOD, np.array([[0.001, 0.001, 0.0]]))
        seen.append(Motion(ph.motion[0]))
    assert seen == [MOV, MOV, HOLD, HOLD, HOLD, HOLD, STOP]
    for k in range(10):
        ph.advance_motion(e, GOOD, np.array([[0.007, 0.001, 0.0]]))  # 7 mm > 3 x 2 mm
        assert ph.motion[0] == (STOP if k < 9 else MOV)
    assert ph.n_release[0] == 0


def test_hold_needs_consecutive_frames_and_a_known_estimate():
    ph = _phase()
    e = np.array([[0.001, 0.0, 0.0]])
    for rem, good in [(0.001, True), (0.001, True), (0.01, True), (0.001, True), (0.001, False), (0.001, True)]:
        ph.advance_motion(e, np.array([good]), np.array([[rem, 0.001, 0.0]]))
    assert ph.motion[0] == MOV and ph.n_hold[0] == 1


def test_stop_on_the_error_norm_without_pos_hold():
    ph = _phase(pos_hold=None)
    ph.advance_motion(np.array([[0.005, 0.005, 0.005]]), GOOD, np.full((1, 3), np.nan))  # |e0| > stop_heading
    assert ph.motion[0] == MOV
    ph.advance_motion(np.array([[0.001, 0.005, 0.005]]), GOOD, np.full((1, 3), np.nan))
    assert ph.motion[0] == STOP


def test_freeze_then_dock_then_restart():
    """AMPLIFIED -> FROZEN on entering ||e|| < freeze_band * eps; -> DOCKED after dock_window frames
    with the lateral offset in the band (t_amp = 0); a lateral offset beyond dock_restart x the band
    for release_window frames restarts the law (clock 0, AMPLIFIED, MOVING)."""
    ph = _phase()
    t = np.array([50.0])
    clock, t_amp = ph.advance_approach(np.array([[0.1, 0.1, 0.1]]), GOOD, np.full((1, 3), 1.0), np.array([40.0]), t)
    assert ph.approach[0] == A and t_amp.tolist() == [40.0]
    e = np.array([[0.001, 0.002, 0.02]])  # ||e|| < 3 x 0.01
    clock, t_amp = ph.advance_approach(e, GOOD, np.array([[0.5, 0.01, 0.01]]), np.array([41.0]), t)
    assert ph.approach[0] == F and t_amp.tolist() == [41.0]
    _, t_amp = ph.advance_approach(e, GOOD, np.array([[0.5, 0.01, 0.01]]), np.array([45.0]), t)
    assert t_amp.tolist() == [41.0]  # frozen
    in_band = np.array([[0.2, 0.001, 0.001]])  # lateral 1 mm + |e0| |p| = 0.2 mm < 3 mm
    states = []
    for _ in range(3):
        _, t_amp = ph.advance_approach(e, GOOD, in_band, np.array([46.0]), t)
        states.append(Approach(ph.approach[0]))
    assert states == [F, F, D] and t_amp.tolist() == [0.0]
    ph.motion[0] = HOLD
    for k in range(10):
        clock, t_amp = ph.advance_approach(e, GOOD, np.array([[0.2, 0.001, 0.04]]), np.array([47.0]), t)  # 4 cm > 3 cm
        assert ph.approach[0] == (D if k < 9 else A)
    assert clock.tolist() == [0.0] and t_amp.tolist() == [0.0]
    assert ph.motion[0] == MOV and ph.restarts[0] == 1 and ph.t_ctrl0[0] == 50.0 and np.isnan(ph.t_freeze[0])


def test_gate_holds_stops_and_stands_still_without_an_estimate():
    ph = TerminalPhase(0.01, AnalyticOptions())
    ph.alloc(4)
    ph.motion[:] = [MOV, HOLD, STOP, MOV]
    u = ph.gate(np.full((4, 2), 0.3), np.full(4, -0.01), np.array([True, True, True, False]))
    assert u.tolist() == [[0.3, 0.3], [0.0, -0.01], [0.0, 0.0], [0.0, 0.0]]


# --------------------------------------------------------------------------- the law alone
def test_law_is_eqs_49_52_57_with_the_gains_of_each_envs_sign():
    law = TimeVaryingLaw()
    law.alloc(2)
    law.start(0, -1.0)
    law.start(1, 1.0)
    G = law.stacked()
    assert G.k1.tolist() == [gains_for_sign(-1).k1, gains_for_sign(1).k1]
    e = np.array([[0.2, -0.1, 0.3], [-0.05, 0.02, -0.4]])
    t, t_amp = np.array([3.0, 7.0]), np.array([3.0, 0.0])
    u = law.command(e, t, G, 0.0, t_amp=t_amp)
    for b, g in enumerate((gains_for_sign(-1), gains_for_sign(1))):
        w = -g.k0 * e[b, 0] + g.lam * math.exp(-g.alpha * t[b])                     # (49)
        v = g.k1 * e[b, 2] + g.k2 * e[b, 1] * math.exp(g.alpha * t_amp[b])           # (52), (57)
        assert u[b].tolist() == pytest.approx([v, w], rel=1e-14)
    assert law.turn_only(e, G).tolist() == pytest.approx((-G.k0 * e[:, 0]).tolist())
    assert law.command(np.full((2, 3), 0.001), t, G, 0.01).tolist() == [[0.0, 0.0], [0.0, 0.0]]  # Remark 3


def test_errors_from_motion_are_eqs_42_43_on_the_predicted_rho():
    """(e1, e2) = (t_y, t_x)/z_i* is rho - R(e0) rho* with rho of Eqs. (11)-(14) and e0 = -theta."""
    rng = np.random.default_rng(0)
    theta, t = rng.uniform(-0.5, 0.5, 5), rng.uniform(-0.3, 0.3, (5, 2))
    yz_star = np.column_stack([rng.uniform(-0.3, 0.3, 5), rng.uniform(-0.4, -0.1, 5)])
    e = TimeVaryingLaw.errors_from_motion(theta, t, yz_star[:, 1])
    ref = servo_errors(-theta, rho_from_motion(theta, t, yz_star), rho_from_image(yz_star))
    np.testing.assert_allclose(e, ref, atol=1e-12)


def test_inconsistent_fixed_gains_are_refused_at_episode_start():
    law = TimeVaryingLaw(gains=gains_for_sign(-1))
    law.alloc(1)
    with pytest.raises(ValueError, match="trace condition"):
        law.start(0, 1.0)


# --------------------------------------------------------------------------- the motion filter alone
def _stub(theta, t_scaled):
    """An estimator that returns the given rotation and translation (all points, ratio 1)."""
    def estimate(m, m_star, visible, prev_theta):
        B, N = m.shape[:2]
        th = np.full(B, theta[0])
        theta.pop(0)
        return SimpleNamespace(theta=th, t_scaled=np.tile(t_scaled.pop(0), (B, 1)), ref_index=np.zeros(B),
                               depth_ratios=np.ones((B, N)), status=np.array(["ok"] * B))
    return estimate


def test_motion_filter_predicts_theta_from_the_command_and_learns_the_scale():
    dt, s_true, v = 0.1, 0.5, 0.4
    thetas = [0.1, np.nan, 0.1]
    ts = [np.array([1.0 - s_true * v * dt * k, 0.0]) for k in range(6)]
    filt = MotionFilter(dt, _stub(thetas + [0.1] * 3, ts), structure_refine=False, theta_gain=0.5, t_gain=1.0)
    filt.alloc(1, 3)
    filt.start(np.array([0]))
    f = np.full((1, 3, 2), 0.1)
    u = np.array([[v, 0.2]])
    theta, _ = filt.observe(f, f, np.ones((1, 3), bool), np.zeros(1, int), np.zeros((1, 2)))
    assert theta.tolist() == [0.1]                                # the first measurement
    theta, t_i = filt.observe(f, f, np.ones((1, 3), bool), np.zeros(1, int), u)
    assert theta.tolist() == pytest.approx([0.1 - 0.2 * dt])     # no measurement: theta' = -w predicted
    assert np.isnan(t_i).all()
    for _ in range(4):
        _, t_i = filt.observe(f, f, np.ones((1, 3), bool), np.zeros(1, int), u)
        filt.filter_t(t_i, u)
    assert (filt.scale_num / filt.scale_den).tolist() == pytest.approx([s_true])  # 1/X_i* from the commanded v


# --------------------------------------------------------------------------- composed: bit-identical to 0.6.1
def _actions(make, kwargs, steps, B=2, seed=5):
    envs = gym.make_vec("vservo/Parking-v1", num_envs=B, vectorization_mode="vector_entry_point", **kwargs).unwrapped
    pol = make(envs)
    obs, _ = envs.reset(seed=[seed + k for k in range(B)])
    out = []
    for _ in range(steps):
        a, _ = pol.predict(obs)
        out.append(a)
        obs, *_ = envs.step(a)
    envs.close()
    return hashlib.sha256(np.ascontiguousarray(out, np.float32).tobytes()).hexdigest()[:16]


RANDOM = {"scene": "random", "noise_px": 0.3}
#: sha256 of the float32 actions of 0.6.1 (commit 38d5546, before the split), recorded on x86-64
RECORDED = [
    ("analytic", lambda e: AnalyticPolicy.from_env(e), 80, "49fab51b28cfb059"),
    ("paper_plain", lambda e: AnalyticPolicy.from_env(e, paper_plain=True), 80, "d6ffd22ef68527d9"),
    ("image_errors", lambda e: AnalyticPolicy.from_env(e, error_from_motion=False, pos_hold=None), 80, "51ec86147a5e964d"),
    ("pbvs", lambda e: PolarPBVSPolicy.from_env(e), 80, "b9cb61edee2ef243"),
    ("planner", lambda e: VisibilityPlanner.from_env(e), 40, "635dc7f19b4d5038"),
    ("oracle", lambda e: OraclePolicy.from_env(e), 200, "66280f804f6240e0"),
    ("planner_oracle", lambda e: PlannerOracle.from_env(e), 40, "88d71e164c8516ff"),
]


@pytest.mark.parametrize("name, make, steps, digest", RECORDED, ids=[r[0] for r in RECORDED])
def test_composed_policies_act_as_before_the_split(name, make, steps, digest):
    assert _actions(make, RANDOM, steps) == digest


# --------------------------------------------------------------------------- one polar law
def _polar_061(h, T, gamma, k, h_gain, eps_pos, eps_h):
    """pbvs.polar_command of 0.6.1 (numpy), before it called the compiled polar_law."""
    from vservo_gym.vision.estimation import pose_from_motion

    h, p = pose_from_motion(-np.asarray(h, dtype=float), T)
    x, y = p[:, 0], p[:, 1]
    e = np.hypot(x, y)
    phi = np.arctan2(-y, -x)
    a = np.angle(np.exp(1j * (phi - h)))
    v = gamma * np.cos(a) * e
    w = k * a + gamma * np.cos(a) * np.sinc(a / np.pi) * (a + h_gain * phi)
    hw = np.angle(np.exp(1j * h))
    near = e < eps_pos
    return np.stack([np.where(near, 0.0, v), np.where(near, np.where(np.abs(hw) < eps_h, 0.0, -k * hw), w)], axis=1)


def test_pbvs_and_the_planner_share_one_polar_law():
    rng = np.random.default_rng(1)
    h, T = rng.uniform(-4, 4, 20000), rng.uniform(-3, 3, (20000, 2))
    T[:50] *= 1e-3  # inside eps_pos: the turn in place
    new, old = polar_command(h, T, 0.3, 0.8, 1.5, 0.02, 0.005), _polar_061(h, T, 0.3, 0.8, 1.5, 0.02, 0.005)
    assert new.astype(np.float32).tobytes() == old.astype(np.float32).tobytes()  # the actions PBVS sends
    np.testing.assert_allclose(new, old, rtol=0, atol=1e-15)  # sin(a)/a vs np.sinc: 1 ulp of w at most
    from vservo_gym.vision.estimation import pose_from_motion

    hh, p = pose_from_motion(-h[:5], T[:5])
    for b in range(5):  # the scalar law the planner's rollouts call, forward and backward
        assert polar_law(p[b, 0], p[b, 1], hh[b], False, 0.3, 0.8, 1.5, 0.02, 0.005) == tuple(new[b])
        v, w = polar_law(-p[b, 0], -p[b, 1], hh[b], True, 0.3, 0.8, 1.5, 0.02, 0.005)
        assert (v, w) == (-new[b, 0], new[b, 1])


# --------------------------------------------------------------------------- the planner's vectors by name
def test_planner_vectors_round_trip_by_name():
    from vservo_gym.policies.planner import _MEMORY0, LIMITS, MEMORY, OPT, PlannerOptions
    from vservo_gym.sim.kinematics import RobotLimits

    o = PlannerOptions(k=2.0, near_gamma=3.0, need_visible=4, lost_grace_s=0.7)
    back = OPT.unpack(o.pack())
    assert back == {name: float(getattr(o, name)) for name in OPT.names}
    assert o.pack()[OPT.at.goal_radius] == o.goal_radius and o.pack().size == OPT.size == 19
    assert MEMORY.unpack(_MEMORY0) == {"law": -1.0, "candidate": -1.0, "elapsed": 0.0, "settled": 0.0}
    env = gym.make("vservo/Parking-v1", limits=RobotLimits(0.4, 0.9, 2.0, 5.0))
    assert LIMITS.unpack(VisibilityPlanner.from_env(env).lim) == {"v_max": 0.4, "w_max": pytest.approx(0.9),
                                                                   "a_v_max": 2.0, "a_w_max": 5.0}
