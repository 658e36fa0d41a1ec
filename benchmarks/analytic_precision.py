"""Final precision of the AnalyticPolicy on the ``paper`` scene under pixel noise.

Runs ``n`` noise seeds at once on the native vector env (env ``i`` seeded ``seed + i``) for
the full episode (1000 steps, ``terminate_on_success=False``) and reports how many end
within ``--pos-tol`` m and ``--head-tol`` deg, the median / p95 final errors and the
convergence time (first time after which the robot stays within the tolerances).

    .venv/bin/python benchmarks/analytic_precision.py --n 100 --noise 0.3
    .venv/bin/python benchmarks/analytic_precision.py --n 100 --desired-noise 0   # off-line reference image
    .venv/bin/python benchmarks/analytic_precision.py --n 32 --plain      # the paper's plain law
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from vservo_gym.tools.precision import run_precision_batch


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="number of noise seeds (envs)")
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--noise", type=float, default=0.3, help="pixel noise (px)")
    ap.add_argument("--desired-noise", type=float, default=None,
                    help="pixel noise of the desired image (default: the env's, = --noise); 0 = off-line reference")
    ap.add_argument("--scene", default="paper")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--pos-tol", type=float, default=0.01)
    ap.add_argument("--head-tol", type=float, default=0.5)
    ap.add_argument("--plain", action="store_true", help="AnalyticPolicy(paper_plain=True)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="AnalyticPolicy keyword (repeatable), e.g. --set pos_hold=0.002")
    ap.add_argument("--observation", default="features", choices=("features", "frontend"),
                    help="features: exact projections + --noise; frontend: measured on rendered images (--image-noise, --blur)")
    ap.add_argument("--image-noise", type=float, default=0.0, help="frontend: camera pixel noise std (grey levels)")
    ap.add_argument("--blur", type=float, default=0.0, help="frontend: Gaussian blur sigma (px)")
    ap.add_argument("--json", help="write the summary here")
    a = ap.parse_args(argv)
    kw: dict = {"paper_plain": True} if a.plain else {}
    for s in a.set:
        k, v = s.split("=", 1)
        kw[k] = {"true": True, "false": False, "none": None}[v.lower()] if v.lower() in ("true", "false", "none") else (
            int(v) if v.lstrip("+-").isdigit() else float(v))  # window fields are ints, gains floats
    t0 = time.perf_counter()
    env_kw: dict = {} if a.desired_noise is None else {"desired_noise_px": a.desired_noise}
    if a.observation == "frontend":
        from vservo_gym.vision.pixels import ImageOptions

        env_kw.update(observation="frontend", image_options=ImageOptions(noise_std=a.image_noise, blur_sigma=a.blur))
    r = run_precision_batch(n=a.n, seed=a.seed, noise_px=a.noise, scene=a.scene, steps=a.steps,
                            pos_tol=a.pos_tol, head_tol_deg=a.head_tol, policy_kwargs=kw, **env_kw)
    wall = time.perf_counter() - t0
    pos, head, conv = r["position_error"], np.rad2deg(np.abs(r["heading_error"])), r["converged_time"]
    summary = {
        "n": a.n, "noise_px": a.noise, "desired_noise_px": a.desired_noise, "observation": a.observation,
        "image_noise": a.image_noise, "blur": a.blur, "policy_kwargs": kw, "success": int(r["success"].sum()),
        "pos_median_mm": 1e3 * float(np.median(pos)), "pos_p95_mm": 1e3 * float(np.percentile(pos, 95)),
        "pos_max_mm": 1e3 * float(pos.max()),
        "head_median_deg": float(np.median(head)), "head_p95_deg": float(np.percentile(head, 95)),
        "head_max_deg": float(head.max()),
        "conv_time_median_s": float(np.nanmedian(conv)) if np.isfinite(conv).any() else None,
        "conv_time_p95_s": float(np.nanpercentile(conv, 95)) if np.isfinite(conv).any() else None,
        "stopped": int(np.isfinite(r["stop_time"]).sum()),
        "stop_time_median_s": float(np.nanmedian(r["stop_time"])) if np.isfinite(r["stop_time"]).any() else None,
        "wall_s": wall,
        "failed_seeds": [int(a.seed + i) for i in np.flatnonzero(~r["success"])],
    }
    print(json.dumps(summary, indent=1))
    if a.json:
        from vservo_gym.tools.atomic import write_text

        write_text(a.json, json.dumps(summary, indent=1) + "\n")
    return summary


if __name__ == "__main__":
    main()
