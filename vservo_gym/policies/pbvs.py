"""Reference policies other than the paper's: the controller on the true state, and PBVS.

* :class:`OraclePolicy` -- the controller of Sections IV-V fed with the *true* heading and
  the noise-free image of the true scene (an upper reference that cheats).
* :class:`PolarPBVSPolicy` -- classical position-based servoing in polar coordinates
  (Aicardi et al., 1995) on the estimated pose.

Same ``predict`` signature and episode-start rules as
:class:`vservo_gym.policies.AnalyticPolicy`; both are re-exported by
:mod:`vservo_gym.policies`.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import numpy as np

from vservo_gym.vision.camera import normalize, points_in_camera
from vservo_gym.vision.checks import real, real_array
from vservo_gym.control import Gains, TimeVaryingLaw, polar_batch, rho_from_image, servo_command, servo_errors
from vservo_gym.policies._checks import _checked, _got, _real
from vservo_gym.policies.base import BatchEstimate, _default_estimator, _ServoBase, env_parts, select_point
from vservo_gym.sim.scenes import COORD_MAX

__all__ = ["OraclePolicy", "PolarPBVSPolicy", "polar_command"]


class OraclePolicy(_ServoBase):
    """The controller of Sections IV-V on the **true** state: an upper reference that cheats.

    ``e0`` is the true heading ``h`` and ``rho`` comes from the noise-free projection of the
    true scene point (even outside the image); ``rho*`` from the noise-free desired image.
    The pose comes from ``pose_fn()`` (``(3,)`` or ``(B, 3)``), e.g. the env's internal state
    (:meth:`from_env`); the observation is used only for its batch size.

    Args:
        points_star: ``(N, 3)`` scene points in ``F*`` (``env.unwrapped.scene.points``), or
            ``(B, N, 3)`` one scene per env (the native vector env's ``sim.points``); or a
            callable returning them (re-read at every episode start).
        pose_fn: returns ``(3,)`` or ``(B, 3)`` poses.  :meth:`from_env` detects the native
            vector env and reads ``env.unwrapped.sim.points`` / ``sim.pose`` live.
        dt, gains, eps, v_max, w_max, action_space: as in :class:`AnalyticPolicy` (checked alike).
    """

    def __init__(self, points_star: np.ndarray | Callable[[], np.ndarray], pose_fn: Callable[[], np.ndarray],
                 dt: float = 0.1, gains: Gains | None = None, eps: float = 0.01, v_max: float | None = None,
                 w_max: float | None = None, action_space: Any = None) -> None:
        dt, v_max, w_max, action_space, gains, eps = _checked(dt=dt, v_max=v_max, w_max=w_max, action_space=action_space,
                                                              gains=gains, eps=eps)
        if not callable(pose_fn):
            raise TypeError(f"pose_fn must be a callable returning the true pose(s), got {_got(pose_fn)}")
        super().__init__(dt, v_max, w_max, action_space)
        if not callable(points_star):
            try:
                nd = 3 if np.ndim(points_star) == 3 else 2
            except ValueError:  # ragged
                nd = 2
            P = real_array(points_star, "points_star", (None,) * (nd - 1) + (3,), -COORD_MAX, COORD_MAX, "metres")
            self._points = lambda: P
        else:
            self._points = points_star
        self.pose_fn, self.gains, self.eps = pose_fn, gains, eps
        self.law = TimeVaryingLaw(gains)  # the paper's law; its gains checked against the true |Z_i|
        self.points_star = np.asarray(self._points(), dtype=float)

    @property
    def m_star(self) -> np.ndarray:
        """Noise-free desired image of the current scene(s) (``(N, 2)`` or ``(B, N, 2)``)."""
        return normalize(points_in_camera(self.points_star, np.zeros(3)))[0]

    @classmethod
    def from_env(cls, env: Any, **kwargs: Any) -> "OraclePolicy":
        """Oracle reading ``env.unwrapped``'s true pose (``pose``) and scene (``scene_points``,
        re-read at each episode start), or the native vector env's ``sim.pose`` ``(B, 3)`` and
        ``sim.points`` ``(B, N, 3)``, or an :class:`~vservo_gym.policies.base.EnvParts`'s
        ``pose_fn`` / ``points_fn``; ``dt`` and the action space of ``env``.
        ``evaluate_policy(oracle, env)`` must step that same env object, so that the pose read
        is the one being stepped."""
        parts = env_parts(env)
        kwargs = {"dt": parts.dt, "action_space": parts.action_space, **kwargs}
        if parts.pose_fn is not None and parts.points_fn is not None:
            return cls(parts.points_fn, parts.pose_fn, **kwargs)
        base = env.unwrapped
        sim = getattr(base, "sim", None)
        if hasattr(base, "num_envs") and sim is not None and np.ndim(getattr(sim, "points", None)) == 3:
            # native vector env: per-env scenes (B, N, 3) and poses (B, 3), read live
            return cls(lambda: np.asarray(sim.points, dtype=float), lambda: np.asarray(sim.pose, dtype=float), **kwargs)
        points = (lambda: base.scene_points) if hasattr(base, "scene_points") else base.scene.points
        return cls(points, lambda: np.asarray(base.pose, dtype=float), **kwargs)

    def _alloc(self, B: int, N: int) -> None:
        super()._alloc(B, N)
        self.law.alloc(B)

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None,
                episode_start: Any = None, deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style predict; see the class docstring."""
        o, single = self._batch(observation, episode_start)
        B = o["features"].shape[0]
        pose = np.broadcast_to(np.asarray(self.pose_fn(), dtype=float).reshape(-1, 3), (B, 3))
        if self._need_start.any():  # a random scene may change at reset
            self.points_star = np.asarray(self._points(), dtype=float)
        P_all = np.broadcast_to(self.points_star.reshape((-1,) + self.points_star.shape[-2:]),
                                (B,) + self.points_star.shape[-2:])           # (B, N, 3) per env
        m_star = normalize(points_in_camera(P_all, np.zeros((B, 3))))[0]
        m, _ = normalize(points_in_camera(P_all, pose))
        for b in np.flatnonzero(self._need_start):
            i = select_point(m[b], m_star[b], np.ones(m_star.shape[1]))
            self.law.start(b, float(np.sign(P_all[b, i, 2])) or 1.0, abs_Z=abs(P_all[b, i, 2]))  # the oracle knows |Z_i|
            self.index[b], self.t[b] = i, 0.0
        self._need_start[:] = False
        ar = np.arange(B)
        P = points_in_camera(P_all[ar, self.index][:, None, :], pose)[:, 0]  # (B, 3)
        rho = np.stack([P[:, 1] / P[:, 2], P[:, 0] / P[:, 2]], axis=1)          # (Y, X)/Z
        e = servo_errors(pose[:, 2], rho, rho_from_image(m_star[ar, self.index]))
        return self._finish(servo_command(e, self.t, self.law.stacked(), self.eps), single, state)


