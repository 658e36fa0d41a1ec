"""The camera-image renderer and the colour-threshold front-end (vservo_gym.vision.pixels)."""
import math

import cv2
import numpy as np
import pytest

from vservo_gym.vision.camera import CameraIntrinsics, normalize, points_in_camera
from vservo_gym.vision.pixels import (FrontendOptions, ImageOptions, LKTracker, disc_ellipses, extract, facing_normals,
                                      feature_colours, image_motion, render, render_batch, render_small, scaled_camera)

CAM = CameraIntrinsics(fu=800.0, fv=800.0, u0=390.0, v0=291.0, width=780, height=582)
BIG = CameraIntrinsics(fu=800.0, fv=800.0, u0=490.0, v0=391.0, width=980, height=782)  # CAM with 100 px more on each side
OPT = ImageOptions()
COLS = feature_colours(OPT, 4)
FRONT = np.array([[1.0, 0.0, 0.0]])


def at_pixel(u, v, X, cam=CAM):
    """The 3-D point at depth X that projects to (u, v)."""
    return np.array([[X, (cam.u0 - u) * X / cam.fu, (cam.v0 - v) * X / cam.fv]])


def projection(P, cam=CAM):
    m, _ = normalize(P)
    return cam.to_pixels(m)


def tilted(rng, k=1):
    n = np.column_stack([np.ones(k), rng.uniform(-0.8, 0.8, k), rng.uniform(-0.4, 0.4, k)])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_disc_is_drawn_where_it_projects():
    rng = np.random.default_rng(0)
    for _ in range(6):
        P = at_pixel(rng.uniform(100, 680), rng.uniform(100, 480), 2.0)
        n = tilted(rng)
        uv, vis, info = extract(render(P, n, CAM), CAM, COLS[:1])
        assert vis[0] and info["reason"] == ["ok"]
        assert np.abs(uv - projection(P)).max() < 0.3  # the true projection of the disc's centre
        centre, area, drawn = disc_ellipses(P, n, CAM)
        assert drawn[0] and np.abs(uv - centre).max() < 0.05  # the exact ellipse's centre
        assert info["area"][0] == pytest.approx(area[0], rel=0.01)


def test_size_shrinks_with_depth():
    areas = []
    for X in (1.0, 2.0, 4.0):
        _, vis, info = extract(render(at_pixel(300, 250, X), FRONT, CAM), CAM, COLS[:1])
        assert vis[0]
        assert info["area"][0] == pytest.approx(math.pi * (800 * 0.03 / X) ** 2, rel=0.01)
        areas.append(info["area"][0])
    assert areas[0] / areas[1] == pytest.approx(4, rel=0.02) and areas[1] / areas[2] == pytest.approx(4, rel=0.03)


def test_nearer_disc_hides_the_farther():
    n = np.tile(FRONT, (2, 1))
    hidden = np.vstack([at_pixel(400, 300, 3.0), at_pixel(400, 300, 1.5)])  # far disc (8 px) behind a near one (16 px)
    uv, vis, info = extract(render(hidden, n, CAM), CAM, COLS[:2])
    assert vis.tolist() == [False, True] and info["reason"][0] == "missing" and uv[0].tolist() == [0.0, 0.0]
    assert np.abs(uv[1] - projection(hidden[1:])[0]).max() < 0.3
    # painter's order follows depth, not the order of the features
    _, vis, _ = extract(render(hidden[::-1], n, CAM), CAM, COLS[:2])
    assert vis.tolist() == [True, False]
    for pair in ((0, 1), (0, 2)):  # 90 and 180 deg apart in hue (a blend of opposite hues is grey)
        o = ImageOptions(colours=tuple(tuple(COLS[i]) for i in pair))
        for shift in (8, 12, 16):  # partly hidden: flagged, and not visible when much of it is hidden
            P = np.vstack([at_pixel(400, 300, 3.0), at_pixel(400 - shift, 300, 2.0)])
            uv, vis, info = extract(render(P, n, CAM, o), CAM, COLS[list(pair)])
            alone, _, alone_info = extract(render(P[:1], n[:1], CAM, o), CAM, COLS[list(pair)])
            true_fraction = info["area"][0] / alone_info["area"][0]
            assert info["occluded"][0] and info["cut"][0] and vis[1]
            assert vis[0] == (info["fraction"][0] >= 0.8)
            assert info["fraction"][0] == pytest.approx(true_fraction, abs=0.15)
            if true_fraction < 0.6:
                assert not vis[0]


