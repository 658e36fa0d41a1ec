"""The paper's motion estimate as agent inputs: :class:`MotionTracker` (where
:class:`~vservo_gym.rl.obs.ObsSpec` places its 4 entries: ``motion=True``)."""
from __future__ import annotations

import numpy as np

from vservo_gym.core.geometry import planar_direction, wrap_angle_atan2

__all__ = ["MotionTracker"]

class MotionTracker:
    """The paper's motion estimate as 4 observation entries per env, from the images only.

    Each frame: :func:`~vservo_gym.vision.estimation.estimate_motion_batch` on the visible
    features and the desired image (``prev_theta`` = the last good estimate of that env),
    then ``(h, c_x / |c|, c_y / |c|, fresh)`` with ``h = -theta`` and ``c`` the camera's
    position in ``F*`` up to scale (:func:`~vservo_gym.vision.estimation.pose_from_motion`).
    Where the status is not ``ok``/``two_point`` (too few features) the last good entries are
    held and ``fresh = 0``; at an episode start they are 0.  Nothing privileged is used.
    """

    def __init__(self, num_envs: int) -> None:
        self.prev = np.full(num_envs, np.nan)
        self.value = np.zeros((num_envs, 4))

    def reset(self, mask: np.ndarray | None = None) -> None:
        m = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self.prev[m] = np.nan
        self.value[m] = 0.0

    def _estimate(self, obs: dict[str, np.ndarray], prev: np.ndarray, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from vservo_gym.vision.estimation import estimate_motion_batch, pose_from_motion

        f = np.asarray(obs["features"], np.float64)
        B = f.shape[0]
        vis = np.asarray(obs["visible"], bool).reshape(B, -1)
        d = np.asarray(obs["desired"], np.float64).reshape(f.shape)
        est = estimate_motion_batch(f, d, vis, prev)
        good = (est.status <= 1) & np.isfinite(est.theta) & np.isfinite(est.t_scaled).all(axis=1)
        h, c = pose_from_motion(est.theta, est.t_scaled)
        direction = planar_direction(c)[0]
        new = np.column_stack([wrap_angle_atan2(h), direction, np.ones(B)])
        out = np.where(good[:, None], new, value * np.array([1.0, 1.0, 1.0, 0.0]))
        return np.where(good, est.theta, prev), np.nan_to_num(out)

    def update(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Estimate on a batched raw observation; returns (and keeps) the ``(B, 4)`` entries."""
        self.prev, self.value = self._estimate(obs, self.prev, self.value)
        return self.value

    def peek(self, obs: dict[str, np.ndarray], idx: np.ndarray) -> np.ndarray:
        """The entries of envs ``idx`` for ``obs`` (their rows) without keeping them (terminal obs)."""
        return self._estimate(obs, self.prev[idx], self.value[idx])[1]
