"""Differential-drive kinematics of the camera frame (Section II, Fig. 1).

The robot base (midpoint of the wheel axis) is a unicycle driven by the forward speed
``v`` (m/s) and the yaw rate ``w`` (rad/s).  The camera sits ``offset`` metres ahead of the
base along the heading (the paper assumes ``offset = 0``; ViSP's Pioneer has 0.13 m).
Poses are those of the **camera** in ``F*`` (see :mod:`vservo_gym.vision.camera`).

For constant ``(v, w)`` over a step the base moves on an exact circular arc: its chord has
length ``v dt sinc(w dt / 2)`` and points along ``h + w dt / 2``; no Euler error.

Example::

    >>> import numpy as np
    >>> from vservo_gym.sim.kinematics import integrate_arc
    >>> integrate_arc(np.array([0.0, 0.0, 0.0]), v=1.0, w=np.pi / 2, dt=1.0).round(4).tolist()
    [0.6366, 0.6366, 1.5708]
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from vservo_gym.vision import checks

__all__ = ["RobotLimits", "integrate_arc", "limit_command", "arc_step", "clip_command"]


@dataclass(frozen=True)
class RobotLimits:
    """Speed and acceleration limits.  Defaults lie within a Pioneer 3-DX's (1.2 m/s,
    300 deg/s; ARIA's default accelerations 0.3 m/s^2 and 100 deg/s^2): 1 m/s, 1 rad/s,
    0.5 m/s^2, 100 deg/s^2.  The unit speed limits make the action box exactly
    ``[-1, 1]^2`` in physical units, the range RL libraries expect.  An acceleration of
    ``inf`` disables that limit.

    Allowed (``TypeError`` for a non-number, ``ValueError`` outside): ``v_max`` in
    (0, 10] m/s, ``w_max`` in (0, 20] rad/s, ``a_v_max`` in (0, 1000] m/s^2 or inf,
    ``a_w_max`` in (0, 1000] rad/s^2 or inf."""

    v_max: float = 1.0
    w_max: float = 1.0
    a_v_max: float = 0.5
    a_w_max: float = float(np.deg2rad(100.0))

    def __post_init__(self) -> None:
        for name, high, unit, inf_ok in _LIMITS:
            checks.put(self, name, checks.real(getattr(self, name), name, 0.0, high, low_open=True, unit=unit, inf_ok=inf_ok))


# name, upper bound, unit, inf allowed (no acceleration limit)
_LIMITS = (("v_max", 10.0, "m/s", False), ("w_max", 20.0, "rad/s", False),
           ("a_v_max", 1e3, "m/s^2", True), ("a_w_max", 1e3, "rad/s^2", True))


@njit(cache=True, inline="always")
def clip_command(v, w, pv, pw, v_max, w_max, dv, dw):
    """One command ``(v, w)`` clipped to the speed limits, then to ``+-(dv, dw)`` (the
    acceleration limits times ``dt``) around the previous command ``(pv, pw)``."""
    v = min(max(v, -v_max), v_max)
    w = min(max(w, -w_max), w_max)
    return min(max(v, pv - dv), pv + dv), min(max(w, pw - dw), pw + dw)


@njit(cache=True, inline="always")
def arc_step(x, y, h, v, w, dt, offset):
    """The exact camera pose after ``dt`` at constant ``(v, w)`` (see the module docstring)."""
    dh = w * dt
    if offset != 0.0:
        x, y = x - offset * math.cos(h), y - offset * math.sin(h)
    half = 0.5 * dh
    chord = v * dt * (math.sin(half) / half if half != 0.0 else 1.0)
    mid = h + half
    x, y, h = x + chord * math.cos(mid), y + chord * math.sin(mid), h + dh
    if offset != 0.0:
        x, y = x + offset * math.cos(h), y + offset * math.sin(h)
    return x, y, h


@njit(cache=True)
def _limit_batch(cmd, prev, v_max, w_max, dv, dw, out):
    for i in range(cmd.shape[0]):
        out[i, 0], out[i, 1] = clip_command(cmd[i, 0], cmd[i, 1], prev[i, 0], prev[i, 1], v_max, w_max, dv, dw)


@njit(cache=True)
def _arc_batch(pose, v, w, dt, offset, out):
    for i in range(pose.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = arc_step(pose[i, 0], pose[i, 1], pose[i, 2], v[i], w[i], dt, offset)


def limit_command(
    command: np.ndarray, previous: np.ndarray, limits: RobotLimits, dt: float
) -> np.ndarray:
    """Clip ``(..., 2)`` commands ``(v, w)`` to the speed limits and to what the
    acceleration limits allow from the previously applied ``(v, w)`` within ``dt``
    (:func:`clip_command`, the simulator's own code, over the leading axes)."""
    cmd = np.asarray(command, dtype=np.float64)
    shape = np.broadcast_shapes(cmd.shape, np.shape(previous))
    c = np.ascontiguousarray(np.broadcast_to(cmd, shape)).reshape(-1, 2)
    p = np.ascontiguousarray(np.broadcast_to(np.asarray(previous, np.float64), shape)).reshape(-1, 2)
    out = np.empty_like(c)
    _limit_batch(c, p, float(limits.v_max), float(limits.w_max), float(limits.a_v_max * dt), float(limits.a_w_max * dt), out)
    return out.reshape(shape)


def integrate_arc(
    pose: np.ndarray, v: np.ndarray | float, w: np.ndarray | float, dt: float, offset: float = 0.0
) -> np.ndarray:
    """Exact pose after ``dt`` seconds at constant ``(v, w)`` (:func:`arc_step`, the
    simulator's own code, over the leading axes).

    Args:
        pose: ``(..., 3)`` camera poses ``(x, y, h)`` in ``F*``.
        v, w: base forward speed (m/s) and yaw rate (rad/s), broadcastable to ``pose[..., 0]``.
        dt: step length in s.
        offset: camera position ahead of the wheel-axis midpoint, m.

    Returns:
        ``(..., 3)`` poses; the heading is not wrapped (it stays continuous).
    """
    pose = np.asarray(pose, dtype=np.float64)
    lead = np.broadcast_shapes(pose.shape[:-1], np.shape(v), np.shape(w))
    P = np.ascontiguousarray(np.broadcast_to(pose, lead + (3,))).reshape(-1, 3)
    vv = np.ascontiguousarray(np.broadcast_to(np.asarray(v, np.float64), lead)).reshape(-1)
    ww = np.ascontiguousarray(np.broadcast_to(np.asarray(w, np.float64), lead)).reshape(-1)
    out = np.empty_like(P)
    _arc_batch(P, vv, ww, float(dt), float(offset), out)
    return out.reshape(lead + (3,))
