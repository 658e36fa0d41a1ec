"""Accuracy and speed of the camera-image renderer and the colour-threshold front-end.

    python benchmarks/pixels.py [--quick] [--json results/pixels/frontend.json]

(a) Accuracy: the front-end's centroid against the TRUE projection of each disc's centre
(the 3-D point), on the paper's experiment camera (Sec. VI-B: 780x582, f = 800 px;
``EXPERIMENT_CAMERA``) and on ``PAPER_CAMERA`` (680x420, f = 700 px), for the 'paper' scene
(3 points; poses on the way from the start (-3.8, -0.5, 0) to the goal: 2 to 7 m) and the
'experiment' scene (4 points; 1 to 2.6 m), discs of 3 cm facing the goal camera, at blur
sigma 0, 1, 2 px; and the perspective bias (the centre of the disc's exact image, an
ellipse, minus the projection of its 3-D centre) by distance.  Features count when their
disc lies wholly inside the image and its margins, clear of the other discs; those cut by
the border or by another disc but reported visible (fraction >= 0.8) are counted apart.

(b) Speed, each as a ratio to a reference timed in the same process, interleaved (the
machine's speed drifts): the full-resolution renderer and the front-end at 780x582 against
``cv2.GaussianBlur`` 5x5 of the same frame; ``render_batch`` (B = 256, 84x84, 4 discs)
against ``np.copyto`` of the same bytes; the single small render against
``cv2.GaussianBlur`` 5x5 of one 84x84 frame.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import cv2
import numba
import numpy as np

from vservo_gym.sim.scenes import EXPERIMENT_CAMERA, PAPER_CAMERA, make_scene
from vservo_gym.tools.atomic import write_text
from vservo_gym.vision.camera import CameraIntrinsics, normalize, points_in_camera
from vservo_gym.vision.pixels import (FrontendOptions, ImageOptions, _blobs, disc_ellipses, extract, facing_normals, feature_colours,
                                      render, render_batch, render_small)
from vservo_gym.vision.pixels.frontend import _palette, _palette_key

BLURS = (0.0, 1.0, 2.0)
BIAS_BINS = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 7.0)


def poses(scene_name: str, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` poses on the straight way from the scene's start to the goal, heading jittered
    by +-0.15 rad, and the scene's points."""
    scene = make_scene(scene_name)
    t = rng.uniform(0, 1, n)
    p = (1 - t)[:, None] * scene.start_pose + t[:, None] * np.zeros(3)
    p[:, 2] += rng.uniform(-0.15, 0.15, n)
    return p, scene.points


def clear_view(P, normals, cam: CameraIntrinsics, radius: float) -> np.ndarray:
    """Discs whose whole image lies inside the image and its margins (boundary sampled) and
    clear of every other disc's image (bounding boxes 2 px apart)."""
    boxes, ok = [], np.ones(len(P), bool)
    mu, mv = cam.margin_px
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    for j in range(len(P)):
        n = normals[j]
        a = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        ring = P[j] + radius * (np.cos(t)[:, None] * a + np.sin(t)[:, None] * np.cross(n, a))
        if (ring[:, 0] <= 0.05).any():
            ok[j] = False
            boxes.append(None)
            continue
        uv = cam.to_pixels(normalize(ring)[0])
        lo, hi = uv.min(0), uv.max(0)
        boxes.append((lo - 1.0, hi + 1.0))
        ok[j] = lo[0] >= max(mu, 1) and hi[0] <= cam.width - 2 - mu and lo[1] >= max(mv, 1) and hi[1] <= cam.height - 2 - mv
    for i in range(len(P)):
        for j in range(len(P)):
            if i != j and boxes[i] is not None and boxes[j] is not None and \
                    (boxes[i][0] <= boxes[j][1]).all() and (boxes[j][0] <= boxes[i][1]).all():
                ok[i] = False
    return ok


DISTANCE_BINS = ((0.5, 2.0), (2.0, 3.0), (3.0, 4.5), (4.5, 7.0))  #: metres, for the error against distance


