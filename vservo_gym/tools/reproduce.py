"""``vservo-gym reproduce``: the figures and numbers of Section VI of Zhang, Fang, Liu (T-RO 2011).

Writes under ``--out`` (default ``outputs/paper``), every file atomically (temporary file in
the same folder + :func:`os.replace`):

=========================  ==================================================================
``fig2_trajectory.png``    simulation (66)-(67): robot path in the plane (``paper`` scene)
``fig3_image.png``         its image trajectories (circles: initial, diamonds: desired)
``fig8_errors.png``        its system errors ``e0`` (heading), ``e1``, ``e2`` vs time
``fig9_controls.png``      its commands ``v``, ``w``
``stats_final_errors.png`` final errors of ``--seeds`` noise seeds (100 s each) vs the target
                           (noise-free desired image: see :func:`statistics`)
``fig5_rotation.png``      rotation experiment: estimated vs true angle, and the error
``exp_fig6_image.png``     second experiment (``experiment`` scene): image trajectories
``exp_fig7_u.png``         its ``u`` coordinates vs time with the 30 / 750 px bounds
``exp_fig8_errors.png``    its system errors
``exp_fig9_controls.png``  its commands
``summary.md``             every number, and whether each target of the paper is met
``results.json``           the same numbers, machine readable
=========================  ==================================================================

Sign conventions follow ``docs/conventions.md``: the estimator's ``theta`` of Eq.
(7) is minus the heading, the controller is fed ``e0 = -theta_hat = h``, and the printed
gains (67) are replaced by the sign-consistent ones of :func:`vservo_gym.control.gains_for_sign`
(same magnitudes).  ``e0`` is plotted as "theta" in Fig. 8 with that sign.

``--quick`` (tests, CI) uses 5 noise seeds for the statistics; the single runs are the same.

Library use (the notebook does this)::

    from vservo_gym.tools.reproduce import reproduce
    results = reproduce("outputs/paper", seeds=100)
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Any

import numpy as np

from vservo_gym.core import geometry
from vservo_gym.tools.atomic import write_text
from vservo_gym.tools.evaluation import _jsonable, evaluate, make_policy
from vservo_gym.tools.paper_trace import SETTLE_HEAD_DEG, SETTLE_POS_M, Trace
from vservo_gym.tools.reproduce_figures import (HEADING_TARGET_DEG, POSITION_TARGET_M, ROTATION_TARGET_DEG, fig_controls, fig_errors,
                                fig_image, fig_rotation, fig_stats, fig_trajectory, fig_u)

__all__ = [
    "Trace",
    "simulate",
    "rotation_experiment",
    "statistics",
    "reproduce",
    "ROTATION_TARGET",
    "main",
]

#: the rotation experiment's target: 4 features (m) in the frame of the camera at rest
#: (x forward, y left, z up), about 1.5 m ahead, not on one vertical plane
ROTATION_TARGET = np.array([[1.50, 0.30, -0.18], [1.70, -0.30, -0.32], [1.35, -0.05, 0.20], [1.60, 0.12, -0.26]])
COUNT_TARGET = 0.95  #: statistics: final errors within POSITION/HEADING_TARGET in >= 95 % of the seeds
STATS_DESIRED_NOISE_PX = 0.0  #: ... with a noise-free (off-line, averaged) desired image; see statistics()
class _FigureTrace:
    """Recorder (:mod:`vservo_gym.tools.rollout`) of what the paper's figures show, env 0: poses,
    pixels, field of view, applied commands and the controller's error ``e``."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.cmds: list[np.ndarray] = []
        self.errs: list[np.ndarray] = []
        self.failure = "none"

    def _pix(self, envs: Any, o: dict) -> np.ndarray:
        uv = envs.sim.camera.to_pixels(np.asarray(o["features"][0], dtype=float))
        uv[~np.asarray(o["visible"][0], dtype=bool)] = np.nan
        return uv

    def on_reset(self, envs: Any, obs: dict, info: dict) -> None:
        self.desired_uv = envs.sim.camera.to_pixels(np.asarray(obs["desired"][0], dtype=float))
        self.poses, self.uvs, self.fovs = [envs.sim.pose[0]], [self._pix(envs, obs)], [envs.sim.in_fov[0]]

    def on_step(self, envs: Any, obs: dict, action, reward, terminated, truncated, info: dict, live) -> None:
        e = getattr(self.policy, "last_errors", None)
        self.errs.append(np.asarray(e, dtype=float).reshape(-1)[:3] if e is not None else np.full(3, np.nan))
        self.poses.append(envs.sim.pose[0])
        self.uvs.append(self._pix(envs, obs))
        self.fovs.append(envs.sim.in_fov[0])
        self.cmds.append(np.asarray(info["command"][0], dtype=float).copy())

    def on_end(self, envs: Any, i: int, info: dict) -> None:
        self.failure = str(info["failure"][i])