@pytest.mark.parametrize("side", ["left", "right", "top", "bottom"])
def test_border_cut(side):
    R = 12.0  # px, a frontal disc at 2 m
    for inside, expect in ((0.5, False), (0.7, False), (0.9, True), (0.95, True)):
        t = _cap_offset(inside)
        d = t * R  # the centre's distance inside the border
        u, v = {"left": (-0.5 + d, 291), "right": (779.5 - d, 291), "top": (390, -0.5 + d), "bottom": (390, 581.5 - d)}[side]
        uv, vis, info = extract(render(at_pixel(u, v, 2.0), FRONT, CAM), CAM, COLS[:1])
        assert vis[0] == expect, (side, inside, info)
        assert info["cut"][0] and info["fraction"][0] == pytest.approx(inside, abs=0.02)
        assert info["reason"][0] == ("ok" if expect else "cut")


def _cap_offset(fraction):
    """t such that a circle whose centre lies t radii inside a line has ``fraction`` of its area inside."""
    lo, hi = -1.0, 1.0
    for _ in range(60):
        t = 0.5 * (lo + hi)
        inside = 1 - (math.acos(t) - t * math.sqrt(1 - t * t)) / math.pi
        lo, hi = (t, hi) if inside < fraction else (lo, t)
    return t


def test_border_cut_tilted_discs_match_the_true_fraction():
    rng = np.random.default_rng(3)
    for _ in range(12):
        X = rng.uniform(1.5, 3.5)
        P, n = at_pixel(rng.uniform(-2, 8), rng.uniform(100, 480), X), tilted(rng)
        _, _, info = extract(render(P, n, CAM), CAM, COLS[:1])
        _, _, whole = extract(render(P, n, BIG), BIG, COLS[:1])
        true = info["area"][0] / whole["area"][0]
        if true > 0.5:
            assert info["fraction"][0] == pytest.approx(true, abs=0.03)


def test_behind_the_camera_or_crossing_min_depth_is_not_drawn():
    background = render(np.zeros((0, 3)), np.zeros((0, 3)), CAM)
    assert (background == 128).all()
    for P, n in (([[-2.0, 0.0, 0.0]], FRONT), ([[0.04, 0.0, 0.0]], FRONT),  # behind; in front but nearer than min_depth
                 ([[0.06, 0.01, 0.0]], [[0.0, 1.0, 0.0]])):  # centre beyond min_depth = 0.05, but the disc crosses it
        assert (render(np.array(P), np.array(n), CAM) == background).all()
        assert not disc_ellipses(np.array(P), np.array(n), CAM)[2][0]
    assert (render(np.array([[0.08, 0.0, 0.0]]), FRONT, CAM) != background).any()  # just beyond: drawn, clipped