class PolarPBVSPolicy(_ServoBase):
    """Position-based servoing in polar coordinates (Aicardi et al., 1995) on the estimate.

    Pose from the estimate: ``h = -theta``, ``(x, y) = -R(h) T`` (Eq. (7) with the frames of
    :mod:`vservo_gym.vision.camera`).  The translation is known only up to ``X_c*``, the desired
    depth of a point ``c`` fixed per episode (``T/X_c* = t_scaled * depth_ratios[c]``).
    **Scale assumption**: position = ``depth_scale * T/X_c*`` with a nominal ``depth_scale``
    (m).  Only ``v`` scales with it (the polar angles are scale free), so a wrong
    ``depth_scale`` just rescales ``gamma``; convergence is unaffected.

    With ``e`` the distance to the goal, ``a`` the bearing of the goal relative to the
    heading and ``phi`` its direction in ``F*``: ``v = gamma cos(a) e``,
    ``w = k a + gamma cos(a) sin(a)/a (a + h_gain phi)``.  Within ``eps_pos`` of the goal it
    only turns to ``h = 0`` (``w = -k h``, zero once ``|h| < eps_h``): the bearing is noise there.
    On estimator failure the safe action is zero.

    Checked on construction (``TypeError``/``ValueError`` naming the argument): ``gamma``,
    ``k``, ``h_gain`` in (0, 100] (> 0: the Lyapunov conditions), ``depth_scale`` in (0, 1000] m,
    ``eps_pos`` in [0, 10] m, ``eps_h`` in [0, pi] rad; the others as in :class:`AnalyticPolicy`.
    """

    def __init__(self, dt: float = 0.1, gamma: float = 0.3, k: float = 0.8, h_gain: float = 1.5,
                 depth_scale: float = 1.0, eps_pos: float = 0.02, eps_h: float = 0.005,
                 v_max: float | None = None, w_max: float | None = None, action_space: Any = None,
                 estimator: Callable[..., Any] | None = None) -> None:
        dt, v_max, w_max, action_space, estimator = _checked(dt=dt, v_max=v_max, w_max=w_max, action_space=action_space,
                                                             estimator=estimator)
        super().__init__(dt, v_max, w_max, action_space)
        gain = _real(0.0, 100.0, "(")
        self.gamma, self.k, self.h_gain = gain(gamma, "gamma"), gain(k, "k"), gain(h_gain, "h_gain")
        self.depth_scale = real(depth_scale, "depth_scale", 0.0, 1e3, low_open=True, unit="m")
        self.eps_pos, self.eps_h = real(eps_pos, "eps_pos", 0.0, 10.0, unit="m"), real(eps_h, "eps_h", 0.0, math.pi, unit="rad")
        self.estimator = estimator or _default_estimator

    @classmethod
    def from_env(cls, env: Any, **options: Any) -> "PolarPBVSPolicy":
        """PBVS with the ``dt`` and action space of ``env`` (single or native vector env, or an
        :class:`~vservo_gym.policies.base.EnvParts`); ``options`` (constructor arguments) take precedence."""
        parts = env_parts(env)
        return cls(**{"dt": parts.dt, "action_space": parts.action_space, **options})

    def _alloc(self, B: int, N: int) -> None:
        super()._alloc(B, N)
        self.prev_theta = np.full(B, np.nan)

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None,
                episode_start: Any = None, deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style predict; see the class docstring."""
        o, single = self._batch(observation, episode_start)
        f, vis, des = o["features"], o["visible"].astype(bool), o["desired"]
        B, N = f.shape[:2]
        for b in np.flatnonzero(self._need_start):
            self.index[b] = select_point(f[b], des[b], vis[b])
            self.prev_theta[b], self.t[b] = np.nan, 0.0
        self._need_start[:] = False
        est = BatchEstimate(self.estimator(f, des, vis.astype(np.int8), self.prev_theta.copy()), B, N)
        ar = np.arange(B)
        ratio = est.depth_ratios[ar, self.index]
        ratio = np.where(np.isfinite(ratio), ratio, 1.0)  # unknown ratio: use the estimator's reference
        T = est.t_scaled * ratio[:, None] * self.depth_scale
        u = polar_command(-est.theta, T, self.gamma, self.k, self.h_gain, self.eps_pos, self.eps_h)
        u[~(est.ok & np.all(np.isfinite(T), axis=1))] = 0.0
        self.prev_theta = np.where(est.ok, est.theta, self.prev_theta)
        return self._finish(u, single, state)


def polar_command(h: np.ndarray, T: np.ndarray, gamma: float, k: float, h_gain: float,
                  eps_pos: float = 0.01, eps_h: float = 0.005) -> np.ndarray:
    """Aicardi et al. (1995) control from heading ``h`` ``(B,)`` and ``T = -R(h)^T p`` ``(B, 2)``:
    :func:`~vservo_gym.control.polar_law` (the planner's tail law) at the pose ``p = -R(h) T``.

    >>> polar_command(np.zeros(1), np.array([[1.0, 0.0]]), 0.3, 0.8, 1.5).round(3).tolist()
    [[0.3, 0.0]]
    """
    from vservo_gym.vision.estimation import pose_from_motion  # lazily, as the estimator (policies.base)

    h, p = pose_from_motion(-np.asarray(h, dtype=float), T)  # p = -R(h) T
    pose = np.ascontiguousarray(np.column_stack([p, h]), dtype=float)
    return polar_batch(pose, float(gamma), float(k), float(h_gain), float(eps_pos), float(eps_h))
