"""Error system and time-varying controller (Sections IV-V of Zhang, Fang, Liu, T-RO 2011).

Frames as in :mod:`vservo_gym.vision.camera` (x forward, y left, **z up**; pose ``(x, y, h)`` of the
camera in ``F*``).  One feature point ``i`` is controlled:

* Eq. (34), (40): ``rho = (y_i/z_i, 1/z_i)`` and ``rho* = (y_i*/z_i*, 1/z_i*)``;
* Eq. (42): ``e = rho - R(e0) rho*`` (2-D rotation);
* Eq. (43), **sign erratum**: ``e0 = -theta_hat = h``.  The estimator's ``theta`` of Eq. (7)
  satisfies ``R(theta) = R(h)^T`` (``docs/conventions.md``), so ``theta = -h``.  The
  open-loop system (44)-(46) ``e0' = w, e1' = -e2 w, e2' = -v/Z_i + e1 w`` holds exactly
  when ``e0 = h``: then ``e = -R(h) [y, x] / Z_i``, zero exactly at the desired pose.  With
  the printed ``e0 = theta`` the loop turns the wrong way;
* Eq. (49) ``w = -k0 e0 + lambda exp(-alpha t)``, Eq. (52) ``r = (e2, e1 exp(alpha t))``,
  Eq. (57) ``v = k1 r1 + k2 r2``; Remark 3: ``(v, w) = 0`` while ``||(e0, e1, e2)|| < eps``.

Gains (Theorem 1 with the trace condition, see :func:`check_gains`): the closed loop (59)
``[[-k1/Z, -k2/Z], [alpha lambda/(k0-alpha), alpha]]`` is Hurwitz iff ``k1/Z > alpha`` and
``(k2 lambda/(k0-alpha) - k1)/Z > 0``.  The printed gains (67) satisfy neither sign of Z.

Example (features below the camera, so Z < 0)::

    >>> g = gains_for_sign(-1)
    >>> (g.k1, g.k2, g.lam)
    (-0.0995, -0.105, 0.1)
    >>> round(check_gains(g, -1).abs_Z_max, 3)
    1.421
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Sequence

import numpy as np
from vservo_gym.core.jit import njit

from vservo_gym.core.geometry import wrap_atan2

__all__ = [
    "Gains",
    "GainValidity",
    "PAPER_GAINS",
    "closed_loop_matrix",
    "check_gains",
    "gains_for_sign",
    "rho_from_image",
    "rho_from_motion",
    "servo_errors",
    "servo_command",
    "TimeVaryingLaw",
    "polar_law",
    "polar_batch",
]

ArrayLike = np.ndarray | float


@dataclass(frozen=True)
class Gains:
    """Controller gains of Eqs. (49), (57).  Fields may be floats or arrays that broadcast
    against a batch axis (one gain set per environment, see :meth:`stack`)."""

    k0: ArrayLike
    k1: ArrayLike
    k2: ArrayLike
    lam: ArrayLike
    alpha: ArrayLike

    @staticmethod
    def stack(gains: Sequence["Gains"]) -> "Gains":
        """One :class:`Gains` with ``(B,)`` array fields from ``B`` scalar gain sets.

        >>> Gains.stack([PAPER_GAINS, PAPER_GAINS]).k1.shape
        (2,)
        """
        return Gains(**{f.name: np.array([getattr(g, f.name) for g in gains], dtype=float)
                        for f in fields(Gains)})


#: Gains printed in Eq. (67) (and (68)).  As printed they are *not* stabilizing for either
#: sign of Z_i (see :func:`check_gains`); :func:`gains_for_sign` keeps their magnitudes.
PAPER_GAINS = Gains(k0=0.13, k1=-0.0995, k2=-0.1050, lam=-0.10, alpha=0.07)


@dataclass(frozen=True)
class GainValidity:
    """Result of :func:`check_gains`: the gains are stabilizing for every height
    ``Z_i`` with ``sign(Z_i) = sign_Z`` and ``0 < |Z_i| < abs_Z_max`` (metres)."""

    sign_Z: int
    abs_Z_max: float


def closed_loop_matrix(gains: Gains, Z: ArrayLike) -> np.ndarray:
    """``A1 + B Gamma`` of Eq. (59), shape ``Z.shape + (2, 2)``.

    >>> closed_loop_matrix(PAPER_GAINS, -0.3).round(3).tolist()
    [[-0.332, -0.35], [-0.117, 0.07]]
    """
    g = gains
    Z = np.asarray(Z, dtype=float)
    M = np.empty(np.broadcast_shapes(Z.shape, np.shape(g.k1)) + (2, 2))
    M[..., 0, 0] = -np.asarray(g.k1) / Z
    M[..., 0, 1] = -np.asarray(g.k2) / Z
    M[..., 1, 0] = np.asarray(g.alpha) * np.asarray(g.lam) / (np.asarray(g.k0) - np.asarray(g.alpha))
    M[..., 1, 1] = g.alpha
    return M


def check_gains(gains: Gains, sign_Z: float, abs_Z: float | None = None) -> GainValidity:
    """Theorem 1 (60)-(61) corrected with the trace condition; raises ``ValueError``.

    (59) is Hurwitz iff ``trace < 0`` and ``det > 0``:

    * (60) ``k0 > alpha > 0`` (``e0`` of (50) decays, ``A2(t)`` of (56) vanishes);
    * ``lambda != 0`` (otherwise ``w`` vanishes on the singular manifold ``e0 = 0``);
    * det: ``(k2 lambda/(k0 - alpha) - k1)/Z > 0`` -- depends on ``sign(Z)`` only
      (for Z > 0 this is the second line of (61));
    * trace: ``k1/Z > alpha``.  For unknown ``|Z|`` this needs ``sign(k1) = sign(Z)`` and
      then holds for ``|Z| < |k1|/alpha``: the returned ``abs_Z_max``.  (61) states only
      ``k1 > 0`` for Z > 0, which is not sufficient.

    Args:
        gains: scalar gains.
        sign_Z: sign of the controlled point's height ``Z_i`` (= sign of its ``z_i``).
        abs_Z: optional known bound on ``|Z_i|`` (m); refused if ``>= abs_Z_max``.

    >>> check_gains(PAPER_GAINS, +1)
    Traceback (most recent call last):
    ...
    ValueError: trace condition k1/Z > alpha violated for Z > 0: needs sign(k1) = sign(Z), got k1 = -0.0995
    """
    s = float(np.sign(sign_Z))
    if s == 0:
        raise ValueError("sign_Z must be nonzero: a point at the camera's height (z_i = 0) "
                         "cannot be controlled (Eq. (34) divides by z_i)")
    k0, k1, k2, lam, alpha = (float(getattr(gains, n)) for n in ("k0", "k1", "k2", "lam", "alpha"))
    zs = "Z > 0" if s > 0 else "Z < 0"
    if not alpha > 0:
        raise ValueError(f"condition (60) alpha > 0 violated: alpha = {alpha}")
    if not k0 > alpha:
        raise ValueError(f"condition (60) k0 > alpha violated: k0 = {k0}, alpha = {alpha}")
    if lam == 0:
        raise ValueError("lambda must be nonzero (Eq. (49): it drives e0 off the singular manifold)")
    if not s * k1 > 0:
        raise ValueError(f"trace condition k1/Z > alpha violated for {zs}: needs sign(k1) = sign(Z), "
                         f"got k1 = {k1}")
    det_term = k2 * lam / (k0 - alpha) - k1
    if not s * det_term > 0:
        raise ValueError(f"determinant condition (k2*lambda/(k0-alpha) - k1)/Z > 0 violated for {zs}: "
                         f"k2*lambda/(k0-alpha) - k1 = {det_term:.4g}")
    abs_Z_max = abs(k1) / alpha
    if abs_Z is not None and not abs(abs_Z) < abs_Z_max:
        raise ValueError(f"trace condition k1/Z > alpha violated: |Z| = {abs(abs_Z)} m >= |k1|/alpha "
                         f"= {abs_Z_max:.4g} m")
    return GainValidity(sign_Z=int(s), abs_Z_max=abs_Z_max)


def gains_for_sign(sign_Z: float, magnitudes: Gains = PAPER_GAINS) -> Gains:
    """Consistent signs for ``sign(Z_i)``, keeping ``|k0|, |k1|, |k2|, |lambda|, |alpha|``.

    Derived from :func:`check_gains`: the trace condition fixes ``sign(k1) = sign(Z)``;
    the determinant condition then needs ``sign(k2 lambda) = sign(Z)`` (and
    ``|k2 lambda|/(k0-alpha) > |k1|``).  Only the product ``k2 lambda`` is constrained,
    so ``k2`` keeps its sign from ``magnitudes`` and ``lambda`` takes the remaining sign.
    With the magnitudes of (67): ``Z < 0 -> (k1, k2, lambda) = (-0.0995, -0.105, +0.1)``,
    ``Z > 0 -> (+0.0995, -0.105, -0.1)``.  The result is checked before it is returned.

    >>> gains_for_sign(+1).k1, gains_for_sign(+1).lam
    (0.0995, -0.1)
    """
    s = float(np.sign(sign_Z))
    if s == 0:
        raise ValueError("sign_Z must be nonzero")
    m = magnitudes
    k2 = float(m.k2) if float(m.k2) != 0 else 0.0
    sign_k2 = 1.0 if k2 >= 0 else -1.0
    g = Gains(k0=abs(float(m.k0)), k1=s * abs(float(m.k1)), k2=k2,
              lam=s * sign_k2 * abs(float(m.lam)), alpha=abs(float(m.alpha)))
    check_gains(g, s)
    return g


def rho_from_image(yz: np.ndarray) -> np.ndarray:
    """Eq. (34)/(40): ``rho = (y/z, 1/z)`` from normalized ``(..., 2)`` ``(y, z)``.

    >>> rho_from_image(np.array([0.1, -0.2])).tolist()
    [-0.5, -5.0]
    """
    yz = np.asarray(yz, dtype=float)
    out = np.empty(yz.shape)
    out[..., 0] = yz[..., 0] / yz[..., 1]
    out[..., 1] = 1.0 / yz[..., 1]
    return out


def rho_from_motion(theta: ArrayLike, t_scaled_i: np.ndarray, yz_star: np.ndarray) -> np.ndarray:
    """``rho`` of point ``i`` predicted from the estimated motion, Eqs. (11)-(14).

    Used when the point has left the image.  Dividing (13) and (14) by ``z_i*`` gives
    ``y_i/z_i = (sin th + y_i* cos th + t_y/X_i*)/z_i*`` and
    ``1/z_i = (cos th - y_i* sin th + t_x/X_i*)/z_i*`` -- no division by the (possibly
    vanishing) denominator of (11)-(12).

    Args:
        theta: estimated rotation of Eq. (7) (``= -h``), ``(...)``.
        t_scaled_i: ``(..., 2)`` ``(t_x, t_y)/X_i*`` for *this* point.
        yz_star: ``(..., 2)`` desired normalized coordinates of the point.

    >>> rho_from_motion(0.0, np.zeros(2), np.array([0.1, -0.2])).tolist()
    [-0.5, -5.0]
    """
    th = np.asarray(theta, dtype=float)
    t = np.asarray(t_scaled_i, dtype=float)
    ys, zs = np.asarray(yz_star, dtype=float)[..., 0], np.asarray(yz_star, dtype=float)[..., 1]
    c, s = np.cos(th), np.sin(th)
    return np.stack([(s + ys * c + t[..., 1]) / zs, (c - ys * s + t[..., 0]) / zs], axis=-1)


def servo_errors(e0: ArrayLike, rho: np.ndarray, rho_star: np.ndarray) -> np.ndarray:
    """Eqs. (42)-(43): ``(e0, e1, e2)`` with ``(e1, e2) = rho - R(e0) rho*``, ``(..., 3)``.

    ``e0`` must be ``-theta_hat`` (= heading ``h``), see the module docstring.

    >>> servo_errors(0.0, np.array([1.0, 2.0]), np.array([1.0, 2.0])).tolist()
    [0.0, 0.0, 0.0]
    """
    e0 = np.asarray(e0, dtype=float)
    rho = np.asarray(rho, dtype=float)
    rs = np.asarray(rho_star, dtype=float)
    c, s = np.cos(e0), np.sin(e0)
    e1 = rho[..., 0] - (c * rs[..., 0] - s * rs[..., 1])
    e2 = rho[..., 1] - (s * rs[..., 0] + c * rs[..., 1])
    return np.stack(np.broadcast_arrays(e0, e1, e2), axis=-1)


def servo_command(errors: np.ndarray, t: ArrayLike, gains: Gains, eps: float = 0.01,
                  t_amp: ArrayLike | None = None) -> np.ndarray:
    """Eqs. (49), (52), (57) with the stop threshold of Remark 3; returns ``(..., 2)`` ``(v, w)``.

    ``w = -k0 e0 + lambda exp(-alpha t)``, ``v = k1 e2 + k2 e1 exp(alpha t_amp)``; both are zero
    where ``||(e0, e1, e2)|| < eps`` (``r2`` amplifies noise as ``t`` grows; ``eps = 0``: never).
    The threshold is not latched: control resumes if the error grows again.  ``t_amp`` is the
    clock of the amplification ``exp(alpha t)`` of ``r2`` (52); ``None`` (the paper) = ``t``.
    A caller may freeze it (Remark 3: bound the noise gain) while ``w`` keeps the running
    clock.  Vectorized over leading axes (``gains`` fields may be ``(B,)`` arrays).

    >>> servo_command(np.zeros(3), 0.0, gains_for_sign(-1)).tolist()
    [0.0, 0.0]
    >>> servo_command(np.array([0.0, 0.0, 1.0]), 0.0, gains_for_sign(-1)).round(4).tolist()
    [-0.0995, 0.1]
    >>> servo_command(np.array([0.0, 0.1, 0.0]), 10.0, gains_for_sign(-1), t_amp=0.0).round(4).tolist()
    [-0.0105, 0.0497]
    """
    e = np.asarray(errors, dtype=float)
    t = np.asarray(t, dtype=float)
    ta = t if t_amp is None else np.asarray(t_amp, dtype=float)
    g = gains
    w = -np.asarray(g.k0) * e[..., 0] + np.asarray(g.lam) * np.exp(-np.asarray(g.alpha) * t)
    v = np.asarray(g.k1) * e[..., 2] + np.asarray(g.k2) * e[..., 1] * np.exp(np.asarray(g.alpha) * ta)
    active = np.linalg.norm(e, axis=-1) >= eps
    return np.stack(np.broadcast_arrays(np.where(active, v, 0.0), np.where(active, w, 0.0)), axis=-1)


class TimeVaryingLaw:
    """The paper's controller for a batch of envs: the error system (42)-(43) and the
    time-varying law (49), (52), (57), with one gain set per env fixed at its episode start.

    ``gains`` (checked against ``sign(Z_i)`` by :func:`check_gains` at each start) or, with
    ``gains=None``, :func:`gains_for_sign` of that sign with ``magnitudes`` (default (67)).

    >>> law = TimeVaryingLaw(); law.alloc(1); law.start(0, -1.0)
    >>> e = law.errors_from_motion(np.zeros(1), np.array([[0.0, 0.2]]), np.array([-0.2]))
    >>> e.tolist(), law.command(e, np.zeros(1), law.stacked()).round(4).tolist()
    ([[-0.0, -1.0, -0.0]], [[0.105, 0.1]])
    """

    def __init__(self, gains: Gains | None = None, magnitudes: Gains | None = None) -> None:
        self.gains, self.magnitudes = gains, magnitudes
        self._per_env: list[Gains] = []

    def alloc(self, B: int) -> None:
        """``B`` envs, each with the gains of ``sign(Z_i) < 0`` until its start."""
        self._per_env = [gains_for_sign(-1)] * B

    def start(self, k: int, sign_Z: float, abs_Z: float | None = None) -> None:
        """Env ``k``'s gains for its new episode, whose controlled point has ``sign(Z_i) = sign_Z``
        (and, where known, ``|Z_i| = abs_Z``: the gains are then checked against it too)."""
        if self.gains is not None:
            check_gains(self.gains, sign_Z, abs_Z)
            g = self.gains
        else:
            g = gains_for_sign(sign_Z) if self.magnitudes is None else gains_for_sign(sign_Z, self.magnitudes)
            if abs_Z is not None:
                check_gains(g, sign_Z, abs_Z)
        self._per_env[k] = g

    def stacked(self) -> Gains:
        """The per-env gains as one :class:`Gains` of ``(B,)`` arrays."""
        return Gains.stack(self._per_env)

    @staticmethod
    def errors_from_motion(theta: np.ndarray, t: np.ndarray, zs_i: np.ndarray) -> np.ndarray:
        """``(e0, e1, e2) = (-theta, t_y/z_i*, t_x/z_i*)`` from the motion ``t = T/X_i*``: Eqs. (42)-(43)
        with ``rho`` of Eqs. (11)-(14), for which ``rho - R(-theta) rho* = (t_y, t_x)/z_i*`` exactly."""
        return np.stack([-theta, t[:, 1] / zs_i, t[:, 0] / zs_i], axis=1)

    @staticmethod
    def errors_from_image(theta: np.ndarray, rho: np.ndarray, rho_star: np.ndarray) -> np.ndarray:
        """Eqs. (42)-(43) with ``e0 = -theta`` (the sign erratum): :func:`servo_errors`."""
        return servo_errors(-theta, rho, rho_star)

    @staticmethod
    def command(e: np.ndarray, clock: np.ndarray, G: Gains, eps: float = 0.0, t_amp: ArrayLike | None = None) -> np.ndarray:
        """``(v, w)`` of Eqs. (49), (52), (57) (:func:`servo_command`), unknown errors read as 0."""
        return servo_command(np.nan_to_num(e), clock, G, eps, t_amp=t_amp)

    @staticmethod
    def turn_only(e: np.ndarray, G: Gains) -> np.ndarray:
        """``w = -k0 e0``: Eq. (49) without its excitation ``lambda exp(-alpha t)``."""
        return -np.asarray(G.k0) * np.nan_to_num(e[:, 0])


# --------------------------------------------------------------------------- polar-coordinate law
@njit(cache=True)
def polar_law(x: float, y: float, h: float, backward: bool, gamma: float, k: float, h_gain: float,
              eps_pos: float, eps_h: float) -> tuple[float, float]:
    """The polar-coordinate law of Aicardi et al. (1995) at the camera pose ``(x, y, h)`` in ``F*``.

    With ``e = |(x, y)|``, ``phi = atan2(-y, -x)`` the direction of the goal and ``a = phi - h``
    its bearing: ``v = gamma cos(a) e``, ``w = k a + gamma cos(a) sin(a)/a (a + h_gain phi)``.
    Within ``eps_pos`` of the goal it only turns to ``h = 0`` (``w = -k h``, zero once
    ``|h| < eps_h``).  ``backward``: the law on the pose rotated by pi (``(v, w) -> (-v', w')`` of
    the law at ``(-x, -y, h)``).  Compiled; used by the planner's rollouts and :func:`polar_batch`.
    """
    if backward:
        x, y = -x, -y
    e = math.hypot(x, y)
    if e < eps_pos:  # at the goal: rotate in place, then stop
        hw = wrap_atan2(h)
        return 0.0, (0.0 if abs(hw) < eps_h else -k * hw)
    phi = math.atan2(-y, -x)
    a = wrap_atan2(phi - h)
    sinc = math.sin(a) / a if a != 0.0 else 1.0
    v = gamma * math.cos(a) * e
    w = k * a + gamma * math.cos(a) * sinc * (a + h_gain * phi)
    return (-v if backward else v), w


@njit(cache=True)
def polar_batch(pose: np.ndarray, gamma: float, k: float, h_gain: float, eps_pos: float, eps_h: float) -> np.ndarray:
    """:func:`polar_law` (forward) for every row of ``pose`` ``(B, 3)``; returns ``(B, 2)`` ``(v, w)``."""
    out = np.empty((pose.shape[0], 2))
    for b in range(pose.shape[0]):
        out[b, 0], out[b, 1] = polar_law(pose[b, 0], pose[b, 1], pose[b, 2], False, gamma, k, h_gain, eps_pos, eps_h)
    return out