def test_noise_is_a_function_of_seed_and_counter():
    P, o = at_pixel(300, 200, 2.0), ImageOptions(noise_std=3.0, background="texture")
    a = render(P, FRONT, CAM, o, seed=5, counter=7)
    assert (a == render(P, FRONT, CAM, o, seed=5, counter=7)).all()
    assert (a != render(P, FRONT, CAM, o, seed=5, counter=8)).mean() > 0.3
    assert (a != render(P, FRONT, CAM, o, seed=6, counter=7)).mean() > 0.3
    noise = a.astype(float) - render(P, FRONT, CAM, ImageOptions(background="texture"))
    assert noise[:100, :100].std() == pytest.approx(3.0, rel=0.05) and abs(noise.mean()) < 0.05
    B = 5
    Pb = np.repeat(at_pixel(300, 200, 2.0)[None], B, 0) + np.linspace(0, 0.1, B)[:, None, None]
    nb = np.repeat(FRONT[None], B, 0)
    batch = render_batch(Pb, nb, CAM, o, seed=11, counter=3)
    for i in range(B):  # element i is the single render seeded 11 + i, same counter
        assert (batch[i] == render_small(Pb[i], nb[i], CAM, o, seed=11 + i, counter=3)).all()
    seeds, counters = np.array([4, 4, 9, 1, 0]), np.array([0, 1, 2, 3, 4])
    batch = render_batch(Pb, nb, CAM, o, seed=seeds, counter=counters, out=np.empty((B, 84, 84, 3), np.uint8))
    assert all((batch[i] == render_small(Pb[i], nb[i], CAM, o, seed=int(seeds[i]), counter=int(counters[i]))).all() for i in range(B))


def test_small_render_agrees_with_the_downscaled_full_render():
    rng = np.random.default_rng(1)
    P = np.column_stack([rng.uniform(0.8, 1.6, 4), rng.uniform(-0.3, 0.3, 4), rng.uniform(-0.2, 0.2, 4)])
    n = facing_normals(P, (-1.0, 0.5), np.zeros(3))
    small_cam, fo = scaled_camera(CAM, (84, 84)), FrontendOptions(min_area=0.5, scan_stride=1, ring=1)
    small = render_small(P, n, CAM)
    down = cv2.resize(render(P, n, CAM), (84, 84), interpolation=cv2.INTER_AREA)
    a, b = extract(small, small_cam, COLS, fo), extract(down, small_cam, COLS, fo)
    assert a[1].all() and b[1].all()
    assert np.abs(a[0] - b[0]).max() < 0.05
    assert np.abs(a[2]["area"] - b[2]["area"]).max() < 0.05 * a[2]["area"].max()
    centre = (disc_ellipses(P, n, CAM)[0] + 0.5) * np.array([84 / 780, 84 / 582]) - 0.5
    assert np.abs(a[0] - centre).max() < 0.05
    assert np.abs(small.astype(int) - down).mean() < 0.1


def test_facing_normals_point_at_the_camera():
    P_star = np.array([[2.0, 0.5, -0.3], [3.0, -0.4, 0.2]])
    pose = np.array([-1.0, 0.3, 0.4])
    n = facing_normals(P_star, (pose[0], pose[1]), pose)
    to_cam = -points_in_camera(P_star, pose)  # the camera centre seen from each point, in F
    to_cam[:, 2] = 0.0
    assert np.allclose(n, to_cam / np.linalg.norm(to_cam, axis=1, keepdims=True))
    assert facing_normals(P_star, (0.0, 0.0), np.tile(pose, (3, 1))).shape == (3, 2, 3)
    with pytest.raises(ValueError, match="above or below"):
        facing_normals(P_star, (2.0, 0.5), pose)


