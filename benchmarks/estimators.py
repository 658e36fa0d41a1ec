"""Benchmark of the two-view heading estimators against the Cramer-Rao bound.

Run: ``python benchmarks/estimators.py [--trials N] [--quick]``.  Prints one markdown
table (heading error in deg over answered trials; "fail" = error > 5 deg or no answer /
non-ok status) and the timing figures.  Scenes: 680x420, f = 700 px, points X* in [2, 3] m,
|Z* | >= 0.15 m; poses x in [-2, 0.5], |y| <= 0.5, |h| <= 0.4 with every point visible in
both images; Gaussian pixel noise on both images.  N = 2 gets prev_theta = truth + N(0, 3 deg)
(tracking), the others none.  The CRLB row is the |error| of an efficient unbiased estimator
(truth + sigma_CRLB * N(0, 1) per trial); "crlb sd" is the bound itself.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from vservo_gym.camera import CameraIntrinsics, normalize, points_in_camera  # noqa: E402
from vservo_gym.crlb import heading_crlb_batch  # noqa: E402
from vservo_gym.estimation import estimate_motion, estimate_motion_batch, closed_form_motion  # noqa: E402
from vservo_gym.estimators_cv import (estimate_essential, estimate_homography,  # noqa: E402
                                      estimate_planar_essential)

CAM = CameraIntrinsics(fu=700.0, fv=700.0, u0=340.0, v0=210.0, width=680, height=420)


def _points(rng, kind, n):
    X = rng.uniform(2.0, 3.0, n)
    Y = rng.uniform(-0.45, 0.45, n) * X / 2.5
    if kind == "floor":
        Z = np.full(n, -0.4)
    else:
        Z = rng.choice([-1.0, 1.0], n) * rng.uniform(0.15, 0.5, n)
    if kind == "wall":
        X = 2.5 + 0.5 * Y  # one vertical plane (Property 2)
    return np.stack([X, Y, Z], 1)


def _visible(P_star, pose):
    ok = True
    for P in (P_star, points_in_camera(P_star, pose)):
        m, X = normalize(P)
        uv = CAM.to_pixels(m)
        ok &= bool((X > 0.3).all() and (uv[:, 0] >= 0).all() and (uv[:, 0] <= CAM.width).all()
                   and (uv[:, 1] >= 0).all() and (uv[:, 1] <= CAM.height).all())
    return ok


def make_trials(rng, kind, n, trials):
    Ps, poses = [], []
    while len(Ps) < trials:
        P = _points(rng, kind, n)
        pose = np.array([rng.uniform(-2, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4)])
        if _visible(P, pose):
            Ps.append(P)
            poses.append(pose)
    return np.array(Ps), np.array(poses)


def observe(rng, Ps, poses, sigma):
    m, _ = normalize(points_in_camera(Ps, poses))
    ms, _ = normalize(Ps)
    m = m + rng.normal(0, sigma, m.shape) / CAM.fu
    ms = ms + rng.normal(0, sigma, ms.shape) / CAM.fu
    return m, ms


def stats(err_deg, ok):
    e = err_deg[ok]
    fail = float(np.mean(~ok | (err_deg > 5.0)))
    if e.size == 0:
        return "-", "-", "-", f"{100 * fail:.1f}%"
    return (f"{np.median(e):.2f}", f"{np.percentile(e, 95):.2f}", f"{e.max():.1f}", f"{100 * fail:.1f}%")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    trials = a.trials or (40 if a.quick else 300)
    cv_trials = min(trials, 40 if a.quick else 150)
    rng = np.random.default_rng(20110401)
    scenes = [("N=2", "general", 2), ("N=3", "general", 3), ("N=4", "general", 4),
              ("N=8", "general", 8), ("floor N=6", "floor", 6), ("wall N=6", "wall", 6)]
    sigmas = [0.0, 0.3, 1.0]
    cv_methods = [("homography", estimate_homography), ("essential", estimate_essential),
                  ("planar essential", estimate_planar_essential)]
    rows = []
    for label, kind, n in scenes:
        Ps, poses = make_trials(rng, kind, n, trials)
        truth = -poses[:, 2]
        for sigma in sigmas:
            m, ms = observe(rng, Ps, poses, sigma)
            prev = truth + rng.normal(0, np.radians(3), trials) if n == 2 else None
            for name, refine in (("paper closed form", False), ("paper refined (LM)", True)):
                t0 = time.perf_counter()
                b = estimate_motion_batch(m, ms, None, prev, refine=refine)
                dt = (time.perf_counter() - t0) / trials
                err = np.degrees(np.abs(np.angle(np.exp(1j * (b.theta - truth)))))
                rows.append((label, sigma, name + " [batch]", *stats(err, b.status <= 1), f"{1e6 * dt:.0f}"))
            for name, f in cv_methods:
                err, ok = np.empty(cv_trials), np.empty(cv_trials, bool)
                t0 = time.perf_counter()
                for k in range(cv_trials):
                    e = f(m[k], ms[k], None, None if prev is None else prev[k])
                    err[k] = np.degrees(abs(np.angle(np.exp(1j * (e.theta - truth[k])))))
                    ok[k] = e.status == "ok"
                dt = (time.perf_counter() - t0) / cv_trials
                rows.append((label, sigma, name, *stats(err, ok), f"{1e6 * dt:.0f}"))
            if sigma > 0:
                sd = heading_crlb_batch(Ps, poses, sigma, CAM.fu, CAM.fv)
                fin = np.isfinite(sd)
                e = np.degrees(np.abs(np.where(fin, sd, 0.0) * rng.standard_normal(trials)))
                e = np.where(fin, e, 180.0)
                rows.append((label, sigma, "CRLB (efficient |err|)", *stats(e, fin), "-"))
                sdd = np.degrees(sd[fin])
                med = f"{np.median(sdd):.2f}" if sdd.size else "inf"
                p95 = f"{np.percentile(sdd, 95):.2f}" if sdd.size else "inf"
                rows.append((label, sigma, "CRLB sd", med, p95, "-", f"{100 * np.mean(~fin):.1f}% inf", "-"))
    print(f"trials per cell: {trials} (paper estimator), {cv_trials} (OpenCV-based / planar E)\n")
    print("| scene | sigma px | estimator | median deg | p95 deg | max deg | fail | us/call |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(str(x) for x in r) + " |")

    # timing vs targets: N = 4 at 0.3 px
    Ps, poses = make_trials(rng, "general", 4, 2000)
    m, ms = observe(rng, Ps, poses, 0.3)
    reps = 200 if a.quick else 1000
    t0 = time.perf_counter()
    for k in range(reps):
        estimate_motion(m[k % 2000], ms[k % 2000])
    single = (time.perf_counter() - t0) / reps * 1e6
    t0 = time.perf_counter()
    for k in range(reps):
        closed_form_motion(m[k % 2000], ms[k % 2000])
    single_cf = (time.perf_counter() - t0) / reps * 1e6
    t0 = time.perf_counter()
    estimate_motion_batch(m, ms)
    batch = (time.perf_counter() - t0) / 2000 * 1e6
    print(f"\nsingle call, N=4 refined: {single:.0f} us (target 100 us, ratio {single / 100:.1f}x); "
          f"closed form alone: {single_cf:.0f} us")
    print(f"batched (B=2000), N=4 refined: {batch:.1f} us/estimate (target 5 us, ratio {batch / 5:.1f}x)")


if __name__ == "__main__":
    main()
