"""Benchmark of the two-view heading estimators against the Cramer-Rao bound.

Run: ``python benchmarks/estimators.py [--trials N] [--quick] [--timing-only]``.  Prints one
markdown table (heading error in deg over answered trials; "fail" = error > 5 deg or no answer /
non-ok status) and the timing figures: time per call of the single-problem API (N = 4, refined)
and per estimate of the batched one (B = 1000), their ratios to the targets (50 us, 3 us) and
the speedup over the implementation before the speed work (loaded from git, same process).  Scenes: 680x420, f = 700 px, points X* in [2, 3] m,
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
from vservo_gym.core.geometry import in_view, project, wrap_angle_atan2  # noqa: E402
from vservo_gym.vision.camera import CameraIntrinsics  # noqa: E402
from vservo_gym.vision.crlb import heading_crlb_batch  # noqa: E402
from vservo_gym.vision.estimation import estimate_motion, estimate_motion_batch  # noqa: E402
from vservo_gym.vision.estimators_cv import (estimate_essential, estimate_homography,  # noqa: E402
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
    """Every point in the whole image, 0.3 m ahead at least, from the goal and from ``pose``."""
    return all(bool(in_view(*project(P_star, q), CAM.image_box(margin=False), 0.3).all()) for q in (np.zeros(3), pose))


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
    m, ms = project(Ps, poses)[1], project(Ps, np.zeros((len(Ps), 3)))[1]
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
    ap.add_argument("--timing-only", action="store_true", help="skip the accuracy table")
    ap.add_argument("--no-reference", action="store_true",
                    help=f"do not time the reference implementation (git {REFERENCE_COMMIT})")
    a = ap.parse_args(argv)
    trials = a.trials or (40 if a.quick else 300)
    cv_trials = min(trials, 40 if a.quick else 150)
    rng = np.random.default_rng(20110401)
    if a.timing_only:
        timing(quick=a.quick, with_reference=not a.no_reference)
        return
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
                err = np.degrees(np.abs(wrap_angle_atan2(b.theta - truth)))
                rows.append((label, sigma, name + " [batch]", *stats(err, b.status <= 1), f"{1e6 * dt:.0f}"))
            for name, f in cv_methods:
                err, ok = np.empty(cv_trials), np.empty(cv_trials, bool)
                t0 = time.perf_counter()
                for k in range(cv_trials):
                    e = f(m[k], ms[k], None, None if prev is None else prev[k])
                    err[k] = np.degrees(abs(wrap_angle_atan2(e.theta - truth[k])))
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

    rotation_check()
    timing(quick=a.quick, with_reference=not a.no_reference)


def rotation_check(seeds=(0, 1, 2)) -> None:
    """The paper's rotation experiment (Fig. 5, :func:`vservo_gym.tools.reproduce.rotation_experiment`:
    4 points 1.35-1.7 m ahead, 10 deg pan at 0.25 Hz, 0.3 px, f = 800) with and without the
    planar/rotation model selection; target: <= 0.3 deg at every frame."""
    from unittest import mock

    import vservo_gym.vision.estimation as est
    from vservo_gym.tools.reproduce import rotation_experiment
    print("\nrotation experiment (Fig. 5), heading error deg over 401 frames:")
    print("| model selection | seed | max | median | frames <= 0.3 deg |")
    print("|---|---|---|---|---|")
    off = est.EstimatorOptions(model_selection=False)
    for sel in (True, False):
        for seed in seeds:
            with mock.patch.object(est, "DEFAULT_OPTIONS", est.DEFAULT_OPTIONS if sel else off), \
                    mock.patch.object(est.estimate_motion_batch, "__kwdefaults__",
                                      {"refine": True, "options": est.DEFAULT_OPTIONS if sel else off}):
                r = rotation_experiment(seed=seed)
            print(f"| {'on' if sel else 'off'} | {seed} | {r['max_error_deg']:.3f} | {r['median_error_deg']:.3f} "
                  f"| {100 * r['frames_within_target']:.1f}% |")


#: the estimator before the speed work (single call = batched code with B = 1), for speedups
REFERENCE_COMMIT = "5f1ba3c"  # vservo-gym 0.1.0: the two-path (Python-float scalar + numpy batched) estimator
REFERENCE_FILES = ("__init__", "core", "batched", "scalar")
TARGET_SINGLE_US, TARGET_BATCH_US = 50.0, 3.0


def load_reference(commit: str = REFERENCE_COMMIT):
    """The estimator package of ``commit`` (from git) as the package ``estimation_reference``, or None."""
    import importlib.util
    import subprocess
    import tempfile
    root = Path(__file__).resolve().parents[1]
    pkg = Path(tempfile.mkdtemp()) / "estimation_reference"
    pkg.mkdir()
    try:
        for name in REFERENCE_FILES:
            src = subprocess.run(["git", "show", f"{commit}:vservo_gym/estimation/{name}.py"], cwd=root,
                                 capture_output=True, text=True, check=True, timeout=30).stdout
            (pkg / f"{name}.py").write_text(src)
    except (OSError, subprocess.SubprocessError):
        return None
    spec = importlib.util.spec_from_file_location("estimation_reference", pkg / "__init__.py",
                                                  submodule_search_locations=[str(pkg)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses need the module registered
    spec.loader.exec_module(mod)
    return mod


def _best_us(fn, reps, rounds):
    """Best (least loaded) mean time per call in us over ``rounds`` rounds of ``reps`` calls."""
    best = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        for k in range(reps):
            fn(k)
        best = min(best, (time.perf_counter() - t0) / reps)
    return 1e6 * best


def timing(quick=False, with_reference=True, seed=4) -> None:
    """Time per call, single (N = 4, refined) and batched (B = 1000, per estimate), at 0.3 px,
    with the ratio to the targets and the speedup over the reference implementation measured
    in the same process, interleaved round by round (the machine may be shared)."""
    B = 1000
    rng = np.random.default_rng(seed)  # the same scenes with and without the accuracy table
    Ps, poses = make_trials(rng, "general", 4, B)
    m, ms = observe(rng, Ps, poses, 0.3)
    impls = [("current", sys.modules[estimate_motion.__module__])]
    ref = load_reference() if with_reference else None
    if ref is not None:
        impls.append((f"reference {REFERENCE_COMMIT}", ref))
    rounds = 3 if quick else 5
    res = {}
    for _ in range(rounds):  # interleave implementations so that both see the same load
        for name, mod in impls:
            r = res.setdefault(name, {"single": np.inf, "cf": np.inf, "batch": np.inf})
            reps = (200 if quick else 1000) if name == "current" else (20 if quick else 60)
            r["single"] = min(r["single"], _best_us(lambda k: mod.estimate_motion(m[k % B], ms[k % B]), reps, 1))
            r["cf"] = min(r["cf"], _best_us(lambda k: mod.closed_form_motion(m[k % B], ms[k % B]), reps, 1))
            r["batch"] = min(r["batch"], _best_us(lambda k: mod.estimate_motion_batch(m, ms), 1, 1) / B)
    cur = res["current"]
    print(f"\ntiming (N=4, 0.3 px; best of {rounds} rounds):")
    print("| implementation | single N=4 refined, us/call | vs target 50 us | closed form alone, us/call "
          "| batched B=1000 refined, us/estimate | vs target 3 us |")
    print("|---|---|---|---|---|---|")
    for name, r in res.items():
        print(f"| {name} | {r['single']:.0f} | {r['single'] / TARGET_SINGLE_US:.2f}x | {r['cf']:.0f} "
              f"| {r['batch']:.1f} | {r['batch'] / TARGET_BATCH_US:.2f}x |")
    if ref is not None:
        old = res[impls[1][0]]
        print(f"speedup over the reference: single {old['single'] / cur['single']:.1f}x, "
              f"closed form {old['cf'] / cur['cf']:.1f}x, batched {old['batch'] / cur['batch']:.1f}x")
    else:
        print("(reference implementation not available: no speedup column)")


if __name__ == "__main__":
    main()