def test_options_are_validated():
    with pytest.raises(TypeError, match=r"image radius must be a real number in \(0, 10\]"):
        ImageOptions(radius="0.03")
    with pytest.raises(ValueError, match=r"image radius must be in \(0, 10\] \(metres\), got -1"):
        ImageOptions(radius=-1)
    with pytest.raises(ValueError, match="image noise_std must be in"):
        ImageOptions(noise_std=100)
    with pytest.raises(ValueError, match="image background must be one of"):
        ImageOptions(background="wood")
    with pytest.raises(TypeError, match="image antialias must be a bool"):
        ImageOptions(antialias=1)
    with pytest.raises(ValueError, match="image colours must be integer RGB"):
        ImageOptions(colours=((1.5, 2, 3),))
    with pytest.raises(ValueError, match="image colours must be an array of shape"):
        ImageOptions(colours=((1, 2),))
    with pytest.raises(ValueError, match=r"frontend min_visible_fraction must be in \[0, 1\]"):
        FrontendOptions(min_visible_fraction=1.5)
    with pytest.raises(TypeError, match="frontend scan_stride must be an int"):
        FrontendOptions(scan_stride=2.0)
    assert ImageOptions(colours=[[1, 2, 3]]).colours == ((1, 2, 3),)  # canonical, hashable
    img = render(at_pixel(300, 200, 2.0), FRONT, CAM)
    with pytest.raises(ValueError, match=r"extract image must be an RGB uint8 array of shape \(582, 780, 3\)"):
        extract(img[:100], CAM, COLS)
    with pytest.raises(ValueError, match="differ in hue"):
        extract(img, CAM, [COLS[0], COLS[0]])
    with pytest.raises(ValueError, match="grey"):
        extract(img, CAM, [[100, 100, 100]])
    with pytest.raises(ValueError, match="render P_cam must be an array of shape"):
        render(np.array([[np.nan, 0, 0]]), FRONT, CAM)
    with pytest.raises(ValueError, match="non-zero"):
        render(at_pixel(300, 200, 2.0), np.zeros((1, 3)), CAM)
    with pytest.raises(ValueError, match="seed must be"):
        render(at_pixel(300, 200, 2.0), FRONT, CAM, seed=-1)
    with pytest.raises(ValueError, match="out must be"):
        render_batch(np.ones((2, 1, 3)), np.ones((2, 1, 3)), CAM, out=np.empty((3, 84, 84, 3), np.uint8))


def test_missing_colours_and_ambiguous_blobs_are_not_visible():
    P = np.vstack([at_pixel(200, 200, 2.0), at_pixel(500, 300, 2.5)])
    uv, vis, info = extract(render(P, np.tile(FRONT, (2, 1)), CAM), CAM, COLS)
    assert vis.tolist() == [True, True, False, False] and info["reason"][2:] == ["missing", "missing"]
    assert uv[2:].tolist() == [[0.0, 0.0], [0.0, 0.0]] and np.isfinite(uv).all()
    # two discs of one colour: a mis-association risk -> not visible; a speck is ignored
    o = ImageOptions(colours=(tuple(COLS[0]),))
    twins = np.vstack([at_pixel(200, 200, 2.0), at_pixel(500, 300, 2.2)])
    uv, vis, info = extract(render(twins, np.tile(FRONT, (2, 1)), CAM, o), CAM, COLS[:1])
    assert not vis[0] and info["ambiguous"][0] and info["reason"] == ["ambiguous"] and info["n_blobs"][0] == 2
    speck = np.vstack([at_pixel(200, 200, 2.0), at_pixel(500, 300, 6.0)])
    uv, vis, info = extract(render(speck, np.tile(FRONT, (2, 1)), CAM, o), CAM, COLS[:1])
    assert vis[0] and np.abs(uv[0] - [200, 200]).max() < 0.3 and info["n_blobs"][0] == 2


def test_texture_background_gives_no_false_detections():
    for seed in range(3):
        o = ImageOptions(background="texture", texture_contrast=48.0, texture_seed=seed, noise_std=4.0, blur_sigma=1.0)
        uv, vis, info = extract(render(np.zeros((0, 3)), np.zeros((0, 3)), CAM, o, seed=seed), CAM, COLS)
        assert not vis.any() and (info["n_blobs"] == 0).all()
        P = np.vstack([at_pixel(250, 150, 2.0), at_pixel(550, 420, 3.5)])
        uv, vis, _ = extract(render(P, np.tile(FRONT, (2, 1)), CAM, o, seed=seed), CAM, COLS)
        assert vis.tolist() == [True, True, False, False] and np.abs(uv[:2] - projection(P)).max() < 0.3


