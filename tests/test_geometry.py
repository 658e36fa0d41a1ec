"""Camera (Sec. II) and kinematics against hand-derived cases."""
import numpy as np
import pytest

from vservo_gym.vision.camera import CameraIntrinsics, in_field_of_view, normalize, points_in_camera, rot_z
from vservo_gym.sim.kinematics import RobotLimits, integrate_arc, limit_command

CAM = CameraIntrinsics(fu=700.0, fv=650.0, u0=340.0, v0=210.0, width=680, height=420)


def test_projection_hand_case():
    # Camera at (1, 0) facing +y*: the point (1, 2, 0.5) of F* is 2 m straight ahead, 0.5 m up.
    P = points_in_camera(np.array([[1.0, 2.0, 0.5]]), np.array([1.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(P, [[2.0, 0.0, 0.5]], atol=1e-12)
    m, X = normalize(P)
    np.testing.assert_allclose(m, [[0.0, 0.25]], atol=1e-12)
    # z up, v down: a point above the optical axis appears above the principal point.
    np.testing.assert_allclose(CAM.to_pixels(m), [[340.0, 210.0 - 650.0 * 0.25]], atol=1e-9)


def test_point_to_the_left_is_left_in_image():
    m, _ = normalize(points_in_camera(np.array([[2.0, 0.5, 0.0]]), np.zeros(3)))
    assert CAM.to_pixels(m)[0, 0] < CAM.u0


def test_pixel_normalized_roundtrip_and_matrix():
    rng = np.random.default_rng(0)
    m = rng.normal(size=(50, 2))
    np.testing.assert_allclose(CAM.to_normalized(CAM.to_pixels(m)), m, atol=1e-12)
    # p = A m with m = [1, y, z] (Eq. 3) agrees with to_pixels
    p = (CAM.A @ np.column_stack([np.ones(50), m]).T).T
    np.testing.assert_allclose(p[:, 1:], CAM.to_pixels(m))


def test_points_in_camera_matches_rotation_form_of_eq7():
    rng = np.random.default_rng(1)
    P_star = rng.normal(size=(6, 3))
    pose = np.array([0.3, -0.7, 0.9])
    # Eq. (7): P = R(theta) P* + T with theta = -h, T = -R(h)^T [x, y, 0]
    R = rot_z(-pose[2])
    T = -rot_z(pose[2]).T @ np.array([pose[0], pose[1], 0.0])
    np.testing.assert_allclose(points_in_camera(P_star, pose), P_star @ R.T + T, atol=1e-12)


def test_batched_projection_equals_loop():
    rng = np.random.default_rng(2)
    P_star = rng.normal(size=(5, 3))
    poses = rng.normal(size=(7, 3))
    batched = points_in_camera(P_star, poses)
    for b in range(7):
        np.testing.assert_allclose(batched[b], points_in_camera(P_star, poses[b]))


def test_symmetric_scene_gives_symmetric_image():
    pts = np.array([[2.0, 0.4, -0.3], [2.0, -0.4, -0.3], [3.0, 0.7, 0.2], [3.0, -0.7, 0.2]])
    m, _ = normalize(points_in_camera(pts, np.zeros(3)))
    uv = CAM.to_pixels(m)
    np.testing.assert_allclose(uv[0::2, 0] - CAM.u0, -(uv[1::2, 0] - CAM.u0))
    np.testing.assert_allclose(uv[0::2, 1], uv[1::2, 1])
    # mirrored pose (y -> -y, h -> -h) mirrors the image
    pose = np.array([-1.0, 0.3, 0.2])
    a = CAM.to_pixels(normalize(points_in_camera(pts, pose))[0])
    b = CAM.to_pixels(normalize(points_in_camera(pts, pose * [1, -1, -1]))[0])
    np.testing.assert_allclose(a[[0, 2], 0] - CAM.u0, -(b[[1, 3], 0] - CAM.u0), atol=1e-9)


def test_visibility_at_image_bounds():
    cam = CameraIntrinsics(fu=700.0, fv=700.0, u0=390.0, v0=291.0, width=780, height=582, margin_px=(30.0, 0.0))
    uv = np.array([[30.0, 100.0], [29.99, 100.0], [750.0, 100.0], [750.01, 100.0], [400, 0.0], [400, 582.0], [400, 582.01]])
    vis = in_field_of_view(uv, np.ones(7), cam)
    assert vis.tolist() == [True, False, True, False, True, True, False]
    assert not in_field_of_view(np.array([[390.0, 291.0]]), np.array([-1.0]), cam)[0]  # behind


def test_behind_camera_normalizes_to_zero_not_nan():
    m, X = normalize(np.array([[-1.0, 0.2, 0.3], [0.0, 1.0, 1.0]]))
    assert np.isfinite(m).all() and (m == 0).all()


@pytest.mark.parametrize("w", [0.0, 1e-9, 0.3, -2.0])
@pytest.mark.parametrize("offset", [0.0, 0.13])
def test_exact_arc_matches_fine_euler(w, offset):
    pose0 = np.array([0.2, -0.1, 0.4])
    v, dt = 0.8, 0.5
    exact = integrate_arc(pose0, v, w, dt, offset)
    # fine Euler of the base, then the camera offset
    bx, by, h = pose0[0] - offset * np.cos(pose0[2]), pose0[1] - offset * np.sin(pose0[2]), pose0[2]
    n = 20000
    for _ in range(n):
        bx += v * np.cos(h) * dt / n
        by += v * np.sin(h) * dt / n
        h += w * dt / n
    euler = np.array([bx + offset * np.cos(h), by + offset * np.sin(h), h])
    np.testing.assert_allclose(exact, euler, atol=1e-4)


def test_arc_quarter_circle():
    out = integrate_arc(np.zeros(3), v=1.0, w=np.pi / 2, dt=1.0)
    r = 2 / np.pi
    np.testing.assert_allclose(out, [r, r, np.pi / 2], atol=1e-12)


def test_limits_clip_speed_then_acceleration():
    lim = RobotLimits(v_max=1.0, w_max=1.0, a_v_max=0.5, a_w_max=2.0)
    out = limit_command(np.array([[5.0, -5.0]]), np.array([[0.9, 0.0]]), lim, dt=0.1)
    np.testing.assert_allclose(out, [[0.95, -0.2]])
    with pytest.raises(ValueError, match="v_max"):
        RobotLimits(v_max=0.0)
