"""The rewards, each in one place.

* :func:`potential` and :func:`reward_terms` (:func:`step_reward`: the reward alone): the
  reward of ``vservo/Parking-v1``, called by the compiled simulator kernel for every env
  step; training-time shaping is to call them too, so that the two cannot disagree::

      phi = position_error + heading_weight * |heading_error|
      dense:  r = (phi_prev - phi) - dt * (effort_weight * effort
                                           + visibility_weight * (1 - n_fov / N))
      sparse: r = is_success - 1
      both:   r += success_bonus * is_success - failure_penalty * failed

  with ``effort = (v / v_max)^2 + (w / w_max)^2`` of the applied command.  The envs publish
  the signed terms as ``info["reward_terms"]``: ``progress`` (``phi_prev - phi``; sparse:
  ``is_success - 1``), ``effort`` and ``visibility`` (the two ``-dt * ...`` costs; sparse: 0),
  ``bonus`` and ``penalty`` (``-failure_penalty * failed``); they sum to ``r`` up to rounding.
* :func:`goal_penalty`, :func:`goal_reward` and :func:`goal_reward_terms`: the image-space
  reward of ``vservo/ParkingGoal-v1``, batched, used by its ``step`` and its
  ``compute_reward`` (HER relabelling) alike.
* :func:`parking_potential`: the training-only shaping potential that ``reward_shaping`` of
  the training configs swaps in for :func:`potential` (``baselines/common.py``); no env id
  uses it.

Example::

    >>> from vservo_gym.sim.reward import potential, step_reward
    >>> phi0, phi1 = potential(1.0, 0.2, 0.5), potential(0.9, 0.2, 0.5)
    >>> round(step_reward(phi0, phi1, 0.0, 1.0, False, False, 0.1, True, 0.05, 0.5, 10.0, 10.0), 6)
    0.1
"""
from __future__ import annotations

import numpy as np
from vservo_gym.core.jit import njit

from vservo_gym.core.geometry import wrap_angle_atan2

__all__ = ["potential", "reward_terms", "step_reward", "goal_penalty", "goal_reward", "goal_reward_terms", "image_error", "pose_potential",
           "parking_potential"]


@njit(cache=True, inline="always")
def potential(position_error, heading_error, heading_weight):
    """``phi = d + heading_weight * |a|`` (m): the dense reward is its decrease."""
    return position_error + heading_weight * abs(heading_error)


@njit(cache=True, inline="always")
def reward_terms(phi_prev, phi, effort, fov_fraction, success, failed, dt, dense,
                 effort_weight, visibility_weight, success_bonus, failure_penalty):
    """The reward of one env step and its terms (module docstring): ``(reward, progress,
    effort, visibility, bonus, penalty)``; ``fov_fraction = n_fov / N``."""
    s = 1.0 if success else 0.0
    if dense:
        progress = phi_prev - phi
        effort_cost, visibility_cost = effort_weight * effort, visibility_weight * (1.0 - fov_fraction)
        r = progress - dt * (effort_cost + visibility_cost)
        effort_term, visibility_term = 0.0 - dt * effort_cost, 0.0 - dt * visibility_cost  # +0.0, not -0.0
    else:
        progress = r = s - 1.0
        effort_term = visibility_term = 0.0
    penalty = failure_penalty if failed else 0.0
    return r + success_bonus * s - penalty, progress, effort_term, visibility_term, success_bonus * s, 0.0 - penalty


@njit(cache=True, inline="always")
def step_reward(phi_prev, phi, effort, fov_fraction, success, failed, dt, dense,
                effort_weight, visibility_weight, success_bonus, failure_penalty):
    """The reward of one env step (:func:`reward_terms`' first value)."""
    return reward_terms(phi_prev, phi, effort, fov_fraction, success, failed, dt, dense,
                        effort_weight, visibility_weight, success_bonus, failure_penalty)[0]


def goal_penalty(failed: np.ndarray | bool, effort: np.ndarray | float, dt: float, effort_weight: float,
                 failure_penalty: float) -> np.ndarray | float:
    """The penalty ``ParkingGoal-v1`` subtracts from its image-space reward (``info["penalty"]``):
    ``failure_penalty * failed + dt * effort_weight * effort``, the failure penalty and the
    effort cost of :func:`reward_terms`."""
    return failure_penalty * failed + dt * effort_weight * effort


