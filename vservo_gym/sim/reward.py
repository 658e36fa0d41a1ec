"""The rewards, each in one place.

* :func:`potential` and :func:`step_reward`: the reward of ``vservo/Parking-v1``, called by
  the compiled simulator kernel for every env step and by training-time shaping
  (``baselines``), so that the two cannot disagree::

      phi = position_error + heading_weight * |heading_error|
      dense:  r = (phi_prev - phi) - dt * (effort_weight * effort
                                           + visibility_weight * (1 - n_fov / N))
      sparse: r = is_success - 1
      both:   r += success_bonus * is_success - failure_penalty * failed

  with ``effort = (v / v_max)^2 + (w / w_max)^2`` of the applied command.
* :func:`goal_reward`: the image-space reward of ``vservo/ParkingGoal-v1``, batched, used
  by its ``step`` and its ``compute_reward`` (HER relabelling) alike.

Example::

    >>> from vservo_gym.sim.reward import potential, step_reward
    >>> phi0, phi1 = potential(1.0, 0.2, 0.5), potential(0.9, 0.2, 0.5)
    >>> round(step_reward(phi0, phi1, 0.0, 1.0, False, False, 0.1, True, 0.05, 0.5, 10.0, 10.0), 6)
    0.1
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["potential", "step_reward", "goal_reward"]


@njit(cache=True, inline="always")
def potential(position_error, heading_error, heading_weight):
    """``phi = d + heading_weight * |a|`` (m): the dense reward is its decrease."""
    return position_error + heading_weight * abs(heading_error)


@njit(cache=True, inline="always")
def step_reward(phi_prev, phi, effort, fov_fraction, success, failed, dt, dense,
                effort_weight, visibility_weight, success_bonus, failure_penalty):
    """The reward of one env step (module docstring); ``fov_fraction = n_fov / N``."""
    s = 1.0 if success else 0.0
    if dense:
        r = (phi_prev - phi) - dt * (effort_weight * effort + visibility_weight * (1.0 - fov_fraction))
    else:
        r = s - 1.0
    return r + success_bonus * s - (failure_penalty if failed else 0.0)


def goal_reward(achieved: np.ndarray, desired: np.ndarray, penalty: np.ndarray, n_features: int,
                dense: bool, image_tol: float, image_scale: float) -> np.ndarray:
    """Image-space reward of ``ParkingGoal-v1`` for ``(B, 3N)`` flat goals
    ``[y_1, z_1, ..., y_N, z_N, visible_1..N]`` (see :class:`~vservo_gym.envs.parking.ParkingGoalEnv`)::

        e = sqrt(mean over features visible in both of |f_achieved - f_desired|^2)
        missing = fraction of the goal's features that are not visible now
        dense:  r = -(e / image_scale + missing) - penalty
        sparse: r = -(e > image_tol or missing > 0) - penalty
    """
    N = n_features
    a, d = np.atleast_2d(np.asarray(achieved, np.float64)), np.atleast_2d(np.asarray(desired, np.float64))
    va, vd = a[:, 2 * N :] > 0.5, d[:, 2 * N :] > 0.5
    both = va & vd
    sq = ((a[:, : 2 * N] - d[:, : 2 * N]).reshape(-1, N, 2) ** 2).sum(-1)
    n_both = both.sum(1)
    err = np.sqrt(np.where(n_both > 0, (sq * both).sum(1) / np.maximum(n_both, 1), 0.0))
    missing = (vd & ~va).sum(1) / N
    if dense:
        return -(err / image_scale + missing) - penalty
    return -((err > image_tol) | (missing > 0)).astype(np.float64) - penalty