def simulate(scene: str = "paper", policy: str = "analytic", noise_px: float = 0.3, seed: int = 0,
             steps: int = 1000, **env_kwargs: Any) -> Trace:
    """Run ``policy`` for ``steps`` frames (10 Hz: 1000 = 100 s) without stopping at success."""
    import gymnasium as gym

    import vservo_gym  # noqa: F401
    from vservo_gym.tools import rollout

    env = gym.make_vec("vservo/Parking-v1", num_envs=1, scene=scene, noise_px=noise_px, terminate_on_success=False,
                       max_episode_steps=steps, **env_kwargs).unwrapped
    pol = make_policy(policy, env)
    rec = _FigureTrace(pol)
    rollout.run(pol, env, [seed], [rec])
    base, cam = env.sim, env.sim.camera
    poses, uvs, fovs, cmds, errs, failure, desired_uv = rec.poses, rec.uvs, rec.fovs, rec.cmds, rec.errs, rec.failure, rec.desired_uv
    pose = np.array(poses)
    pts = base.points[0]
    _, m = geometry.project(np.broadcast_to(pts, (len(pose),) + pts.shape), pose)
    T = len(pose)
    env.close()
    return Trace(scene=scene if isinstance(scene, str) else scene.name, policy=policy, seed=seed,
                 noise_px=noise_px, dt=float(env.config.dt), camera=cam, points=pts,
                 time=np.arange(T) * float(env.config.dt), pose=pose, uv=np.array(uvs),
                 uv_true=cam.to_pixels(m), in_fov=np.array(fovs), desired_uv=desired_uv,
                 command=np.array(cmds), errors=np.array(errs), failure=failure)


# --------------------------------------------------------------------------- rotation (Fig. 5)
def rotation_experiment(seed: int = 0, noise_px: float = 0.3, amplitude_deg: float = 10.0, freq_hz: float = 0.25,
                        fps: float = 50.0, duration_s: float = 8.0, points: np.ndarray | None = None,
                        camera: Any = None) -> dict[str, Any]:
    """Fig. 5: the robot stands still, the camera pans ``amplitude * sin(2 pi f t)`` about
    its vertical axis; the desired image is the (noisy) image at zero pan.  Each frame is
    estimated with :func:`vservo_gym.vision.estimation.estimate_motion_batch` (closed form + LM)
    with motion continuity (``prev_theta`` = the previous frame's estimate).  The true
    ``theta`` of Eq. (7) is minus the pan angle.  Noise: ``numpy.random.default_rng(seed)``.
    """
    from vservo_gym.vision.estimation import estimate_motion_batch
    from vservo_gym.sim.scenes import EXPERIMENT_CAMERA

    cam = camera or EXPERIMENT_CAMERA
    P0 = np.asarray(ROTATION_TARGET if points is None else points, dtype=float)
    t = np.arange(int(round(duration_s * fps)) + 1) / fps
    pan = np.deg2rad(amplitude_deg) * np.sin(2 * np.pi * freq_hz * t)
    poses = np.column_stack([np.zeros_like(t), np.zeros_like(t), pan])
    X, m = geometry.project(np.broadcast_to(P0, (len(t),) + P0.shape), poses)
    uv = cam.to_pixels(m)
    vis = geometry.in_view(X, m, cam.image_box(), 1e-3)
    rng = np.random.default_rng(seed)
    m0, _ = geometry.normalize(P0)
    ms = cam.to_normalized(cam.to_pixels(m0) + rng.normal(0.0, noise_px, m0.shape))
    mn = cam.to_normalized(uv + rng.normal(0.0, noise_px, uv.shape))
    theta = np.empty(len(t))
    prev = np.nan
    for k in range(len(t)):  # online: one frame at a time, continuity with the previous one
        est = estimate_motion_batch(mn[k:k + 1], ms[None], vis[k:k + 1], np.array([prev]))
        theta[k] = prev = float(est.theta[0])
    true = -pan
    err = np.rad2deg(np.abs(geometry.wrap_angle_atan2(theta - true)))
    return {"time": t, "true_deg": np.rad2deg(true), "estimated_deg": np.rad2deg(theta), "error_deg": err,
            "all_visible": bool(vis.all()), "max_error_deg": float(err.max()),
            "median_error_deg": float(np.median(err)), "p95_error_deg": float(np.percentile(err, 95)),
            "frames_within_target": float(np.mean(err <= ROTATION_TARGET_DEG)), "n_frames": int(len(t)),
            "seed": seed, "noise_px": noise_px, "fps": fps}


