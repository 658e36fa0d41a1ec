"""The paper's method as a policy: :class:`AnalyticPolicy` (see :mod:`vservo_gym.policies`).

Reference policies with Stable-Baselines3's ``predict`` signature.

* :class:`AnalyticPolicy` -- the paper's method, composed of three parts: the filtered
  motion estimate (Section III; :class:`~vservo_gym.policies.motion_filter.MotionFilter`), the
  paper's law (49), (52), (57) (:class:`~vservo_gym.control.TimeVaryingLaw`) and the
  terminal-phase state machine (:class:`~vservo_gym.policies.terminal.TerminalPhase`).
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
    >>> pol = AnalyticPolicy.from_env(env)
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

from vservo_gym.control import Gains, TimeVaryingLaw, rho_from_image, rho_from_motion
from vservo_gym.policies.base import BatchEstimate, _ServoBase, env_parts, select_point
from vservo_gym.policies._checks import _checked, _unknown
from vservo_gym.policies.analytic_options import AnalyticOptions
from vservo_gym.policies.motion_filter import MotionFilter
from vservo_gym.policies.terminal import TerminalPhase
from vservo_gym.vision.checks import instance

__all__ = ["AnalyticPolicy", "AnalyticOptions"]


class AnalyticPolicy(_ServoBase):
    """Motion estimation + time-varying controller (Sections III-V), with Remark 3's practice.

    Per episode: the controlled point ``i`` is picked on the first image
    (:func:`select_point`); the gain signs follow ``sign(Z_i) = sign(z_i)`` of that image
    (:func:`~vservo_gym.control.gains_for_sign`, or the given ``gains`` after
    :func:`~vservo_gym.control.check_gains` -- a ``ValueError`` at episode start if they are
    inconsistent).  Each step the estimator is called **once for all envs**; ``e0 = -theta_hat``
    (sign erratum, :mod:`vservo_gym.control`) and the controller is the paper's (49), (52), (57)
    with the gain magnitudes of (67).  Three parts, each usable alone:

    * ``self.filter`` -- :class:`~vservo_gym.policies.motion_filter.MotionFilter`, the estimate
      and its structure and filters (mechanisms 2-3);
    * ``self.law`` -- :class:`~vservo_gym.control.TimeVaryingLaw`, the errors (42)-(43) and the
      law (49), (52), (57);
    * ``self.phase`` -- :class:`~vservo_gym.policies.terminal.TerminalPhase`, the terminal phase
      (mechanisms 5-9) as named states.

    **The paper's plain law** (``paper_plain=True``): ``rho`` of point ``i`` from its image
    while it is visible, else predicted from the estimated motion by Eqs. (11)-(14); no
    filtering; ``(v, w) = 0`` while ``||e|| < eps`` (not latched).

    **Remark 3 additions** (each has a field of :class:`AnalyticOptions`; ``paper_plain``
    switches them off).  Remark 3 notes that ``r2 = e1 e^{alpha t}`` enlarges the measurement
    error of ``e1`` as ``t`` grows, that the control is set to zero below a threshold, and that
    filtering should be added.  What each was measured to do: ``docs/analytic_policy.md``.

    1. ``error_from_motion``: ``(e1, e2)`` from the estimated motion instead of point ``i``'s
       image.  With ``t = T/X_i*`` and Eqs. (11)-(14), ``rho - R(-theta) rho* = (t_y, t_x)/z_i*``
       **exactly** (= ``T/Z_i``), so noise-free the law is unchanged, but ``T`` is a fit to
       *all* points, not one.
    2. ``structure_refine``: the depth ratios averaged over the episode and, once known, the
       motion re-fitted with them fixed (:class:`~vservo_gym.policies.motion_filter.MotionFilter`).
    3. Predict-correct filters on ``theta`` (``theta_gain``) and ``t`` (``t_gain``) with the
       online scale ``1/X_i*`` (``scale_min``); ``rho_gain`` filters ``rho`` in the image-error
       mode.  Gain 1 = off.
    4. ``accel_limits``: the command is rate limited as the robot does (the env's
       :class:`~vservo_gym.sim.kinematics.RobotLimits`: :meth:`from_env` reads them), so the
       filters predict with the velocity actually applied.  ``None``: off.
    5. ``dock_lateral``, ``dock_heading``, ``dock_window``, ``dock_lever``, ``dock_restart``:
       **docking** (``r2 = e1``) and its restart.
    6. ``freeze_band``: the amplification clock frozen near the goal.
    7. ``latch_stop``, ``pos_hold``, ``hold_window``, ``hold_excitation``: the translation **hold**.
    8. ``stop_heading``, ``stop_window``: the **stop** of Remark 3 / Sec. VI-B.
    9. ``release_factor``, ``release_window``: hold and stop released.
    10. ``clock_cap``: the clock of (49)/(52) frozen at ``clock_cap`` s (default off).

    Mechanisms 5-9 are the states of :class:`~vservo_gym.policies.terminal.TerminalPhase` (its
    docstring); they need ``latch_stop=True`` and use the motion estimate
    (``error_from_motion=True``).  With ``latch_stop=False``: the paper's non-latched rule
    (``(v, w) = 0`` while ``||e|| < eps``); with ``latch_stop=True`` that zeroing is *not*
    applied (it deadlocked runs whose ``||e||`` was below ``eps`` with ``|e0|`` still above the
    stop heading).  When the estimator fails the filters hold their prediction; when nothing
    can be predicted the **safe action is zero** (the clock keeps running, as in the paper's
    wall-clock ``t``).

    **Episode starts.**  ``episode_start[b]`` must be true for the **first observation** of a
    new episode in env ``b``.  With Gymnasium's NEXT_STEP autoreset (the native vector env's
    default) ``env.step`` returns ``done`` together with the old episode's **last** obs; the
    *following* ``env.step`` returns the new episode's first obs.  So the episode start of the
    call on the obs of step ``k + 1`` is the done flags of step ``k``: keep them one step
    (``start, pending = pending, term | trunc``; all true on the first call).  With SAME_STEP
    autoreset (SB3's VecEnvs) ``dones`` is the right ``episode_start`` directly (what SB3
    passes).  See :func:`vservo_gym.tools.rollout.run`.

    Args:
        dt: control period in (0, 1] s (the env's range); the clock ``t`` of (49)/(52) advances by ``dt`` per call.
        gains: fixed gains, or ``None`` to derive them per episode from ``sign(z_i)`` with the
            magnitudes ``magnitudes`` (default (67)); :class:`Gains` or None.
        eps: stop threshold of Remark 3 on ``||(e0, e1, e2)||``, in [0, 1] (0: never).
        v_max, w_max: symmetric action limits, None (unbounded), inf or in (0, 10] m/s, (0, 20] rad/s;
            or ``action_space`` (a ``(v, w)`` Box with ``low <= 0 <= high``, ``low < high``).
        estimator: ``f(m (B,N,2), m_star (B,N,2), visible (B,N), prev_theta (B,))`` returning
            an object with batched fields (or a list) like ``estimation.estimate_motion_batch``.
        options: the mechanisms 1-10 above, an :class:`AnalyticOptions` (default: the shipped settings).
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
        self.filter = MotionFilter.from_options(self.dt, opts, estimator)
        self.law = TimeVaryingLaw(gains, magnitudes)
        self.phase = TerminalPhase(eps, opts)

    @classmethod
    def from_env(cls, env: Any, **options: Any) -> "AnalyticPolicy":
        """The policy for ``env`` (single or native vector env, or an
        :class:`~vservo_gym.policies.base.EnvParts`): its ``dt``, action space and the
        acceleration limits of its :class:`~vservo_gym.sim.kinematics.RobotLimits` as
        ``accel_limits`` (unless the settings switch the limit off: ``paper_plain``, or
        ``options`` with ``accel_limits=None``); ``options`` (any argument of the constructor)
        take precedence."""
        parts = env_parts(env)
        base = options.get("options") or AnalyticOptions()
        limited = base.accel_limits is not None and not options.get("paper_plain", False)
        if limited and "accel_limits" not in options:  # the robot's limits, where the settings limit at all
            options = {**options, "accel_limits": parts.accel_limits()}
        return cls(**{"dt": parts.dt, "action_space": parts.action_space, **options})

    @property
    def estimator(self) -> Callable[..., Any]:
        return self.filter.estimator

    @property
    def last_estimate(self) -> BatchEstimate | None:
        return self.filter.last_estimate

    @property
    def stopped(self) -> np.ndarray:
        """``(B,)`` latched stop (``Motion.STOPPED``)."""
        return self.phase.stopped

    @property
    def held(self) -> np.ndarray:
        """``(B,)`` translation hold (``v = 0``)."""
        return self.phase.held

    @property
    def docked(self) -> np.ndarray:
        return self.phase.docked

    @property
    def restarts(self) -> np.ndarray:
        """``(B,)`` restarts of the law per env (mechanism 5)."""
        return self.phase.restarts

    def _alloc(self, B: int, N: int) -> None:
        super()._alloc(B, N)
        self.filter.alloc(B, N)
        self.law.alloc(B)
        self.phase.alloc(B)
        self.u_prev = np.zeros((B, 2))
        self.last_errors = np.full((B, 3), np.nan)
        self.remaining = np.full((B, 3), np.nan)     # estimated remaining motion: (m, rad)

    def _start(self, b: np.ndarray, yz: np.ndarray, yz_star: np.ndarray, vis: np.ndarray) -> None:
        for k in b:
            i = select_point(yz[k], yz_star[k], vis[k])
            z = yz[k, i, 1] if vis[k, i] else yz_star[k, i, 1]
            self.law.start(k, float(np.sign(z)) or 1.0)
            self.index[k] = i
        self.t[b] = 0.0
        self.filter.start(b)
        self.u_prev[b] = 0.0
        self.phase.start(b)

    def _observe(self, o: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Episode starts and the filtered estimate (:meth:`MotionFilter.observe`)."""
        f, vis, des = o["features"], o["visible"].astype(bool), o["desired"]
        starts = np.flatnonzero(self._need_start)
        if starts.size:
            self._start(starts, f, des, vis)
        self._need_start[:] = False
        return self.filter.observe(f, des, vis, self.index, self.u_prev)

    def _held_command(self, e: np.ndarray, good: np.ndarray, theta: np.ndarray, clock: np.ndarray,
                      G: Gains) -> np.ndarray:
        """The law (49), (52), (57) as the terminal phase allows (mechanisms 4-9)."""
        rem = (self.filter.remaining(theta, self.u_prev, self.accel_limits) if self.error_from_motion
               else np.full((len(e), 3), np.nan))
        self.remaining = rem
        clock, t_amp = self.phase.advance_approach(e, good, rem, clock, self.t)
        u = self.law.command(e, clock, G, 0.0, t_amp=t_amp)
        self.phase.advance_motion(e, good, rem)
        return self.phase.gate(u, self.law.turn_only(e, G), good)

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
            e = self.law.errors_from_motion(theta, self.filter.filter_t(t_i, self.u_prev), zs_i)  # e0 = -theta_hat = h
        else:
            seen = vis[ar, idx] & (f[ar, idx, 1] != 0)
            rho = np.where(seen[:, None], rho_from_image(np.where(seen[:, None], f[ar, idx], 1.0)),
                           rho_from_motion(theta, t_i, des[ar, idx]))
            rho = self.filter.filter_rho(rho, self.u_prev)
            e = self.law.errors_from_image(theta, rho, rho_from_image(des[ar, idx]))
        good = np.all(np.isfinite(e), axis=1)
        self.last_errors = e
        G = self.law.stacked()
        clock = self.t - self.phase.t_ctrl0  # the law's clock (restarted by mechanism 5's release)
        clock = clock if self.clock_cap is None else np.minimum(clock, self.clock_cap)
        if not self.latch_stop:  # the paper's rule: zero while ||e|| < eps, not latched
            u = self.law.command(e, clock, G, self.eps)
            u[~good] = 0.0  # safe action: stand still
        else:
            u = self._held_command(e, good, theta, clock, G)
        u = np.clip(u, self.low, self.high)
        if self.accel_limits is not None:  # what the robot will apply (and the filters predict with)
            step = self.accel_limits * self.dt
            u = np.clip(u, self.u_prev - step, self.u_prev + step)
        self.u_prev = u
        return self._finish(u, single, state)
