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

__all__ = ["AnalyticPolicy", "OraclePolicy", "PolarPBVSPolicy", "BatchEstimate", "select_point",
           "refine_known_structure", "run_precision_batch"]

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
    """Motion estimation + time-varying controller (Sections III-V), with Remark 3's practice.

    Per episode: the controlled point ``i`` is picked on the first image
    (:func:`select_point`); the gain signs follow ``sign(Z_i) = sign(z_i)`` of that image
    (:func:`gains_for_sign`, or the given ``gains`` after :func:`check_gains` -- a
    ``ValueError`` at episode start if they are inconsistent).  Each step the estimator
    (:func:`vservo_gym.estimation.estimate_motion_batch`) is called **once for all envs**;
    ``e0 = -theta_hat`` (sign erratum, :mod:`vservo_gym.control`) and the controller is the
    paper's (49), (52), (57) with the gain magnitudes of (67).

    **The paper's plain law** (``paper_plain=True``): ``rho`` of point ``i`` from its image
    while it is visible, else predicted from the estimated motion by Eqs. (11)-(14); no
    filtering; ``(v, w) = 0`` while ``||e|| < eps`` (not latched).

    **Remark 3 additions** (each has a parameter and is switched off by ``paper_plain``).
    Remark 3 notes that ``r2 = e1 e^{alpha t}`` enlarges the measurement error of ``e1`` as
    ``t`` grows, that the control is set to zero below a threshold, and that filtering
    should be added.  Under 0.3 px noise the plain law's per-frame noise of ``e1`` is ~0.03
    (heading noise times ``|rho2*|`` ~ 6.5), three times ``eps``, and ``e^{alpha t}`` ~ 270 at
    80 s: the robot reaches the goal and drifts off again.  Added:

    1. ``error_from_motion`` (default True): ``(e1, e2)`` from the estimated motion instead
       of point ``i``'s image.  With ``t = T/X_i*`` and Eqs. (11)-(14),
       ``rho - R(-theta) rho* = (t_y, t_x)/z_i*`` **exactly** (= ``T/Z_i``), so noise-free the
       error system and the law are unchanged, but ``T`` is a fit to *all* points, not one.
       (The paper already uses (11)-(14) when point ``i`` leaves the image.)
    2. ``structure_refine`` (default True): the depth ratios ``X_i*/X_j*`` are constants of the
       episode; they are averaged over the episode (weighted by ``|T/X*|^2``, since they are
       unobservable without translation) and, once known, the motion ``(theta, t)`` is
       re-fitted to all visible points by Gauss-Newton on the reprojection error (29) with the
       depth ratios **fixed** (3 unknowns for ``2 N`` measurements instead of ``N + 2``).
       Near the goal, where the estimator cannot observe the depth ratios, this is what makes
       ``t`` precise.
    3. Predict-correct filters on ``theta`` (``theta_gain``, default 0.05) and ``t``
       (``t_gain``, default 0.03): ``theta' = -w`` and ``t' = w (t_y, -t_x) - (v/X_i*, 0)``
       (the derivative of ``T = -R(h)^T p``) are predicted from the last command, with
       ``1/X_i*`` estimated online by least squares from the commanded ``v`` (the only scale
       the images lack); a small correction gain then removes noise without lag.  Until the
       scale is known (``sum (v dt)^2 < scale_min``), ``t`` is not filtered.  Gain 1 = off.
       In the image-error mode (``error_from_motion=False``) ``rho_gain`` filters ``rho``
       instead (rotation part predicted).
    4. ``latch_stop`` (default True): once ``||e|| < eps`` (on the filtered error) the control
       stays zero for the rest of the episode, as in the paper's experiment.  Without the
       latch, noise re-crossing ``eps`` restarts the high-gain ``r2`` term.
    5. ``stop_heading`` (default 0.0075 rad = 0.43 deg): the stop also requires ``|e0|``
       below it.  ``eps = 0.01`` on ``||(e0, e1, e2)||`` alone allows 0.57 deg of heading.
    6. ``accel_limits`` (default ``(0.5 m/s^2, 100 deg/s^2)``, the env's
       :class:`~vservo_gym.kinematics.RobotLimits`): the command is rate limited as the robot
       does, so the filters predict with the velocity actually applied (with the env's limits
       the robot otherwise coasts for several frames after the stop, and the online scale
       ``1/X_i*`` is biased by commands the robot never executed).  ``None``: off.
    7. ``stop_speed`` (default 0.02 m/s): the latch fires only when the applied ``|v|`` is
       below it, so the robot does not coast past the point where the stop fired (under the
       acceleration limit it needs ``v^2/(2 a)``: 4 cm from 0.2 m/s).
    8. ``clock_cap`` (default None = off): the clock of (49)/(52) is frozen at ``clock_cap`` s,
       capping the ``e^{alpha t}`` amplification of Remark 3.  At 0.3 px (16 seeds) 75 s
       cut the p95 final error from ~0.8 m to ~0.12 m but lowered the count within 1 cm
       (11 vs 12 of 16): the frozen ``lambda e^{-alpha t}`` term leaves a slow residual turn.

    When the estimator fails (status ``degenerate``/``insufficient``) the filters hold their
    prediction; when nothing can be predicted the **safe action is zero** (stand still; the
    clock keeps running, as in the paper's wall-clock ``t``).

    **Episode starts.**  ``episode_start[b]`` must be true for the **first observation** of a
    new episode in env ``b``.  With Gymnasium's NEXT_STEP autoreset (the native vector env's
    default) ``env.step`` returns ``done`` together with the old episode's **last** obs; the
    *following* ``env.step`` (whose actions are ignored for that env) returns the new
    episode's first obs.  So the episode start of the call on the obs of step ``k + 1`` is the
    done flags of step ``k``: keep them one step (``start, pending = pending, term | trunc``;
    all true on the first call).  Passing ``term | trunc`` of the step just taken would mark
    the old episode's last obs instead.  With SAME_STEP autoreset (SB3's VecEnvs) the obs
    returned with ``done`` is already the new episode's first, and ``dones`` is the right
    ``episode_start`` directly (what SB3 passes).  See
    :func:`run_precision_batch`.

    Precision (``benchmarks/analytic_precision.py --n 100``, paper scene, 0.3 px, seeds 0-99,
    100 s): **49/100** within 1 cm / 0.5 deg (median 8.0 mm, 0.18 deg; p95 1.5 m -- some seeds
    still diverge before the stop fires); the plain law: 2/100 (median 0.56 m).  The desired image is itself measured with noise once; the pose that
    best matches it (true structure, least squares) is within 1 cm / 0.5 deg for 94 of the
    seeds 0-99 -- no image-based policy can do better on average.

    Args:
        dt: control period (s); the clock ``t`` of (49)/(52) advances by ``dt`` per call.
        gains: fixed gains, or ``None`` to derive them per episode from ``sign(z_i)`` with the
            magnitudes ``magnitudes`` (default (67)).
        eps: stop threshold of Remark 3 on ``||(e0, e1, e2)||``.
        v_max, w_max: symmetric action limits; or ``action_space`` (a Box with low/high).
        estimator: ``f(m (B,N,2), m_star (B,N,2), visible (B,N), prev_theta (B,))`` returning
            an object with batched fields (or a list) like ``estimation.estimate_motion_batch``.
        paper_plain: the paper's plain law (overrides all of the following).
        error_from_motion, structure_refine, theta_gain, t_gain, rho_gain, latch_stop,
        stop_heading, accel_limits, stop_speed, clock_cap: the mechanisms 1-8 above
            (``None``: off).
        scale_min: ``sum (v dt)^2`` (m^2) before the online ``1/X_i*`` is used.
        depth_weight_min: weight ``sum |T/X*|^2`` before the averaged depth ratios are used.
    """

    def __init__(self, dt: float = 0.1, gains: Gains | None = None, eps: float = 0.01,
                 v_max: float | None = None, w_max: float | None = None, action_space: Any = None,
                 estimator: Callable[..., Any] | None = None, magnitudes: Gains | None = None,
                 paper_plain: bool = False, error_from_motion: bool = True, structure_refine: bool = True,
                 theta_gain: float = 0.05, t_gain: float = 0.03, rho_gain: float = 0.5,
                 latch_stop: bool = True, stop_heading: float | None = 0.0075, stop_speed: float | None = 0.02,
                 accel_limits: tuple[float, float] | None = (0.5, float(np.deg2rad(100.0))),
                 clock_cap: float | None = None,
                 scale_min: float = 1e-3, depth_weight_min: float = 0.5) -> None:
        super().__init__(dt, v_max, w_max, action_space)
        if paper_plain:
            error_from_motion = structure_refine = latch_stop = False
            theta_gain = t_gain = rho_gain = 1.0
            stop_heading = accel_limits = stop_speed = clock_cap = None
        for name, val in (("theta_gain", theta_gain), ("t_gain", t_gain), ("rho_gain", rho_gain)):
            if not 0 < val <= 1:
                raise ValueError(f"{name} must lie in (0, 1], got {val}")
        self.gains, self.eps, self.paper_plain = gains, float(eps), bool(paper_plain)
        self.error_from_motion, self.structure_refine = bool(error_from_motion), bool(structure_refine)
        self.theta_gain, self.t_gain, self.rho_gain = float(theta_gain), float(t_gain), float(rho_gain)
        self.latch_stop = bool(latch_stop)
        self.stop_heading = None if stop_heading is None else float(stop_heading)
        self.stop_speed = None if stop_speed is None else float(stop_speed)
        self.clock_cap = None if clock_cap is None else float(clock_cap)
        self.scale_min, self.depth_weight_min = float(scale_min), float(depth_weight_min)
        self.accel_limits = None if accel_limits is None else np.asarray(accel_limits, dtype=float).reshape(2)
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
        self.theta_f, self.rho_f, self.t_f = np.full(B, np.nan), np.full((B, 2), np.nan), np.full((B, 2), np.nan)
        self.t_meas_prev = np.full((B, 2), np.nan)
        self.scale_num, self.scale_den = np.zeros(B), np.zeros(B)
        self.u_prev = np.zeros((B, 2))
        self.stopped = np.zeros(B, dtype=bool)
        self.last_errors = np.full((B, 3), np.nan)

    def _start(self, b: np.ndarray, yz: np.ndarray, yz_star: np.ndarray, vis: np.ndarray) -> None:
        for k in b:
            i = select_point(yz[k], yz_star[k], vis[k])
            z = yz[k, i, 1] if vis[k, i] else yz_star[k, i, 1]
            sign = float(np.sign(z)) or 1.0
            if self.gains is not None:
                check_gains(self.gains, sign)
                g = self.gains
            else:
                g = gains_for_sign(sign) if self.magnitudes is None else gains_for_sign(sign, self.magnitudes)
            self.index[k], self._gains[k] = i, g
        self.t[b], self.prev_theta[b] = 0.0, np.nan
        self.kappa_sum[b], self.kappa_w[b] = 0.0, 0.0
        self.theta_f[b], self.rho_f[b], self.t_f[b], self.t_meas_prev[b] = np.nan, np.nan, np.nan, np.nan
        self.scale_num[b], self.scale_den[b] = 0.0, 0.0
        self.u_prev[b], self.stopped[b] = 0.0, False

    # ------------------------------------------------------------------ filters
    def _filter_theta(self, meas: np.ndarray) -> np.ndarray:
        """Predict-correct filter of theta: ``theta' = -w`` is known from the last command, so
        a small gain removes noise without lag.  Holds the prediction where ``meas`` is NaN."""
        pred = self.theta_f - self.u_prev[:, 1] * self.dt
        innov = np.angle(np.exp(1j * (meas - pred)))
        out = np.where(np.isfinite(pred), pred + self.theta_gain * np.nan_to_num(innov), meas)
        self.theta_f = np.where(np.isfinite(out), out, self.theta_f)
        return self.theta_f.copy()

    def _filter_t(self, meas: np.ndarray) -> np.ndarray:
        """Predict-correct filter of ``t = T/X_i*`` with ``t' = w (t_y, -t_x) - (v/X_i*, 0)``;
        ``1/X_i*`` by online least squares on the measured increments against ``-v dt``."""
        v, w = self.u_prev[:, 0] * self.dt, self.u_prev[:, 1] * self.dt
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

    def _filter_rho(self, meas: np.ndarray) -> np.ndarray:
        """First-order filter of ``rho`` (image-error mode); rotation part of (38)-(39)
        predicted from the last ``w``."""
        w = self.u_prev[:, 1] * self.dt
        r = self.rho_f
        pred = np.stack([r[:, 0] - r[:, 1] * w, r[:, 1] + r[:, 0] * w], axis=1)
        ok = np.isfinite(meas).all(1)
        out = np.where(np.isfinite(pred), pred + self.rho_gain * (meas - pred), meas)
        self.rho_f = np.where(ok[:, None], out, np.nan)  # no measurement: drop the state
        return self.rho_f.copy()

    # ------------------------------------------------------------------ structure
    def _ratio_to_point(self, est: BatchEstimate) -> tuple[np.ndarray, np.ndarray]:
        """``X_ref*/X_i*`` per env (the estimator's own while point ``i`` is in its fit, else
        from the cached ``kappa``) and the cached ``X_i*/X_j*`` ``(B, N)`` (NaN until known)."""
        ar = np.arange(len(self.index))
        d_i = est.depth_ratios[ar, self.index]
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
        inv[ar, self.index] = 1.0
        return ratio, inv

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None,
                episode_start: Any = None, deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style predict for one obs dict or a batch; returns ``((B,) 2 actions, state)``.
        ``episode_start``: see the class docstring (NEXT_STEP convention)."""
        o, single = self._batch(observation, episode_start)
        f, vis, des = o["features"], o["visible"].astype(bool), o["desired"]
        B, N = f.shape[:2]
        starts = np.flatnonzero(self._need_start)
        if starts.size:
            self._start(starts, f, des, vis)
        self._need_start[:] = False
        est = BatchEstimate(self.estimator(f, des, vis.astype(np.int8), self.prev_theta.copy()), B, N)
        self.last_estimate = est
        ar = np.arange(B)
        idx = self.index
        ratio, inv_kappa = self._ratio_to_point(est)
        theta_m = np.where(est.ok, est.theta, np.nan)
        t_i = np.where(est.ok[:, None], est.t_scaled * ratio[:, None], np.nan)  # T/X_i*
        if self.structure_refine:
            theta_m, t_i = refine_known_structure(f, des, vis, inv_kappa, theta_m, t_i)
        self.prev_theta = np.where(np.isfinite(theta_m), theta_m, self.prev_theta)
        theta = self._filter_theta(theta_m)
        zs_i = des[ar, idx, 1]
        if self.error_from_motion:
            t_f = self._filter_t(t_i)
            e = np.stack([-theta, t_f[:, 1] / zs_i, t_f[:, 0] / zs_i], axis=1)  # e0 = -theta_hat = h
        else:
            seen = vis[ar, idx] & (f[ar, idx, 1] != 0)
            rho = np.where(seen[:, None], rho_from_image(np.where(seen[:, None], f[ar, idx], 1.0)),
                           rho_from_motion(theta, t_i, des[ar, idx]))
            rho = self._filter_rho(rho)
            e = servo_errors(-theta, rho, rho_from_image(des[ar, idx]))
        good = np.all(np.isfinite(e), axis=1)
        clock = self.t if self.clock_cap is None else np.minimum(self.t, self.clock_cap)
        u = servo_command(np.nan_to_num(e), clock, Gains.stack(self._gains), self.eps)
        below = good & (np.linalg.norm(np.nan_to_num(e, nan=np.inf), axis=1) < self.eps)
        if self.stop_heading is not None:
            below &= np.abs(np.nan_to_num(e[:, 0], nan=np.inf)) < self.stop_heading
        if self.stop_speed is not None:  # latch only once the robot (nearly) stands: no coasting
            below &= np.abs(self.u_prev[:, 0]) < self.stop_speed
        if self.latch_stop:  # Remark 3 / Sec. VI-B: control set to zero once ||e|| < eps
            self.stopped |= below
        u[~good | self.stopped] = 0.0  # safe action (and latched stop): stand still
        self.last_errors = e
        u = np.clip(u, self.low, self.high)
        if self.accel_limits is not None:  # what the robot will apply (and the filters predict with)
            step = self.accel_limits * self.dt
            u = np.clip(u, self.u_prev - step, self.u_prev + step)
        self.u_prev = u
        return self._finish(u, single, state)


def refine_known_structure(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray, inv_kappa: np.ndarray,
                           theta: np.ndarray, t: np.ndarray, iters: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton on the reprojection error (29) with the depth ratios **known**.

    Unknowns ``(theta, t_x, t_y)`` with ``t = T/X_i*``; point ``j`` predicted by Eqs. (11)-(12)
    with ``T/X_j* = inv_kappa[j] t`` (``inv_kappa = X_i*/X_j*``, NaN = unknown: the point is
    left out).  Vectorized over ``B``.  Where fewer than 2 points are usable, the start is
    not finite, or the fit does not lower the cost, the inputs are returned unchanged.

    >>> ms = np.array([[[0.1, -0.15], [-0.1, -0.2], [0.05, -0.08]]])
    >>> from vservo_gym.estimation import predict_image
    >>> k = np.array([[1.0, 0.8, 0.7]]); m = predict_image(np.array([0.2]), np.array([[0.3, -0.1]]), k, ms)
    >>> th, tt = refine_known_structure(m, ms, np.ones((1, 3), bool), k, np.array([0.15]), np.array([[0.2, 0.0]]))
    >>> np.round(th, 6).tolist(), np.round(tt, 6).tolist()
    ([0.2], [[0.3, -0.1]])
    """
    th0, t0 = np.asarray(theta, float), np.asarray(t, float)
    k = np.asarray(inv_kappa, float)
    use = np.asarray(visible, bool) & np.isfinite(k) & np.isfinite(m).all(-1)
    ok = (use.sum(1) >= 2) & np.isfinite(th0) & np.isfinite(t0).all(1)
    k = np.where(use, k, 0.0)
    W = use.astype(float)
    y, z = np.nan_to_num(m[..., 0]), np.nan_to_num(m[..., 1])
    ys, zs = m_star[..., 0], m_star[..., 1]
    th, tx, ty = np.nan_to_num(th0).copy(), np.nan_to_num(t0[:, 0]).copy(), np.nan_to_num(t0[:, 1]).copy()

    def resid(th, tx, ty):
        c, s = np.cos(th)[:, None], np.sin(th)[:, None]
        D = c - ys * s + k * tx[:, None]
        Ny = s + ys * c + k * ty[:, None]
        Dn = np.where(np.abs(D) > 1e-9, D, 1e-9)
        return c, s, D, Dn, Ny, (Ny / Dn - y) * W, (zs / Dn - z) * W

    c, s, D, Dn, Ny, ry, rz = resid(th, tx, ty)
    cost0 = np.sum(ry ** 2 + rz ** 2, axis=1)
    for _ in range(iters):
        dD = -s - ys * c
        J = np.empty(ry.shape + (2, 3))
        J[..., 0, 0] = ((c - ys * s) * Dn - Ny * dD) / Dn ** 2
        J[..., 0, 1] = -Ny * k / Dn ** 2
        J[..., 0, 2] = k / Dn
        J[..., 1, 0] = -zs * dD / Dn ** 2
        J[..., 1, 1] = -zs * k / Dn ** 2
        J[..., 1, 2] = 0.0
        J *= W[..., None, None]
        Jf = J.reshape(J.shape[0], -1, 3)
        r = np.stack([ry, rz], axis=-1).reshape(J.shape[0], -1)
        H = np.einsum("bki,bkj->bij", Jf, Jf) + 1e-12 * np.eye(3)
        g = np.einsum("bki,bk->bi", Jf, r)
        step = np.linalg.solve(H, -g[..., None])[..., 0]
        th, tx, ty = th + step[:, 0], tx + step[:, 1], ty + step[:, 2]
        c, s, D, Dn, Ny, ry, rz = resid(th, tx, ty)
    cost = np.sum(ry ** 2 + rz ** 2, axis=1)
    ok &= np.isfinite(cost) & (cost <= cost0 + 1e-18) & np.all((np.abs(D) > 1e-6) | ~use, axis=1)
    th_out = np.where(ok, th, th0)
    t_out = np.where(ok[:, None], np.stack([tx, ty], axis=1), t0)
    return th_out, t_out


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
        """Noise-free desired image of the current scene(s) (``(N, 2)`` or ``(B, N, 2)``)."""
        return normalize(points_in_camera(self.points_star, np.zeros(3)))[0]

    @classmethod
    def from_env(cls, env: Any, **kwargs: Any) -> "OraclePolicy":
        """Oracle reading ``env.unwrapped``'s true pose (``pose``) and scene (``scene_points``,
        re-read at each episode start), or the native vector env's ``sim.pose`` ``(B, 3)`` and
        ``sim.points`` ``(B, N, 3)``.  ``evaluate_policy(oracle, env)`` must step that same env
        object, so that the pose read is the one being stepped."""
        base = env.unwrapped
        kwargs.setdefault("action_space", getattr(env, "single_action_space", env.action_space))
        kwargs.setdefault("dt", getattr(base, "dt", 0.1))
        sim = getattr(base, "sim", None)
        if hasattr(base, "num_envs") and sim is not None and np.ndim(getattr(sim, "points", None)) == 3:
            # native vector env: per-env scenes (B, N, 3) and poses (B, 3), read live
            return cls(lambda: np.asarray(sim.points, dtype=float), lambda: np.asarray(sim.pose, dtype=float), **kwargs)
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
        if self._need_start.any():  # a random scene may change at reset
            self.points_star = np.asarray(self._points(), dtype=float)
        P_all = np.broadcast_to(self.points_star.reshape((-1,) + self.points_star.shape[-2:]),
                                (B,) + self.points_star.shape[-2:])           # (B, N, 3) per env
        m_star = normalize(points_in_camera(P_all, np.zeros((B, 3))))[0]
        m, _ = normalize(points_in_camera(P_all, pose))
        for b in np.flatnonzero(self._need_start):
            i = select_point(m[b], m_star[b], np.ones(m_star.shape[1]))
            sign = float(np.sign(P_all[b, i, 2])) or 1.0
            g = self.gains if self.gains is not None else gains_for_sign(sign)
            check_gains(g, sign, abs_Z=abs(P_all[b, i, 2]))  # the oracle knows |Z_i|
            self.index[b], self._gains[b], self.t[b] = i, g, 0.0
        self._need_start[:] = False
        ar = np.arange(B)
        P = points_in_camera(P_all[ar, self.index][:, None, :], pose)[:, 0]  # (B, 3)
        rho = np.stack([P[:, 1] / P[:, 2], P[:, 0] / P[:, 2]], axis=1)          # (Y, X)/Z
        e = servo_errors(pose[:, 2], rho, rho_from_image(m_star[ar, self.index]))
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


