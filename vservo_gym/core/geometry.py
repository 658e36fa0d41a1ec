"""The camera geometry every layer shares: angle wrap, projection, image box, field of view.

One home for each, in two forms that give bit-identical results: a compiled scalar form
(numba ``@njit(inline="always")``, for the kernels: :func:`wrap`, :func:`wrap_atan2`,
:func:`to_camera_one`, :func:`project_one`, :func:`in_view_one`) and a numpy batch form
(:func:`wrap_angle`, :func:`wrap_angle_atan2`, :func:`points_in_camera`, :func:`project`,
:func:`in_view`) written with the same operations in the same order.

Frames (see :mod:`vservo_gym.vision.camera`): a point ``P* = (X*, Y*, Z*)`` of ``F*`` seen
from the camera pose ``(x, y, h)`` (position and heading of ``F`` in ``F*``) has depth
``X = c dx + s dy`` and normalized coordinates (Eq. (4)) ``y = (c dy - s dx) / X``,
``z = Z* / X``, with ``c, s = cos h, sin h`` and ``dx, dy = X* - x, Y* - y`` (Eqs. (6)-(8)
with ``theta = -h``); pixels follow by Eq. (3), ``u = u0 - fu y``, ``v = v0 - fv z``.
A point is in the field of view when it lies in front (``X > min_depth``) and inside the
image box: the normalized bounds of the image less ``margin_px`` on each side, bounds
inclusive (:func:`image_box`).

Example::

    >>> import numpy as np
    >>> X, m = project(np.array([[2.0, 0.0, -0.4]]), np.zeros(3))
    >>> X.tolist(), m.tolist()
    ([2.0], [[0.0, -0.2]])
    >>> box = image_box(700.0, 700.0, 340.0, 210.0, 680, 420)
    >>> in_view(X, m, box, 0.2).tolist()
    [True]
    >>> float(wrap_angle(3 * np.pi / 2))
    -1.5707963267948966
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from vservo_gym.core.jit import njit

__all__ = ["wrap_angle", "wrap", "wrap_angle_atan2", "wrap_atan2", "points_in_camera", "normalize", "project", "project_one",
           "to_camera_one", "image_box", "in_view", "in_view_one", "planar_direction"]


# --------------------------------------------------------------------------- angle wrap
def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Angle(s) wrapped to [-pi, pi): ``(a + pi) % (2 pi) - pi``.

    ``+-pi`` map to ``-pi``; an angle a rounding error below ``-pi`` can give ``+pi``
    (``(a + pi) % (2 pi)`` rounds up to ``2 pi``).  Scalars give a numpy float64 scalar.
    """
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@njit(cache=True, inline="always")
def wrap(a: float) -> float:
    """Compiled scalar :func:`wrap_angle`: the angle ``a`` wrapped to [-pi, pi).

    Python's float ``%`` (numba calls ``fmod`` through a helper, 15-20 ns) is ``t`` itself
    for ``0 <= t < 2 pi`` and ``t + 2 pi`` for ``-2 pi < t < 0``; those two cases, which hold
    every heading but a spinning robot's, are written out, bit for bit the same."""
    t, turn = a + math.pi, 2.0 * math.pi
    if 0.0 <= t < turn:
        return t - math.pi
    if -turn < t < 0.0:
        return (t + turn) - math.pi
    return t % turn - math.pi


def wrap_angle_atan2(a: np.ndarray | float) -> np.ndarray:
    """Angle(s) wrapped as ``atan2(sin a, cos a)``, in [-pi, pi] (``+pi`` stays ``pi``).

    The estimator's and the polar law's convention, kept where it defines published
    numbers: it keeps a small angle to within an ulp or so, where :func:`wrap_angle`'s
    ``(a + pi) - pi`` rounds it to a multiple of ``2**-51``; the two differ in the last bits
    of most angles (up to ~5e-14 at ``|a| ~ 1e3``).
    """
    return np.arctan2(np.sin(a), np.cos(a))


@njit(cache=True, inline="always")
def wrap_atan2(a: float) -> float:
    """Compiled scalar :func:`wrap_angle_atan2`."""
    return math.atan2(math.sin(a), math.cos(a))