# --------------------------------------------------------------------------- statistics
def statistics(seeds: int = 100, noise_px: float = 0.3, num_envs: int = 32, progress: bool = True,
               desired_noise_px: float | None = STATS_DESIRED_NOISE_PX) -> dict[str, Any]:
    """``seeds`` noise seeds of the simulation (66)-(67), 100 s each (no stop at success):
    how many end within 1 cm and 0.5 deg.

    ``desired_noise_px`` (default 0: an off-line reference image, e.g. averaged over many
    frames) is the noise of the desired image; ``None`` = ``noise_px`` (measured once, like
    every frame).  With a noisy desired image the goal pose itself moves: the pose that best
    matches that image is within 1 cm / 0.5 deg for only ~94 of 100 seeds, so the paper's
    95 % target would be unreachable for any image-based policy."""
    env_kwargs = {"scene": "paper", "noise_px": noise_px, "terminate_on_success": False}
    if desired_noise_px is not None:
        env_kwargs["desired_noise_px"] = float(desired_noise_px)
    res = evaluate("analytic", env_kwargs, episodes=seeds, seed=0, num_envs=num_envs, progress=progress)
    pos = res.array("final_position_error")
    head = np.abs(np.rad2deg(res.array("final_heading_error")))
    ok = (pos <= POSITION_TARGET_M) & (head <= HEADING_TARGET_DEG)
    return {"seeds": seeds, "desired_noise_px": desired_noise_px, "noise_px": noise_px,
            "count": int(ok.sum()), "needed": int(math.ceil(COUNT_TARGET * seeds)),
            "met": bool(ok.sum() >= math.ceil(COUNT_TARGET * seeds)), "position_error_m": pos,
            "heading_error_deg": head, "within": ok, "summary": res.summary()}


# --------------------------------------------------------------------------- summary
def _f(v: Any, fmt: str = "{:.3g}") -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)


