"""Camera and frames (Section II of Zhang, Fang, Liu, T-RO 2011).

Frame notation (one notation everywhere in this package):

* ``F``  -- the camera frame at the current pose, ``F*`` -- at the desired pose.
  Origin at the camera centre, **x = optical axis = robot forward, y left, z up**
  (right-handed; the paper leaves the direction of z open, see
  ``docs/conventions.md``).
* ``P`` (``..., 3``) -- a point in ``F``: ``[X, Y, Z]``; ``P_star`` -- the same point in ``F*``.
* ``pose = (x, y, h)`` -- position of the camera centre and heading of ``F`` expressed in
  ``F*`` (``h`` counter-clockwise from the x* axis).  A static point then satisfies
  ``P = R(h)^T (P* - [x, y, 0])``, i.e. the paper's Eq. (7) ``P = R(theta) P* + T`` holds with
  ``theta = -h`` and ``T = -R(h)^T [x, y, 0]``.
* normalized coordinates, Eq. (4): ``m = P / X = [1, y, z]``; arrays here hold only the
  informative part ``(y, z)`` in a trailing axis of length 2.
* pixels, Eqs. (3), (5): ``u`` to the right, ``v`` down: ``u = u0 - fu*y``, ``v = v0 - fv*z``,
  i.e. ``p = A m`` with ``A = [[1, 0, 0], [u0, -fu, 0], [v0, 0, -fv]]``.

Example::

    >>> import numpy as np
    >>> from vservo_gym.vision.camera import CameraIntrinsics, points_in_camera, normalize
    >>> cam = CameraIntrinsics(fu=700., fv=700., u0=340., v0=210., width=680, height=420)
    >>> P = points_in_camera(np.array([[2.0, 0.0, -0.4]]), np.array([0.0, 0.0, 0.0]))
    >>> m, X = normalize(P)
    >>> cam.to_pixels(m).round(1).tolist()
    [[340.0, 350.0]]
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from vservo_gym.core import geometry
from vservo_gym.core.geometry import normalize, points_in_camera  # their home; re-exported here
from vservo_gym.core import fields as F
from vservo_gym.vision import checks

__all__ = [
    "CameraIntrinsics",
    "rot_z",
    "points_in_camera",
    "normalize",
    "in_field_of_view",
]


@F.specified(prefix="camera ")
@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of Eq. (3): focal lengths and principal point in pixels.

    ``margin_px`` shrinks the usable image on each side: the paper's experiment
    (Sec. VI-B) counts a feature as lost when ``u > 750`` or ``u < 30`` on a 780 px wide
    image, i.e. ``margin_px = (30, 0)``.

    Allowed (``TypeError`` for a wrong type, ``ValueError`` outside; from the field specs);
    numbers are stored as Python floats and ints:

    {spec_table}
    """

    # below 1 px the features blow up to inf (observation_space.contains still passes)
    fu: float = F.real(dataclasses.MISSING, 1.0, 1e5, unit="pixels")
    fv: float = F.real(dataclasses.MISSING, 1.0, 1e5, unit="pixels")
    u0: float = F.custom(dataclasses.MISSING, "[0, width] pixels")
    v0: float = F.custom(dataclasses.MISSING, "[0, height] pixels")
    width: int = F.integer(dataclasses.MISSING, 1, 100_000, unit="pixels")
    height: int = F.integer(dataclasses.MISSING, 1, 100_000, unit="pixels")
    margin_px: tuple[float, float] = F.custom((0.0, 0.0), "two reals in [0, width/2) x [0, height/2) pixels")

    def __post_init__(self) -> None:
        F.validate(self)
        checks.put(self, "u0", checks.real(self.u0, "camera u0", 0.0, self.width, unit="pixels, from 0 to the width"))
        checks.put(self, "v0", checks.real(self.v0, "camera v0", 0.0, self.height, unit="pixels, from 0 to the height"))
        mu, mv = checks.real_pair(self.margin_px, "camera margin_px", 0.0, max(self.width, self.height), "pixels", ordered=False)
        if not (mu < self.width / 2 and mv < self.height / 2):
            raise ValueError(
                f"camera margin_px must lie in [0, width/2) x [0, height/2), got {self.margin_px!r}"
            )
        checks.put(self, "margin_px", (mu, mv))

    @property
    def A(self) -> np.ndarray:
        """Intrinsic matrix of Eq. (3) acting on ``m = [1, y, z]``."""
        return np.array([[1.0, 0.0, 0.0], [self.u0, -self.fu, 0.0], [self.v0, 0.0, -self.fv]])

    def to_pixels(self, m: np.ndarray) -> np.ndarray:
        """Normalized ``(..., 2)`` ``(y, z)`` to pixels ``(..., 2)`` ``(u, v)``, Eq. (3)."""
        m = np.asarray(m)
        out = np.empty(m.shape, dtype=np.result_type(m.dtype, np.float32))
        out[..., 0] = self.u0 - self.fu * m[..., 0]
        out[..., 1] = self.v0 - self.fv * m[..., 1]
        return out

    def to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Pixels ``(..., 2)`` to normalized ``(y, z)``, Eq. (5): ``m = A^-1 p``."""
        uv = np.asarray(uv)
        out = np.empty(uv.shape, dtype=np.result_type(uv.dtype, np.float32))
        out[..., 0] = (self.u0 - uv[..., 0]) / self.fu
        out[..., 1] = (self.v0 - uv[..., 1]) / self.fv
        return out

    def image_box(self, margin: bool = True) -> np.ndarray:
        """``(y_lo, y_hi, z_lo, z_hi)``: the normalized coordinates of the image less
        ``margin_px`` (the whole image with ``margin=False``), :func:`~vservo_gym.core.geometry.image_box`."""
        return geometry.image_box(self.fu, self.fv, self.u0, self.v0, self.width, self.height,
                                  self.margin_px if margin else (0.0, 0.0))

    def normalized_bounds(self, slack: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
        """Box ``(low, high)`` of the normalized ``(y, z)`` that the whole image covers,
        widened by ``slack`` (a fraction) so that pixel noise at the border stays inside."""
        y_lo, y_hi, z_lo, z_hi = self.image_box(margin=False).tolist()
        low = np.array([y_lo, z_lo]) - slack * np.array([y_hi - y_lo, z_hi - z_lo])
        high = np.array([y_hi, z_hi]) + slack * np.array([y_hi - y_lo, z_hi - z_lo])
        return low, high


def rot_z(angle: np.ndarray | float) -> np.ndarray:
    """Rotation about z, Eq. (6): ``R(angle)``, shape ``(..., 3, 3)``."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R


def in_field_of_view(
    uv: np.ndarray, X: np.ndarray, cam: CameraIntrinsics, min_depth: float = 1e-3
) -> np.ndarray:
    """Boolean visibility of pixels ``uv``: in front of the camera (``X > min_depth``) and
    inside the image shrunk by ``cam.margin_px`` on each side (bounds inclusive): the test of
    :func:`~vservo_gym.core.geometry.in_view` (the simulator's) on the normalized ``uv`` (Eq. (5))."""
    return geometry.in_view(np.asarray(X), cam.to_normalized(uv), cam.image_box(), min_depth)
