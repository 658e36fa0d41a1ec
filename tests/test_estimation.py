"""Tests of the paper's estimator (Section III) and the heading CRLB."""
import numpy as np
import pytest

from vservo_gym.vision.camera import normalize, points_in_camera
from vservo_gym.vision.crlb import heading_crlb, pixel_jacobian
from vservo_gym.vision.estimation import (STATUS_NAMES, closed_form_motion, estimate_motion,
                                   estimate_motion_batch, pair_coefficients, predict_image,
                                   two_point_roots)


def _scene(rng, n):
    X = rng.uniform(2, 3, n)
    return np.stack([X, rng.uniform(-.4, .4, n) * X / 2.5,
                     rng.choice([-1, 1], n) * rng.uniform(.15, .5, n)], 1)


def _pose(rng):
    return np.array([rng.uniform(-2, .5), rng.uniform(-.5, .5), rng.uniform(-.4, .4)])


def _obs(P, pose):
    m, _ = normalize(points_in_camera(P, pose))
    ms, Xs = normalize(P)
    return m, ms, Xs


def _T(pose):
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return -np.array([[c, s], [-s, c]]) @ pose[:2]


def test_noise_free_exact_refined_and_closed_form():
    rng = np.random.default_rng(1)
    for _ in range(150):
        P, pose = _scene(rng, rng.integers(3, 9)), _pose(rng)
        if np.hypot(*pose[:2]) < 0.2:
            continue
        m, ms, Xs = _obs(P, pose)
        e = estimate_motion(m, ms)
        assert e.status == "ok"
        assert abs(e.theta + pose[2]) < 1e-9
        np.testing.assert_allclose(e.t_scaled, _T(pose) / Xs[e.ref_index], atol=1e-9)
        np.testing.assert_allclose(e.depth_ratios, Xs[e.ref_index] / Xs, atol=1e-6)
        c = closed_form_motion(m, ms)
        assert abs(c.theta + pose[2]) < 1e-6  # closed form: conditioning-limited
        np.testing.assert_allclose(predict_image(e.theta, e.t_scaled, e.depth_ratios, ms), m, atol=1e-9)


def test_pair_coefficients_satisfy_eq21():
    rng = np.random.default_rng(2)
    P, pose = _scene(rng, 5), _pose(rng)
    m, ms, _ = _obs(P, pose)
    a, b, c = pair_coefficients(m, ms, 0)
    th = -pose[2]
    np.testing.assert_allclose(a * np.sin(th) + b * np.cos(th) + c, 0, atol=1e-12)
    assert np.abs(a).max() > 1e-3


def test_two_point_roots_and_continuity():
    rng = np.random.default_rng(3)
    n_checked = 0
    for _ in range(40):
        P, pose = _scene(rng, 2), _pose(rng)
        m, ms, _ = _obs(P, pose)
        a, b, c = pair_coefficients(m, ms, 0)
        r1, r2 = two_point_roots(a[1], b[1], c[1])
        for r in (r1, r2):  # both are roots of (25)
            assert abs(a[1] * np.sin(r) + b[1] * np.cos(r) + c[1]) < 1e-9
        truth, other = (r1, r2) if abs(r1 + pose[2]) < abs(r2 + pose[2]) else (r2, r1)
        assert abs(truth + pose[2]) < 1e-9
        if abs(np.angle(np.exp(1j * (truth - other)))) < 0.05:
            continue
        n_checked += 1
        e = estimate_motion(m, ms, prev_theta=truth + 0.01)
        assert e.status == "two_point" and abs(e.theta - truth) < 1e-9
        e2 = estimate_motion(m, ms, prev_theta=other + 0.01)
        assert abs(np.angle(np.exp(1j * (e2.theta - other)))) < 1e-6
        e0 = estimate_motion(m, ms)  # no prev: root nearer 0
        near0 = truth if abs(truth) <= abs(other) else other
        assert abs(np.angle(np.exp(1j * (e0.theta - near0)))) < 1e-6
    assert n_checked > 10


def _check_no_nan(e):
    assert np.isfinite(e.theta) and np.all(np.isfinite(e.t_scaled)) and not np.isnan(e.residual)
    assert not np.any(np.isnan(e.depth_ratios))


