"""Strict contract of the estimator (issue 10): status ok/two_point only with finite outputs,
collapsed images degenerate, extreme inputs never raise, validated options and inputs.

The first tests are regressions, one per defect found by an adversarial pass; the last ones
are property-based (hypothesis) over feature sets mixing normal, huge, non-finite and
collapsed values.
"""
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from vservo_gym.vision.camera import normalize, points_in_camera
from vservo_gym.vision.estimation import EstimatorOptions, estimate_motion, estimate_motion_batch

# three points of a normal scene and their images (the module docstring's, less one point)
P3 = np.array([[2., .3, -.4], [2.5, -.2, .3], [3., .1, -.2]])
M3 = normalize(points_in_camera(P3, np.array([-1.0, 0.2, 0.3])))[0]
MS3 = normalize(P3)[0]
SPECIALS = (1e76, -1e76, 1e80, 1e300, -1e300, math.inf, -math.inf, math.nan, 1e6, 2e6, 0.0, 5e-324)


def _check_contract(e, prev=None):
    """ok/two_point: every output finite; otherwise the documented failure outputs; never NaN."""
    outs = np.concatenate([[e.theta, e.residual], e.t_scaled, e.depth_ratios])
    assert not np.isnan(outs).any(), e
    if e.ok:
        assert np.isfinite(outs).all() and e.message == "", e
    else:
        fallback = prev if prev is not None and math.isfinite(prev) else 0.0
        assert e.theta == fallback and e.residual == math.inf and e.ref_index == 0 and e.model == "planar", e
        assert (e.t_scaled == 0).all() and (e.depth_ratios == 0).all() and e.message, e


def _same(e, b, k=None):
    """Row k of a batch answer (or answer b) is the single answer e, bit for bit."""
    r = b if k is None else b.item(k)
    assert (e.status, e.message, e.model, e.ref_index) == (r.status, r.message, r.model, r.ref_index)
    np.testing.assert_array_equal(np.r_[e.theta, e.residual, e.t_scaled, e.depth_ratios],
                                  np.r_[r.theta, r.residual, r.t_scaled, r.depth_ratios])


# ----------------------------------------------------------------------------- regressions
def test_huge_desired_feature_gives_no_nan_ok():
    """Was: theta = nan, t = nan with status ok (one desired feature near 1e76)."""
    m = np.array([[-0.35363359, -0.62792144], [-0.01491679, -0.07394764], [0.28696797, 0.04508309]])
    ms = np.array([[5.49462576e-02, -4.07304382e+76], [4.84996070e-01, -2.25888441e-01], [3.60184125e-01, 6.06831241e-01]])
    e = estimate_motion(m, ms)
    _check_contract(e)
    _same(e, estimate_motion_batch(m[None], ms[None]), 0)


def test_huge_coordinate_rows_count_as_not_visible():
    """Was: ok with residual inf and t ~ 1e75.  A row beyond MAX_COORD is dropped like a NaN one."""
    for img, d, v in [(1, 0, 1e76), (1, 1, -1e76), (0, 0, 1e300), (0, 1, 1e80)]:
        m, ms = M3.copy(), MS3.copy()
        (m, ms)[img][0, d] = v
        e = estimate_motion(m, ms)
        _check_contract(e)
        _same(e, estimate_motion(M3, MS3, visible=[False, True, True]))  # as if row 0 were hidden


def test_infinite_residual_is_not_ok():
    """Was: status ok with residual inf (no fit keeps every point in front of the camera)."""
    m = np.array([[0.03771907, -0.03963146], [0.1921268, 0.03147004], [-0.16070081, 0.10847852], [0.39120001, 0.28412429]])
    ms = np.array([[-0.21112057, -0.37962644], [-0.18698234, 0.01239779], [-0.69750923, -0.0656375], [-0.37377328, -0.21968021]])
    e = estimate_motion(m, ms, prev_theta=0.4)
    assert e.status == "degenerate" and "residual" in e.message and e.theta == 0.4
    _check_contract(e, 0.4)
    _same(e, estimate_motion_batch(m[None], ms[None], prev_theta=np.array([0.4])), 0)


