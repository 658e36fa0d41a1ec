"""The terminal phase of :class:`~vservo_gym.policies.AnalyticPolicy` as an explicit state
machine: :class:`TerminalPhase` (mechanisms 5-9 of that policy's docstring).

Near the goal the lateral offset that ``r2 = e1 e^{alpha t}`` of Eq. (52) is there to remove
is already sub-millimetre while ``e^{alpha t}`` is in the hundreds, so the estimate's noise
would dominate ``v``.  Two state variables per env, each with named states:

``approach`` -- the clock of the amplification ``e^{alpha t_amp}`` of ``r2``:

* :attr:`Approach.AMPLIFIED` -- the paper's ``t_amp = t``;
* :attr:`Approach.FROZEN` -- ``t_amp`` frozen at its value on the first entry into
  ``||e|| < freeze_band * eps`` (mechanism 6);
* :attr:`Approach.DOCKED` -- ``t_amp = 0`` (``r2 = e1``) once the estimated lateral offset
  (plus ``|e0| |p|`` with ``dock_lever``) is below ``dock_lateral`` and ``|e0| < dock_heading`` for
  ``dock_window`` frames (mechanism 5).  **Restart**: a lateral offset above
  ``dock_restart * dock_lateral`` for ``release_window`` frames restarts the law, clock at 0,
  back to ``AMPLIFIED`` and ``MOVING`` (Theorem 1 holds from any initial state).

``motion`` -- what the command may do:

* :attr:`Motion.MOVING` -- the law (49)-(57);
* :attr:`Motion.HOLDING` -- ``v = 0`` (mechanism 7): the estimated remaining translation below
  ``pos_hold`` for ``hold_window`` frames; the robot only turns, ``w = -k0 e0`` (unless
  ``hold_excitation``);
* :attr:`Motion.STOPPED` -- ``(v, w) = 0`` (mechanism 8): held and ``|e0| < stop_heading`` for
  ``stop_window`` frames.  ``HOLDING`` and ``STOPPED`` go back to ``MOVING`` when the estimated
  ``|p|`` stays above ``release_factor * pos_hold`` for ``release_window`` frames (mechanism 9).

With ``pos_hold=None`` the stop is latched on ``||e|| < eps`` (and ``|e0| < stop_heading``):
``MOVING -> STOPPED``.  A mechanism whose setting is ``None`` never leaves its first state.
All quantities are estimates; no true state is used.
"""
from __future__ import annotations

import enum
from typing import Any

import numpy as np

__all__ = ["Approach", "Motion", "TerminalPhase"]


class Approach(enum.IntEnum):
    """The amplification clock of ``r2`` (module docstring)."""

    AMPLIFIED = 0
    FROZEN = 1
    DOCKED = 2


class Motion(enum.IntEnum):
    """What the command may do (module docstring)."""

    MOVING = 0
    HOLDING = 1
    STOPPED = 2


