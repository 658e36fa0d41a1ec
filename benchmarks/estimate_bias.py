"""Why image-based policies miss at 2 px: the motion estimate near the goal, per frame.

    python benchmarks/estimate_bias.py [--noise-px 2] [--frames 200] [--scenes 200]

On the benchmark's random scenes (held-out seeds from 20,000,000), the camera is held at a
pose near the goal along the lateral/heading ambiguity (10 cm to the left, -2.5 deg: for
points 2-3 m ahead a lateral shift and a rotation move the image almost alike) and the
current image is measured ``--frames`` times.  Printed: the mean estimate over frames
(median over scenes: a bias survives any filter) and the per-frame spread, with a clean
and with a noisy desired image; and the share of scenes whose noisy desired image alone
puts the estimated goal outside the 5 cm / 2 deg tolerance (noise-free current image at
the true goal): a ceiling for every policy that parks on the estimate.
"""
from __future__ import annotations

import argparse

import numpy as np

import gymnasium as gym
import vservo_gym  # noqa: F401
from vservo_gym.envs.benchmark import SETTINGS, TEST_SEED
from vservo_gym.vision.camera import normalize, points_in_camera
from vservo_gym.vision.estimation import estimate_motion_batch, pose_from_motion


def metric_pose(est, P):
    h, c = pose_from_motion(est.theta, est.t_scaled)
    X = P[np.arange(len(P)), est.ref_index, 0]
    return np.column_stack([c * X[:, None], h])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--noise-px", type=float, default=2.0)
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--scenes", type=int, default=200)
    a = p.parse_args()
    B = a.scenes
    env = gym.make_vec("vservo/Parking-v1", num_envs=B, vectorization_mode="vector_entry_point", **SETTINGS["benchmark"].kwargs())
    env.reset(seed=[TEST_SEED + i for i in range(B)])
    P = env.unwrapped.sim.points
    f = env.unwrapped.sim.camera.fu
    sig = a.noise_px / f
    rng = np.random.default_rng(0)
    goal = normalize(points_in_camera(P, np.zeros((B, 3))))[0]
    pose = np.column_stack([np.zeros(B), np.full(B, 0.10), np.full(B, np.deg2rad(-2.5))])
    cur = normalize(points_in_camera(P, pose))[0]
    print(f"{a.noise_px:g} px, {B} scenes, {a.frames} frames; true pose y = 0.100 m, h = -2.50 deg")
    for label, dn in (("clean desired image", 0.0), ("noisy desired image", sig)):
        des = goal + rng.normal(0, dn, goal.shape)
        est = np.array([metric_pose(estimate_motion_batch(cur + rng.normal(0, sig, cur.shape), des), P) for _ in range(a.frames)])
        mean, std = est.mean(0), est.std(0)
        print(f"  {label}: mean estimate y = {np.median(mean[:, 1]):.3f} m, h = {np.rad2deg(np.median(mean[:, 2])):.2f} deg; "
              f"per-frame std y = {np.median(std[:, 1]):.3f} m, h = {np.rad2deg(np.median(std[:, 2])):.2f} deg")
    des = goal + rng.normal(0, sig, goal.shape)
    g = metric_pose(estimate_motion_batch(goal, des), P)
    inside = (np.hypot(g[:, 0], g[:, 1]) <= 0.05) & (np.abs(g[:, 2]) <= np.deg2rad(2.0))
    print(f"  goal implied by the noisy desired image within 5 cm / 2 deg: {inside.mean():.2f} of scenes")


if __name__ == "__main__":
    main()
