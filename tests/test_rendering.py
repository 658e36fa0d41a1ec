"""Tests of vservo_gym.envs.rendering.render_frame (pure drawing function)."""
from __future__ import annotations

import time

import numpy as np
import pytest

from vservo_gym.vision.camera import CameraIntrinsics, normalize, points_in_camera
from vservo_gym.envs.rendering import (
    MAP_W,
    PALETTE,
    PANEL_H,
    feature_color,
    frame_shape,
    image_to_panel,
    render_frame,
)

CAM = CameraIntrinsics(fu=700.0, fv=700.0, u0=390.0, v0=240.0, width=780, height=480,
                       margin_px=(30.0, 0.0))
PTS = np.array([[2.0, 0.3, -0.4], [2.5, -0.2, -0.3], [3.0, 0.5, 0.2], [2.2, -0.6, 0.1]])
EXT = (-5.0, 1.5, -3.0, 3.0)
BG = np.array([250, 250, 250])


def _uv(pose, pts=PTS, cam=CAM):
    m, _ = normalize(points_in_camera(pts, np.asarray(pose, float)))
    return cam.to_pixels(m)


def _render(pose=(-2.0, -0.3, 0.2), uv=None, visible=None, uvd=None, trail=None, pts=PTS,
            cam=CAM, ext=EXT, text="t = 1.0 s"):
    n = len(pts)
    uv = _uv(pose, pts, cam) if uv is None else uv
    uvd = _uv((0, 0, 0), pts, cam) if uvd is None else uvd
    visible = np.ones(n, bool) if visible is None else visible
    trail = np.zeros((0, 2)) if trail is None else trail
    return render_frame(cam, pts, np.asarray(pose, float), trail, uv, visible, uvd, text=text,
                        map_extent=ext)


def _left_w(img):
    return img.shape[1] - MAP_W


def test_shape_dtype_constant_and_even():
    shapes = set()
    rng = np.random.default_rng(0)
    for k in range(12):
        n = int(rng.integers(2, 17))
        pts = np.column_stack([rng.uniform(1, 4, n), rng.uniform(-1, 1, n), rng.uniform(-0.5, 0.5, n)])
        pose = (rng.uniform(-4, 0), rng.uniform(-1, 1), rng.uniform(-0.5, 0.5))
        trail = rng.normal(size=(int(rng.integers(0, 40)), 2))
        ext = EXT if k % 2 else None
        img = _render(pose=pose, pts=pts, trail=trail, ext=ext, text="a\nb" * k)
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
        shapes.add(img.shape)
    assert shapes == {frame_shape(CAM)}
    h, w, _ = frame_shape(CAM)
    assert h == PANEL_H and h % 2 == 0 and w % 2 == 0
    # an odd-sized camera still gives even dimensions
    odd = CameraIntrinsics(fu=500.0, fv=500.0, u0=320.0, v0=240.0, width=641, height=479)
    img = _render(cam=odd, uv=np.full((4, 2), 100.0), uvd=np.full((4, 2), 200.0))
    assert img.shape[0] % 2 == 0 and img.shape[1] % 2 == 0 and img.shape == frame_shape(odd)


def test_visible_feature_drawn_at_its_pixel():
    uv = np.array([[200.0, 100.0], [600.0, 380.0], [-50.0, 10.0], [400.0, 50.0]])
    uvd = np.full((4, 2), np.nan)
    img = _render(uv=uv, uvd=uvd, visible=np.array([True, True, True, False]))
    lw = _left_w(img)
    for i in (0, 1):
        col = int(round(uv[i, 0] * lw / CAM.width))
        row = int(round(uv[i, 1] * PANEL_H / CAM.height))
        assert np.allclose(image_to_panel(CAM, uv[i]), (uv[i, 0] * lw / CAM.width, uv[i, 1] * PANEL_H / CAM.height))
        px = img[row, col].astype(int)
        assert np.abs(px - BG).max() > 50, f"feature {i} not drawn at ({col}, {row})"
        assert np.abs(px - np.array(feature_color(i))).max() < 30, "wrong colour"
    # the same spots are background when nothing is drawn
    empty = _render(uv=np.full((4, 2), np.nan), uvd=uvd)
    for i in (0, 1):
        c, r = np.round(image_to_panel(CAM, uv[i])).astype(int)
        assert np.abs(empty[r, c].astype(int) - BG).max() < 5