@pytest.mark.parametrize("which", ["desired", "current"])
@pytest.mark.parametrize("jitter", [0.0, 1e-4])
def test_collapsed_image_is_degenerate(which, jitter):
    """Was: ok (the desired image at one pixel: 1,717 of 2,000 cases).  Now degenerate, single and batch."""
    rng = np.random.default_rng(0)
    P = np.stack([rng.uniform(2, 3, 5), rng.uniform(-.4, .4, 5), rng.choice([-1, 1], 5) * rng.uniform(.15, .5, 5)], 1)
    m, ms = normalize(points_in_camera(P, np.array([-0.8, 0.1, 0.2])))[0], normalize(P)[0]
    one = (ms if which == "desired" else m)
    one[:] = one[2] + rng.uniform(-jitter, jitter, one.shape)  # all within 1e-4 (0.1 px)
    e = estimate_motion(m, ms)
    assert e.status == "degenerate" and e.message.startswith(which + " image collapsed"), e
    _check_contract(e)
    b = estimate_motion_batch(np.repeat(m[None], 40, 0), np.repeat(ms[None], 40, 0))  # the parallel path too
    for k in (0, 39):
        _same(e, b, k)


def test_collapse_threshold_follows_noise_sigma():
    """Span below min_spread * noise_sigma (tol_vert without noise_sigma) is degenerate; 0 turns it off."""
    for span, opts, collapsed in [(1.1e-3, EstimatorOptions(), True), (1.3e-3, EstimatorOptions(), False),
                                  (2.9e-3, EstimatorOptions(noise_sigma=1e-3), True),
                                  (0.9e-3, EstimatorOptions(noise_sigma=None), True),
                                  (1.1e-3, EstimatorOptions(noise_sigma=None), False),
                                  (0.0, EstimatorOptions(min_spread=0.0), False)]:
        ms = MS3[0] + np.array([[0, 0], [span, 0], [0, span]])
        e = estimate_motion(M3, ms, options=opts)
        assert ("desired image collapsed" in e.message) == collapsed, (span, opts, e)
        _check_contract(e)


@pytest.mark.parametrize("v", [1e80, -1e80, 1e300, math.inf, math.nan])
def test_two_points_huge_coordinate_single_equals_batch(v):
    """Was: two_point with t ~ 1e80 (a 'math domain error' in the former scalar path)."""
    for img in (0, 1):
        for d in (0, 1):
            m, ms = M3[:2].copy(), MS3[:2].copy()
            (m, ms)[img][0, d] = v
            e = estimate_motion(m, ms, prev_theta=0.2)
            assert e.status == "insufficient" and e.theta == 0.2
            _check_contract(e, 0.2)
            _same(e, estimate_motion_batch(m[None], ms[None], prev_theta=0.2), 0)


@pytest.mark.parametrize("alpha", [0, 0.0, 1, 1.0, 2, -0.1, 1e-20, math.nan, math.inf])
def test_select_alpha_outside_its_range_is_refused(alpha):
    """Was: accepted, then StatisticsError from NormalDist().inv_cdf at the first estimate."""
    with pytest.raises(ValueError, match=r"^select_alpha must be (finite and )?in \[1e-15, 1\), got "):
        EstimatorOptions(select_alpha=alpha)


def test_select_alpha_edges_work():
    for alpha in (1e-15, 0.5, 1 - 1e-12):
        assert estimate_motion(M3, MS3, options=EstimatorOptions(select_alpha=alpha)).ok


@pytest.mark.parametrize("name,value,exc", [
    ("z_min", 0.0, ValueError),  # was: ZeroDivisionError in the kernel for a point at z = 0
    ("z_min", -0.01, ValueError), ("z_min", None, TypeError), ("z_min", "0.01", TypeError),
    ("tol_rank", math.nan, ValueError), ("tol_rank", 2.0, ValueError), ("tol_vert", -1e-3, ValueError),
    ("noise_tol", math.inf, ValueError), ("doubt_dtheta", 4.0, ValueError), ("doubt_ratio", np.array([0.1]), TypeError),
    ("max_iter", 0, ValueError), ("max_iter", 10_000, ValueError), ("max_iter", 25.0, TypeError),
    ("max_iter", True, TypeError), ("max_iter", "25", TypeError), ("n_refs", 0, ValueError), ("n_refs", 1000, ValueError),
    ("model_selection", 1, TypeError), ("model_selection", "yes", TypeError), ("model_selection", None, TypeError),
    ("noise_sigma", 0.0, ValueError), ("noise_sigma", -4e-4, ValueError), ("noise_sigma", math.inf, ValueError),
    ("noise_sigma", False, TypeError), ("min_spread", -1.0, ValueError), ("min_spread", math.nan, ValueError),
    ("tol_rank", 10 ** 400, ValueError), ("max_view", 0.0, ValueError), ("max_view", 2e6, ValueError),
    ("outlier_residual", 0.0, ValueError), ("outlier_residual", math.nan, ValueError), ("outlier_residual", None, TypeError),
], ids=lambda v: repr(v)[:12] if not isinstance(v, type) else v.__name__)
def test_options_validate_every_field(name, value, exc):
    """Was: nothing validated."""
    with pytest.raises(exc, match=rf"^{name} must be .*, got (\w+ )?{re.escape(repr(value)[:60])}"):
        EstimatorOptions(**{name: value})


