"""The planner's filtered state estimate as agent inputs: :class:`StateTracker` (where
:class:`~vservo_gym.rl.obs.ObsSpec` places its entries: ``state=True``).

Why: the per-frame motion estimate (:class:`~vservo_gym.rl.motion.MotionTracker`) has no scale
and, near the goal, its direction is noise.  :class:`~vservo_gym.policies.VisibilityPlanner`
parks from a *filtered* metric pose: the paper's estimate through the analytic policy's
:class:`~vservo_gym.policies.motion_filter.MotionFilter`, at the scale that the commanded motion
gives (its step 1).  This tracker runs exactly that estimation, and nothing of the planning, on
the frames and on the commands the robot applied, so an agent (an RL policy or a DAgger student
of the planner) acts on the state the planner acts on.  Nothing privileged is used.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from vservo_gym.core.geometry import planar_direction

__all__ = ["StateTracker", "STATE_DIM"]

#: entries per env: x, y (m, clipped to +-5), sin h, cos h, log(|p| + 1 cm), 30 x the terminal band (m),
#: and the direction p / |p| of the position (the polar law's bearing: near the goal x and y are
#: small numbers, but the manoeuvre depends on their direction)
STATE_DIM = 8
#: the entries of an env before its first frame: the goal pose, facing it, no band
_UNKNOWN = np.array([0.0, 0.0, 0.0, 1.0, np.log(0.01), 0.0, 0.0, 0.0])


class StateTracker:
    """:data:`STATE_DIM` entries per env from :meth:`VisibilityPlanner.estimate
    <vservo_gym.policies.VisibilityPlanner.estimate>` (camera pose ``(x, y, h)`` in the goal
    frame, its distance on a log scale, and the planner's terminal band: the estimate's own noise
    level) and the position's direction; where the pose is not known yet the pose entries are
    those of the goal pose (``x = y = 0``, ``cos h = 1``, ``log(1 cm)``, no direction; the band is
    the planner's).  Every frame is estimated before the entries are read, so the values a reset
    writes (:data:`_UNKNOWN`) are only what :meth:`peek` would give before any frame.

    :param dt, limits: the control period and :class:`~vservo_gym.sim.kinematics.RobotLimits` of the env.
    """

    def __init__(self, num_envs: int, dt: float, limits: Any) -> None:
        from vservo_gym.policies.planner import VisibilityPlanner
        from vservo_gym.sim.scenes import PAPER_CAMERA

        self.num_envs = int(num_envs)
        # the camera only bounds the planner's predicted visibility, which the estimate does not use
        self.planner = VisibilityPlanner(dt=dt, camera=PAPER_CAMERA, limits=limits, v_max=limits.v_max, w_max=limits.w_max)
        self.value = np.tile(_UNKNOWN, (self.num_envs, 1))
        self._start = np.ones(self.num_envs, dtype=bool)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start episodes in the envs of ``mask`` (all if None): the estimate is forgotten at their next frame."""
        m = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self._start[m] = True
        self.value[m] = _UNKNOWN

    def update(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Estimate on a batched raw observation; returns (and keeps) the ``(B, STATE_DIM)`` entries."""
        pose, _, ok, band, _ = self.planner.estimate(obs, episode_start=self._start)
        self.planner.filter.last_estimate = None  # the analytic policy's diagnostic, not state: a run resumes without it
        self._start[:] = False
        p = np.where(ok[:, None], np.nan_to_num(pose), 0.0)
        u, r = planar_direction(p[:, :2])
        self.value = np.column_stack([np.clip(p[:, 0], -5.0, 5.0), np.clip(p[:, 1], -5.0, 5.0), np.sin(p[:, 2]),
                                      np.cos(p[:, 2]), np.log(r + 0.01), 30.0 * band, u])
        return self.value

    def peek(self, idx: np.ndarray) -> np.ndarray:
        """The entries of envs ``idx`` at their last frame (a terminal observation: the filter is not
        stepped on a frame whose action the env ignores)."""
        return self.value[np.asarray(idx, dtype=np.intp)]

    def executed(self, command: np.ndarray) -> None:
        """The commands ``(B, 2)`` the robots applied (env units): the filter's odometry."""
        self.planner.executed(command)
