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

from dataclasses import dataclass, fields, replace

import numpy as np

from vservo_gym.core import fields as F
from vservo_gym.core import geometry
from vservo_gym.vision import checks
from vservo_gym.vision.camera import CameraIntrinsics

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


#: scenes fit in a box of +-COORD_MAX metres around the goal: farther points are unseeable
#: specks and a start pose of 1e200 m gives an infinite error and a NaN reward
COORD_MAX = 1e3
MAX_FEATURES = 64  #: the most feature points of a scene (the kernel's state row grows by 12 per point)


@dataclass(frozen=True)
class Scene:
    """Feature points ``points`` (N, 3) in ``F*``, the camera and the nominal start pose.

    ``start_jitter`` (dx, dy, dh) draws the start uniformly within +-jitter of
    ``start_pose`` at each reset (0 = the fixed start of the paper).

    Checked on construction (``TypeError`` for a wrong type, ``ValueError`` outside):
    ``name`` a str; ``points`` (N, 3) reals with N in [2, 64] and ``|coordinate| <= 1000`` m;
    ``start_pose`` (x, y, h) with ``|x|, |y| <= 1000`` m, ``|h| <= pi``; ``camera`` a
    :class:`CameraIntrinsics`; ``start_jitter`` (dx, dy, dh) in [0, 1000] m x [0, 1000] m x
    [0, pi].  Arrays are stored as float64 copies.  That the points are visible at the
    goal is checked by :func:`validate_scene` (it depends on ``min_depth``).
    """

    name: str
    points: np.ndarray
    start_pose: np.ndarray
    camera: CameraIntrinsics = PAPER_CAMERA
    start_jitter: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise TypeError(f"scene name must be a str, got {type(self.name).__name__}")
        pts = checks.real_array(self.points, "scene points", (None, 3), -COORD_MAX, COORD_MAX, "metres")
        if not 2 <= pts.shape[0] <= MAX_FEATURES:
            raise ValueError(f"scene needs at least 2 features and at most {MAX_FEATURES}, got {pts.shape[0]}")
        checks.put(self, "points", pts)
        start = checks.real_array(self.start_pose, "scene start_pose (x, y, h)", (3,), -COORD_MAX, COORD_MAX, "metres, radians")
        checks.real(start[2], "scene start_pose heading h", -np.pi, np.pi, unit="radians")
        checks.put(self, "start_pose", start)
        checks.instance(self.camera, "scene camera", CameraIntrinsics)
        jit = checks.real_array(self.start_jitter, "scene start_jitter (dx, dy, dh)", (3,), 0.0, COORD_MAX, "metres, radians")
        checks.real(jit[2], "scene start_jitter dh", 0.0, np.pi, unit="radians")
        checks.put(self, "start_jitter", tuple(jit.tolist()))

    @property
    def n_features(self) -> int:
        return int(self.points.shape[0])


_M = {"low": -COORD_MAX, "high": COORD_MAX, "unit": "metres"}


@F.specified(prefix="random scene ")
@dataclass(frozen=True)
class RandomSceneSpec:
    """Region of the ``random`` scene: points uniform in the box ``x_range x y_range x
    z_range`` of ``F*`` with ``|Z| >= min_abs_height`` (points at the camera's height
    make ``z_i`` vanish, see the conventions note); start uniform in ``start_x x start_y
    x start_h``, redrawn until every point is visible from it (and at the goal).

    Checked on construction (``TypeError`` for a wrong type, ``ValueError`` outside; from
    the field specs); ranges are stored as tuples of floats:

    {spec_table}

    When the env is made, a spec whose seeds would find no scene in ``max_tries`` more
    often than once in a million is refused, with the estimated fraction and the ranges to widen (:func:`vservo_gym.sim.simulator.feasibility`:
    the kernel's own sampler on fixed keys; ``y_range=(1, 2)`` fails about 27 % of seeds)."""

    x_range: tuple[float, float] = F.pair((2.0, 3.0), doc="in front of the goal (low > 0)", **_M)
    y_range: tuple[float, float] = F.pair((-0.6, 0.6), **_M)
    z_range: tuple[float, float] = F.pair((-0.6, 0.6), **_M)
    min_abs_height: float = F.custom(0.15, "[0, max|z_range|) metres")
    start_x: tuple[float, float] = F.pair((-2.0, 0.5), **_M)
    start_y: tuple[float, float] = F.pair((-0.5, 0.5), **_M)
    start_h: tuple[float, float] = F.pair((-0.4, 0.4), -np.pi, np.pi, unit="radians")
    max_tries: int = F.integer(1000, 1, 1_000_000)

    def __post_init__(self) -> None:
        F.validate(self)
        if self.x_range[0] <= 0:
            raise ValueError(f"random scene x_range must be in front of the goal (> 0), got {self.x_range!r}")
        top = max(abs(self.z_range[0]), abs(self.z_range[1]))
        low = checks.real(self.min_abs_height, "random scene min_abs_height", 0.0, top, high_open=True, unit="metres, < max|z_range|")
        checks.put(self, "min_abs_height", low)

    def short(self) -> str:
        """The spec with only the fields that differ from the defaults, for messages.

        >>> RandomSceneSpec(y_range=(1, 2)).short()
        'RandomSceneSpec(y_range=(1.0, 2.0))'
        """
        base = RandomSceneSpec()
        changed = [f"{f.name}={getattr(self, f.name)!r}" for f in fields(self) if getattr(self, f.name) != getattr(base, f.name)]
        return f"RandomSceneSpec({', '.join(changed)})"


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
    """The field of view of the points from ``pose``: the kernel's test (:mod:`vservo_gym.core.geometry`)."""
    X, m = geometry.project(points, pose, min_depth)
    return geometry.in_view(X, m, cam.image_box(), min_depth)


def validate_scene(scene: Scene, min_depth: float = 0.2) -> Scene:
    """Check that every feature is in front of the camera (``X* > min_depth``) and in the
    image at the goal (the desired image must show them all); raise ``ValueError`` naming
    the issue.  Types, shapes and ranges are checked by :class:`Scene` itself."""
    pts = scene.points
    behind = pts[:, 0] <= min_depth
    if behind.any():
        raise ValueError(
            f"scene points: features {np.flatnonzero(behind).tolist()} are behind the camera at the goal "
            f"(X* <= min_depth = {min_depth} m); move them forward or lower min_depth"
        )
    outside = ~_visible_from(pts, np.zeros(3), scene.camera, min_depth)
    if outside.any():
        c = scene.camera
        raise ValueError(f"scene points / camera: features {np.flatnonzero(outside).tolist()} are outside the image at the goal "
                         f"(camera fu={c.fu:g}, fv={c.fv:g}, u0={c.u0:g}, v0={c.v0:g}, width={c.width}, height={c.height} px); "
                         "the desired image must show every feature")
    return scene


def make_scene(scene: str | Scene, min_depth: float = 0.2, **overrides) -> Scene:
    """A named scene (see the module docstring) or a :class:`Scene` passed through, with
    dataclass fields overridden by keyword (e.g. ``start_jitter=(0.2, 0.2, 0.1)``),
    checked by :func:`validate_scene` with ``min_depth``."""
    if isinstance(scene, Scene):
        base = scene
    elif isinstance(scene, str):
        if scene == "random":
            raise ValueError("the 'random' scene is drawn per episode: ParkingConfig(scene='random') draws it")
        base = _fixed(scene)
    else:
        raise TypeError(f"scene must be a name in {SCENE_NAMES} or a Scene, got {type(scene).__name__}")
    return validate_scene(replace(base, **overrides) if overrides else base, min_depth)