def run_precision_batch(n: int = 100, seed: int = 0, noise_px: float = 0.3, scene: str = "paper",
                        steps: int = 1000, pos_tol: float = 0.01, head_tol_deg: float = 0.5,
                        policy: Any = None, policy_kwargs: Mapping[str, Any] | None = None,
                        **env_kwargs: Any) -> dict[str, np.ndarray]:
    """Closed-loop precision study on the native vector env (``n`` envs, seeds ``seed + i``).

    Runs ``steps`` steps with ``terminate_on_success=False`` (the full episode) and the
    NEXT_STEP episode-start convention (see :class:`AnalyticPolicy`).  Returns arrays of
    length ``n``: ``position_error`` (m) and ``heading_error`` (rad) after the last step,
    ``success`` (both within the tolerances), ``converged_time`` (s, the first time after
    which the true pose stays within the tolerances to the end; NaN if never) and
    ``stop_time`` (s, when the policy's latched stop first fired; NaN if never).
    ``benchmarks/analytic_precision.py`` is its command line.
    """
    import gymnasium as gym

    import vservo_gym  # noqa: F401  (registers the envs)

    env = gym.make_vec("vservo/Parking-v0", num_envs=n, vectorization_mode="vector_entry_point",
                       scene=scene, noise_px=noise_px, terminate_on_success=False,
                       max_episode_steps=steps, **env_kwargs)
    pol = policy if policy is not None else AnalyticPolicy(action_space=env.single_action_space,
                                                           dt=float(getattr(env.unwrapped, "dt", 0.1)),
                                                           **dict(policy_kwargs or {}))
    obs, _ = env.reset(seed=seed)
    start, pending = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
    inside_since = np.full(n, np.nan)
    stop_time = np.full(n, np.nan)
    head_tol = np.deg2rad(head_tol_deg)
    pos = head = None
    for k in range(steps):
        a, _ = pol.predict(obs, episode_start=start)
        obs, _, term, trunc, info = env.step(a)
        # NEXT_STEP: obs returned with done is the old episode's last; the *next* step's obs
        # is the new episode's first, so the done flags start the call after the next one
        start, pending = pending, term | trunc
        pos, head = np.asarray(info["position_error"], float), np.asarray(info["heading_error"], float)
        inside = (pos <= pos_tol) & (np.abs(head) <= head_tol)
        inside_since = np.where(inside, np.where(np.isnan(inside_since), (k + 1) * pol.dt, inside_since), np.nan)
        stopped = getattr(pol, "stopped", None)
        if stopped is not None:
            stop_time = np.where(np.isnan(stop_time) & np.asarray(stopped), (k + 1) * pol.dt, stop_time)
    env.close()
    return {"position_error": pos, "heading_error": head,
            "success": (pos <= pos_tol) & (np.abs(head) <= head_tol),
            "converged_time": inside_since, "stop_time": stop_time}