class TerminalPhase:
    """The per-env terminal-phase state (module docstring).

    :param eps: the stop threshold of Remark 3 on ``||e||``.
    :param options: an :class:`~vservo_gym.policies.AnalyticOptions` (its mechanisms 5-9 fields).
    """

    def __init__(self, eps: float, options: Any) -> None:
        self.eps, self.o = eps, options

    def alloc(self, B: int) -> None:
        """State for ``B`` envs (every env then needs :meth:`start`)."""
        self.approach = np.zeros(B, np.int8)
        self.motion = np.zeros(B, np.int8)
        self.t_freeze = np.full(B, np.nan)   # the frozen amplification clock (FROZEN)
        self.n_hold, self.n_stop, self.n_release = np.zeros(B, int), np.zeros(B, int), np.zeros(B, int)
        self.n_dock, self.n_undock = np.zeros(B, int), np.zeros(B, int)
        self.t_ctrl0, self.restarts = np.zeros(B), np.zeros(B, int)

    @property
    def held(self) -> np.ndarray:
        """``v = 0`` (``HOLDING`` or ``STOPPED``)."""
        return self.motion >= Motion.HOLDING

    @property
    def stopped(self) -> np.ndarray:
        return self.motion == Motion.STOPPED

    @property
    def docked(self) -> np.ndarray:
        return self.approach == Approach.DOCKED

    def start(self, b: np.ndarray) -> None:
        """A new episode in envs ``b``: the law's clock at 0, no restart yet."""
        self._clear(b)
        self.t_ctrl0[b], self.restarts[b] = 0.0, 0

    def restart(self, b: np.ndarray, t: np.ndarray) -> None:
        """Restart the law in envs ``b`` at time ``t``: its clock back to 0, ``AMPLIFIED`` and ``MOVING``."""
        self._clear(b)
        self.t_ctrl0[b] = t[b]
        self.restarts[b] += 1

    def _clear(self, b: np.ndarray) -> None:
        self.approach[b], self.motion[b], self.t_freeze[b] = Approach.AMPLIFIED, Motion.MOVING, np.nan
        self.n_hold[b], self.n_stop[b], self.n_release[b], self.n_dock[b], self.n_undock[b] = 0, 0, 0, 0, 0

    def _t_amp(self, clock: np.ndarray) -> np.ndarray:
        frozen = self.approach == Approach.FROZEN
        t_amp = np.where(frozen, np.minimum(clock, np.where(frozen, self.t_freeze, 0.0)), clock)
        return np.where(self.approach == Approach.DOCKED, 0.0, t_amp)

    def advance_approach(self, e: np.ndarray, good: np.ndarray, rem: np.ndarray, clock: np.ndarray,
                         t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One frame of ``approach`` (freeze, docking, restart) from the errors ``e`` ``(B, 3)``,
        whether they are known (``good``), the remaining motion ``rem`` ``(B, 3)``
        (:meth:`~vservo_gym.policies.MotionFilter.remaining`) and the law's ``clock``; ``t`` the
        policy's time.  Returns the law's clock (0 where restarted) and ``t_amp``."""
        o = self.o
        if o.freeze_band is not None:  # AMPLIFIED -> FROZEN at the first entry into the band
            norm = np.linalg.norm(np.nan_to_num(e, nan=np.inf), axis=1)
            first = (self.approach == Approach.AMPLIFIED) & good & (norm < o.freeze_band * self.eps)
            self.t_freeze = np.where(first, clock, self.t_freeze)
            self.approach[first] = Approach.FROZEN
        if o.dock_lateral is not None:  # lateral error at its noise floor: r2 = e1 (no amplification)
            e0 = np.abs(np.nan_to_num(e[:, 0], nan=np.inf))
            # the remaining heading correction still moves the goal sideways by ~|e0| |p|
            lat = rem[:, 2] + (e0 * rem[:, 0] if o.dock_lever else 0.0)
            near = good & (lat < o.dock_lateral) & (e0 < o.dock_heading)
            self.n_dock = np.where(near, self.n_dock + 1, 0)
            far = self.docked & (rem[:, 2] > (np.inf if o.dock_restart is None else o.dock_restart)
                                 * o.dock_lateral)  # NaN (no estimate) is not "far"
            self.n_undock = np.where(far, self.n_undock + 1, 0)
            self.approach[self.n_dock >= o.dock_window] = Approach.DOCKED
            restart = self.n_undock >= o.release_window
            if restart.any():  # the lateral error grew well beyond the band: the law restarts at t = 0
                self.restart(np.flatnonzero(restart), t)
                clock = np.where(restart, 0.0, clock)
        return clock, self._t_amp(clock)

    def advance_motion(self, e: np.ndarray, good: np.ndarray, rem: np.ndarray) -> None:
        """One frame of ``motion`` (hold, stop, release), arguments as :meth:`advance_approach`."""
        o = self.o
        if o.pos_hold is None:  # Remark 3 latched on ||e|| < eps (and |e0| < stop_heading)
            below = good & (np.linalg.norm(np.nan_to_num(e, nan=np.inf), axis=1) < self.eps)
            if o.stop_heading is not None:
                below &= np.abs(np.nan_to_num(e[:, 0], nan=np.inf)) < o.stop_heading
            self.motion[below] = Motion.STOPPED
            return
        inside = good & (rem[:, 0] < o.pos_hold)
        self.n_hold = np.where(inside, self.n_hold + 1, 0)
        self.motion[(self.motion == Motion.MOVING) & (self.n_hold >= o.hold_window)] = Motion.HOLDING
        held = self.held
        self.n_release = np.where(held & (rem[:, 0] > o.release_factor * o.pos_hold), self.n_release + 1, 0)
        release = self.n_release >= o.release_window
        head_ok = held & good & ((rem[:, 1] < o.stop_heading) if o.stop_heading is not None else True)
        self.n_stop = np.where(head_ok, self.n_stop + 1, 0)
        self.motion[self.n_stop >= o.stop_window] = Motion.STOPPED  # n_stop > 0 only while held
        self.motion[release] = Motion.MOVING
        self.n_release[release] = 0

    def gate(self, u: np.ndarray, turn: np.ndarray, good: np.ndarray) -> np.ndarray:
        """The command ``u`` ``(B, 2)`` as the states allow: ``HOLDING`` ``(0, turn)`` (``turn``:
        ``w = -k0 e0``, or the law's ``w`` with ``hold_excitation``), ``STOPPED`` or unknown errors 0."""
        held = self.held
        if not self.o.hold_excitation:  # in the hold only -k0 e0 turns the robot
            u[:, 1] = np.where(held, turn, u[:, 1])
        u[held, 0] = 0.0
        u[~good | self.stopped] = 0.0  # safe action (and the latched stop): stand still
        return u