def accuracy_row(cam: CameraIntrinsics, blur: float, clean: bool, frames: int, seed: int) -> dict:
    """Centroid errors (px) over ``frames`` frames of each scene."""
    rng = np.random.default_rng(seed)
    o = ImageOptions(blur_sigma=blur) if clean else ImageOptions(blur_sigma=blur, background="texture", noise_std=2.0)
    errors, depths, n_true, n_found, n_other, n_far = [], [], 0, 0, 0, 0
    for scene_name in ("paper", "experiment"):
        pose, P_star = poses(scene_name, frames, rng)
        cols = feature_colours(o, len(P_star))
        for i in range(frames):
            P, n = points_in_camera(P_star, pose[i]), facing_normals(P_star, (0.0, 0.0), pose[i])
            m, X = normalize(P)
            truth = cam.to_pixels(m)
            uv, vis, _ = extract(render(P, n, cam, o, seed=seed, counter=i), cam, cols)
            ok = clear_view(P, n, cam, o.radius)
            n_true += int(ok.sum())
            n_found += int((ok & vis).sum())
            err = np.hypot(*(uv - truth).T)
            n_other += int((vis & ~ok).sum())
            n_far += int((vis & ~ok & (err > 1.0)).sum())
            errors += err[ok & vis].tolist()
            depths += X[ok & vis].tolist()
    e, d = np.array(errors), np.array(depths)
    by_distance = [{"distance_m": [lo, hi], "features": int(((d >= lo) & (d < hi)).sum()),
                    "median_px": float(np.median(e[(d >= lo) & (d < hi)])), "p95_px": float(np.percentile(e[(d >= lo) & (d < hi)], 95))}
                   for lo, hi in DISTANCE_BINS if ((d >= lo) & (d < hi)).sum() >= 5]
    return {"camera": f"{cam.width}x{cam.height} f={cam.fu:g}", "blur_sigma_px": blur, "by_distance": by_distance,
            "background": "plain, no noise" if clean else "texture, noise 2 grey levels", "features": len(e),
            "detected_fraction": n_found / max(n_true, 1),
            "cut_or_occluded_reported_visible": n_other, "of_those_off_by_over_1px": n_far,
            "median_px": float(np.median(e)), "p95_px": float(np.percentile(e, 95)), "max_px": float(e.max()),
            "depth_range_m": [float(np.min(depths)), float(np.max(depths))]}


def bias_table(cam: CameraIntrinsics, samples: int, seed: int) -> list[dict]:
    """Perspective bias |ellipse centre - projection of the centre| by distance bin."""
    rng = np.random.default_rng(seed)
    rows = []
    for lo, hi in zip(BIAS_BINS[:-1], BIAS_BINS[1:]):
        X = rng.uniform(lo, hi, samples)
        P = np.column_stack([X, rng.uniform(-0.4, 0.4, samples) * X, rng.uniform(-0.3, 0.3, samples) * X])
        cam_pos = rng.uniform(-1.0, 1.0, (samples, 2)) * [[0.5, 1.0]] * X[:, None]  # seen up to ~45 deg off the normal
        n = np.column_stack([cam_pos[:, 0] - X, cam_pos[:, 1] - P[:, 1], np.zeros(samples)])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        centre, _, drawn = disc_ellipses(P, n, cam)
        m, _ = normalize(P)
        b = np.hypot(*(centre - cam.to_pixels(m)).T)[drawn]
        rows.append({"distance_m": [lo, hi], "median_px": float(np.median(b)), "p95_px": float(np.percentile(b, 95)),
                     "max_px": float(b.max())})
    return rows


def rate(f, seconds: float) -> float:
    f()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        f()
        n += 1
    return n / (time.perf_counter() - t0)


