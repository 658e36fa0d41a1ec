"""Cramer-Rao lower bound of the heading for planar two-view estimation.

Model: both images are measured with i.i.d. Gaussian pixel noise ``sigma_px``; pixels by
Eq. (3) (``u = u0 - fu Y/X``, ``v = v0 - fv Z/X``).  Unknowns: the pose ``(h, x, y)`` of the
current camera in ``F*`` (:mod:`vservo_gym.vision.camera`) and the 3-D points ``P*_j`` in ``F*``
(nuisance parameters).  The pose is ``(x, y, h)`` as everywhere in the package
(:func:`vservo_gym.vision.camera.points_in_camera`); the parameter vector is ``[x, y, h, P*]``.
(Until this was fixed the pose was read as ``(h, x, y)``: every bound was computed for the
wrong pose, e.g. a pan of 5 deg was taken as a lateral translation of 8.7 cm, which made the
bound "jump" from 0.7 deg to 0.16 deg at zero pan.)

The global scale is not observable (scaling ``x, y`` and all ``P*`` leaves every image
unchanged), so the Fisher information is singular along that gauge direction.  The gauge is
fixed explicitly by holding ``X_1*`` fixed (a valid gauge: the null direction has a non-zero
``X_1*`` component); the heading is gauge invariant, so the bound does not depend on this
choice (the test checks it against the pseudo-inverse).

Zero translation is a singular point of the model: at ``t = 0`` every depth along its ray is
unobservable (N null directions instead of one), and the pseudo-inverse of that Fisher
information gives a bound (0.16 deg for the Fig. 5 scene at 0.3 px) that is *not* the limit
of the bound as ``t -> 0`` (0.71 deg there, for every direction of approach but the purely
forward one, 0.20 deg): near ``t = 0`` a small translation with free depth ratios mimics a
rotation.  For an estimator that does not know ``t = 0`` the limit is the relevant bound, so
below ``|t| < _T_MIN * min X*`` the bound is evaluated at ``|t| = _T_MIN * min X*`` (along
``t`` if non-zero, else the largest over the lateral and forward directions): continuous in
``t`` and in the pan angle.  ``known_translation=True`` gives the bound with ``(x, y)``
known (e.g. the rotation-only model at ``t = 0``: 0.015 deg for the Fig. 5 scene).

Example::

    >>> import numpy as np
    >>> P = np.array([[2., .3, -.4], [2.5, -.2, .3], [3., .1, -.2], [2.2, -.4, -.5]])
    >>> b = heading_crlb(P, np.array([-1.0, 0.2, 0.3]), 0.3, 700., 700.)
    >>> 0 < b < 0.02
    True
"""
from __future__ import annotations

import numpy as np

__all__ = ["pixel_jacobian", "heading_crlb", "heading_crlb_batch"]


def _pixels(params: np.ndarray, fu: float, fv: float) -> np.ndarray:
    """Noise-free pixels (minus the principal point) of both images, flattened:
    ``params = [x, y, h, P*_1, ..., P*_N]``, shape ``(..., 3 + 3N)``."""
    x, y, h = params[..., 0:1], params[..., 1:2], params[..., 2:3]
    P = params[..., 3:].reshape(params.shape[:-1] + (-1, 3))
    Xs, Ys, Zs = P[..., 0], P[..., 1], P[..., 2]
    c, s = np.cos(h), np.sin(h)
    dx, dy = Xs - x, Ys - y
    X, Y = c * dx + s * dy, -s * dx + c * dy  # P = R(h)^T (P* - [x, y, 0])
    return np.concatenate([-fu * Ys / Xs, -fv * Zs / Xs, -fu * Y / X, -fv * Zs / X], -1)


