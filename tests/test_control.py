"""Tests of the error system and controller (Sections IV-V) in a noise-free closed loop."""
from __future__ import annotations

import numpy as np
import pytest

from vservo_gym.vision.camera import normalize, points_in_camera, rot_z
from vservo_gym.control import (
    PAPER_GAINS,
    Gains,
    check_gains,
    closed_loop_matrix,
    gains_for_sign,
    rho_from_image,
    rho_from_motion,
    servo_command,
    servo_errors,
)
from vservo_gym.sim.kinematics import integrate_arc

START = np.array([-3.8, -0.5, 0.0])  # Eq. (66)
BELOW = np.array([[2.0, 0.3, -0.3], [2.5, -0.2, -0.4], [3.0, 0.1, -0.25]])
ABOVE = BELOW * np.array([1.0, 1.0, -1.0])


def closed_loop(P_star, gains=None, T=100.0, dt=0.1, i=0, v_max=np.inf, w_max=np.inf):
    """True theta, no noise: returns final pose, and the time the stop threshold first held."""
    pose = START.copy()
    m_star, _ = normalize(points_in_camera(P_star, np.zeros(3)))
    m0, _ = normalize(points_in_camera(P_star, pose))
    g = gains if gains is not None else gains_for_sign(np.sign(m0[i, 1]))
    rho_star = rho_from_image(m_star[i])
    t_stop = None
    for k in range(int(round(T / dt))):
        m, _ = normalize(points_in_camera(P_star, pose))
        e = servo_errors(-(-pose[2]), rho_from_image(m[i]), rho_star)  # e0 = -theta, theta = -h
        u = servo_command(e, k * dt, g)
        if t_stop is None and not u.any():
            t_stop = k * dt
        pose = integrate_arc(pose, np.clip(u[0], -v_max, v_max), np.clip(u[1], -w_max, w_max), dt)
        if not np.all(np.isfinite(pose)) or np.abs(pose[:2]).max() > 50:
            break
    return pose, t_stop


@pytest.mark.parametrize("sign", [-1, +1])
def test_gains_for_sign_are_consistent(sign):
    g = gains_for_sign(sign)
    assert np.sign(g.k1) == sign and g.k2 == -0.1050 and np.sign(g.lam) == -sign
    assert abs(g.lam) == 0.10 and g.k0 == 0.13 and g.alpha == 0.07
    v = check_gains(g, sign)
    assert v.abs_Z_max == pytest.approx(0.0995 / 0.07)
    # the analytic conditions agree with the eigenvalues of (59) over the valid |Z| range
    for absZ in np.linspace(0.01, 0.999 * v.abs_Z_max, 50):
        assert np.linalg.eigvals(closed_loop_matrix(g, sign * absZ)).real.max() < 0
    assert np.linalg.eigvals(closed_loop_matrix(g, sign * 1.01 * v.abs_Z_max)).real.max() > 0
    assert np.linalg.eigvals(closed_loop_matrix(g, -sign * 0.3)).real.max() > 0


def test_expected_signs_from_the_note():
    assert (gains_for_sign(-1).k1, gains_for_sign(-1).k2, gains_for_sign(-1).lam) == (-0.0995, -0.105, 0.1)
    assert (gains_for_sign(+1).k1, gains_for_sign(+1).k2, gains_for_sign(+1).lam) == (0.0995, -0.105, -0.1)


@pytest.mark.parametrize("sign", [-1, +1])
def test_printed_gains_67_are_refused(sign):
    with pytest.raises(ValueError, match="condition"):
        check_gains(PAPER_GAINS, sign)
    for absZ in (0.05, 0.3, 1.0, 3.0):
        assert np.linalg.eigvals(closed_loop_matrix(PAPER_GAINS, sign * absZ)).real.max() > 0


def test_check_gains_names_the_violated_condition():
    g = gains_for_sign(-1)
    with pytest.raises(ValueError, match=r"\(60\) k0 > alpha"):
        check_gains(Gains(k0=0.05, k1=g.k1, k2=g.k2, lam=g.lam, alpha=0.07), -1)
    with pytest.raises(ValueError, match="alpha > 0"):
        check_gains(Gains(k0=0.13, k1=g.k1, k2=g.k2, lam=g.lam, alpha=0.0), -1)
    with pytest.raises(ValueError, match="determinant"):
        check_gains(Gains(k0=0.13, k1=g.k1, k2=g.k2, lam=-g.lam, alpha=0.07), -1)
    with pytest.raises(ValueError, match="trace"):
        check_gains(g, -1, abs_Z=2.0)
    with pytest.raises(ValueError, match="lambda"):
        check_gains(Gains(k0=0.13, k1=g.k1, k2=g.k2, lam=0.0, alpha=0.07), -1)
    with pytest.raises(ValueError, match="nonzero"):
        check_gains(g, 0)