def test_options_normalise_numpy_scalars():
    o = EstimatorOptions(max_iter=np.int64(30), z_min=np.float32(0.5), tol_vert=0, model_selection=np.bool_(False))
    assert type(o.max_iter) is int and type(o.z_min) is float and type(o.tol_vert) is float
    assert type(o.model_selection) is bool
    assert o == EstimatorOptions(max_iter=30, z_min=0.5, tol_vert=0.0, model_selection=False) and hash(o) == hash(
        EstimatorOptions(max_iter=30, z_min=0.5, tol_vert=0.0, model_selection=False))


_BAD = [  # (keyword arguments, exception, message): the single call's, then the batch's
    (dict(m=np.zeros((3, 3)), m_star=np.zeros((3, 3))), ValueError, r"^m must have shape \(N, 2\)"),
    (dict(m=M3, m_star=np.zeros((4, 2))), ValueError, r"^m_star must have the shape of m"),
    (dict(m="abc", m_star=MS3), ValueError, r"^m must be"),
    (dict(m=M3, m_star=[[1, 2], [3]]), ValueError, r"^m_star must be"),
    (dict(m=M3 + 0j, m_star=MS3), ValueError, r"^m must be"),
    (dict(m=M3, m_star=MS3, visible=[True, False]), ValueError, r"^visible must have shape \(3,\)"),
    (dict(m=M3, m_star=MS3, visible=["a", "b", "c"]), ValueError, r"^visible must be"),
    (dict(m=M3, m_star=MS3, visible=[1, 2, 0]), ValueError, r"^visible must hold"),
    (dict(m=M3, m_star=MS3, prev_theta="0.1"), ValueError, r"^prev_theta must be"),
    (dict(m=M3, m_star=MS3, prev_theta=[0.1, 0.2]), ValueError, r"^prev_theta must be"),
    (dict(m=M3, m_star=MS3, refine="yes"), TypeError, r"^refine must be a bool"),
    (dict(m=M3, m_star=MS3, options={"z_min": 0.1}), TypeError, r"^options must be an EstimatorOptions"),
]
_BAD_BATCH = [
    (dict(m=M3, m_star=MS3), ValueError, r"^m must have shape \(B, N, 2\)"),
    (dict(m=M3[None], m_star=MS3[None, :2]), ValueError, r"^m_star must have the shape of m"),
    (dict(m=[["x"]], m_star=MS3[None]), ValueError, r"^m must be"),
    (dict(m=M3[None], m_star=MS3[None], visible=np.ones(3, bool)), ValueError, r"^visible must have shape \(1, 3\)"),
    (dict(m=M3[None], m_star=MS3[None], visible=np.full((1, 3), 0.5)), ValueError, r"^visible must hold"),
    (dict(m=M3[None], m_star=MS3[None], prev_theta=[0.1, 0.2]), ValueError, r"^prev_theta must be"),
    (dict(m=M3[None], m_star=MS3[None], prev_theta=np.array(["0.1"])), ValueError, r"^prev_theta must be"),
    (dict(m=M3[None], m_star=MS3[None], refine=1), TypeError, r"^refine must be a bool"),
]


@pytest.mark.parametrize("batch,kw,exc,msg", [(False, *c) for c in _BAD] + [(True, *c) for c in _BAD_BATCH])
def test_bad_inputs_name_the_argument(batch, kw, exc, msg):
    """Was: numpy's own errors (no argument named) or silent acceptance (prev_theta='0.1', visible=2)."""
    with pytest.raises(exc, match=msg):
        (estimate_motion_batch if batch else estimate_motion)(**kw)