def compare(f, ref, seconds: float, rounds: int, per_call: int = 1) -> dict:
    """Interleaved rates of ``f`` and ``ref`` (calls/s x ``per_call``, e.g. frames/s): the
    best of each and the median over the rounds of their ratio (``f``'s rate / ``ref``'s)."""
    fr, rr = [], []
    for _ in range(rounds):
        rr.append(rate(ref, seconds) * per_call)
        fr.append(rate(f, seconds) * per_call)
    return {"per_s": float(max(fr)), "reference_per_s": float(max(rr)), "ratio": float(np.median(np.array(fr) / np.array(rr)))}


def speed(seconds: float, rounds: int) -> dict:
    cam = EXPERIMENT_CAMERA
    rng = np.random.default_rng(0)
    # 4 discs 1.5 to 4 m away, clear of each other (the 'experiment' scene's features 1 and 3
    # overlap in the image along its path when the discs are 3 cm)
    P = np.array([[2.0, 0.4, -0.2], [3.0, -0.5, -0.3], [1.5, 0.1, 0.1], [4.0, -0.2, 0.3]])
    n = facing_normals(P, (-0.3, 0.2), np.zeros(3))
    o = ImageOptions(background="texture", noise_std=2.0)
    img = render(P, n, cam, o)
    cols = feature_colours(o, 4)
    assert extract(img, cam, cols)[1].all(), "the speed scene must show its 4 discs"
    blur = lambda: cv2.GaussianBlur(img, (5, 5), 0)  # noqa: E731
    out = {"full_render_plain": compare(lambda: render(P, n, cam), blur, seconds, rounds),
           "full_render_texture_noise": compare(lambda: render(P, n, cam, o, counter=1), blur, seconds, rounds),
           "full_render_motion_1rad_s": compare(lambda: render(P, n, cam, command=(0.5, 1.0)), blur, seconds, rounds),
           "frontend_780x582": compare(lambda: extract(img, cam, cols), blur, seconds, rounds),
           "frontend_780x582_stride2": compare(lambda: extract(img, cam, cols, FrontendOptions(scan_stride=2, min_area=6.0)), blur,
                                               seconds, rounds)}
    # the alternatives for the first pass (the choice in vservo_gym/vision/pixels/frontend.py)
    lo = [np.clip(c.astype(int) - 40, 0, 255).astype(np.uint8) for c in cols]
    hi = [np.clip(c.astype(int) + 40, 0, 255).astype(np.uint8) for c in cols]
    out["alt_cv2_inRange_x4"] = compare(lambda: [cv2.inRange(img, lo[k], hi[k]) for k in range(4)], blur, seconds, rounds)
    out["alt_cv2_inRange_and_connectedComponentsWithStats_x4"] = compare(
        lambda: [cv2.connectedComponentsWithStats(cv2.inRange(img, lo[k], hi[k])) for k in range(4)], blur, seconds, rounds)
    pal = _palette(_palette_key(cols), 0.55, 0.5)
    stats = np.empty((4, 5), np.int64)
    for stride in (1, 2, 3):
        out[f"first_pass_lookup_stride{stride}"] = compare(lambda: _blobs.scan(img, pal.lut, stride, stats), blur, seconds, rounds)
    B = 256
    PB = np.repeat(P[None], B, 0) + rng.normal(0, 0.01, (B, 4, 3))
    nB = np.repeat(n[None], B, 0)
    buf, ref = np.empty((B, 84, 84, 3), np.uint8), np.empty((B, 84, 84, 3), np.uint8)
    copy = lambda: np.copyto(ref, buf)  # noqa: E731
    out["render_batch_256_84x84"] = compare(lambda: render_batch(PB, nB, cam, out=buf), copy, seconds, rounds, B)
    cmd = np.tile([0.5, 1.0], (B, 1))  # 1 rad/s over the default 10 ms exposure: a 0.9 px smear at 84x84
    out["render_batch_256_84x84_motion"] = compare(lambda: render_batch(PB, nB, cam, out=buf, command=cmd), copy, seconds, rounds, B)
    noisy = ImageOptions(noise_std=2.0)
    out["render_batch_256_84x84_noise"] = compare(lambda: render_batch(PB, nB, cam, noisy, out=buf), copy, seconds, rounds, B)
    small = render_small(P, n, cam)
    out["render_small_84x84"] = compare(lambda: render_small(P, n, cam), lambda: cv2.GaussianBlur(small, (5, 5), 0), seconds, rounds)
    out["render_small_84x84"]["us_per_frame"] = 1e6 / out["render_small_84x84"]["per_s"]
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames and shorter timings (a smoke run)")
    ap.add_argument("--json", default=os.path.join("results", "pixels", "frontend.json"), help="where to write the results")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    frames, samples, seconds, rounds = (25, 200, 0.1, 3) if args.quick else (80, 2000, 0.25, 3)
    t0 = time.perf_counter()
    acc = [accuracy_row(EXPERIMENT_CAMERA, 0.0, True, frames, args.seed)]
    acc += [accuracy_row(EXPERIMENT_CAMERA, b, False, frames, args.seed) for b in BLURS]
    acc += [accuracy_row(PAPER_CAMERA, 0.0, False, frames, args.seed)]
    print(f"(a) centroid error vs the true projection of the disc centre ({frames} frames per scene)")
    print(f"{'camera':>16} {'background':>28} {'blur':>5} {'n':>5} {'found':>6} {'median':>7} {'p95':>6} {'max':>6}  depth m"
          "   cut/occluded but visible (> 1 px off)")
    for r in acc:
        print(f"{r['camera']:>16} {r['background']:>28} {r['blur_sigma_px']:5.1f} {r['features']:5d} {r['detected_fraction']:6.3f} "
              f"{r['median_px']:7.3f} {r['p95_px']:6.3f} {r['max_px']:6.3f}  {r['depth_range_m'][0]:.1f}-{r['depth_range_m'][1]:.1f}"
              f"   {r['cut_or_occluded_reported_visible']} ({r['of_those_off_by_over_1px']})")
    print("    median (p95) px by distance: " + "; ".join(
        f"{r['camera']} blur {r['blur_sigma_px']:g}: " + ", ".join(f"{b['distance_m'][0]:g}-{b['distance_m'][1]:g} m {b['median_px']:.3f} "
                                                              f"({b['p95_px']:.3f})" for b in r["by_distance"]) for r in acc[1:4]))
    bias = bias_table(EXPERIMENT_CAMERA, samples, args.seed)
    print("perspective bias |ellipse centre - projection of the centre| (780x582, f=800, 3 cm discs seen up to ~45 deg off-normal)")
    for r in bias:
        print(f"  {r['distance_m'][0]:.1f}-{r['distance_m'][1]:.1f} m: median {r['median_px']:.4f} px, p95 {r['p95_px']:.4f}, "
              f"max {r['max_px']:.4f}")
    sp = speed(seconds, rounds)
    print(f"(b) speed (best of {rounds} interleaved rounds; ratio = median of the rounds)")
    for name, r in sp.items():
        print(f"  {name:>52}: {r['per_s']:10.0f} /s   reference {r['reference_per_s']:10.0f} /s   ratio {r['ratio']:7.3f}"
              + (f"   ({r['us_per_frame']:.1f} us per frame)" if "us_per_frame" in r else ""))
    result = {"accuracy": acc, "perspective_bias": bias, "speed": sp, "quick": args.quick, "seed": args.seed,
              "references": {"full_render, frontend": "cv2.GaussianBlur 5x5 of the 780x582 frame, calls/s",
                             "render_batch": "np.copyto of the (256, 84, 84, 3) batch, frames/s",
                             "render_small": "cv2.GaussianBlur 5x5 of one 84x84 frame, calls/s"},
              "machine": {"cpus": os.cpu_count(), "cv2_threads": cv2.getNumThreads(), "numba_threads": numba.config.NUMBA_NUM_THREADS,
                          "load_average": list(os.getloadavg())}, "seconds": time.perf_counter() - t0}
    path = write_text(args.json, json.dumps(result, indent=1) + "\n")
    print(f"wrote {path} ({result['seconds']:.0f} s)")
    return result


if __name__ == "__main__":
    main()
