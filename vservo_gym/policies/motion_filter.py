"""The paper's motion estimate, filtered: :class:`MotionFilter` (mechanisms 2-3 of
:class:`~vservo_gym.policies.AnalyticPolicy`), shared by that policy and the
:class:`~vservo_gym.policies.VisibilityPlanner`.

Each frame the estimator of Section III (:func:`vservo_gym.vision.estimation.estimate_motion_batch`)
gives, for all envs at once, the rotation ``theta`` of Eq. (7) and the translation
``T/X_ref*`` up to the depth of its reference point.  The filter turns it into the motion of
the controlled point ``i``, ``t = T/X_i*``:

* **structure** (``structure_refine``): the depth ratios ``X_i*/X_j*`` are constants of the
  episode; they are averaged (weighted by ``|T/X*|^2``: unobservable without translation) and,
  once known, ``(theta, t)`` is re-fitted to all visible points by Gauss-Newton on the
  reprojection error (29) with the ratios fixed (:func:`~vservo_gym.policies.base.refine_known_structure`);
* **predict-correct filters** on ``theta`` (``theta' = -w``) and ``t``
  (``t' = w (t_y, -t_x) - (v/X_i*, 0)``), predicted from the command applied last, with the
  scale ``1/X_i*`` estimated online by least squares of the image motion on the commanded
  ``v`` (the only scale the images lack); gain 1 = no filtering.  ``rho`` (image-error mode)
  has its own first-order filter.

The filter holds its prediction where the estimator fails.  It keeps per-env state; the
caller allocates it (:meth:`MotionFilter.alloc`) and restarts envs (:meth:`MotionFilter.start`).
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from vservo_gym.core.geometry import wrap_angle_atan2
from vservo_gym.policies.base import BatchEstimate, _default_estimator, refine_known_structure

__all__ = ["MotionFilter"]


class MotionFilter:
    """The filtered motion estimate of the controlled point (module docstring).

    :param dt: control period (s); the commands are integrated over it.
    :param estimator: ``f(m, m_star, visible, prev_theta)`` as ``estimation.estimate_motion_batch`` (default).
    :param structure_refine, theta_gain, t_gain, rho_gain, scale_min, depth_weight_min: the
        :class:`~vservo_gym.policies.AnalyticOptions` fields of the same names (checked there).
    """

    def __init__(self, dt: float, estimator: Callable[..., Any] | None = None, structure_refine: bool = True,
                 theta_gain: float = 0.05, t_gain: float = 0.03, rho_gain: float = 0.5, scale_min: float = 1e-3,
                 depth_weight_min: float = 0.5) -> None:
        self.dt, self.estimator = float(dt), estimator or _default_estimator
        self.structure_refine, self.theta_gain, self.t_gain, self.rho_gain = structure_refine, theta_gain, t_gain, rho_gain
        self.scale_min, self.depth_weight_min = scale_min, depth_weight_min
        self.last_estimate: BatchEstimate | None = None

    @classmethod
    def from_options(cls, dt: float, options: Any, estimator: Callable[..., Any] | None = None) -> "MotionFilter":
        """The filter with the settings of an :class:`~vservo_gym.policies.AnalyticOptions`."""
        o = options
        return cls(dt, estimator, o.structure_refine, o.theta_gain, o.t_gain, o.rho_gain, o.scale_min, o.depth_weight_min)

    def alloc(self, B: int, N: int) -> None:
        """State for ``B`` envs of ``N`` points (every env then needs :meth:`start`)."""
        self.prev_theta = np.full(B, np.nan)
        # kappa[b, j] ~ X_j*/X_i* (constant per episode): a running mean, weighted by |T/X*|^2
        self.kappa_sum, self.kappa_w = np.zeros((B, N)), np.zeros((B, N))
        self.theta_f, self.rho_f, self.t_f = np.full(B, np.nan), np.full((B, 2), np.nan), np.full((B, 2), np.nan)
        self.t_meas_prev = np.full((B, 2), np.nan)
        self.scale_num, self.scale_den = np.zeros(B), np.zeros(B)
        self.inv_kappa = np.full((B, N), np.nan)

    def start(self, b: np.ndarray) -> None:
        """A new episode in envs ``b``: estimates, structure and filters forgotten."""
        self.prev_theta[b] = np.nan
        self.kappa_sum[b], self.kappa_w[b] = 0.0, 0.0
        self.theta_f[b], self.rho_f[b], self.t_f[b], self.t_meas_prev[b] = np.nan, np.nan, np.nan, np.nan
        self.scale_num[b], self.scale_den[b] = 0.0, 0.0

    # ------------------------------------------------------------------ the estimate
    def observe(self, f: np.ndarray, des: np.ndarray, vis: np.ndarray, index: np.ndarray,
                u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The estimator (once for all envs), the structure and the theta filter: returns the
        filtered ``theta`` and the measured ``t = T/X_i*`` of point ``index[b]`` (NaN where not
        estimated).  ``u_prev``: the command applied over the last period."""
        B, N = f.shape[:2]
        est = BatchEstimate(self.estimator(f, des, vis.astype(np.int8), self.prev_theta.copy()), B, N)
        self.last_estimate = est
        ratio, inv_kappa = self._ratio_to_point(est, index)
        self.inv_kappa = inv_kappa
        theta_m = np.where(est.ok, est.theta, np.nan)
        t_i = np.where(est.ok[:, None], est.t_scaled * ratio[:, None], np.nan)  # T/X_i*
        if self.structure_refine:
            theta_m, t_i = refine_known_structure(f, des, vis, inv_kappa, theta_m, t_i)
        self.prev_theta = np.where(np.isfinite(theta_m), theta_m, self.prev_theta)
        return self._filter_theta(theta_m, u_prev), t_i

    def _ratio_to_point(self, est: BatchEstimate, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``X_ref*/X_i*`` per env (the estimator's own while point ``i`` is in its fit, else
        from the cached ``kappa``) and the cached ``X_i*/X_j*`` ``(B, N)`` (NaN until known)."""
        ar = np.arange(len(index))
        d_i = est.depth_ratios[ar, index]
        good = est.ok & np.isfinite(d_i)
        kap = d_i[:, None] / est.depth_ratios                       # X_j*/X_i*
        w = np.where(good[:, None] & np.isfinite(kap), np.sum(est.t_scaled ** 2, axis=1)[:, None], 0.0)
        self.kappa_sum += w * np.nan_to_num(kap)
        self.kappa_w += w
        with np.errstate(invalid="ignore", divide="ignore"):
            kappa = np.where(self.kappa_w > 0, self.kappa_sum / np.where(self.kappa_w > 0, self.kappa_w, 1.0), np.nan)
        ref = np.nan_to_num(est.ref_index).astype(int)
        ratio = np.where(good, d_i, kappa[ar, ref])
        inv = np.where((self.kappa_w >= self.depth_weight_min) & (kappa > 0), 1.0 / np.where(kappa > 0, kappa, 1.0), np.nan)
        inv[ar, index] = 1.0
        return ratio, inv

    # ------------------------------------------------------------------ filters
    def _filter_theta(self, meas: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """Predict-correct filter of theta: ``theta' = -w`` is known from the last command, so
        a small gain removes noise without lag.  Holds the prediction where ``meas`` is NaN."""
        pred = self.theta_f - u_prev[:, 1] * self.dt
        innov = wrap_angle_atan2(meas - pred)
        out = np.where(np.isfinite(pred), pred + self.theta_gain * np.nan_to_num(innov), meas)
        self.theta_f = np.where(np.isfinite(out), out, self.theta_f)
        return self.theta_f.copy()

    def filter_t(self, meas: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """Predict-correct filter of ``t = T/X_i*`` with ``t' = w (t_y, -t_x) - (v/X_i*, 0)``;
        ``1/X_i*`` by online least squares on the measured increments against ``-v dt``.
        Until the scale is known (``sum (v dt)^2 <= scale_min``), ``t`` is not filtered."""
        v, w = u_prev[:, 0] * self.dt, u_prev[:, 1] * self.dt
        p = self.t_meas_prev
        rot = np.stack([p[:, 0] + w * p[:, 1], p[:, 1] - w * p[:, 0]], axis=1)
        inc = meas[:, 0] - rot[:, 0]
        okr = np.isfinite(inc) & (v != 0)
        self.scale_num += np.where(okr, -v * np.nan_to_num(inc), 0.0)
        self.scale_den += np.where(okr, v * v, 0.0)
        self.t_meas_prev = np.where(np.isfinite(meas), meas, np.nan)
        known = self.scale_den > self.scale_min
        s = np.where(known, self.scale_num / np.where(known, self.scale_den, 1.0), 0.0)
        f = self.t_f
        pred = np.stack([f[:, 0] + w * f[:, 1] - s * v, f[:, 1] - w * f[:, 0]], axis=1)
        gain = np.where(known, self.t_gain, 1.0)[:, None]
        have_pred = np.isfinite(pred).all(1)[:, None]
        have_meas = np.isfinite(meas).all(1)[:, None]
        out = np.where(have_pred, np.where(have_meas, pred + gain * (meas - pred), pred), meas)
        self.t_f = np.where(known[:, None] | have_meas, out, np.nan)
        return self.t_f.copy()

    def filter_rho(self, meas: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """First-order filter of ``rho`` (image-error mode); rotation part of (38)-(39)
        predicted from the last ``w``."""
        w = u_prev[:, 1] * self.dt
        r = self.rho_f
        pred = np.stack([r[:, 0] - r[:, 1] * w, r[:, 1] + r[:, 0] * w], axis=1)
        ok = np.isfinite(meas).all(1)
        out = np.where(np.isfinite(pred), pred + self.rho_gain * (meas - pred), meas)
        self.rho_f = np.where(ok[:, None], out, np.nan)  # no measurement: drop the state
        return self.rho_f.copy()

    # ------------------------------------------------------------------ metric readings
    def remaining(self, theta: np.ndarray, u_prev: np.ndarray, accel_limits: np.ndarray | None) -> np.ndarray:
        """``(|p| after coasting (m), |h| (rad), |lateral| = |T_y| (m))`` from the estimate: ``p = -R(h) T`` with
        ``T = t / s`` (``s`` the online ``1/X_i*``), plus the distance the robot still coasts
        under the acceleration limit if ``v = 0`` is commanded now.  NaN until ``s`` is known."""
        known = (self.scale_den > self.scale_min) & (self.scale_num > 0)
        s = np.where(known, self.scale_num / np.where(known, self.scale_den, 1.0), np.nan)
        from vservo_gym.vision.estimation import pose_from_motion  # lazily, as the estimator (policies.base): heavy

        h, p = pose_from_motion(theta, self.t_f / s[:, None])
        c, sn = np.cos(h), np.sin(h)
        T = self.t_f / s[:, None]
        v = u_prev[:, 0]
        if accel_limits is not None:  # sum_k max(|v| - k a dt, 0) dt
            a = accel_limits[0] * self.dt
            n = np.floor(np.abs(v) / a)
            coast = self.dt * (n * np.abs(v) - a * n * (n + 1) / 2)
        else:
            coast = np.zeros_like(v)
        p = p + (np.sign(v) * coast)[:, None] * np.stack([c, sn], axis=1)
        return np.stack([np.hypot(p[:, 0], p[:, 1]), np.abs(wrap_angle_atan2(h)), np.abs(T[:, 1])], axis=1)