def test_good_inputs_of_other_types_still_work():
    e = estimate_motion(M3.tolist(), MS3.astype(np.float32), visible=np.array([1, 1, 1], np.int8), prev_theta=np.float64(-0.3))
    assert e.ok and e.status == estimate_motion(M3, MS3, prev_theta=-0.3).status
    b = estimate_motion_batch(M3[None], MS3[None], np.ones((1, 3)), prev_theta=-0.3)
    _same(estimate_motion(M3, MS3, prev_theta=-0.3), b, 0)
    assert len(estimate_motion_batch(np.zeros((0, 3, 2)), np.zeros((0, 3, 2)))) == 0


def test_every_special_value_in_every_coordinate():
    """Deterministic sweep: one special value in each coordinate of 2-4 points; never raises."""
    for n in (2, 3, 4):
        rows_m, rows_ms = [], []
        P = np.vstack([P3, [[2.2, -.4, -.5]]])[:n]
        m, ms = normalize(points_in_camera(P, np.array([-1.0, 0.2, 0.3])))[0], normalize(P)[0]
        for v in SPECIALS:
            for img in (0, 1):
                for j in range(n):
                    for d in (0, 1):
                        a, b = m.copy(), ms.copy()
                        (a, b)[img][j, d] = v
                        e = estimate_motion(a, b)
                        _check_contract(e)
                        rows_m.append(a)
                        rows_ms.append(b)
        bb = estimate_motion_batch(np.array(rows_m), np.array(rows_ms))
        for k in range(0, len(rows_m), 7):
            _same(estimate_motion(rows_m[k], rows_ms[k]), bb, k)


# ----------------------------------------------------------------------------- outliers (issue 19, defect 10)
P4 = np.vstack([P3, [[2.2, -.4, -.5]]])
POSE = np.array([-1.0, 0.2, 0.3])  # theta = -0.3


def _outlier_scenes(seed, n_scenes):
    """(m, m_star, true theta) of random scenes of 3 to 8 points, every point in view."""
    rng = np.random.default_rng(seed)
    for k in range(n_scenes):
        N = 3 + k % 6
        X = rng.uniform(1.5, 3.5, N)
        P = np.stack([X, rng.uniform(-.25, .25, N) * X, rng.choice([-1, 1], N) * rng.uniform(.15, .5, N)], 1)
        pose = np.array([rng.uniform(-2, .3), rng.uniform(-.4, .4), rng.uniform(-.4, .4)])
        yield normalize(points_in_camera(P, pose))[0], normalize(P)[0], -pose[2]


def _angle_err(theta, truth):
    return abs(math.degrees(math.remainder(theta - truth, 2 * math.pi)))


def test_outlier_desired_row_at_100_is_left_out():
    """Was: status ok, theta wrong by 154 deg (desired row 2 at (100, 100)).  A row beyond
    max_view (outside any field of view) is no visible point: the other three give the answer."""
    m, ms = normalize(points_in_camera(P4, POSE))[0], normalize(P4)[0]
    for img in (0, 1):
        for j in range(4):
            a, b = m.copy(), ms.copy()
            (a, b)[img][j] = (100.0, 100.0)
            e = estimate_motion(a, b)
            assert e.status == "ok" and _angle_err(e.theta, -0.3) < 1e-6 and e.depth_ratios[j] == 0, (img, j, e)
            _same(e, estimate_motion(m, ms, visible=np.arange(4) != j))
    old = estimate_motion(m, np.where(np.arange(4)[:, None] == 2, 100.0, ms), options=EstimatorOptions(max_view=1e6,
                                                                                                     outlier_residual=math.inf))
    assert old.status == "ok" and _angle_err(old.theta, -0.3) > 150  # the defect, with both tests off


def test_outlier_sweep_10_to_1e6_never_ok_and_wrong():
    """One outlier row of magnitude 10 to 1e6 (either image, any sign, any row): status ok
    only with the angle within 3 deg; two_point (3 points less one) only as the two inliers give."""
    n_cases = n_ok = 0
    for m, ms, th in _outlier_scenes(1, 24):
        cases = []
        for mag in 10.0 ** np.arange(1, 6.5, 0.5):
            for img in (0, 1):
                for sy, sz in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                    a, b = m.copy(), ms.copy()
                    (a, b)[img][len(cases) % len(m)] = (sy * mag, sz * mag)
                    cases.append((a, b))
        e = estimate_motion_batch(np.array([c[0] for c in cases]), np.array([c[1] for c in cases]))
        errs = np.array([_angle_err(t, th) for t in e.theta])
        assert not ((e.status == 0) & (errs > 3)).any(), (len(m), errs[e.status == 0].max())
        n_cases, n_ok = n_cases + len(cases), n_ok + (e.status == 0).sum()
        for k in np.flatnonzero(e.status == 1)[::9]:  # two_point: the two inliers' answer
            a, b = cases[k]
            _same(e.item(k), estimate_motion(a, b, visible=(np.abs(a).max(1) <= 5) & (np.abs(b).max(1) <= 5)))
    assert n_cases > 2000 and n_ok > 0.75 * n_cases  # mostly the inliers' answer, not a blanket refusal