# --------------------------------------------------------------------------- projection
def points_in_camera(P_star: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Static points of ``F*`` in the camera frame ``F`` at ``pose``, Eqs. (7)-(8) with
    ``theta = -h``: ``P = R(h)^T (P* - [x, y, 0])``, i.e. ``X = c dx + s dy``, ``Y = c dy - s dx``.

    Args:
        P_star: ``(N, 3)`` points in ``F*`` (or ``(B, N, 3)``, one scene per pose).
        pose: ``(3,)`` or ``(B, 3)`` camera poses ``(x, y, h)`` in ``F*``.

    Returns:
        ``(N, 3)`` for a single pose, ``(B, N, 3)`` for a batch.
    """
    pose = np.asarray(pose, dtype=float)
    P_star = np.asarray(P_star, dtype=float)
    if pose.shape[-1:] != (3,) or P_star.shape[-1:] != (3,):
        raise ValueError(f"pose must be (..., 3) and P_star (..., 3), got shapes {pose.shape} and {P_star.shape}")
    x, y, h = pose[..., 0, None], pose[..., 1, None], pose[..., 2, None]
    c, s = np.cos(h), np.sin(h)
    dx, dy = P_star[..., 0] - x, P_star[..., 1] - y
    out = np.empty(np.broadcast_shapes(dx.shape) + (3,))
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy  # = c dy - s dx bit for bit (IEEE addition commutes, negation is exact)
    out[..., 2] = np.broadcast_to(P_star[..., 2], dx.shape)
    return out


def planar_direction(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(p / |p|, |p|)`` of planar positions ``p`` ``(B, 2)``; the direction is 0 where
    ``|p| <= 1e-9`` (the goal itself has none)."""
    n = np.hypot(p[:, 0], p[:, 1])
    return np.where(n[:, None] > 1e-9, p / np.maximum(n, 1e-9)[:, None], 0.0), n


def normalize(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalized coordinates of Eq. (4) of points ``P`` of the camera frame: ``(y, z) = (Y/X, Z/X)``
    (as ``Y * (1/X)``, the kernel's order) and the depth ``X``.

    Points with ``X <= 0`` (behind the camera) get ``(y, z) = (0, 0)`` (signed zeros): check
    the depth (or :func:`in_view`) before using them.
    """
    P = np.asarray(P, dtype=float)
    X = P[..., 0]
    inv = np.divide(1.0, X, out=np.zeros_like(X), where=X > 0)
    return P[..., 1:3] * inv[..., None], X


def project(P_star: np.ndarray, pose: np.ndarray, min_depth: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Depth ``X`` and normalized ``(y, z)`` of static points of ``F*`` seen from ``pose``,
    Eqs. (4), (7)-(8): ``X = c dx + s dy``, ``(y, z) = (c dy - s dx, Z*) / X``
    (:func:`points_in_camera`, then :func:`normalize`).

    Args:
        P_star: ``(N, 3)`` points in ``F*`` (or ``(B, N, 3)``, one scene per pose).
        pose: ``(3,)`` or ``(B, 3)`` camera poses ``(x, y, h)`` in ``F*``.
        min_depth: points with ``X <= min_depth`` get ``(y, z) = (+0, +0)``, as in :func:`project_one`.

    Returns:
        ``X`` ``(N,)`` or ``(B, N)`` and ``m`` of that shape plus a trailing axis of 2.
    """
    P = points_in_camera(P_star, pose)
    X = P[..., 0]
    front = X > min_depth
    inv = np.divide(1.0, X, out=np.zeros_like(X), where=front)
    return X, np.where(front[..., None], P[..., 1:3] * inv[..., None], 0.0)


@njit(cache=True, inline="always")
def to_camera_one(px: float, py: float, x: float, y: float, c: float, s: float) -> tuple[float, float]:
    """Compiled scalar :func:`points_in_camera`: ``(X, Y)`` of the point ``(px, py)`` of ``F*``
    from the pose ``(x, y, h)`` given as ``x, y, c = cos h, s = sin h`` (a direction: ``x = y = 0``)."""
    dx, dy = px - x, py - y
    return c * dx + s * dy, c * dy - s * dx


@njit(cache=True, inline="always")
def project_one(px: float, py: float, pz: float, x: float, y: float, c: float, s: float,
                min_depth: float) -> tuple[float, float, float]:
    """Compiled scalar :func:`project` of the point ``(px, py, pz)`` from the pose
    ``(x, y, h)`` given as ``x, y, c = cos h, s = sin h`` (computed once per pose):
    returns ``(X, y, z)``, with ``(y, z) = (0, 0)`` where ``X <= min_depth``."""
    X, Y = to_camera_one(px, py, x, y, c, s)
    if X > min_depth:
        inv = 1.0 / X
        return X, Y * inv, pz * inv
    return X, 0.0, 0.0


# --------------------------------------------------------------------------- image box, field of view
def image_box(fu: float, fv: float, u0: float, v0: float, width: float, height: float,
              margin_px: Sequence[float] = (0.0, 0.0)) -> np.ndarray:
    """``(y_lo, y_hi, z_lo, z_hi)``: the normalized coordinates (Eq. (5)) of the image less
    ``margin_px = (mu, mv)`` pixels on each side; ``y_hi = (u0 - mu) / fu``,
    ``y_lo = (u0 - width + mu) / fu`` and the same in ``z`` with ``v0, height, mv, fv``.

    :raises ValueError: a focal length that is not positive, or a margin that is not two values.
    """
    if not (fu > 0 and fv > 0):
        raise ValueError(f"image_box: focal lengths must be positive, got fu={fu!r}, fv={fv!r}")
    if len(margin_px) != 2:
        raise ValueError(f"image_box: margin_px must be two values (mu, mv), got {margin_px!r}")
    mu, mv = margin_px
    return np.array([(u0 - width + mu) / fu, (u0 - mu) / fu, (v0 - height + mv) / fv, (v0 - mv) / fv])


def in_view(X: np.ndarray, m: np.ndarray, box: Sequence[float], min_depth: float) -> np.ndarray:
    """Boolean field of view of points with depth ``X`` and normalized ``m`` (``(..., 2)``):
    in front (``X > min_depth``) and inside ``box`` (:func:`image_box`), bounds inclusive."""
    y_lo, y_hi, z_lo, z_hi = box
    y, z = m[..., 0], m[..., 1]
    return (X > min_depth) & (y_lo <= y) & (y <= y_hi) & (z_lo <= z) & (z <= z_hi)


@njit(cache=True, inline="always")
def in_view_one(X: float, y: float, z: float, min_depth: float, y_lo: float, y_hi: float, z_lo: float,
                z_hi: float) -> bool:
    """Compiled scalar :func:`in_view` of one point."""
    return X > min_depth and y_lo <= y <= y_hi and z_lo <= z <= z_hi