def test_invisible_feature_not_drawn():
    uv = np.array([[200.0, 100.0], [600.0, 380.0], [300.0, 300.0], [400.0, 50.0]])
    uvd = np.full((4, 2), np.nan)
    vis = np.array([True, False, True, False])
    a = _render(uv=uv, uvd=uvd, visible=vis)
    # drawing only the visible ones by hand must give the identical image
    uv_only = uv.copy()
    uv_only[~vis] = np.nan
    b = _render(uv=uv_only, uvd=uvd, visible=np.ones(4, bool))
    assert np.array_equal(a, b)
    c, r = np.round(image_to_panel(CAM, uv[1])).astype(int)
    assert np.abs(a[r, c].astype(int) - BG).max() < 5
    # and turning it visible does change the image there
    d = _render(uv=uv, uvd=uvd, visible=np.ones(4, bool))
    assert np.abs(d[r, c].astype(int) - BG).max() > 50


def test_desired_diamond_is_hollow_and_coloured():
    uvd = np.array([[200.0, 100.0], [600.0, 380.0], [300.0, 300.0], [400.0, 50.0]])
    img = _render(uv=np.full((4, 2), np.nan), uvd=uvd)
    c, r = np.round(image_to_panel(CAM, uvd[0])).astype(int)
    assert np.abs(img[r, c].astype(int) - BG).max() < 5          # centre empty
    ring = img[r - 9:r + 10, c - 9:c + 10].reshape(-1, 3).astype(int)
    assert (np.abs(ring - np.array(feature_color(0))).max(axis=1) < 40).any()


def test_margin_shaded():
    img = _render(uv=np.full((4, 2), np.nan), uvd=np.full((4, 2), np.nan))
    lw = _left_w(img)
    mid = PANEL_H // 2
    assert np.abs(img[mid, 10].astype(int) - BG).max() > 10
    assert np.abs(img[mid, lw - 10].astype(int) - BG).max() > 10
    nomargin = CameraIntrinsics(fu=700.0, fv=700.0, u0=390.0, v0=240.0, width=780, height=480)
    img2 = _render(cam=nomargin, uv=np.full((4, 2), np.nan), uvd=np.full((4, 2), np.nan))
    assert np.abs(img2[mid, 10].astype(int) - BG).max() < 5


def _robot_centroid(img, pose):
    """Centroid (col, row) of the dark robot pixels on the map panel."""
    lw = _left_w(img)
    ref = _render(pose=(np.nan, np.nan, np.nan))[:, lw:]
    m = img[:, lw:]
    mask = (m.max(axis=2) < 80) & (ref.max(axis=2) >= 80)
    assert mask.sum() > 20
    r, c = np.nonzero(mask)
    return c.mean(), r.mean()


def test_robot_moves_on_map():
    p0, p1 = (-2.0, 0.0, 0.0), (-1.0, 0.0, 0.0)
    a, b = _render(pose=p0), _render(pose=p1)
    lw = _left_w(a)
    assert not np.array_equal(a[:, lw:], b[:, lw:])
    # x* up the page: larger x -> smaller row; y* left: larger y -> smaller column
    ca, cb = _robot_centroid(a, p0), _robot_centroid(b, p1)
    assert cb[1] < ca[1] - 20 and abs(cb[0] - ca[0]) < 3
    p2 = (-2.0, 1.0, 0.0)
    cc = _robot_centroid(_render(pose=p2), p2)
    assert cc[0] < ca[0] - 20 and abs(cc[1] - ca[1]) < 3