def test_moderate_outlier_is_dropped_or_refused():
    """An outlier inside the view (~250 px off) is found by its residual: with 6 points the one
    refit without it is the answer; with 3 the answer is degenerate (reason outlier).  (One
    moved along its epipolar line fits as another depth: no residual can see it.)"""
    rng = np.random.default_rng(0)
    X = rng.uniform(1.5, 3.5, 6)
    P = np.stack([X, rng.uniform(-.25, .25, 6) * X, rng.choice([-1, 1], 6) * rng.uniform(.15, .5, 6)], 1)
    m, ms = normalize(points_in_camera(P, POSE))[0], normalize(P)[0]
    a = m.copy()
    a[4] += (0.3, -0.2)
    off = estimate_motion(a, ms, options=EstimatorOptions(outlier_residual=math.inf))
    assert off.status == "ok" and _angle_err(off.theta, -0.3) > 15  # the defect: ok and 19.5 deg off
    e = estimate_motion(a, ms)
    assert e.status == "ok" and _angle_err(e.theta, -0.3) < 1e-6 and e.depth_ratios[4] == 0 and e.depth_ratios[3] > 0
    _same(e, estimate_motion(m, ms, visible=np.arange(6) != 4))
    _same(e, estimate_motion_batch(a[None], ms[None]), 0)
    e3 = estimate_motion(a[2:5], ms[2:5], prev_theta=0.1)
    assert e3.status == "degenerate" and e3.message.startswith("outlier") and e3.theta == 0.1
    _check_contract(e3, 0.1)
    _same(e3, estimate_motion_batch(a[None, 2:5], ms[None, 2:5], prev_theta=0.1), 0)


def test_outlier_test_leaves_inliers_alone():
    """Noisy inlier data (0.3 px, hidden points, prev_theta): the same answers, bit for bit, as
    with both outlier tests off; the closed form is never touched."""
    rng = np.random.default_rng(8)
    m, ms, th = map(np.array, zip(*[(a, b, t) for a, b, t in _outlier_scenes(2, 60) if len(a) == 6]))
    m, ms = m + rng.normal(0, 4e-4, m.shape), ms + rng.normal(0, 4e-4, ms.shape)
    vis, prev = rng.random(m.shape[:2]) > 0.15, th + 0.02
    off = EstimatorOptions(max_view=1e6, outlier_residual=math.inf)
    for refine in (True, False):
        e, o = estimate_motion_batch(m, ms, vis, prev, refine=refine), estimate_motion_batch(m, ms, vis, prev, refine=refine,
                                                                                           options=off)
        for k in range(len(m)):
            _same(e.item(k), o, k)


# ----------------------------------------------------------------------------- property-based
@st.composite
def feature_sets(draw, n=None):
    """(m, m_star, visible, prev): a scene's images or random coordinates, with some entries
    huge / non-finite, or one image collapsed (within 0 to 1e-3)."""
    n = draw(st.integers(2, 8)) if n is None else n
    if draw(st.booleans()):
        rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
        X = rng.uniform(1.2, 4, n)
        P = np.stack([X, rng.uniform(-.4, .4, n) * X / 2.5, rng.choice([-1, 1], n) * rng.uniform(.05, .5, n)], 1)
        pose = np.array([rng.uniform(-2, .5), rng.uniform(-.5, .5), rng.uniform(-.5, .5)])
        m, ms = normalize(points_in_camera(P, pose))[0], normalize(P)[0]
    else:
        coords = st.floats(-2.0, 2.0, allow_nan=False)
        m = np.array(draw(st.lists(coords, min_size=2 * n, max_size=2 * n))).reshape(n, 2)
        ms = np.array(draw(st.lists(coords, min_size=2 * n, max_size=2 * n))).reshape(n, 2)
    for img, j, d, v in draw(st.lists(st.tuples(st.integers(0, 1), st.integers(0, n - 1), st.integers(0, 1),
                                                st.sampled_from(SPECIALS)), max_size=3)):
        (m, ms)[img][j, d] = v
    collapse = draw(st.sampled_from([None, 0, 1, None]))
    if collapse is not None:
        x = (m, ms)[collapse]
        x[:] = x[0] + draw(st.sampled_from([0.0, 1e-9, 1e-4, 1e-3])) * np.linspace(-1, 1, 2 * n).reshape(n, 2)
    visible = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n))) | draw(st.booleans())
    prev = draw(st.one_of(st.none(), st.floats(-4, 4), st.sampled_from([math.nan, math.inf, 1e300])))
    return m, ms, visible, prev


