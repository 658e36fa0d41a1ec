"""vservo_gym.core.geometry: the compiled and numpy forms agree bit for bit, and agree with
the camera model of Eqs. (3)-(5)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from vservo_gym.core.geometry import (image_box, in_view, in_view_one, project, project_one, wrap, wrap_angle,
                                      wrap_angle_atan2, wrap_atan2)
from vservo_gym.vision.camera import CameraIntrinsics

CAM = CameraIntrinsics(fu=800.0, fv=790.0, u0=390.0, v0=291.0, width=780, height=582, margin_px=(30.0, 4.0))
BOX = image_box(CAM.fu, CAM.fv, CAM.u0, CAM.v0, CAM.width, CAM.height, CAM.margin_px)
MIN_DEPTH = 0.2


@njit(cache=True)
def _wrap_all(a):
    out = np.empty_like(a)
    for i in range(a.size):
        out[i] = wrap(a[i])
    return out


@njit(cache=True)
def _wrap_atan2_all(a):
    out = np.empty_like(a)
    for i in range(a.size):
        out[i] = wrap_atan2(a[i])
    return out


@njit(cache=True)
def _project_all(P, pose, min_depth, box):
    """The kernel's loop: c, s once per pose, then each point projected and tested."""
    n = P.shape[0]
    X, m, ok = np.empty(n), np.empty((n, 2)), np.empty(n, np.bool_)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    for j in range(n):
        X[j], m[j, 0], m[j, 1] = project_one(P[j, 0], P[j, 1], P[j, 2], pose[0], pose[1], c, s, min_depth)
        ok[j] = in_view_one(X[j], m[j, 0], m[j, 1], min_depth, box[0], box[1], box[2], box[3])
    return X, m, ok


def _bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(st.lists(finite, min_size=1, max_size=20))
def test_wrap_compiled_equals_numpy_bitwise(angles):
    a = np.array(angles)
    np.testing.assert_array_equal(_bits(_wrap_all(a)), _bits(wrap_angle(a)))


def test_wrap_fast_cases_equal_python_modulo_at_their_edges():
    """wrap writes out Python's % for -2 pi < a + pi < 2 pi: its edges (a + pi = 0, +-0.0,
    +-2 pi and the floats next to them) and a dense sweep give the same bits as the modulo."""
    edges = [-3 * math.pi, -math.pi, 0.0, -0.0, math.pi, 3 * math.pi, -2 * math.pi, 2 * math.pi]
    a = np.array([x for e in edges for x in (np.nextafter(e, -np.inf), e, np.nextafter(e, np.inf))]
                 + list(np.random.default_rng(0).uniform(-10.0, 10.0, 20000)) + [np.nan, np.inf, -np.inf, 1e300])
    with np.errstate(invalid="ignore"):  # inf % x is nan
        expected = (a + math.pi) % (2.0 * math.pi) - math.pi  # numpy's float %: Python's semantics
    got = _wrap_all(a)
    np.testing.assert_array_equal(_bits(got), _bits(expected))


@settings(max_examples=40, deadline=None)
@given(st.lists(finite, min_size=1, max_size=20))
def test_wrap_atan2_compiled_equals_numpy_bitwise(angles):
    a = np.array(angles)
    got = wrap_angle_atan2(a)
    np.testing.assert_array_equal(_bits(_wrap_atan2_all(a)), _bits(got))
    assert np.all(np.abs(wrap_angle(got - wrap_angle(a))) <= 1e-12 * (1 + np.abs(a)))  # the same angle, other rounding
    assert np.all(np.abs(got) <= math.pi)


def test_wrap_conventions_differ_at_pi_and_in_small_angles():
    assert wrap_angle_atan2(math.pi) == math.pi and wrap_angle(math.pi) == -math.pi
    assert wrap_angle_atan2(1e-10) == 1e-10 and wrap_angle(1e-10) != 1e-10  # (a + pi) - pi rounds a small angle