def summary_markdown(results: dict[str, Any]) -> str:
    sim, st, rot, exp = results["simulation"], results["statistics"], results["rotation"], results["experiment"]
    yes = lambda b: "**met**" if b else "**not met**"  # noqa: E731
    L = [
        "# Reproduction of Zhang, Fang, Liu (T-RO 2011), Section VI",
        "",
        "Conventions: frames x forward, y left, z up; `e0 = -theta_hat = h` and sign-consistent gains with the",
        "magnitudes of (67) (`docs/conventions.md`).  Policy: `AnalyticPolicy` (estimator of Sec. III +",
        "controller of Sec. IV-V), images only.",
        "",
        "## Simulation (66)-(67): `paper` scene, 10 Hz, 680x420, 0.3 px noise, seed 0",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| final position error | {_f(100 * sim['final_position_error_m'], '{:.2f}')} cm |",
        f"| final heading error | {_f(sim['final_heading_error_deg'], '{:.3f}')} deg |",
        f"| convergence time (errors stay < {SETTLE_POS_M * 100:.0f} cm, {SETTLE_HEAD_DEG:g} deg) | "
        f"{_f(sim['convergence_time_s'], '{:.1f}')} s |",
        f"| features that left the image | {[j + 1 for j in sim['features_left_image']]} "
        f"(time outside: {', '.join(_f(x, '{:.1f}') for x in sim['time_outside_image_s'])} s) |",
        f"| failure | {sim['failure']} |",
        "",
        "Figures: `fig2_trajectory.png`, `fig3_image.png`, `fig8_errors.png`, `fig9_controls.png`.",
        "",
        f"## Statistics: {st['seeds']} noise seeds, 100 s each",
        "",
        f"Target: final position error <= 1 cm and heading error <= 0.5 deg in >= 95 % of the seeds.  "
        f"Achieved: **{st['count']}/{st['seeds']}** (needed {st['needed']}): {yes(st['met'])}.",
        "",
        f"Noise: {st['noise_px']} px on every frame; desired image "
        + ("measured once with the same noise." if st.get("desired_noise_px") is None else
           f"with {st['desired_noise_px']:g} px (an off-line reference image, e.g. averaged over many frames)."),
        "Why: with a desired image measured once at 0.3 px the goal pose itself moves -- the pose that best",
        "matches that image (true structure, least squares) is within 1 cm / 0.5 deg for only 94 of the seeds",
        "0-99, so 95 % would be out of reach for any image-based policy."
        + ("" if results.get("statistics_noisy_desired") is None else
           f"  With the desired image measured once at {results['statistics_noisy_desired']['noise_px']} px, the same"
           f" policy reaches **{results['statistics_noisy_desired']['count']}/{results['statistics_noisy_desired']['seeds']}**"
           f" (median {_f(100 * results['statistics_noisy_desired']['summary']['final_position_error_m']['median'], '{:.2f}')} cm,"
           f" p95 {_f(100 * results['statistics_noisy_desired']['summary']['final_position_error_m']['p95'], '{:.2f}')} cm)."),
        "",
        "| | median | p95 |",
        "|---|---|---|",
        f"| final position error (cm) | {_f(100 * st['summary']['final_position_error_m']['median'], '{:.2f}')} | "
        f"{_f(100 * st['summary']['final_position_error_m']['p95'], '{:.2f}')} |",
        f"| final heading error (deg) | {_f(st['summary']['final_heading_error_deg']['median'], '{:.3f}')} | "
        f"{_f(st['summary']['final_heading_error_deg']['p95'], '{:.3f}')} |",
        "",
        f"Failures: {st['summary']['failures'] or 'none'}.  Figure: `stats_final_errors.png`.",
        "",
        "## Rotation experiment (Fig. 5)",
        "",
        f"Robot still, camera panned 10 deg at 0.25 Hz, {rot['n_frames']} frames at {rot['fps']:g} fps, 4 features",
        f"1.35-1.7 m ahead, experiment intrinsics (f = 800 px), {rot['noise_px']} px noise on both images.",
        f"Max estimation error **{_f(rot['max_error_deg'], '{:.3f}')} deg** (median {_f(rot['median_error_deg'], '{:.3f}')},"
        f" p95 {_f(rot['p95_error_deg'], '{:.3f}')}; {100 * rot['frames_within_target']:.1f} % of frames <= 0.3 deg).",
        f"Target <= 0.3 deg at every frame: {yes(rot['max_error_deg'] <= ROTATION_TARGET_DEG)}.  Figure: `fig5_rotation.png`.",
        "",
        "## Second experiment (Figs. 6-9): `experiment` scene, 4 features, 0.3 px noise, seed 0",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| final position error | {_f(100 * exp['final_position_error_m'], '{:.2f}')} cm |",
        f"| final heading error | {_f(exp['final_heading_error_deg'], '{:.3f}')} deg |",
        f"| convergence time | {_f(exp['convergence_time_s'], '{:.1f}')} s |",
        f"| features that left the image (u < 30 or u > 750) | {[j + 1 for j in exp['features_left_image']]} "
        f"(time outside: {', '.join(_f(x, '{:.1f}') for x in exp['time_outside_image_s'])} s) |",
        f"| failure | {exp['failure']} |",
        "",
        "Figures: `exp_fig6_image.png`, `exp_fig7_u.png`, `exp_fig8_errors.png`, `exp_fig9_controls.png`.",
        "",
        f"Wall time: {results['wall_time_s']:.1f} s.",
        "",
    ]
    return "\n".join(L)


