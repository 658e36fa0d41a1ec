"""Scenes: static feature points in the desired frame ``F*``, intrinsics and a start pose.

Named scenes (``make_scene(name)``):

=================  =========================================================================
``paper``          Sec. VI-A: 3 features not on one vertical plane, below the camera;
                   start (-3.8 m, -0.5 m, 0 deg), goal (0, 0, 0); 680x420 image with
                   fu = fv = 700 px (a 52 deg horizontal FOV, a common calibrated webcam).
``experiment``     Sec. VI-B: 4 features on a target about 2.2 m ahead of the goal; the robot
                   starts about 1 m from the target, so it must back away; 780x582 image,
                   f = 800 px (a 1/2-in CCD with a 6 mm lens), features lost within 30 px
                   of the left/right border as in the paper.
``floor``          4 coplanar markers on the floor (a non-vertical plane), 0.4 m below the camera.
``random``         ``n_features`` random non-coplanar points and a random start from which
                   they are all visible; region configurable (:class:`RandomSceneSpec`).
``vertical_wall``  degenerate for every two-view estimator: all points on one vertical plane.
``vertical_line``  degenerate (Property 1): two points on one vertical line.
=================  =========================================================================

Example::

    >>> from vservo_gym.sim.scenes import make_scene
    >>> s = make_scene("paper")
    >>> s.points.shape, s.start_pose.tolist()
    ((3, 3), [-3.8, -0.5, 0.0])
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from vservo_gym.vision.camera import CameraIntrinsics, in_field_of_view, normalize, points_in_camera

__all__ = [
    "Scene",
    "RandomSceneSpec",
    "SCENE_NAMES",
    "make_scene",
    "validate_scene",
]

PAPER_CAMERA = CameraIntrinsics(fu=700.0, fv=700.0, u0=340.0, v0=210.0, width=680, height=420)
EXPERIMENT_CAMERA = CameraIntrinsics(
    fu=800.0, fv=800.0, u0=390.0, v0=291.0, width=780, height=582, margin_px=(30.0, 0.0)
)


@dataclass(frozen=True)
class Scene:
    """Feature points ``points`` (N, 3) in ``F*``, the camera and the nominal start pose.

    ``start_jitter`` (dx, dy, dh) draws the start uniformly within +-jitter of
    ``start_pose`` at each reset (0 = the fixed start of the paper).
    """

    name: str
    points: np.ndarray
    start_pose: np.ndarray
    camera: CameraIntrinsics = PAPER_CAMERA
    start_jitter: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def n_features(self) -> int:
        return int(self.points.shape[0])


@dataclass(frozen=True)
class RandomSceneSpec:
    """Region of the ``random`` scene: points uniform in the box ``x_range x y_range x
    z_range`` of ``F*`` with ``|Z| >= min_abs_height`` (points at the camera's height
    make ``z_i`` vanish, see the conventions note); start uniform in ``start_x x start_y
    x start_h``, redrawn until every point is visible from it (and at the goal)."""

    x_range: tuple[float, float] = (2.0, 3.0)
    y_range: tuple[float, float] = (-0.6, 0.6)
    z_range: tuple[float, float] = (-0.6, 0.6)
    min_abs_height: float = 0.15
    start_x: tuple[float, float] = (-2.0, 0.5)
    start_y: tuple[float, float] = (-0.5, 0.5)
    start_h: tuple[float, float] = (-0.4, 0.4)
    max_tries: int = 1000

    def __post_init__(self) -> None:
        for name in ("x_range", "y_range", "z_range", "start_x", "start_y", "start_h"):
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise ValueError(f"random scene {name} must be a finite (low, high) with low <= high, got {(lo, hi)!r}")
        if self.x_range[0] <= 0:
            raise ValueError(f"random scene x_range must be in front of the goal (> 0), got {self.x_range!r}")
        if self.min_abs_height < 0 or self.min_abs_height >= max(abs(self.z_range[0]), abs(self.z_range[1])):
            raise ValueError(f"random scene min_abs_height must lie in [0, max|z_range|), got {self.min_abs_height!r}")


SCENE_NAMES = ("paper", "experiment", "floor", "random", "vertical_wall", "vertical_line")


def _fixed(name: str) -> Scene:
    if name == "paper":
        pts = [[2.0, 0.55, -0.30], [2.6, -0.25, -0.40], [3.0, 0.20, -0.22]]
        return Scene("paper", np.array(pts), np.array([-3.8, -0.5, 0.0]), PAPER_CAMERA)
    if name == "experiment":
        # Target about 2.2 m ahead and 0.4 m to the left of the goal, seen 3 deg off-axis;
        # the start is 1 m in front of it, facing it: the robot has to back away.
        centre, phi = np.array([2.2, 0.4]), np.deg2rad(3.0)
        # Features 1 and 3 sit far right and behind: they leave the image (u > 750 px) for
        # several seconds while the robot turns during the manoeuvre, as in Fig. 7.
        offsets = np.array([[0.00, 0.30, -0.18], [0.35, -0.52, -0.32], [-0.15, -0.05, 0.20], [0.10, -0.45, -0.26]])
        c, s = np.cos(phi), np.sin(phi)
        pts = np.column_stack(
            [centre[0] + c * offsets[:, 0] - s * offsets[:, 1], centre[1] + s * offsets[:, 0] + c * offsets[:, 1], offsets[:, 2]]
        )
        start = np.array([centre[0] - 1.0 * c, centre[1] - 1.0 * s, phi])
        return Scene("experiment", pts, start, EXPERIMENT_CAMERA)
    if name == "floor":
        pts = [[1.6, 0.35, -0.4], [1.8, -0.40, -0.4], [2.4, 0.10, -0.4], [2.6, -0.25, -0.4]]
        return Scene("floor", np.array(pts), np.array([-1.5, -0.4, 0.1]), PAPER_CAMERA)
    if name == "vertical_wall":
        pts = [[2.5, 0.4, -0.3], [2.5, -0.3, -0.2], [2.5, 0.1, 0.25], [2.5, -0.1, -0.45]]
        return Scene("vertical_wall", np.array(pts), np.array([-1.0, 0.3, 0.1]), PAPER_CAMERA)
    if name == "vertical_line":
        pts = [[2.5, 0.2, -0.3], [2.5, 0.2, 0.3]]
        return Scene("vertical_line", np.array(pts), np.array([-1.0, 0.3, 0.1]), PAPER_CAMERA)
    raise ValueError(f"unknown scene {name!r}; choose one of {SCENE_NAMES} or pass a Scene")


def _visible_from(points: np.ndarray, pose: np.ndarray, cam: CameraIntrinsics, min_depth: float) -> np.ndarray:
    m, X = normalize(points_in_camera(points, pose))
    return in_field_of_view(cam.to_pixels(m), X, cam, min_depth)


def validate_scene(scene: Scene, min_depth: float = 0.2) -> Scene:
    """Check shapes and that every feature is in front of the camera and in the image at
    the goal (the desired image must show them all); raise ``ValueError`` naming the issue."""
    pts = np.asarray(scene.points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"scene points must have shape (N, 3), got {pts.shape}")
    if pts.shape[0] < 2:
        raise ValueError(f"scene needs at least 2 features, got {pts.shape[0]}")
    if not np.isfinite(pts).all():
        raise ValueError("scene points must be finite")
    start = np.asarray(scene.start_pose, dtype=float)
    if start.shape != (3,) or not np.isfinite(start).all():
        raise ValueError(f"scene start_pose must be 3 finite numbers (x, y, h), got {scene.start_pose!r}")
    jit = np.asarray(scene.start_jitter, dtype=float)
    if jit.shape != (3,) or not np.isfinite(jit).all() or (jit < 0).any():
        raise ValueError(f"scene start_jitter must be 3 non-negative numbers, got {scene.start_jitter!r}")
    behind = pts[:, 0] <= min_depth
    if behind.any():
        raise ValueError(
            f"features {np.flatnonzero(behind).tolist()} are behind the camera at the goal (X* <= {min_depth} m)"
        )
    outside = ~_visible_from(pts, np.zeros(3), scene.camera, min_depth)
    if outside.any():
        raise ValueError(f"features {np.flatnonzero(outside).tolist()} are outside the image at the goal")
    return replace(scene, points=pts, start_pose=start)


def make_scene(scene: str | Scene, **overrides) -> Scene:
    """A named scene (see the module docstring) or a :class:`Scene` passed through, with
    dataclass fields overridden by keyword (e.g. ``start_jitter=(0.2, 0.2, 0.1)``)."""
    if isinstance(scene, Scene):
        base = scene
    elif isinstance(scene, str):
        if scene == "random":
            raise ValueError("the 'random' scene is drawn per episode: ParkingConfig(scene='random') draws it")
        base = _fixed(scene)
    else:
        raise ValueError(f"scene must be a name in {SCENE_NAMES} or a Scene, got {type(scene).__name__}")
    return validate_scene(replace(base, **overrides) if overrides else base)