def test_error_is_zero_exactly_at_goal_and_matches_pose_formula():
    """e = -R(h)[y, x]/Z_i when e0 = h (conventions note)."""
    rng = np.random.default_rng(0)
    m_star, _ = normalize(points_in_camera(BELOW, np.zeros(3)))
    for _ in range(20):
        pose = np.array([rng.uniform(-2, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4)])
        m, _ = normalize(points_in_camera(BELOW, pose))
        e = servo_errors(pose[2], rho_from_image(m[0]), rho_from_image(m_star[0]))
        expected = -(rot_z(pose[2])[:2, :2] @ pose[[1, 0]]) / BELOW[0, 2]
        np.testing.assert_allclose(e[1:], expected, atol=1e-12)
        assert e[0] == pose[2]


def test_rho_from_motion_matches_the_image():
    """Eqs. (11)-(14) with the true theta = -h and T/X_i* reproduce rho of the image."""
    rng = np.random.default_rng(1)
    m_star, X_star = normalize(points_in_camera(BELOW, np.zeros(3)))
    for _ in range(20):
        pose = np.array([rng.uniform(-2, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4)])
        m, _ = normalize(points_in_camera(BELOW, pose))
        T = -(rot_z(pose[2]).T @ np.array([pose[0], pose[1], 0.0]))[:2]
        for i in range(3):
            np.testing.assert_allclose(
                rho_from_motion(-pose[2], T / X_star[i], m_star[i]), rho_from_image(m[i]), rtol=1e-10
            )


def test_servo_command_is_vectorized_over_a_batch():
    rng = np.random.default_rng(2)
    e = rng.normal(size=(5, 3))
    t = rng.uniform(0, 50, size=5)
    signs = np.array([-1, 1, -1, 1, 1])
    batch = servo_command(e, t, Gains.stack([gains_for_sign(s) for s in signs]))
    for b in range(5):
        np.testing.assert_allclose(batch[b], servo_command(e[b], t[b], gains_for_sign(signs[b])))
    np.testing.assert_array_equal(Gains.stack([gains_for_sign(s) for s in signs]).k1, [gains_for_sign(s).k1 for s in signs])


def test_stop_threshold_remark_3():
    g = gains_for_sign(-1)
    assert not servo_command(np.array([0.005, -0.005, 0.005]), 50.0, g).any()
    assert servo_command(np.array([0.02, 0.0, 0.0]), 50.0, g).any()


def test_closed_loop_converges_features_below_camera():
    pose, t_stop = closed_loop(BELOW, T=100.0)
    assert np.hypot(pose[0], pose[1]) < 0.01
    assert abs(np.rad2deg(pose[2])) < 0.5
    pose, t_stop = closed_loop(BELOW, T=110.0)  # the stop threshold holds from ~100.4 s
    assert t_stop is not None and t_stop <= 105.0


def test_closed_loop_converges_with_actuator_limits():
    # the clipped start (1.4 m/s wanted) costs ~10 s: 1.1 cm left at 100 s
    pose, _ = closed_loop(BELOW, T=120.0, v_max=0.3, w_max=1.0)
    assert np.hypot(pose[0], pose[1]) < 0.01 and abs(np.rad2deg(pose[2])) < 0.5


def test_closed_loop_converges_features_above_camera():
    # lambda < 0 for Z > 0 first turns away from y = 0 at this start: slower (stop threshold holds from ~119 s)
    pose, t_stop = closed_loop(ABOVE, T=130.0)
    assert np.hypot(pose[0], pose[1]) < 0.01
    assert abs(np.rad2deg(pose[2])) < 0.5


@pytest.mark.parametrize("P", [BELOW, ABOVE], ids=["below", "above"])
def test_printed_gains_67_diverge(P):
    with np.errstate(all="ignore"):  # the diverging loop overflows
        pose, _ = closed_loop(P, gains=PAPER_GAINS, T=100.0)
    assert not (np.hypot(pose[0], pose[1]) < 0.1)