# --------------------------------------------------------------------------- driver
def reproduce(out: str = "outputs/paper", seeds: int = 100, quick: bool = False, num_envs: int = 32,
              progress: bool = True, sim_seed: int = 0) -> dict[str, Any]:
    """Write every figure, ``summary.md`` and ``results.json`` under ``out``; return the
    numbers (and, under ``"traces"``, the runs themselves)."""
    t0 = time.time()
    if quick:
        seeds = min(seeds, 5)
    if int(seeds) < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds!r}")
    os.makedirs(out, exist_ok=True)
    p = lambda name: os.path.join(out, name)  # noqa: E731
    figs: list[str] = []

    tr = simulate("paper", "analytic", noise_px=0.3, seed=sim_seed)
    figs += [fig_trajectory(tr, p("fig2_trajectory.png"), "Fig. 2: trajectory of the robot (paper scene)"),
             fig_image(tr, p("fig3_image.png"), "Fig. 3: image trajectories (680x420)"),
             fig_errors(tr, p("fig8_errors.png"), "Fig. 8 (simulation): system errors"),
             fig_controls(tr, p("fig9_controls.png"), "Fig. 9 (simulation): control inputs")]

    st = statistics(seeds, num_envs=num_envs, progress=progress)
    figs.append(fig_stats(st, p("stats_final_errors.png")))
    st_noisy = statistics(seeds, num_envs=num_envs, progress=progress, desired_noise_px=None)  # for context

    rot = rotation_experiment()
    figs.append(fig_rotation(rot, p("fig5_rotation.png")))

    ex = simulate("experiment", "analytic", noise_px=0.3, seed=sim_seed)
    figs += [fig_image(ex, p("exp_fig6_image.png"), "Fig. 6: image trajectories (780x582)"),
             fig_u(ex, p("exp_fig7_u.png"), "Fig. 7: u coordinates (bounds 30 / 750 px)"),
             fig_errors(ex, p("exp_fig8_errors.png"), "Fig. 8 (experiment): system errors"),
             fig_controls(ex, p("exp_fig9_controls.png"), "Fig. 9 (experiment): control inputs"),
             fig_trajectory(ex, p("exp_trajectory.png"), "Experiment scene: trajectory of the robot")]

    results: dict[str, Any] = {
        "simulation": tr.numbers(),
        "statistics": {k: v for k, v in st.items() if k not in ("position_error_m", "heading_error_deg", "within")},
        "statistics_noisy_desired": {k: v for k, v in st_noisy.items() if k not in ("within",)},
        "rotation": {k: v for k, v in rot.items() if not isinstance(v, np.ndarray)},
        "experiment": ex.numbers(),
        "figures": [os.path.basename(f) for f in figs],
    }
    results["statistics"]["position_error_m"] = st["position_error_m"]
    results["statistics"]["heading_error_deg"] = st["heading_error_deg"]
    results["wall_time_s"] = time.time() - t0
    md = summary_markdown(results)
    write_text(p("summary.md"), md)
    write_text(p("results.json"), json.dumps(_jsonable(results), indent=2, allow_nan=False) + "\n")
    results["summary_markdown"] = md
    results["traces"] = {"simulation": tr, "experiment": ex, "rotation": rot}
    results["out"] = out
    return results


def build_parser() -> argparse.ArgumentParser:
    from vservo_gym.tools.argtypes import positive_int

    ap = argparse.ArgumentParser(prog="vservo-gym reproduce",
                                 description="Reproduce the figures and numbers of Section VI of the paper.")
    ap.add_argument("--out", default="outputs/paper", help="output folder (default: outputs/paper)")
    ap.add_argument("--seeds", type=positive_int, default=100, help="noise seeds for the statistics (default: 100)")
    ap.add_argument("--quick", action="store_true", help="5 seeds only (tests/CI; under a minute)")
    ap.add_argument("--num-envs", type=positive_int, default=32, help="robots simulated at once (default: 32)")
    ap.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        ap.error(f"--out {args.out!r} exists and is not a directory")
    from vservo_gym.tools.outputs import check_folder

    try:  # a probe write before the episodes: an --out that cannot be written is refused now
        check_folder(args.out, "--out", ("summary.md", "results.json"))
    except ValueError as exc:
        ap.error(str(exc))
    try:
        res = reproduce(args.out, seeds=args.seeds, quick=args.quick, num_envs=args.num_envs,
                        progress=not args.no_progress)
    except (ValueError, OSError) as exc:
        print(f"vservo-gym reproduce: error: {exc}", file=sys.stderr)
        return 2
    print(res["summary_markdown"])
    print(f"wrote {len(res['figures'])} figures, summary.md and results.json to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