def pixel_jacobian(P_star: np.ndarray, pose: np.ndarray, fu: float, fv: float,
                   eps: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian ``(..., 4N, 3 + 3N)`` of both images' pixels w.r.t.
    ``[x, y, h, P*]`` (``pose = (x, y, h)``; relative error ~1e-9, ample for a bound)."""
    P_star = np.asarray(P_star, float)
    pose = np.asarray(pose, float)
    params = np.concatenate([pose, P_star.reshape(P_star.shape[:-2] + (-1,))], -1)
    n = params.shape[-1]
    E = np.eye(n) * eps
    plus = _pixels(params[..., None, :] + E, fu, fv)
    minus = _pixels(params[..., None, :] - E, fu, fv)
    return np.swapaxes((plus - minus) / (2 * eps), -1, -2)


#: below |t| < _T_MIN * min X* the bound is the limit t -> 0 (see the module docstring)
_T_MIN = 1e-4
_H = 2  # index of the heading in [x, y, h, P*]


def _bound(P_star, pose, sigma_px, fu, fv, known_translation):
    J = pixel_jacobian(P_star, pose, fu, fv)
    keep = np.ones(J.shape[-1], bool)
    keep[3] = False  # gauge: X_1* fixed
    if known_translation:
        keep[0:2] = False
    J = J[..., keep]
    F = np.swapaxes(J, -1, -2) @ J / float(sigma_px) ** 2
    h = _H - (2 if known_translation else 0)
    e = np.zeros(F.shape[:-1])
    e[..., h] = 1.0
    with np.errstate(all="ignore"):
        try:
            var = np.linalg.solve(F, e[..., None])[..., h, 0]
        except np.linalg.LinAlgError:
            var = np.array([np.linalg.pinv(f)[h, h] for f in F.reshape((-1,) + F.shape[-2:])])
            var = var.reshape(F.shape[:-2])
    return np.sqrt(np.where(np.isfinite(var) & (var > 0), var, np.inf))


def heading_crlb_batch(P_star: np.ndarray, pose: np.ndarray, sigma_px: float, fu: float,
                       fv: float, known_translation: bool = False) -> np.ndarray:
    """:func:`heading_crlb` over a leading axis: ``P_star (B, N, 3)``, ``pose (B, 3)``."""
    P_star = np.asarray(P_star, float)
    pose = np.array(pose, float)
    if known_translation:
        return _bound(P_star, pose, sigma_px, fu, fv, True)
    tau = _T_MIN * np.min(np.abs(P_star[..., 0]), axis=-1)
    tn = np.hypot(pose[..., 0], pose[..., 1])
    small = tn < tau
    if not small.any():
        return _bound(P_star, pose, sigma_px, fu, fv, False)
    out = _bound(P_star, pose, sigma_px, fu, fv, False)
    idx = np.flatnonzero(small)
    dirs = []
    for k in idx:  # along t where it has a direction, else lateral and forward
        dirs.append([pose[k, :2] / tn[k]] if tn[k] > 0 else [np.array([0.0, 1.0]), np.array([1.0, 0.0])])
    for k, ds in zip(idx, dirs):
        b = 0.0
        for d in ds:
            p = pose[k].copy()
            p[:2] = tau[k] * d
            b = max(b, float(_bound(P_star[k][None], p[None], sigma_px, fu, fv, False)[0]))
        out[k] = b
    return out


def heading_crlb(P_star: np.ndarray, pose: np.ndarray, sigma_px: float, fu: float,
                 fv: float, known_translation: bool = False) -> float:
    """Lower bound (rad) on the standard deviation of any unbiased heading estimate.

    ``sqrt([F^-1]_hh)`` with ``F = J^T J / sigma^2`` the Fisher information of the pixels
    of both images, unknowns ``x, y, h`` and the points ``P*`` (``X_1*`` fixed as gauge);
    ``pose = (x, y, h)``.  Near ``t = 0`` the limit ``t -> 0`` (module docstring);
    ``known_translation``: ``(x, y)`` known.  ``inf`` when the heading is not identifiable
    (e.g. a vertical wall, Property 2).
    """
    if not sigma_px > 0:
        raise ValueError(f"sigma_px must be > 0, got {sigma_px!r}")
    return float(heading_crlb_batch(np.asarray(P_star, float)[None], np.asarray(pose, float)[None],
                                    sigma_px, fu, fv, known_translation)[0])