def test_wrap_edges():
    pi = math.pi
    edges = np.array([pi, -pi, 0.0, -0.0, 3 * pi, -3 * pi, 2 * pi, 1e6 * pi, -1e6 * pi + 0.5, pi - 1e-9,
                      -pi + 1e-9, np.nextafter(pi, 0)])
    got = wrap_angle(edges)
    np.testing.assert_array_equal(_bits(_wrap_all(edges)), _bits(got))
    assert got[0] == -pi and got[1] == -pi  # [-pi, pi): +pi and -pi both go to -pi
    assert _bits(got[3]) == _bits(0.0)  # -0.0 comes back as +0.0 (as the simulator always had it)
    np.testing.assert_allclose(got[9:11], [pi - 1e-9, -pi + 1e-9], rtol=0, atol=1e-15)
    assert got[11] == -pi  # one ulp below pi: a + pi rounds to 2 pi
    assert np.all((got >= -pi) & (got < pi))
    assert wrap_angle(-pi / 2) == -pi / 2 and isinstance(wrap_angle(1.0), np.floating)


coord = st.floats(-20.0, 20.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(coord, coord, coord), min_size=1, max_size=12), st.tuples(coord, coord, st.floats(-7.0, 7.0)))
def test_projection_and_view_compiled_equal_numpy_bitwise(points, pose):
    P, pose = np.array(points), np.array(pose)
    X, m, ok = _project_all(P, pose, MIN_DEPTH, BOX)
    Xn, mn = project(P, pose, MIN_DEPTH)
    np.testing.assert_array_equal(_bits(X), _bits(Xn))
    np.testing.assert_array_equal(_bits(m), _bits(mn))
    np.testing.assert_array_equal(ok, in_view(Xn, mn, BOX, MIN_DEPTH))