@settings(max_examples=800, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(feature_sets(), st.booleans())
def test_property_never_raises_and_ok_means_finite(case, refine):
    m, ms, visible, prev = case
    e = estimate_motion(m, ms, visible, prev, refine=refine)
    event(f"{e.status}: {e.message[:30]}")
    _check_contract(e, prev)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(2, 8).flatmap(lambda n: st.lists(feature_sets(n), min_size=1, max_size=3)), st.booleans())
def test_property_batch_row_equals_single(rows, refine):
    B = 33  # from PARALLEL_MIN_ROWS rows up: the parallel build; fewer: the serial one
    idx = np.arange(B) % len(rows)
    m, ms = np.array([rows[i][0] for i in idx]), np.array([rows[i][1] for i in idx])
    vis = np.array([rows[i][2] for i in idx])
    prev = np.array([np.nan if rows[i][3] is None else rows[i][3] for i in idx])
    big, small = estimate_motion_batch(m, ms, vis, prev, refine=refine), estimate_motion_batch(
        m[:len(rows)], ms[:len(rows)], vis[:len(rows)], prev[:len(rows)], refine=refine)
    for k in range(B):
        e = estimate_motion(m[k], ms[k], vis[k], rows[idx[k]][3], refine=refine)
        _same(e, big, k)
        if k < len(rows):
            _same(e, small, k)


_FIELDS = {"z_min": ("(0, 1]", 0, 1), "tol_rank": ("[0, 1]", 0, 1), "tol_vert": ("[0, 1]", 0, 1),
           "noise_tol": ("[0, 1]", 0, 1), "doubt_dtheta": ("[0, pi]", 0, math.pi), "doubt_ratio": ("[0, 1]", 0, 1),
           "noise_sigma": ("(0, 1)", 0, 1), "select_alpha": ("[1e-15, 1)", 1e-15, 1), "min_spread": ("[0, inf)", 0, math.inf),
           "max_iter": ("int", 1, 300), "n_refs": ("int", 1, 64), "model_selection": ("bool", 0, 0),
           "max_view": ("(0, 1e6]", 0, 1e6), "outlier_residual": ("(0, inf]", 0, math.inf)}


def _valid(name, v):
    """The documented ranges, written out independently of core.py."""
    kind, lo, hi = _FIELDS[name]
    if kind == "bool":
        return isinstance(v, (bool, np.bool_))
    if name == "noise_sigma" and v is None:
        return True
    if isinstance(v, (bool, np.bool_)):
        return False
    if kind == "int":
        return isinstance(v, (int, np.integer)) and lo <= v <= hi
    if not isinstance(v, (int, float, np.integer, np.floating)):
        return False
    try:
        x = float(v)
    except OverflowError:
        x = math.inf
    ok_lo = lo < x if kind[0] == "(" else lo <= x
    ok_hi = x <= hi if kind[-1] == "]" else x < hi
    return (math.isfinite(x) or kind == "(0, inf]" and x == math.inf) and ok_lo and ok_hi


_ANY = st.one_of(st.none(), st.booleans(), st.integers(-3, 400), st.integers(), st.floats(), st.floats(0, 1),
                 st.floats(0, 1e-14), st.text(max_size=2), st.just([0.5]), st.just(np.float32(0.25)), st.just(np.int64(7)))


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(sorted(_FIELDS)), _ANY, max_size=4))
def test_property_options_valid_or_named_error(kw):
    try:
        o = EstimatorOptions(**kw)
    except (TypeError, ValueError) as err:
        event("refused")
        bad = [k for k in kw if not _valid(k, kw[k])]
        assert bad, (kw, err)
        assert any(str(err).startswith(f"{k} must be ") for k in bad), (kw, err)
        return
    assert all(_valid(k, v) for k, v in kw.items()), kw
    assert all(_valid(k, getattr(o, k)) for k in _FIELDS)
    _check_contract(estimate_motion(M3, MS3, options=o))

