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
from vservo_gym.core.jit import njit

from vservo_gym.core.geometry import wrap_angle
from vservo_gym.core import fields as F

__all__ = ["RobotLimits", "integrate_arc", "limit_command", "arc_step", "clip_command", "min_steps_to_cover", "park_time_bound"]


@F.specified()
@dataclass(frozen=True)
class RobotLimits:
    """Speed and acceleration limits.  Defaults lie within a Pioneer 3-DX's (1.2 m/s,
    300 deg/s; ARIA's default accelerations 0.3 m/s^2 and 100 deg/s^2): 1 m/s, 1 rad/s,
    0.5 m/s^2, 100 deg/s^2.  The unit speed limits make the action box exactly
    ``[-1, 1]^2`` in physical units, the range RL libraries expect.  An acceleration of
    ``inf`` disables that limit.

    Allowed (``TypeError`` for a non-number, ``ValueError`` outside; from the field specs):

    {spec_table}
    """

    v_max: float = F.real(1.0, 0.0, 10.0, low_open=True, unit="m/s")
    w_max: float = F.real(1.0, 0.0, 20.0, low_open=True, unit="rad/s")
    a_v_max: float = F.real(0.5, 0.0, 1e3, low_open=True, unit="m/s^2", inf_ok=True, doc="inf: no limit")
    a_w_max: float = F.real(float(np.deg2rad(100.0)), 0.0, 1e3, low_open=True, unit="rad/s^2", inf_ok=True,
                            doc="100 deg/s^2; inf: no limit")

    def __post_init__(self) -> None:
        F.validate(self)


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


def min_steps_to_cover(distance: np.ndarray, speed_max: float, step_change: float, end_speed: float, dt: float) -> np.ndarray:
    """The fewest steps of ``dt`` in which a command starting at rest, changing by at most
    ``step_change`` per step, at most ``speed_max`` and at most ``end_speed`` at the last step,
    covers ``distance`` (one coordinate of the motion: a length at speed ``v`` or an angle at
    rate ``w``).  The most a command of ``n`` steps covers is ``dt * sum_k min(speed_max,
    k * step_change, (n - k) * step_change + end_speed)``; the answer is the first ``n`` that
    reaches ``distance`` (exact for the env's clipped, piecewise-constant commands)."""
    d = np.asarray(distance, dtype=float)
    out = np.zeros(d.shape, dtype=np.int64)
    todo = d > 0
    n = 0
    while todo.any():
        n += 1
        k = np.arange(1, n + 1)
        reach = dt * np.minimum(np.minimum(speed_max, k * step_change), (n - k) * step_change + end_speed).sum()
        hit = todo & (reach >= d)
        out[hit] = n
        todo &= ~hit
        if n > 10**6:  # pragma: no cover - distances are bounded by the scenes
            raise ValueError("park_time_bound: distance too large for the limits")
    return out


def park_time_bound(pose: np.ndarray, limits: RobotLimits, dt: float, position_tol: float, heading_tol: float,
                    stop_speed: float, stop_yaw_rate: float, park_steps: int, offset: float = 0.0) -> np.ndarray:
    """A lower bound (s) on the time to park from rest at the camera poses ``pose`` ``(B, 3)``
    (v1's success: inside the tolerance and stopped for ``park_steps`` steps).

    The camera must cover at least ``|p| - position_tol`` of path and turn through at least
    ``|h| - heading_tol``, each from rest and ending at the stop thresholds under the speed and
    acceleration limits (:func:`min_steps_to_cover`; the camera ahead of the axle by
    ``offset`` moves at most ``v + |offset| w``); the two can overlap, so the bound takes the
    longer, then adds the ``park_steps - 1`` steps of the dwell after the first step inside."""
    pose = np.atleast_2d(np.asarray(pose, dtype=float))
    dist = np.maximum(np.hypot(pose[:, 0], pose[:, 1]) - position_tol, 0.0)
    turn = np.maximum(np.abs(wrap_angle(pose[:, 2])) - heading_tol, 0.0)
    o = abs(float(offset))
    n_move = min_steps_to_cover(dist, limits.v_max + o * limits.w_max, (limits.a_v_max + o * limits.a_w_max) * dt,
                                stop_speed + o * stop_yaw_rate, dt)
    n_turn = min_steps_to_cover(turn, limits.w_max, limits.a_w_max * dt, stop_yaw_rate, dt)
    return (np.maximum(n_move, n_turn) + (park_steps - 1)) * dt