def test_projection_matches_camera_pixels_of_eq3():
    # camera at (1, 0) facing +y*: the point (1, 2, 0.5) is 2 m ahead, 0.5 m up, on the optical axis
    X, m = project(np.array([[1.0, 2.0, 0.5], [0.5, 3.0, 0.0]]), np.array([1.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(X, [2.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(m, [[0.0, 0.25], [0.5 / 3.0, 0.0]], atol=1e-12)
    # a point to the left (y > 0) and above (z > 0) appears left of and above the principal point
    np.testing.assert_allclose(CAM.to_pixels(m), [[390.0, 291.0 - 790.0 * 0.25], [390.0 - 800.0 / 6, 291.0]], atol=1e-9)


def test_batched_pose_and_scene_shapes():
    rng = np.random.default_rng(0)
    P, poses = rng.normal(size=(5, 3)) + [4, 0, 0], rng.normal(size=(3, 3)) * 0.3
    X, m = project(P, poses)
    assert X.shape == (3, 5) and m.shape == (3, 5, 2)
    for b in range(3):
        Xb, mb = project(P, poses[b])
        np.testing.assert_array_equal(X[b], Xb)
        np.testing.assert_array_equal(m[b], mb)
    Xs, ms = project(np.broadcast_to(P, (3, 5, 3)), poses)
    np.testing.assert_array_equal(ms, m)
    with pytest.raises(ValueError, match="pose must be"):
        project(P, np.zeros(2))


def test_points_at_min_depth_and_behind_are_out_and_zero():
    P = np.array([[MIN_DEPTH, 0.0, 0.0], [np.nextafter(MIN_DEPTH, 1), 0.0, 0.0], [-1.0, 0.5, 0.5], [0.0, 1.0, 1.0]])
    X, m = project(P, np.zeros(3), MIN_DEPTH)
    assert in_view(X, m, BOX, MIN_DEPTH).tolist() == [False, True, False, False]
    assert np.all(m[[0, 2, 3]] == 0.0) and np.all(np.isfinite(m))
    Xc, mc, okc = _project_all(P, np.zeros(3), MIN_DEPTH, BOX)
    np.testing.assert_array_equal(_bits(mc), _bits(m))
    assert okc.tolist() == [False, True, False, False]


def test_box_edges_are_inclusive():
    y_lo, y_hi, z_lo, z_hi = BOX
    ys = np.array([y_lo, y_hi, np.nextafter(y_lo, -1), np.nextafter(y_hi, 1), 0.0, 0.0, 0.0, 0.0])
    zs = np.array([0.0, 0.0, 0.0, 0.0, z_lo, z_hi, np.nextafter(z_lo, -1), np.nextafter(z_hi, 1)])
    X = np.ones_like(ys)
    expect = [True, True, False, False, True, True, False, False]
    assert in_view(X, np.stack([ys, zs], -1), BOX, MIN_DEPTH).tolist() == expect
    assert [in_view_one(1.0, y, z, MIN_DEPTH, *BOX) for y, z in zip(ys, zs)] == expect


def test_image_box_is_the_margin_shrunk_image_in_pixels():
    # the box's edges map back (Eq. 3) onto the pixel columns mu and width - mu, rows mv and height - mv
    u = CAM.to_pixels(np.array([[BOX[0], BOX[2]], [BOX[1], BOX[3]]]))
    np.testing.assert_allclose(u, [[CAM.width - 30.0, CAM.height - 4.0], [30.0, 4.0]], atol=1e-9)
    np.testing.assert_array_equal(CAM.image_box(), BOX)
    with pytest.raises(ValueError, match="focal lengths"):
        image_box(0.0, 1.0, 0.0, 0.0, 10, 10)
    with pytest.raises(ValueError, match="margin_px"):
        image_box(1.0, 1.0, 0.0, 0.0, 10, 10, (1.0,))


def test_field_of_view_agrees_with_the_camera_pixel_test():
    rng = np.random.default_rng(1)
    P = np.column_stack([rng.uniform(-1, 8, 400), rng.uniform(-3, 3, 400), rng.uniform(-2, 2, 400)])
    X, m = project(P, np.array([0.3, -0.2, 0.1]), MIN_DEPTH)
    uv = CAM.to_pixels(m)
    mu, mv = CAM.margin_px
    pixel_test = (X > MIN_DEPTH) & (uv[:, 0] >= mu) & (uv[:, 0] <= CAM.width - mu) & (uv[:, 1] >= mv) & (
        uv[:, 1] <= CAM.height - mv)
    assert 50 < pixel_test.sum() < 350  # both sides of every edge are sampled
    np.testing.assert_array_equal(in_view(X, m, BOX, MIN_DEPTH), pixel_test)


def test_projection_equals_the_camera_frame_transform_then_eq4_bitwise():
    from vservo_gym.vision.camera import normalize, points_in_camera

    rng = np.random.default_rng(2)
    P, poses = rng.normal(size=(30, 3)) * 3, rng.normal(size=(4, 3))
    X, m = project(P, poses)
    m_cam, X_cam = normalize(points_in_camera(P, poses))
    front = X > 0
    assert 0 < front.sum() < front.size
    np.testing.assert_array_equal(_bits(X), _bits(X_cam))
    np.testing.assert_array_equal(_bits(m[front]), _bits(m_cam[front]))


def test_the_complex_exponential_spelling_is_the_atan2_wrap_bit_for_bit():
    # np.angle(np.exp(1j a)), used before in tools and benchmarks, is wrap_angle_atan2 exactly
    a = np.random.default_rng(3).uniform(-50, 50, 2000)
    np.testing.assert_array_equal(_bits(np.angle(np.exp(1j * a))), _bits(wrap_angle_atan2(a)))


def test_directions_rotate_without_translation():
    from vservo_gym.core.geometry import points_in_camera, to_camera_one

    h = 0.7
    X, Y = to_camera_one(0.3, -0.4, 0.0, 0.0, math.cos(h), math.sin(h))
    P = points_in_camera(np.array([[0.3, -0.4, 0.0]]), np.array([0.0, 0.0, h]))[0]
    assert (_bits(X), _bits(Y)) == (_bits(P[0]), _bits(P[1]))
    assert math.isclose(math.hypot(X, Y), 0.5, rel_tol=1e-15)


def test_old_homes_still_export_the_one_functions():
    import vservo_gym.core.geometry as g
    from vservo_gym.sim import wrap_angle as sim_wrap
    from vservo_gym.vision import camera

    assert sim_wrap is g.wrap_angle and camera.points_in_camera is g.points_in_camera and camera.normalize is g.normalize


def test_planar_direction_unit_rows_and_none_at_the_goal():
    from vservo_gym.core.geometry import planar_direction

    p = np.array([[3.0, -4.0], [0.0, 0.0], [1e-10, 0.0], [-2.0, 0.0]])
    u, n = planar_direction(p)
    np.testing.assert_array_equal(n, [5.0, 0.0, 1e-10, 2.0])
    np.testing.assert_allclose(u, [[0.6, -0.8], [0, 0], [0, 0], [-1, 0]])