def test_heading_changes_map():
    a = _render(pose=(-2.0, 0.0, 0.0))
    b = _render(pose=(-2.0, 0.0, 0.6))
    lw = _left_w(a)
    assert not np.array_equal(a[:, lw:], b[:, lw:])


def test_map_features_orientation():
    pts = np.array([[0.0, 2.0, 0.0], [0.0, -2.0, 0.0], [-3.0, 0.0, 0.0]])
    img = _render(pose=(np.nan,) * 3, pts=pts, uv=np.full((3, 2), np.nan), uvd=np.full((3, 2), np.nan))
    m = img[:, _left_w(img):].astype(int)

    def where(i):
        mask = np.abs(m - np.array(feature_color(i))).max(axis=2) < 20
        assert mask.sum() > 5
        r, c = np.nonzero(mask)
        return c.mean(), r.mean()

    (c0, r0), (c1, r1), (_, r2) = where(0), where(1), where(2)
    assert c0 < c1 - 50 and abs(r0 - r1) < 2     # +y left of -y
    assert r2 > r0 + 50                          # smaller x lower on the page


def test_trail_drawn():
    trail = np.linspace([-4.0, -2.0], [-1.0, 2.0], 30)
    a = _render(trail=trail)
    b = _render(trail=np.zeros((0, 2)))
    lw = _left_w(a)
    assert not np.array_equal(a[:, lw:], b[:, lw:])
    assert np.array_equal(a[:, :lw], b[:, :lw])


def test_non_finite_and_off_image_inputs_do_not_crash():
    bad = np.array([[np.nan, 1.0], [np.inf, -np.inf], [1e30, -1e30], [-5e3, 9e9]])
    shape = frame_shape(CAM)
    cases = [
        dict(uv=bad, uvd=bad),
        dict(pose=(np.nan, 0.0, 0.0), uv=bad),
        dict(pose=(1e12, -1e12, np.inf), uv=bad),
        dict(trail=np.array([[np.nan, np.nan], [0.0, 0.0], [np.inf, 1.0], [1e20, 3.0], [-1.0, 0.5]])),
        dict(pts=np.array([[np.nan, 0.0, 0.0], [2.0, np.inf, 0.0], [1e25, 0.0, 0.0]]),
             uv=bad[:3], uvd=bad[:3], ext=None),
        dict(ext=(np.nan, 1.0, 0.0, 1.0)),
        dict(ext=(1.0, 1.0, 0.0, 1.0)),
        dict(visible=np.array([True, True])),   # short mask: missing entries are invisible
        dict(trail=np.array([[-1.0, 0.0]])),
    ]
    for kw in cases:
        img = _render(**kw)
        assert img.shape == shape and img.dtype == np.uint8
    # off-image (finite) pixels are skipped: image equals the no-feature image
    off = np.array([[-100.0, 10.0], [900.0, 10.0], [10.0, -60.0], [10.0, 600.0]])
    a = _render(uv=off, uvd=off)
    b = _render(uv=np.full((4, 2), np.nan), uvd=np.full((4, 2), np.nan))
    lw = _left_w(a)
    assert np.array_equal(a[:, :lw], b[:, :lw])


@pytest.mark.parametrize("n", [2, 16])
def test_palette_covers_n_features(n):
    assert len(set(PALETTE)) == len(PALETTE) >= 16
    pts = np.column_stack([np.linspace(1.5, 3, n), np.linspace(-0.5, 0.5, n), np.full(n, -0.3)])
    img = _render(pts=pts, pose=(-1.0, 0.0, 0.0))
    assert img.shape == frame_shape(CAM)


def test_render_is_fast():
    trail = np.linspace([-4.0, -1.0], [-1.0, 0.0], 500)
    _render(trail=trail)
    t0 = time.perf_counter()
    for _ in range(50):
        _render(trail=trail)
    dt = (time.perf_counter() - t0) / 50
    assert dt < 0.02, f"{dt * 1e3:.1f} ms per frame"