def test_sensor_effects_keep_the_centroid():
    rng = np.random.default_rng(2)
    P = np.vstack([at_pixel(rng.uniform(100, 680), rng.uniform(100, 480), rng.uniform(1.5, 3.5)) for _ in range(4)])
    n = tilted(rng, 4)
    truth = projection(P)
    for o in (ImageOptions(gain=0.7, offset=20), ImageOptions(gain=1.3, offset=-30), ImageOptions(blur_sigma=2.0, noise_std=2.0),
              ImageOptions(antialias=False)):
        uv, vis, _ = extract(render(P, n, CAM, o, seed=1), CAM, COLS)
        assert vis.all() and np.abs(uv - truth).max() < 0.3, o
    # motion blur at 1 rad/s over 20 ms: a 16-19 px smear along u, centred on the frame time
    o = ImageOptions(exposure=0.02)
    motion = image_motion(P, CAM, (0.0, 1.0), 0.02)
    assert (np.abs(motion[:, 1]) < 3).all() and (16 <= motion[:, 0]).all() and (motion[:, 0] <= 19).all()
    moving = extract(render(P, n, CAM, o, command=(0.0, 1.0)), CAM, COLS)
    assert moving[1].all() and np.abs(moving[0] - truth).max() < 0.3
    background = render(np.zeros((0, 3)), np.zeros((0, 3)), CAM)
    smear = [(render(P, n, CAM, o, command=c) != background).any(-1).sum() for c in (None, (0.0, 1.0))]
    assert smear[1] > smear[0] + 4 * 14 * 2 * 5  # 4 discs, >= 14 px longer, 2 * radius (>= 5 px) tall
    assert (render(P, n, CAM, ImageOptions(exposure=0.0), command=(0.0, 1.0)) == render(P, n, CAM)).all()
    Pb, nb = np.repeat(P[None], 3, 0), np.repeat(n[None], 3, 0)
    cmd = np.array([[0.0, 0.0], [0.0, 1.0], [0.5, -1.0]])
    batch = render_batch(Pb, nb, CAM, o, command=cmd)
    assert all((batch[i] == render_small(P, n, CAM, o, seed=i, command=cmd[i])).all() for i in range(3))
    assert (batch[0] == render_small(P, n, CAM)).all() and (batch[1] != batch[0]).any()


def test_lk_tracker_follows_and_redetects():
    rng = np.random.default_rng(4)
    P = np.vstack([at_pixel(300, 250, 2.0), at_pixel(450, 320, 2.6)])
    n = tilted(rng, 2)
    img0 = render(P, n, CAM, ImageOptions(noise_std=1.0), seed=0)
    uv0, vis0, _ = extract(img0, CAM, COLS[:2])
    tracker = LKTracker(CAM, COLS[:2])
    tracker.reset(img0, uv0, vis0)
    P1 = P.copy()
    P1[:, 1] -= 3.0 * P[:, 0] / 800  # 3 px to the right
    uv, vis = tracker.update(render(P1, n, CAM, ImageOptions(noise_std=1.0), seed=1))
    assert vis.all() and np.abs(uv - disc_ellipses(P1, n, CAM)[0]).max() < 0.3
    P2 = P1.copy()
    P2[0, 1] -= 120.0 * P[0, 0] / 800  # a jump far beyond the window: the track fails, the detection takes over
    uv, vis = tracker.update(render(P2, n, CAM))
    assert vis.all() and np.abs(uv - disc_ellipses(P2, n, CAM)[0]).max() < 0.3
    P2[0, 0] = -1.0  # feature 0 gone (behind the camera)
    uv, vis = tracker.update(render(P2, n, CAM))
    assert vis.tolist() == [False, True] and uv[0].tolist() == [0.0, 0.0]
    with pytest.raises(RuntimeError, match="before reset"):
        LKTracker(CAM, COLS[:2]).update(img0)