def goal_reward(achieved: np.ndarray, desired: np.ndarray, penalty: np.ndarray, n_features: int,
                dense: bool, image_tol: float, image_scale: float,
                error: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Image-space reward of ``ParkingGoal-v1`` for ``(B, 3N)`` flat goals
    ``[y_1, z_1, ..., y_N, z_N, visible_1..N]`` (see :class:`~vservo_gym.envs.parking.ParkingGoalEnv`)::

        e = sqrt(mean over features visible in both of |f_achieved - f_desired|^2)
        missing = fraction of the goal's features that are not visible now
        dense:  r = -(e / image_scale + missing) - penalty
        sparse: r = -(e > image_tol or missing > 0) - penalty

    ``error``: :func:`image_error` of the goals, if already computed.
    """
    err, missing = image_error(achieved, desired, n_features) if error is None else error
    if dense:
        return -(err / image_scale + missing) - penalty
    return -((err > image_tol) | (missing > 0)).astype(np.float64) - penalty


def goal_reward_terms(achieved: np.ndarray, desired: np.ndarray, failed: np.ndarray, effort: np.ndarray,
                      n_features: int, dense: bool, image_tol: float, image_scale: float, dt: float,
                      effort_weight: float, failure_penalty: float,
                      error: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """The terms of :func:`goal_reward` with ``penalty =`` :func:`goal_penalty`, by the names
    of :func:`reward_terms`: ``progress`` (dense ``-e / image_scale``; sparse ``-(e > image_tol
    or missing > 0)``), ``visibility`` (dense ``-missing``, sparse 0), ``effort``, ``bonus``
    (0) and ``penalty``; they sum to the reward up to rounding.  ``error``: as for :func:`goal_reward`."""
    err, missing = image_error(achieved, desired, n_features) if error is None else error
    zero = np.zeros_like(err)
    if dense:
        progress, visibility = 0.0 - err / image_scale, 0.0 - missing
    else:
        progress, visibility = 0.0 - ((err > image_tol) | (missing > 0)).astype(np.float64), zero
    return {"progress": progress, "effort": 0.0 - dt * effort_weight * np.asarray(effort, np.float64) + zero,
            "visibility": visibility, "bonus": zero.copy(),
            "penalty": 0.0 - failure_penalty * np.asarray(failed, np.float64) + zero}


def image_error(achieved: np.ndarray, desired: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """The RMS image error over the features visible in both and the fraction of the goal's
    features missing now, per row of ``(B, 3N)`` flat goals."""
    a, d = np.atleast_2d(np.asarray(achieved, np.float64)), np.atleast_2d(np.asarray(desired, np.float64))
    va, vd = a[:, 2 * N :] > 0.5, d[:, 2 * N :] > 0.5
    both = va & vd
    sq = ((a[:, : 2 * N] - d[:, : 2 * N]).reshape(-1, N, 2) ** 2).sum(-1)
    n_both = both.sum(1)
    err = np.sqrt(np.where(n_both > 0, (sq * both).sum(1) / np.maximum(n_both, 1), 0.0))
    return err, (vd & ~va).sum(1) / N


# ---- training-time shaping (not part of any env id's reward)
def pose_potential(pose: np.ndarray, heading_weight: float) -> np.ndarray:
    """:func:`potential` of true poses ``(B, >=3)`` in the goal frame (numpy): what the shaping
    removes from the env's reward.  The heading is wrapped by atan2 (the shaping's published
    training runs used it; it can differ from the kernel's modulo wrap in the last bit)."""
    pose = np.asarray(pose, dtype=np.float64)
    return potential.py_func(np.hypot(pose[:, 0], pose[:, 1]), wrap_angle_atan2(pose[:, 2]), heading_weight)


def _tri(a: np.ndarray) -> np.ndarray:
    """|a| folded to [0, pi/2] (angle of a line, forward or backward): continuous."""
    return np.abs(np.mod(a + np.pi / 2, np.pi) - np.pi / 2)


def parking_potential(pose: np.ndarray, k: float = 0.5, r0: float = 0.1) -> np.ndarray:
    """Training-only potential for nonholonomic parking from the TRUE pose ``(B, 3)`` in the
    goal frame (a Lyapunov-style function of the polar coordinates of Aicardi et al.):
    ``rho + k * (w * (tri(alpha) + tri(theta_p)) + (1 - w) * |h|)`` with ``rho`` the distance,
    ``theta_p = atan2(-y, -x)`` the direction to the goal, ``alpha = theta_p - h`` the bearing,
    ``tri`` the angle of a line (forward and backward approaches alike) and ``w = rho /
    (rho + r0)`` (far: approach direction and bearing; near the goal: heading).  Unlike the
    env's ``rho + 0.5 |h|`` it rewards turning towards the goal line to remove a lateral offset."""
    pose = np.asarray(pose, dtype=np.float64)
    x, y, h = pose[:, 0], pose[:, 1], wrap_angle_atan2(pose[:, 2])
    rho = np.hypot(x, y)
    tp = np.arctan2(-y, -x)
    w = rho / (rho + r0)
    return rho + k * (w * (_tri(tp - h) + _tri(tp)) + (1.0 - w) * np.abs(h))
