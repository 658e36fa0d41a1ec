"""The paper's method as a policy: :class:`AnalyticPolicy` (see :mod:`vservo_gym.policies`).

Reference policies with Stable-Baselines3's ``predict`` signature.

* :class:`AnalyticPolicy` -- the paper's method: motion estimation (Section III, from
  :mod:`vservo_gym.vision.estimation`) + the error system and controller of Sections IV-V
  (:mod:`vservo_gym.control`).
* :class:`OraclePolicy` -- the same controller fed with the *true* heading and the
  noise-free image of the true scene (an upper reference that cheats); in :mod:`vservo_gym.policies.pbvs`.
* :class:`PolarPBVSPolicy` -- classical position-based servoing in polar coordinates
  (Aicardi et al., 1995) on the estimated pose; in :mod:`vservo_gym.policies.pbvs`.

Module layout: shared bookkeeping, the estimator adapter, :func:`select_point` and
:func:`refine_known_structure` live in :mod:`vservo_gym.policies.base`; the package
:mod:`vservo_gym.policies` exports them all.

All take the environment's observation dict (``features`` ``(N, 2)`` or ``(B, N, 2)``,
``visible``, ``desired``) and return ``(action, state)`` with ``action`` ``(2,)`` or ``(B, 2)``
float32 ``(v, w)`` clipped to ``[-v_max, v_max] x [-w_max, w_max]``.  They keep their own
per-environment clock and memory, reset where ``episode_start[b]`` is true, when the batch
size changes, or by :meth:`reset`.  Without ``episode_start`` a call continues the current
episode (the first call after construction or :meth:`reset` starts one): call
:meth:`reset` between episodes when stepping an env by hand.  ``state`` is passed through.

Example (the paper's scene; `README.md` has the full loop)::

    >>> import gymnasium as gym, vservo_gym
    >>> env = gym.make("vservo/Parking-v1", scene="paper")
    >>> pol = AnalyticPolicy(action_space=env.action_space)
    >>> obs, _ = env.reset(seed=0)
    >>> for _ in range(50):
    ...     action, _ = pol.predict(obs)
    ...     obs, reward, terminated, truncated, info = env.step(action)
    >>> action.shape, bool(env.action_space.contains(action)), info["position_error"] < 3.8
    ((2,), True, True)
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping

import numpy as np

from vservo_gym.control import Gains, check_gains, gains_for_sign, rho_from_image, rho_from_motion, servo_command, \
    servo_errors
from vservo_gym.policies.base import (BatchEstimate, _default_estimator, _ServoBase, refine_known_structure,  # noqa: F401
                                   select_point)
from vservo_gym.policies._checks import _checked, _unknown
from vservo_gym.policies.analytic_options import AnalyticOptions
from vservo_gym.vision.checks import instance

__all__ = ["AnalyticPolicy", "AnalyticOptions"]


class AnalyticPolicy(_ServoBase):
    """Motion estimation + time-varying controller (Sections III-V), with Remark 3's practice.

    Per episode: the controlled point ``i`` is picked on the first image
    (:func:`select_point`); the gain signs follow ``sign(Z_i) = sign(z_i)`` of that image
    (:func:`gains_for_sign`, or the given ``gains`` after :func:`check_gains` -- a
    ``ValueError`` at episode start if they are inconsistent).  Each step the estimator
    (:func:`vservo_gym.vision.estimation.estimate_motion_batch`) is called **once for all envs**;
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
    4. ``accel_limits`` (default ``(0.5 m/s^2, 100 deg/s^2)``, the env's
       :class:`~vservo_gym.sim.kinematics.RobotLimits`): the command is rate limited as the robot
       does, so the filters predict with the velocity actually applied (with the env's limits
       the robot otherwise coasts for several frames after the stop, and the online scale
       ``1/X_i*`` is biased by commands the robot never executed).  ``None``: off.

    The terminal phase (mechanisms 5-9; all need ``latch_stop=True``).  Near the goal the
    lateral offset that ``r2 = e1 e^{alpha t}`` is there to remove is already sub-millimetre,
    but ``e^{alpha t}`` is 150-1100 (70-100 s): the estimate error of ``e1`` (~0.002, i.e.
    ~1 mm of lateral offset) then dominates ``v``.  Measured (100 seeds, noise-free desired
    image, before 5-9): the robot either parked 5-10 cm short (``k1 e2 = -k2 e1 e^{alpha t}``)
    or was driven 10-50 cm away as the clock grew, and the ``||e|| < eps`` stop often never
    fired (75/100).  All quantities below are *estimates* (no true state is used).

    5. ``dock_lateral`` (default 3 mm), ``dock_heading`` (0.02 rad), ``dock_window`` (3 frames),
       ``dock_lever`` (True): **docking** -- once the estimated lateral offset
       ``|T_y| = |t_y| / s`` (``s`` the online ``1/X_i*``), plus ``|e0| |p|`` (the sideways
       shift the remaining heading correction still causes at distance ``|p|``; ``dock_lever``)
       is below ``dock_lateral`` and ``|e0| < dock_heading`` for ``dock_window`` frames, the
       amplification clock of ``r2`` is set to zero (``r2 = e1``,
       :func:`~vservo_gym.control.servo_command`'s ``t_amp``): ``v = k1 e2 + k2 e1`` drives the
       remaining longitudinal error down at the rate ``|k1/Z_i|`` of (59); ``w`` keeps the
       paper's clock.  **Restart** (``dock_restart``, default 10): only if ``|T_y|`` grows
       well beyond the band, above ``dock_restart * dock_lateral`` (3 cm) for
       ``release_window`` frames, the law restarts from the current state with its clock at 0
       (Theorem 1 holds from any initial state), so the amplification is never switched back
       on at a late, large ``e^{alpha t}`` (that threw one ``experiment`` run 9 m away).  A
       restart at 3x the band instead left 3 noisy-desired ``experiment`` runs mid-manoeuvre
       (21 deg off) at 100 s, without gaining a success.  ``None``: docking is final.
       Docking is what makes the stop reachable: 97 -> 100/100 (noise-free desired image),
       85 -> 93 (noisy).  ``dock_lever=False``: 100 and 92, 2 s earlier convergence;
       ``dock_lateral = 2 mm``: some runs never dock (one ``experiment`` run 12 m away).
    6. ``freeze_band`` (default 3.0): the amplification clock of ``r2`` is frozen at its value
       on the first entry into ``||e|| < freeze_band * eps`` (Remark 3's noise gain bounded for
       a run that comes near the goal without docking).  Neutral on the benchmark (same counts
       with ``None``); kept as a safeguard.  Cleared by a restart (5).
    7. ``latch_stop`` (default True), ``pos_hold`` (2 mm), ``hold_window`` (3 frames):
       **translation hold** -- once the estimated remaining translation (``|p|``,
       ``p = -R(h) t / s``, plus the distance the robot still coasts under the acceleration
       limit if ``v = 0`` is sent now) is below ``pos_hold`` for ``hold_window`` consecutive
       frames, ``v = 0`` (latched).  During the hold ``w = -k0 e0`` (``hold_excitation=False``):
       the ``lambda e^{-alpha t}`` excitation of (49) exists to steer the lateral error through
       ``r2``, which no longer happens with ``v = 0``; without it the heading decays at ``k0``
       instead of ``alpha``.  Rotating in place does not move the camera (``camera_offset = 0``).
       Docked, the robot converges anyway, so a hold that does not fire is harmless; 2 mm
       rather than 3 mm: median 1.7 vs 2.6 mm, noisy desired image 94 vs 93/100.
    8. ``stop_heading`` (default 0.003 rad = 0.17 deg), ``stop_window`` (5 frames): the
       **stop** of Remark 3 / Sec. VI-B -- during the hold, once ``|e0| < stop_heading`` for
       ``stop_window`` frames, ``(v, w) = 0`` (latched, ``stopped``).  If the heading estimate
       never gets there the robot keeps aligning with ``w = -k0 e0`` (harmless: no translation).
    9. ``release_factor`` (default 3.0), ``release_window`` (10 frames): hold and stop are
       released (the law (49)-(57) resumes, docked or with the amplification clock frozen by 6)
       if the estimated ``|p|`` stays above ``release_factor * pos_hold`` for ``release_window``
       frames.  The docking release of 5 restarts the law; ``restarts`` counts them per env.

    With ``pos_hold=None`` the stop is the earlier rule: latched once ``||e|| < eps`` and
    ``|e0| < stop_heading``.  With ``latch_stop=False``: the paper's non-latched rule
    (``(v, w) = 0`` while ``||e|| < eps``).  With ``latch_stop=True`` that non-latched zeroing is
    *not* applied: it deadlocked runs whose ``||e||`` was below ``eps`` with ``|e0|`` still above
    the stop heading (both commands zero, nothing changes).
    10. ``clock_cap`` (default None = off): the clock of (49)/(52) is frozen at ``clock_cap`` s.
       At 0.3 px (16 seeds, before 5-9) 75 s cut the p95 final error from ~0.8 m to ~0.12 m but
       lowered the count within 1 cm: the frozen ``lambda e^{-alpha t}`` term leaves a slow
       residual turn.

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

    Measured precision and the effect of each mechanism: ``docs/analytic_policy.md``.

    Args:
        dt: control period in (0, 1] s (the env's range); the clock ``t`` of (49)/(52) advances by ``dt`` per call.
        gains: fixed gains, or ``None`` to derive them per episode from ``sign(z_i)`` with the
            magnitudes ``magnitudes`` (default (67)); :class:`Gains` or None.
        eps: stop threshold of Remark 3 on ``||(e0, e1, e2)||``, in [0, 1] (0: never).
        v_max, w_max: symmetric action limits, None (unbounded), inf or in (0, 10] m/s, (0, 20] rad/s;
            or ``action_space`` (a ``(v, w)`` Box with ``low <= 0 <= high``, ``low < high``).
        estimator: ``f(m (B,N,2), m_star (B,N,2), visible (B,N), prev_theta (B,))`` returning
            an object with batched fields (or a list) like ``estimation.estimate_motion_batch``.
        options: the mechanisms 1-10 above, an :class:`AnalyticOptions` (default: the shipped
            settings).  The terminal mechanisms 5, 7-9 use the motion estimate
            (``error_from_motion=True``).
        paper_plain: ``options = AnalyticOptions.paper()``, the paper's plain law.
        **overrides: fields of :class:`AnalyticOptions` replaced on ``options``
            (``AnalyticPolicy(pos_hold=None)``).
        Each is checked (``TypeError``/``ValueError`` naming the argument or field).
    """

    def __init__(self, dt: float = 0.1, gains: Gains | None = None, eps: float = 0.01,
                 v_max: float | None = None, w_max: float | None = None, action_space: Any = None,
                 estimator: Callable[..., Any] | None = None, magnitudes: Gains | None = None,
                 options: "AnalyticOptions | None" = None, paper_plain: bool = False, **overrides: Any) -> None:
        dt, v_max, w_max, action_space, gains, magnitudes, eps, estimator, paper_plain = _checked(
            dt=dt, v_max=v_max, w_max=w_max, action_space=action_space, gains=gains, magnitudes=magnitudes, eps=eps,
            estimator=estimator, paper_plain=paper_plain)
        super().__init__(dt, v_max, w_max, action_space)
        instance(options, "options", AnalyticOptions, none_ok=True)
        _unknown(list(overrides), [f.name for f in dataclasses.fields(AnalyticOptions)], "an AnalyticPolicy argument or AnalyticOptions field")
        opts = AnalyticOptions.paper() if paper_plain else (options or AnalyticOptions())
        opts = dataclasses.replace(opts, **overrides) if overrides else opts
        self.options, self.gains, self.eps, self.paper_plain = opts, gains, eps, paper_plain
        for f in dataclasses.fields(opts):  # the mechanisms read their settings as attributes
            setattr(self, f.name, getattr(opts, f.name))
        self.accel_limits = None if opts.accel_limits is None else np.asarray(opts.accel_limits, dtype=float).reshape(2)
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
        self.held = np.zeros(B, dtype=bool)          # translation hold (v = 0)
        self.t_freeze = np.full(B, np.nan)           # frozen clock of exp(alpha t) in r2 (NaN: running)
        self.n_hold, self.n_stop, self.n_release = np.zeros(B, int), np.zeros(B, int), np.zeros(B, int)
        self.docked, self.n_dock, self.n_undock = np.zeros(B, bool), np.zeros(B, int), np.zeros(B, int)
        self.t_ctrl0, self.restarts = np.zeros(B), np.zeros(B, int)
        self.last_errors = np.full((B, 3), np.nan)
        self.remaining = np.full((B, 3), np.nan)     # estimated remaining motion: (m, rad)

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
        self.u_prev[b], self.stopped[b], self.held[b], self.t_freeze[b] = 0.0, False, False, np.nan
        self.n_hold[b], self.n_stop[b], self.n_release[b] = 0, 0, 0
        self.docked[b], self.n_dock[b], self.n_undock[b] = False, 0, 0
        self.t_ctrl0[b], self.restarts[b] = 0.0, 0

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

    # ------------------------------------------------------------------ stop rule
    def _remaining_motion(self, theta: np.ndarray) -> np.ndarray:
        """``(|p| after coasting (m), |h| (rad), |lateral| = |T_y| (m))`` from the estimate: ``p = -R(h) T`` with
        ``T = t / s`` (``s`` the online ``1/X_i*``), plus the distance the robot still coasts
        under the acceleration limit if ``v = 0`` is commanded now.  NaN until ``s`` is known."""
        known = (self.scale_den > self.scale_min) & (self.scale_num > 0)
        s = np.where(known, self.scale_num / np.where(known, self.scale_den, 1.0), np.nan)
        from vservo_gym.vision.estimation import pose_from_motion  # lazily, as the estimator (policies.base)

        h, p = pose_from_motion(theta, self.t_f / s[:, None])
        c, sn = np.cos(h), np.sin(h)
        T = self.t_f / s[:, None]
        v = self.u_prev[:, 0]
        if self.accel_limits is not None:  # sum_k max(|v| - k a dt, 0) dt
            a = self.accel_limits[0] * self.dt
            n = np.floor(np.abs(v) / a)
            coast = self.dt * (n * np.abs(v) - a * n * (n + 1) / 2)
        else:
            coast = np.zeros_like(v)
        p = p + (np.sign(v) * coast)[:, None] * np.stack([c, sn], axis=1)
        return np.stack([np.hypot(p[:, 0], p[:, 1]), np.abs(np.angle(np.exp(1j * h))), np.abs(T[:, 1])], axis=1)

    def _restart(self, b: np.ndarray) -> None:
        """Restart the law (49)-(57) from the current state in envs ``b``: its clock back to 0,
        amplification freeze, docking, hold and stop cleared (estimates and filters kept)."""
        self.t_ctrl0[b] = self.t[b]
        self.t_freeze[b], self.docked[b], self.held[b], self.stopped[b] = np.nan, False, False, False
        self.n_hold[b], self.n_stop[b], self.n_release[b], self.n_dock[b], self.n_undock[b] = 0, 0, 0, 0, 0
        self.restarts[b] += 1

    def _held_command(self, e: np.ndarray, good: np.ndarray, theta: np.ndarray, clock: np.ndarray,
                      G: Gains) -> np.ndarray:
        """Controller (49), (52), (57) with the hold / stop / release rules (mechanisms 4-9)."""
        norm = np.linalg.norm(np.nan_to_num(e, nan=np.inf), axis=1)
        if self.freeze_band is not None:  # freeze exp(alpha t) of r2 at first entry into the band
            first = np.isnan(self.t_freeze) & good & (norm < self.freeze_band * self.eps)
            self.t_freeze = np.where(first, clock, self.t_freeze)
        t_amp = np.where(np.isnan(self.t_freeze), clock, np.minimum(clock, self.t_freeze))
        rem = self._remaining_motion(theta) if self.error_from_motion else np.full((len(e), 3), np.nan)
        self.remaining = rem
        if self.dock_lateral is not None:  # lateral error at its noise floor: r2 = e1 (no amplification)
            e0 = np.abs(np.nan_to_num(e[:, 0], nan=np.inf))
            # the remaining heading correction still moves the goal sideways by ~|e0| |p|
            lat = rem[:, 2] + (e0 * rem[:, 0] if self.dock_lever else 0.0)
            near = good & (lat < self.dock_lateral) & (e0 < self.dock_heading)
            self.n_dock = np.where(near, self.n_dock + 1, 0)
            far = self.docked & (rem[:, 2] > (np.inf if self.dock_restart is None else self.dock_restart)
                                 * self.dock_lateral)  # NaN (no estimate) is not "far"
            self.n_undock = np.where(far, self.n_undock + 1, 0)
            self.docked |= self.n_dock >= self.dock_window
            restart = self.n_undock >= self.release_window
            if restart.any():  # the lateral error grew well beyond the band: the law restarts at t = 0
                self._restart(np.flatnonzero(restart))
                clock = np.where(restart, 0.0, clock)
            t_amp = np.where(np.isnan(self.t_freeze), clock, np.minimum(clock, self.t_freeze))
            t_amp = np.where(self.docked, 0.0, t_amp)
        u = servo_command(np.nan_to_num(e), clock, G, 0.0, t_amp=t_amp)
        if self.pos_hold is None:  # Remark 3 latched on ||e|| < eps (and |e0| < stop_heading)
            below = good & (norm < self.eps)
            if self.stop_heading is not None:
                below &= np.abs(np.nan_to_num(e[:, 0], nan=np.inf)) < self.stop_heading
            self.stopped |= below
            self.held |= self.stopped
        else:
            inside = good & (rem[:, 0] < self.pos_hold)
            self.n_hold = np.where(inside, self.n_hold + 1, 0)
            self.held |= self.n_hold >= self.hold_window
            out = self.held & (rem[:, 0] > self.release_factor * self.pos_hold)
            self.n_release = np.where(out, self.n_release + 1, 0)
            release = self.n_release >= self.release_window
            head_ok = self.held & good & ((rem[:, 1] < self.stop_heading) if self.stop_heading is not None
                                          else np.ones(len(e), bool))
            self.n_stop = np.where(head_ok, self.n_stop + 1, 0)
            self.stopped |= self.n_stop >= self.stop_window
            self.held &= ~release
            self.stopped &= ~release
            self.n_release[release] = 0
        if not self.hold_excitation:  # in the hold only -k0 e0 turns the robot
            u[:, 1] = np.where(self.held, -np.asarray(G.k0) * np.nan_to_num(e[:, 0]), u[:, 1])
        u[self.held, 0] = 0.0
        u[~good | self.stopped] = 0.0  # safe action (and the latched stop): stand still
        return u

    def _observe(self, o: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Episode starts, the estimator (once for all envs), the structure and the theta filter:
        returns the filtered ``theta`` and the measured ``t = T/X_i*`` (NaN where not estimated)
        of this frame.  The ``t`` filter runs in the command step (error-from-motion mode)."""
        f, vis, des = o["features"], o["visible"].astype(bool), o["desired"]
        B, N = f.shape[:2]
        starts = np.flatnonzero(self._need_start)
        if starts.size:
            self._start(starts, f, des, vis)
        self._need_start[:] = False
        est = BatchEstimate(self.estimator(f, des, vis.astype(np.int8), self.prev_theta.copy()), B, N)
        self.last_estimate = est
        ratio, inv_kappa = self._ratio_to_point(est)
        self.inv_kappa = inv_kappa
        theta_m = np.where(est.ok, est.theta, np.nan)
        t_i = np.where(est.ok[:, None], est.t_scaled * ratio[:, None], np.nan)  # T/X_i*
        if self.structure_refine:
            theta_m, t_i = refine_known_structure(f, des, vis, inv_kappa, theta_m, t_i)
        self.prev_theta = np.where(np.isfinite(theta_m), theta_m, self.prev_theta)
        return self._filter_theta(theta_m), t_i

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None,
                episode_start: Any = None, deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style predict for one obs dict or a batch; returns ``((B,) 2 actions, state)``.
        ``episode_start``: see the class docstring (NEXT_STEP convention)."""
        o, single = self._batch(observation, episode_start)
        theta, t_i = self._observe(o)
        f, vis, des = o["features"], o["visible"].astype(bool), o["desired"]
        ar = np.arange(f.shape[0])
        idx = self.index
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
        self.last_errors = e
        G = Gains.stack(self._gains)
        clock = self.t - self.t_ctrl0  # the law's clock (restarted by mechanism 5's release)
        clock = clock if self.clock_cap is None else np.minimum(clock, self.clock_cap)
        if not self.latch_stop:  # the paper's rule: zero while ||e|| < eps, not latched
            u = servo_command(np.nan_to_num(e), clock, G, self.eps)
            u[~good] = 0.0  # safe action: stand still
        else:
            u = self._held_command(e, good, theta, clock, G)
        u = np.clip(u, self.low, self.high)
        if self.accel_limits is not None:  # what the robot will apply (and the filters predict with)
            step = self.accel_limits * self.dt
            u = np.clip(u, self.u_prev - step, self.u_prev + step)
        self.u_prev = u
        return self._finish(u, single, state)

