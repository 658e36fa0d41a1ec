"""Comparison estimators: exact on noise-free data where not degenerate."""
import numpy as np

from vservo_gym.vision.camera import normalize, points_in_camera
from vservo_gym.vision.estimators_cv import estimate_essential, estimate_homography, estimate_planar_essential


def _run(f, make_points, n_trials=40, tol=1e-6):
    rng = np.random.default_rng(11)
    for _ in range(n_trials):
        pose = np.array([rng.uniform(-2, .5), rng.uniform(-.5, .5), rng.uniform(-.4, .4)])
        if np.hypot(*pose[:2]) < 0.2:
            continue
        P = make_points(rng)
        m, _ = normalize(points_in_camera(P, pose))
        ms, Xs = normalize(P)
        e = f(m, ms)
        c, s = np.cos(pose[2]), np.sin(pose[2])
        T = -np.array([[c, s], [-s, c]]) @ pose[:2]
        assert e.status == "ok"
        assert abs(e.theta + pose[2]) < tol
        np.testing.assert_allclose(e.t_scaled, T / Xs[e.ref_index], atol=tol)


def _general(n):
    return lambda rng: np.stack([rng.uniform(2, 3, n), rng.uniform(-.4, .4, n), rng.uniform(-.5, .5, n)], 1)


def test_homography_floor_plane():
    _run(estimate_homography, lambda rng: np.stack(
        [rng.uniform(2, 3, 6), rng.uniform(-.4, .4, 6), np.full(6, -0.4)], 1), tol=1e-5)


def test_essential_general():
    _run(estimate_essential, _general(8), tol=1e-8)


def test_planar_essential_general():
    _run(estimate_planar_essential, _general(4), tol=1e-9)


def test_insufficient_and_degenerate():
    rng = np.random.default_rng(12)
    P = _general(4)(rng)
    m, _ = normalize(points_in_camera(P, np.array([-1.0, 0.1, 0.2])))
    ms, _ = normalize(P)
    assert estimate_essential(m, ms, prev_theta=0.3).status == "insufficient"
    assert estimate_essential(m, ms, prev_theta=0.3).theta == 0.3
    assert estimate_planar_essential(m[:2], ms[:2]).status == "insufficient"
    assert estimate_homography(m[:3], ms[:3]).status == "insufficient"
    m0, _ = normalize(points_in_camera(P, np.array([0.0, 0.0, 0.2])))  # zero translation
    e = estimate_planar_essential(m0, ms)
    assert e.status == "degenerate" and np.isfinite(e.theta)