def test_degeneracies():
    rng = np.random.default_rng(4)
    pose = np.array([-1.0, 0.3, 0.2])
    # Property 1: two points on one vertical line
    P = np.array([[2.5, 0.1, -0.4], [2.5, 0.1, 0.3]])
    e = estimate_motion(*_obs(P, pose)[:2], prev_theta=0.1)
    assert e.status == "degenerate" and "Property 1" in e.message and e.theta == 0.1
    _check_no_nan(e)
    # Property 2: vertical wall
    Y = rng.uniform(-.4, .4, 6)
    P = np.stack([2.5 + 0.5 * Y, Y, rng.choice([-1, 1], 6) * rng.uniform(.15, .5, 6)], 1)
    e = estimate_motion(*_obs(P, pose)[:2])
    assert e.status == "degenerate" and "Property 2" in e.message and e.theta == 0.0
    _check_no_nan(e)
    # points at the camera height
    P = _scene(rng, 4)
    P[:, 2] = [0.0, 0.0, 0.0, -0.3]
    e = estimate_motion(*_obs(P, pose)[:2])
    assert e.status == "insufficient"
    _check_no_nan(e)
    # pure rotation: closed form singular, still answered
    P = _scene(rng, 4)
    m, ms, _ = _obs(P, np.array([0.0, 0.0, 0.25]))
    e = estimate_motion(m, ms)
    assert e.status == "ok" and abs(e.theta + 0.25) < 1e-9 and np.abs(e.t_scaled).max() < 1e-9
    m = m + rng.normal(0, 0.3 / 700, m.shape)
    e = estimate_motion(m, ms)
    assert e.status == "ok" and abs(e.theta + 0.25) < 0.01
    # < 2 points and NaN input: treated as invisible -> insufficient
    m, ms, _ = _obs(_scene(rng, 3), pose)
    e = estimate_motion(m, ms, visible=np.array([True, False, False]), prev_theta=-0.2)
    assert e.status == "insufficient" and e.theta == -0.2
    m[1:] = np.nan
    e = estimate_motion(m, ms)
    assert e.status == "insufficient"
    _check_no_nan(e)
    with pytest.raises(ValueError):
        estimate_motion(m[:, :1], ms)


def test_batch_matches_single():
    rng = np.random.default_rng(5)
    B, N = 60, 5
    P = np.stack([_scene(rng, N) for _ in range(B)])
    poses = np.stack([_pose(rng) for _ in range(B)])
    m, _ = normalize(points_in_camera(P, poses))
    ms, _ = normalize(P)
    m += rng.normal(0, 0.5 / 700, m.shape)
    vis = rng.random((B, N)) > 0.2
    prev = np.where(rng.random(B) > 0.5, -poses[:, 2], np.nan)
    b = estimate_motion_batch(m, ms, vis, prev)
    assert set(np.unique(b.status)) >= {0}
    for k in range(B):
        e = estimate_motion(m[k], ms[k], vis[k], None if np.isnan(prev[k]) else prev[k])
        assert e.status == STATUS_NAMES[b.status[k]]
        assert abs(e.theta - b.theta[k]) < 1e-12
        np.testing.assert_allclose(e.t_scaled, b.t_scaled[k], atol=1e-12)


def test_refined_beats_closed_form_under_noise():
    rng = np.random.default_rng(6)
    B = 400
    P = np.stack([_scene(rng, 4) for _ in range(B)])
    poses = np.stack([_pose(rng) for _ in range(B)])
    m, _ = normalize(points_in_camera(P, poses))
    ms, _ = normalize(P)
    m += rng.normal(0, 0.5 / 700, m.shape)
    ms += rng.normal(0, 0.5 / 700, ms.shape)
    er = np.abs(estimate_motion_batch(m, ms).theta + poses[:, 2])
    ec = np.abs(estimate_motion_batch(m, ms, refine=False).theta + poses[:, 2])
    assert np.mean(er) < np.mean(ec) and np.percentile(er, 95) < np.percentile(ec, 95)


def test_crlb_properties():
    rng = np.random.default_rng(7)
    pose = np.array([-1.0, 0.2, 0.15])
    P8 = _scene(rng, 8)
    b4, b8 = heading_crlb(P8[:4], pose, 0.3, 700, 700), heading_crlb(P8, pose, 0.3, 700, 700)
    assert 0 < b8 < b4 < 0.1
    assert heading_crlb(P8, pose, 0.9, 700, 700) == pytest.approx(3 * b8, rel=1e-6)
    # gauge fixing equals the pseudo-inverse on the identifiable subspace
    J = pixel_jacobian(P8, pose, 700, 700)
    F = J.T @ J / 0.09
    assert np.sqrt(np.linalg.pinv(F, rcond=1e-12)[2, 2]) == pytest.approx(b8, rel=1e-5)


