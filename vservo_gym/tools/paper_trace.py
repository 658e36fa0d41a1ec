"""One closed-loop run of ``vservo-gym reproduce`` as the paper's figures read it: :class:`Trace`,
below both :mod:`vservo_gym.tools.reproduce` (which records it) and
:mod:`vservo_gym.tools.reproduce_figures` (which draws it)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from vservo_gym.core.geometry import wrap_angle_atan2

__all__ = ["Trace", "SETTLE_POS_M", "SETTLE_HEAD_DEG"]

SETTLE_POS_M, SETTLE_HEAD_DEG = 0.05, 2.0  #: convergence time: errors stay below these


@dataclass
class Trace:
    """One closed-loop run, sampled at every frame ``k = 0..T`` (``T`` steps).

    ``pose`` (T+1, 3) true camera pose in ``F*``; ``uv`` (T+1, N, 2) measured pixels (NaN
    where not measured); ``uv_true`` noise-free projections (also outside the image);
    ``in_fov`` (T+1, N); ``desired_uv`` (N, 2) the desired image; ``command`` (T, 2) the
    applied (v, w); ``errors`` (T, 3) the policy's ``(e0, e1, e2)`` (NaN if it exposes none).
    """

    scene: str
    policy: str
    seed: int
    noise_px: float
    dt: float
    camera: Any
    points: np.ndarray
    time: np.ndarray
    pose: np.ndarray
    uv: np.ndarray
    uv_true: np.ndarray
    in_fov: np.ndarray
    desired_uv: np.ndarray
    command: np.ndarray
    errors: np.ndarray
    failure: str = "none"

    @property
    def position_error(self) -> np.ndarray:
        return np.hypot(self.pose[:, 0], self.pose[:, 1])

    @property
    def heading_error_deg(self) -> np.ndarray:
        return np.rad2deg(wrap_angle_atan2(self.pose[:, 2]))

    def convergence_time(self, pos_tol: float = SETTLE_POS_M, head_tol_deg: float = SETTLE_HEAD_DEG) -> float:
        """First time after which the position and heading errors stay within the
        tolerances until the end (NaN if they are not within them at the end)."""
        ok = (self.position_error <= pos_tol) & (np.abs(self.heading_error_deg) <= head_tol_deg)
        if not ok[-1]:
            return float("nan")
        bad = np.flatnonzero(~ok)
        return float(self.time[bad[-1] + 1]) if bad.size else 0.0

    def features_left(self) -> list[int]:
        """Indices of the features that left the field of view at some frame."""
        return [int(j) for j in np.flatnonzero((~self.in_fov).any(axis=0))]

    def numbers(self) -> dict[str, Any]:
        out = (~self.in_fov).sum(axis=0) * self.dt
        return {
            "scene": self.scene, "policy": self.policy, "seed": self.seed, "noise_px": self.noise_px,
            "duration_s": float(self.time[-1]),
            "final_position_error_m": float(self.position_error[-1]),
            "final_heading_error_deg": float(self.heading_error_deg[-1]),
            "convergence_time_s": self.convergence_time(),
            "features_left_image": self.features_left(),
            "time_outside_image_s": [float(x) for x in out],
            "min_features_in_image": int(self.in_fov.sum(axis=1).min()),
            "failure": self.failure,
        }
