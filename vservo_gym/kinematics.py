"""Differential-drive kinematics of the camera frame (Section II, Fig. 1).

The robot base (midpoint of the wheel axis) is a unicycle driven by the forward speed
``v`` (m/s) and the yaw rate ``w`` (rad/s).  The camera sits ``offset`` metres ahead of the
base along the heading (the paper assumes ``offset = 0``; ViSP's Pioneer has 0.13 m).
Poses are those of the **camera** in ``F*`` (see :mod:`vservo_gym.camera`).

For constant ``(v, w)`` over a step the base moves on an exact circular arc: its chord has
length ``v dt sinc(w dt / 2)`` and points along ``h + w dt / 2``; no Euler error.

Example::

    >>> import numpy as np
    >>> from vservo_gym.kinematics import integrate_arc
    >>> integrate_arc(np.array([0.0, 0.0, 0.0]), v=1.0, w=np.pi / 2, dt=1.0).round(4).tolist()
    [0.6366, 0.6366, 1.5708]
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RobotLimits", "integrate_arc", "limit_command"]


@dataclass(frozen=True)
class RobotLimits:
    """Speed and acceleration limits.  Defaults lie within a Pioneer 3-DX's (1.2 m/s,
    300 deg/s; ARIA's default accelerations 0.3 m/s^2 and 100 deg/s^2): 1 m/s, 1 rad/s,
    0.5 m/s^2, 100 deg/s^2.  The unit speed limits make the action box exactly
    ``[-1, 1]^2`` in physical units, the range RL libraries expect.  An acceleration of
    ``inf`` disables that limit."""

    v_max: float = 1.0
    w_max: float = 1.0
    a_v_max: float = 0.5
    a_w_max: float = float(np.deg2rad(100.0))

    def __post_init__(self) -> None:
        for name in ("v_max", "w_max", "a_v_max", "a_w_max"):
            val = getattr(self, name)
            if np.isnan(val) or val <= 0:
                raise ValueError(f"{name} must be > 0 (inf allowed for accelerations), got {val!r}")
        for name in ("v_max", "w_max"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")


def limit_command(
    command: np.ndarray, previous: np.ndarray, limits: RobotLimits, dt: float
) -> np.ndarray:
    """Clip ``(..., 2)`` commands ``(v, w)`` to the speed limits and to what the
    acceleration limits allow from the previously applied ``(v, w)`` within ``dt``."""
    vmax = np.array([limits.v_max, limits.w_max])
    step = np.array([limits.a_v_max, limits.a_w_max]) * dt
    out = np.clip(command, -vmax, vmax)
    return np.clip(out, previous - step, previous + step)


def integrate_arc(
    pose: np.ndarray, v: np.ndarray | float, w: np.ndarray | float, dt: float, offset: float = 0.0
) -> np.ndarray:
    """Exact pose after ``dt`` seconds at constant ``(v, w)``.

    Args:
        pose: ``(..., 3)`` camera poses ``(x, y, h)`` in ``F*``.
        v, w: base forward speed (m/s) and yaw rate (rad/s), broadcastable to ``pose[..., 0]``.
        dt: step length in s.
        offset: camera position ahead of the wheel-axis midpoint, m.

    Returns:
        ``(..., 3)`` poses; the heading is not wrapped (it stays continuous).
    """
    pose = np.asarray(pose, dtype=float)
    x, y, h = pose[..., 0], pose[..., 1], pose[..., 2]
    dh = np.asarray(w, dtype=float) * dt
    if offset:
        x, y = x - offset * np.cos(h), y - offset * np.sin(h)
    half = 0.5 * dh
    sinc = np.divide(np.sin(half), half, out=np.ones_like(half), where=half != 0)
    chord = np.asarray(v, dtype=float) * dt * sinc
    mid = h + half
    out = np.empty(np.broadcast_shapes(x.shape, dh.shape) + (3,))
    out[..., 0] = x + chord * np.cos(mid)
    out[..., 1] = y + chord * np.sin(mid)
    out[..., 2] = h + dh
    if offset:
        out[..., 0] += offset * np.cos(out[..., 2])
        out[..., 1] += offset * np.sin(out[..., 2])
    return out