def test_crlb_pose_order_and_continuity_at_zero_translation():
    """The pose is (x, y, h): a pure pan is not a translation.  At t = 0 the bound is the
    limit t -> 0, continuous in the pan angle and in t; with t known it is much smaller."""
    P = np.array([[1.50, 0.30, -0.18], [1.70, -0.30, -0.32], [1.35, -0.05, 0.20], [1.60, 0.12, -0.26]])
    pans = np.radians([-2.0, -0.5, -1e-3, 0.0, 1e-3, 0.5, 2.0])
    b = np.array([heading_crlb(P, [0.0, 0.0, h], 0.3, 800, 800) for h in pans])
    assert np.all(np.isfinite(b)) and np.ptp(b) < 0.01 * b.mean()
    near = [heading_crlb(P, [0.0, d, 0.05], 0.3, 800, 800) for d in (1e-6, 1e-4, 1e-3)]
    assert heading_crlb(P, [0.0, 0.0, 0.05], 0.3, 800, 800) == pytest.approx(near[-1], rel=0.01)
    np.testing.assert_allclose(near, near[-1], rtol=0.01)
    known = heading_crlb(P, [0.0, 0.0, 0.05], 0.3, 800, 800, known_translation=True)
    assert 0 < known < 0.1 * b.mean()


@pytest.mark.parametrize("pose,known", [((-1.0, 0.3, 0.2), False), ((0.0, 0.0, 0.1), True)])
def test_crlb_matches_monte_carlo_of_the_estimator(pose, known):
    """At low noise the estimator is (nearly) efficient: its heading sd matches the bound,
    general motion (planar model) and pure rotation (rotation model, bound with t known)."""
    rng = np.random.default_rng(40)
    P = np.stack([rng.uniform(2, 3, 8), rng.uniform(-.4, .4, 8), rng.choice([-1, 1], 8) * rng.uniform(.15, .5, 8)], 1)
    pose = np.array(pose)
    sig, f, B = 0.1, 700.0, 800
    m, _ = normalize(points_in_camera(P, pose))
    ms, _ = normalize(P)
    b = estimate_motion_batch(m + rng.normal(0, sig / f, (B,) + m.shape), ms + rng.normal(0, sig / f, (B,) + ms.shape))
    assert (b.model == (1 if known else 0)).all()
    ratio = np.std(b.theta + pose[2]) / heading_crlb(P, pose, sig, f, f, known_translation=known)
    assert 0.9 < ratio < 1.15


def _noisy_batch(rng, B, N, sigma_px):
    P = np.stack([_scene(rng, N) for _ in range(B)])
    poses = np.stack([_pose(rng) for _ in range(B)])
    m, _ = normalize(points_in_camera(P, poses))
    ms, _ = normalize(P)
    return m + rng.normal(0, sigma_px / 700, m.shape), ms + rng.normal(0, sigma_px / 700, ms.shape), poses


@pytest.mark.parametrize("N", [3, 4, 8, 12])
def test_scalar_and_vectorised_paths_agree(N):
    """The single call (Python floats) and the batched code (numpy) do the same operations in
    the same order: equal results, also with hidden points, prev_theta and heavy noise."""
    rng = np.random.default_rng(10 + N)
    B = 40  # above the small-batch size, so the vectorised code runs
    for sigma in (0.3, 1.5):
        m, ms, poses = _noisy_batch(rng, B, N, sigma)
        vis = rng.random((B, N)) > 0.15
        prev = np.where(rng.random(B) > 0.5, -poses[:, 2] + 0.02, np.nan)
        b = estimate_motion_batch(m, ms, vis, prev)
        for k in range(B):
            e = estimate_motion(m[k], ms[k], vis[k], None if np.isnan(prev[k]) else prev[k])
            assert e.status == STATUS_NAMES[b.status[k]] and e.ref_index == b.ref_index[k]
            assert abs(e.theta - b.theta[k]) < 1e-12
            np.testing.assert_allclose(e.t_scaled, b.t_scaled[k], atol=1e-12)
            np.testing.assert_allclose(e.depth_ratios, b.depth_ratios[k], atol=1e-10)
            assert e.residual == pytest.approx(b.residual[k], rel=1e-9, abs=1e-15)


def test_small_batches_and_many_points():
    """Batches of a few rows (scalar path row by row) equal the same rows in a large batch;
    many points (batched code with B = 1 behind the single call) equal the batch too."""
    rng = np.random.default_rng(21)
    m, ms, _ = _noisy_batch(rng, 30, 5, 0.3)
    big = estimate_motion_batch(m, ms)
    small = estimate_motion_batch(m[:3], ms[:3])
    np.testing.assert_allclose(small.theta, big.theta[:3], atol=1e-12)
    np.testing.assert_array_equal(small.status, big.status[:3])
    m, ms, _ = _noisy_batch(rng, 12, 60, 0.3)
    b = estimate_motion_batch(m, ms)
    for k in (0, 5):
        assert abs(estimate_motion(m[k], ms[k]).theta - b.theta[k]) < 1e-12


