"""Reference policies with Stable-Baselines3's ``predict`` signature.

* :class:`AnalyticPolicy` -- the paper's method: motion estimation (Section III, from
  :mod:`vservo_gym.estimation`) + the error system and controller of Sections IV-V
  (:mod:`vservo_gym.control`).
* :class:`OraclePolicy` -- the same controller fed with the *true* heading and the
  noise-free image of the true scene (an upper reference that cheats).
* :class:`PolarPBVSPolicy` -- classical position-based servoing in polar coordinates
  (Aicardi et al., 1995) on the estimated pose.

All take the environment's observation dict (``features`` ``(N, 2)`` or ``(B, N, 2)``,
``visible``, ``desired``) and return ``(action, state)`` with ``action`` ``(2,)`` or ``(B, 2)``
float32 ``(v, w)`` clipped to ``[-v_max, v_max] x [-w_max, w_max]``.  They keep their own
per-environment clock and memory, reset where ``episode_start[b]`` is true, when the batch
size changes, or by :meth:`reset`.  Without ``episode_start`` a call continues the current
episode (the first call after construction or :meth:`reset` starts one): call
:meth:`reset` between episodes when stepping an env by hand.  ``state`` is passed through.

Example (one env, true-motion estimator stubbed by a closed loop in the tests)::

    >>> pol = AnalyticPolicy(dt=0.1, v_max=0.75, w_max=1.0)
    >>> pol.eps
    0.01
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

from vservo_gym.camera import normalize, points_in_camera
from vservo_gym.control import (
    Gains,
    check_gains,
    gains_for_sign,
    rho_from_image,
    rho_from_motion,
    servo_command,
    servo_errors,
)

__all__ = ["AnalyticPolicy", "OraclePolicy", "PolarPBVSPolicy", "BatchEstimate", "select_point"]

#: estimator statuses whose theta is trusted
_GOOD = ("ok", "two_point")


class BatchEstimate:
    """Batched view of the estimator's output: ``theta`` ``(B,)``, ``t_scaled`` ``(B, 2)``,
    ``ref_index`` ``(B,)``, ``depth_ratios`` ``(B, N)`` (``X_ref*/X_j*``, NaN if unknown),
    ``ok`` ``(B,)`` (status in ``ok``/``two_point``)."""

    def __init__(self, raw: Any, B: int, N: int) -> None:
        items = raw if isinstance(raw, (list, tuple)) else None
        get = (lambda name, default: np.array([getattr(r, name, default) for r in items], dtype=object)) \
            if items is not None else (lambda name, default: getattr(raw, name, default))
        self.theta = _float(get("theta", np.nan), (B,))
        self.t_scaled = _float(get("t_scaled", np.nan), (B, 2))
        self.ref_index = np.asarray(_float(get("ref_index", 0), (B,)), dtype=float)
        dr = get("depth_ratios", None)
        if dr is None or (items is not None and any(d is None for d in dr)):
            self.depth_ratios = np.full((B, N), np.nan)
            self.depth_ratios[np.arange(B), np.nan_to_num(self.ref_index).astype(int)] = 1.0
        else:
            d = _float(dr, (B, N))
            self.depth_ratios = np.where(d > 0, d, np.nan)  # the estimator reports 0 = not estimated
        status = np.broadcast_to(np.asarray(get("status", "ok"), dtype=object).reshape(-1), (B,))
        # names ("ok", ...) or the batch estimator's int codes (0 = ok, 1 = two_point)
        self.ok = np.array([s in _GOOD if isinstance(s, str) else int(s) in (0, 1) for s in status])
        self.ok &= np.isfinite(self.theta)


def _float(val: Any, shape: tuple[int, ...]) -> np.ndarray:
    if isinstance(val, np.ndarray) and val.dtype == object:
        val = np.stack([np.asarray(v, dtype=float) for v in val])
    return np.broadcast_to(np.asarray(val, dtype=float), shape).astype(float)


def _default_estimator(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray, prev_theta: np.ndarray) -> Any:
    from vservo_gym import estimation  # imported lazily: it is heavy and optional for the oracle

    if hasattr(estimation, "estimate_motion_batch"):
        return estimation.estimate_motion_batch(m, m_star, visible, prev_theta)
    return [estimation.estimate_motion(m[b], m_star[b], visible=visible[b],
                                       prev_theta=None if np.isnan(prev_theta[b]) else float(prev_theta[b]))
            for b in range(m.shape[0])]


def select_point(yz: np.ndarray, yz_star: np.ndarray, visible: np.ndarray) -> int:
    """Controlled point ``i``: visible now and in the desired image, with the largest
    ``min(|z_i|, |z_i*|)`` -- ``rho = (y/z, 1/z)`` of Eq. (34) is best conditioned, and a
    large ``|z|`` keeps ``|v| ~ |k1| X/|Z|`` moderate (Eq. (57)).  Falls back to the desired
    image alone when no point qualifies.

    >>> select_point(np.array([[0.1, -0.05], [0.0, -0.2]]), np.array([[0.1, -0.1], [0.0, -0.3]]), np.array([1, 1]))
    1
    """
    z, zs = np.abs(yz[:, 1]), np.abs(yz_star[:, 1])
    seen_star = np.any(yz_star != 0, axis=1)
    score = np.where((np.asarray(visible) > 0) & seen_star, np.minimum(z, zs), -1.0)
    if score.max() <= 0:
        score = np.where(seen_star, zs, -1.0)
    return int(np.argmax(score))


class _ServoBase:
    """Shared bookkeeping: batch handling, clocks, clipping, episode starts."""

    def __init__(self, dt: float, v_max: float | None, w_max: float | None, action_space: Any) -> None:
        if action_space is not None:
            low, high = np.asarray(action_space.low, float), np.asarray(action_space.high, float)
        else:
            vm = np.inf if v_max is None else float(v_max)
            wm = np.inf if w_max is None else float(w_max)
            low, high = np.array([-vm, -wm]), np.array([vm, wm])
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.dt, self.low, self.high = float(dt), low, high
        self._B = 0

    def reset(self) -> None:
        """Forget all episodes: the next call starts a new one in every env."""
        self._B = 0

    def _alloc(self, B: int, N: int) -> None:
        self._B = B
        self.t = np.zeros(B)
        self.index = np.zeros(B, dtype=int)
        self._need_start = np.ones(B, dtype=bool)

    def _batch(self, obs: Mapping[str, np.ndarray], episode_start: Any) -> tuple[dict[str, np.ndarray], bool]:
        f = np.asarray(obs["features"], dtype=float)
        single = f.ndim == 2
        o = {k: np.asarray(obs[k])[None] if single else np.asarray(obs[k]) for k in ("features", "visible", "desired")}
        o["features"], o["desired"] = o["features"].astype(float), o["desired"].astype(float)
        B, N = o["features"].shape[:2]
        if B != self._B:
            self._alloc(B, N)
        if episode_start is not None:
            es = np.asarray(episode_start, dtype=bool).reshape(-1)
            self._need_start |= np.broadcast_to(es if es.size != 1 else es[:1], (B,))
        return o, single

    def _finish(self, u: np.ndarray, single: bool, state: Any) -> tuple[np.ndarray, Any]:
        u = np.clip(np.nan_to_num(u, nan=0.0), self.low, self.high).astype(np.float32)
        self.t = self.t + self.dt
        return (u[0] if single else u), state


class AnalyticPolicy(_ServoBase):
    """Motion estimation + time-varying controller (Sections III-V).

    Per episode: the controlled point ``i`` is picked on the first image
    (:func:`select_point`); the gain signs follow ``sign(Z_i) = sign(z_i)`` of that image
    (:func:`gains_for_sign`, or the given ``gains`` after :func:`check_gains` -- a
    ``ValueError`` at episode start if they are inconsistent).  Each step:
    ``e0 = -theta_hat`` (sign erratum, :mod:`vservo_gym.control`); ``rho`` from the image
    while ``i`` is visible, else predicted from the estimated motion by Eqs. (11)-(14) with
    ``T/X_i* = t_scaled * depth_ratios[i]``.

    When the estimator fails (status ``degenerate``/``insufficient``) or ``rho`` cannot be
    predicted, the previous theta is held and the **safe action is zero** (stand still;
    the clock keeps running, as in the paper's wall-clock ``t``).

    Args:
        dt: control period (s); the clock ``t`` of (49)/(52) advances by ``dt`` per call.
        gains: fixed gains, or ``None`` to derive them per episode from ``sign(z_i)`` with the
            magnitudes ``magnitudes`` (default (67)).
        eps: stop threshold of Remark 3 on ``||(e0, e1, e2)||``.
        v_max, w_max: symmetric action limits; or ``action_space`` (a Box with low/high).
        estimator: ``f(m (B,N,2), m_star (B,N,2), visible (B,N), prev_theta (B,))`` returning
            an object with batched fields (or a list) like ``estimation.estimate_motion_batch``.
        theta_gain: correction gain of the predict-correct theta filter (prediction
            ``theta -= w dt`` from the last command; 1 = no filtering).
        rho_gain: gain of the first-order ``rho`` filter (rotation part predicted; 1 = none).
        latch_stop: once ``||e|| < eps`` the control stays zero for the rest of the episode
            (the paper's experiment).  Remark 3 filtering: under 0.3 px noise the per-frame
            noise of ``e1`` is ~0.03 (theta noise times ``|rho2*|``), far above ``eps``, and
            ``r2 = e1 e^{alpha t}`` amplifies it ~e^{alpha t}; without the filters and the
            latch the robot reaches the goal and then drifts off.
    """

    def __init__(self, dt: float = 0.1, gains: Gains | None = None, eps: float = 0.01,
                 v_max: float | None = None, w_max: float | None = None, action_space: Any = None,
                 estimator: Callable[..., Any] | None = None, magnitudes: Gains | None = None,
                 theta_gain: float = 0.05, rho_gain: float = 0.5, latch_stop: bool = True) -> None:
        super().__init__(dt, v_max, w_max, action_space)
        for name, val in (("theta_gain", theta_gain), ("rho_gain", rho_gain)):
            if not 0 < val <= 1:
                raise ValueError(f"{name} must lie in (0, 1], got {val}")
        self.gains, self.eps = gains, float(eps)
        self.theta_gain, self.rho_gain, self.latch_stop = float(theta_gain), float(rho_gain), bool(latch_stop)
        self.magnitudes = magnitudes
        self.estimator = estimator or _default_estimator
        self.last_estimate: BatchEstimate | None = None

    def _alloc(self, B: int, N: int) -> None:
        super()._alloc(B, N)
        self.prev_theta = np.full(B, np.nan)
        self._gains: list[Gains] = [gains_for_sign(-1)] * B
        # kappa[b, j] ~ X_j*/X_i* (constant per episode): a running mean, weighted by |T/X*|^2
        # because the depth ratios are unobservable without translation
        self.kappa_sum, self.kappa_w = np.zeros((B, N)), np.zeros((B, N))
        self.theta_f, self.rho_f = np.full(B, np.nan), np.full((B, 2), np.nan)
        self.u_prev = np.zeros((B, 2))
        self.stopped = np.zeros(B, dtype=bool)

    def _start(self, b: int, yz: np.ndarray, yz_star: np.ndarray, vis: np.ndarray) -> None:
        i = select_point(yz, yz_star, vis)
        z = yz[i, 1] if vis[i] else yz_star[i, 1]
        sign = float(np.sign(z)) or 1.0
        if self.gains is not None:
            check_gains(self.gains, sign)
            g = self.gains
        else:
            g = gains_for_sign(sign) if self.magnitudes is None else gains_for_sign(sign, self.magnitudes)
        self.index[b], self._gains[b], self.t[b] = i, g, 0.0
        self.prev_theta[b] = np.nan
        self.kappa_sum[b], self.kappa_w[b] = 0.0, 0.0
        self.theta_f[b], self.rho_f[b], self.u_prev[b], self.stopped[b] = np.nan, np.nan, 0.0, False

    def _filter_theta(self, meas: np.ndarray) -> np.ndarray:
        """Predict-correct filter of theta: ``theta' = -w`` is known from the last command, so
        a small gain removes noise without lag.  Holds the prediction where ``meas`` is NaN."""
        pred = self.theta_f - self.u_prev[:, 1] * self.dt
        innov = np.angle(np.exp(1j * (meas - pred)))
        out = np.where(np.isfinite(pred), pred + self.theta_gain * np.nan_to_num(innov), meas)
        self.theta_f = np.where(np.isfinite(out), out, self.theta_f)
        return self.theta_f.copy()

    def _filter_rho(self, meas: np.ndarray) -> np.ndarray:
        """First-order filter of ``rho`` (Remark 3: ``r2 = e1 e^{alpha t}`` amplifies noise);
        the rotation part of (38)-(39) is predicted from the last ``w``."""
        w = self.u_prev[:, 1] * self.dt
        r = self.rho_f
        pred = np.stack([r[:, 0] - r[:, 1] * w, r[:, 1] + r[:, 0] * w], axis=1)
        ok = np.isfinite(meas).all(1)
        out = np.where(np.isfinite(pred), pred + self.rho_gain * (meas - pred), meas)
        self.rho_f = np.where(ok[:, None], out, np.nan)  # no measurement: drop the state
        return self.rho_f.copy()

    def _ratio_to_point(self, est: BatchEstimate) -> np.ndarray:
        """``X_ref*/X_i*`` per env: the estimator's own while point ``i`` is in its fit,
        else from the cached ``kappa`` (needed once ``i`` has left the image)."""
        ar = np.arange(len(self.index))
        d_i = est.depth_ratios[ar, self.index]
        good = est.ok & np.isfinite(d_i)
        kap = d_i[:, None] / est.depth_ratios                       # X_j*/X_i*
        w = np.where(good[:, None] & np.isfinite(kap), np.sum(est.t_scaled ** 2, axis=1)[:, None], 0.0)
        self.kappa_sum += w * np.nan_to_num(kap)
        self.kappa_w += w
        ref = np.nan_to_num(est.ref_index).astype(int)
        cached = self.kappa_sum[ar, ref] / np.where(self.kappa_w[ar, ref] > 0, self.kappa_w[ar, ref], np.nan)
        return np.where(good, d_i, cached)

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None,
                episode_start: Any = None, deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style predict for one obs dict or a batch; returns ``((B,) 2 actions, state)``."""
        o, single = self._batch(observation, episode_start)
        f, vis, des = o["features"], o["visible"].astype(bool), o["desired"]
        B, N = f.shape[:2]
        for b in np.flatnonzero(self._need_start):
            self._start(int(b), f[b], des[b], vis[b])
        self._need_start[:] = False
        est = BatchEstimate(self.estimator(f, des, vis.astype(np.int8), self.prev_theta.copy()), B, N)
        self.last_estimate = est
        theta = self._filter_theta(np.where(est.ok, est.theta, np.nan))
        ar = np.arange(B)
        idx = self.index
        t_i = est.t_scaled * self._ratio_to_point(est)[:, None]  # T/X_i* = T/X_ref* * X_ref*/X_i*
        t_i = np.where(est.ok[:, None], t_i, np.nan)
        seen = vis[ar, idx] & (f[ar, idx, 1] != 0)
        rho = np.where(seen[:, None], rho_from_image(np.where(seen[:, None], f[ar, idx], 1.0)),
                       rho_from_motion(theta, t_i, des[ar, idx]))
        rho = self._filter_rho(rho)
        e = servo_errors(-theta, rho, rho_from_image(des[ar, idx]))  # e0 = -theta_hat = h
        good = np.all(np.isfinite(e), axis=1)
        u = servo_command(np.nan_to_num(e), self.t, Gains.stack(self._gains), self.eps)
        if self.latch_stop:  # Remark 3 / Sec. VI-B: control set to zero once ||e|| < eps
            self.stopped |= good & (np.linalg.norm(np.nan_to_num(e, nan=np.inf), axis=1) < self.eps)
        u[~good | self.stopped] = 0.0  # safe action (and latched stop): stand still
        self.last_errors = e
        self.u_prev = np.clip(u, self.low, self.high)
        self.prev_theta = theta
        return self._finish(u, single, state)


class OraclePolicy(_ServoBase):
    """The controller of Sections IV-V on the **true** state: an upper reference that cheats.

    ``e0`` is the true heading ``h`` and ``rho`` comes from the noise-free projection of the
    true scene point (even outside the image); ``rho*`` from the noise-free desired image.
    The pose comes from ``pose_fn()`` (``(3,)`` or ``(B, 3)``), e.g. the env's internal state
    (:meth:`from_env`); the observation is used only for its batch size.

    Args:
        points_star: ``(N, 3)`` scene points in ``F*`` (``env.unwrapped.scene.points``).
        pose_fn: returns the current true camera pose(s) ``(x, y, h)``.
        dt, gains, eps, v_max, w_max, action_space: as in :class:`AnalyticPolicy`.
    """

    def __init__(self, points_star: np.ndarray | Callable[[], np.ndarray], pose_fn: Callable[[], np.ndarray],
                 dt: float = 0.1, gains: Gains | None = None, eps: float = 0.01, v_max: float | None = None,
                 w_max: float | None = None, action_space: Any = None) -> None:
        super().__init__(dt, v_max, w_max, action_space)
        self._points = points_star if callable(points_star) else (lambda P=np.asarray(points_star, float): P)
        self.pose_fn, self.gains, self.eps = pose_fn, gains, float(eps)
        self.points_star = np.asarray(self._points(), dtype=float)

    @property
    def m_star(self) -> np.ndarray:
        """Noise-free desired image of the current scene."""
        return normalize(points_in_camera(self.points_star, np.zeros(3)))[0]

    @classmethod
    def from_env(cls, env: Any, **kwargs: Any) -> "OraclePolicy":
        """Oracle reading ``env.unwrapped``'s true pose (``pose``) and scene (``scene_points``,
        re-read at each episode start).  One (non-vector) env; ``evaluate_policy(oracle, env)``
        wraps that same env object, so the pose read is the one being stepped."""
        base = env.unwrapped
        kwargs.setdefault("action_space", getattr(env, "single_action_space", env.action_space))
        kwargs.setdefault("dt", getattr(base, "dt", 0.1))
        points = (lambda: base.scene_points) if hasattr(base, "scene_points") else base.scene.points
        return cls(points, lambda: np.asarray(base.pose, dtype=float), **kwargs)

    def _alloc(self, B: int, N: int) -> None:
        super()._alloc(B, N)
        self._gains = [gains_for_sign(-1)] * B

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None,
                episode_start: Any = None, deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style predict; see the class docstring."""
        o, single = self._batch(observation, episode_start)
        B = o["features"].shape[0]
        pose = np.broadcast_to(np.asarray(self.pose_fn(), dtype=float).reshape(-1, 3), (B, 3))
        m, _ = normalize(points_in_camera(self.points_star, pose))
        if self._need_start.any():  # a random scene may change at reset
            self.points_star = np.asarray(self._points(), dtype=float)
            m, _ = normalize(points_in_camera(self.points_star, pose))
        for b in np.flatnonzero(self._need_start):
            i = select_point(m[b], self.m_star, np.ones(len(self.m_star)))
            sign = float(np.sign(self.points_star[i, 2])) or 1.0
            g = self.gains if self.gains is not None else gains_for_sign(sign)
            check_gains(g, sign, abs_Z=abs(self.points_star[i, 2]))  # the oracle knows |Z_i|
            self.index[b], self._gains[b], self.t[b] = i, g, 0.0
        self._need_start[:] = False
        P = points_in_camera(self.points_star[self.index][:, None, :], pose)[:, 0]  # (B, 3)
        rho = np.stack([P[:, 1] / P[:, 2], P[:, 0] / P[:, 2]], axis=1)          # (Y, X)/Z
        e = servo_errors(pose[:, 2], rho, rho_from_image(self.m_star[self.index]))
        return self._finish(servo_command(e, self.t, Gains.stack(self._gains), self.eps), single, state)


class PolarPBVSPolicy(_ServoBase):
    """Position-based servoing in polar coordinates (Aicardi et al., 1995) on the estimate.

    Pose from the estimate: ``h = -theta``, ``(x, y) = -R(h) T`` (Eq. (7) with the frames of
    :mod:`vservo_gym.camera`).  The translation is known only up to ``X_c*``, the desired
    depth of a point ``c`` fixed per episode (``T/X_c* = t_scaled * depth_ratios[c]``).
    **Scale assumption**: position = ``depth_scale * T/X_c*`` with a nominal ``depth_scale``
    (m).  Only ``v`` scales with it (the polar angles are scale free), so a wrong
    ``depth_scale`` just rescales ``gamma``; convergence is unaffected.

    With ``e`` the distance to the goal, ``a`` the bearing of the goal relative to the
    heading and ``phi`` its direction in ``F*``: ``v = gamma cos(a) e``,
    ``w = k a + gamma cos(a) sin(a)/a (a + h_gain phi)``.  Within ``eps_pos`` of the goal it
    only turns to ``h = 0`` (``w = -k h``, zero once ``|h| < eps_h``): the bearing is noise there.
    On estimator failure the safe action is zero.
    """

    def __init__(self, dt: float = 0.1, gamma: float = 0.3, k: float = 0.8, h_gain: float = 1.5,
                 depth_scale: float = 1.0, eps_pos: float = 0.02, eps_h: float = 0.005,
                 v_max: float | None = None, w_max: float | None = None, action_space: Any = None,
                 estimator: Callable[..., Any] | None = None) -> None:
        super().__init__(dt, v_max, w_max, action_space)
        if not (gamma > 0 and k > 0 and h_gain > 0 and depth_scale > 0):
            raise ValueError("gamma, k, h_gain and depth_scale must be > 0 (Lyapunov conditions)")
        self.gamma, self.k, self.h_gain, self.depth_scale = gamma, k, h_gain, depth_scale
        self.eps_pos, self.eps_h = eps_pos, eps_h
        self.estimator = estimator or _default_estimator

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
    """Aicardi et al. (1995) control from heading ``h`` ``(B,)`` and ``T = -R(h)^T p`` ``(B, 2)``.

    >>> polar_command(np.zeros(1), np.array([[1.0, 0.0]]), 0.3, 0.8, 1.5).round(3).tolist()
    [[0.3, 0.0]]
    """
    h = np.asarray(h, dtype=float)
    T = np.asarray(T, dtype=float)
    c, s = np.cos(h), np.sin(h)
    x, y = -(c * T[:, 0] - s * T[:, 1]), -(s * T[:, 0] + c * T[:, 1])  # p = -R(h) T
    e = np.hypot(x, y)
    phi = np.arctan2(-y, -x)
    a = np.angle(np.exp(1j * (phi - h)))
    sinc_a = np.sinc(a / np.pi)  # sin(a)/a
    v = gamma * np.cos(a) * e
    w = k * a + gamma * np.cos(a) * sinc_a * (a + h_gain * phi)
    near = e < eps_pos
    hw = np.angle(np.exp(1j * h))
    v = np.where(near, 0.0, v)
    w = np.where(near, np.where(np.abs(hw) < eps_h, 0.0, -k * hw), w)
    return np.stack([v, w], axis=1)