def test_pure_rotation_with_hidden_points():
    """The pure-rotation fit uses the visible points only (hidden rows must not pull it to 0)."""
    rng = np.random.default_rng(22)
    P = _scene(rng, 6)
    m, ms, _ = _obs(P, np.array([0.0, 0.0, 0.25]))
    vis = np.array([True, True, False, True, True, False])
    for refine in (False, True):
        e = estimate_motion(m, ms, vis, refine=refine)
        assert e.status == "ok" and abs(e.theta + 0.25) < 1e-12
        b = estimate_motion_batch(np.repeat(m[None], 20, 0), np.repeat(ms[None], 20, 0),
                                  np.repeat(vis[None], 20, 0), refine=refine)
        np.testing.assert_allclose(b.theta, e.theta, atol=1e-12)


def _rotation_frames(rng, P, n_frames, sigma, f=800.0, lateral=0.0):
    pan = np.radians(10) * np.sin(np.linspace(0, 4 * np.pi, n_frames))
    poses = np.column_stack([np.zeros(n_frames), np.full(n_frames, lateral), pan])
    m, _ = normalize(points_in_camera(np.broadcast_to(P, (n_frames,) + P.shape), poses))
    ms, _ = normalize(P)
    ms = np.broadcast_to(ms + rng.normal(0, sigma / f, ms.shape), m.shape)
    return m + rng.normal(0, sigma / f, m.shape), np.ascontiguousarray(ms), -pan


def test_pure_rotation_with_noise_model_selection():
    """Pure rotation, 4 points 1.35-1.7 m ahead, 0.3 px at f = 800 (the paper's Fig. 5 set-up):
    the rotation model is chosen and the heading error stays below 0.3 deg on every frame
    (the planar model alone: ~1-2 deg on some frames); scalar and batched paths agree."""
    from vservo_gym.vision.estimation import MODEL_NAMES, EstimatorOptions
    P = np.array([[1.50, 0.30, -0.18], [1.70, -0.30, -0.32], [1.35, -0.05, 0.20], [1.60, 0.12, -0.26]])
    rng = np.random.default_rng(31)
    worst, worst_planar = 0.0, 0.0
    for _ in range(4):
        m, ms, truth = _rotation_frames(rng, P, 150, 0.3)
        b = estimate_motion_batch(m, ms)
        assert (b.status == 0).all() and (b.model == 1).mean() > 0.99
        worst = max(worst, np.degrees(np.abs(b.theta - truth)).max())
        bp = estimate_motion_batch(m, ms, options=EstimatorOptions(model_selection=False))
        worst_planar = max(worst_planar, np.degrees(np.abs(bp.theta - truth)).max())
        for k in range(0, 150, 7):
            e = estimate_motion(m[k], ms[k])
            assert e.model == MODEL_NAMES[b.model[k]] and e.theta == b.theta[k]
            assert e.residual == b.residual[k] and (e.t_scaled == b.t_scaled[k]).all()
            if e.model == "rotation":
                assert (e.t_scaled == 0).all() and e.ok
    assert worst < 0.3 < worst_planar


def test_model_selection_not_under_clear_translation():
    """A clear translation (general poses of the benchmark, or 7 cm sideways of the pure
    rotation above) keeps the planar model: the answers are those without the selection."""
    from vservo_gym.vision.estimation import EstimatorOptions
    off = EstimatorOptions(model_selection=False)
    rng = np.random.default_rng(32)
    for N in (3, 4, 8):
        m, ms, poses = _noisy_batch(rng, 60, N, 0.3)
        keep = np.hypot(poses[:, 0], poses[:, 1]) > 0.15
        b, b0 = estimate_motion_batch(m, ms), estimate_motion_batch(m, ms, options=off)
        assert (b.model[keep] == 0).all()
        np.testing.assert_array_equal(b.theta[keep], b0.theta[keep])
    P = np.array([[1.50, 0.30, -0.18], [1.70, -0.30, -0.32], [1.35, -0.05, 0.20], [1.60, 0.12, -0.26]])
    m, ms, _ = _rotation_frames(rng, P, 100, 0.3, lateral=0.07)
    assert (estimate_motion_batch(m, ms).model == 0).all()
    # noise-free general motion stays exact
    m, ms, Xs = _obs(_scene(rng, 5), np.array([-0.8, 0.1, 0.2]))
    assert estimate_motion(m, ms).model == "planar"
