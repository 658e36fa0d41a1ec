"""Cramer-Rao lower bound of the heading for planar two-view estimation.

Model: both images are measured with i.i.d. Gaussian pixel noise ``sigma_px``; pixels by
Eq. (3) (``u = u0 - fu Y/X``, ``v = v0 - fv Z/X``).  Unknowns: the pose ``(h, x, y)`` of the
current camera in ``F*`` (:mod:`vservo_gym.camera`) and the 3-D points ``P*_j`` in ``F*``
(nuisance parameters).  The global scale is not observable (scaling ``x, y`` and all
``P*`` leaves every image unchanged), so the Fisher information is singular along that
gauge direction.  The gauge is fixed explicitly by holding ``X_1*`` fixed (a valid gauge:
the null direction has a non-zero ``X_1*`` component); the heading is gauge invariant, so
the bound does not depend on this choice (the test checks it against the pseudo-inverse).

Example::

    >>> import numpy as np
    >>> P = np.array([[2., .3, -.4], [2.5, -.2, .3], [3., .1, -.2], [2.2, -.4, -.5]])
    >>> b = heading_crlb(P, np.array([-1.0, 0.2, 0.3]), 0.3, 700., 700.)
    >>> 0 < b < 0.05
    True
"""
from __future__ import annotations

import numpy as np

__all__ = ["pixel_jacobian", "heading_crlb", "heading_crlb_batch"]


def _pixels(params: np.ndarray, fu: float, fv: float) -> np.ndarray:
    """Noise-free pixels (minus the principal point) of both images, flattened:
    ``params = [h, x, y, P*_1, ..., P*_N]``, shape ``(..., 3 + 3N)``."""
    h, x, y = params[..., 0:1], params[..., 1:2], params[..., 2:3]
    P = params[..., 3:].reshape(params.shape[:-1] + (-1, 3))
    Xs, Ys, Zs = P[..., 0], P[..., 1], P[..., 2]
    c, s = np.cos(h), np.sin(h)
    dx, dy = Xs - x, Ys - y
    X, Y = c * dx + s * dy, -s * dx + c * dy  # P = R(h)^T (P* - [x, y, 0])
    return np.concatenate([-fu * Ys / Xs, -fv * Zs / Xs, -fu * Y / X, -fv * Zs / X], -1)


def pixel_jacobian(P_star: np.ndarray, pose: np.ndarray, fu: float, fv: float,
                   eps: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian ``(..., 4N, 3 + 3N)`` of both images' pixels w.r.t.
    ``[h, x, y, P*]`` (relative error ~1e-9, ample for a bound)."""
    P_star = np.asarray(P_star, float)
    pose = np.asarray(pose, float)
    params = np.concatenate([pose, P_star.reshape(P_star.shape[:-2] + (-1,))], -1)
    n = params.shape[-1]
    E = np.eye(n) * eps
    plus = _pixels(params[..., None, :] + E, fu, fv)
    minus = _pixels(params[..., None, :] - E, fu, fv)
    return np.swapaxes((plus - minus) / (2 * eps), -1, -2)


def heading_crlb_batch(P_star: np.ndarray, pose: np.ndarray, sigma_px: float, fu: float,
                       fv: float) -> np.ndarray:
    """:func:`heading_crlb` over a leading axis: ``P_star (B, N, 3)``, ``pose (B, 3)``."""
    J = pixel_jacobian(P_star, pose, fu, fv)
    keep = np.ones(J.shape[-1], bool)
    keep[3] = False  # gauge: X_1* fixed
    J = J[..., keep]
    F = np.swapaxes(J, -1, -2) @ J / float(sigma_px) ** 2
    e = np.zeros(F.shape[:-1])
    e[..., 0] = 1.0
    with np.errstate(all="ignore"):
        try:
            var = np.linalg.solve(F, e[..., None])[..., 0, 0]
        except np.linalg.LinAlgError:
            var = np.array([np.linalg.pinv(f)[0, 0] for f in F.reshape((-1,) + F.shape[-2:])])
            var = var.reshape(F.shape[:-2])
    return np.sqrt(np.where(np.isfinite(var) & (var > 0), var, np.inf))


def heading_crlb(P_star: np.ndarray, pose: np.ndarray, sigma_px: float, fu: float,
                 fv: float) -> float:
    """Lower bound (rad) on the standard deviation of any unbiased heading estimate.

    ``sqrt([F^-1]_hh)`` with ``F = J^T J / sigma^2`` the Fisher information of the pixels
    of both images, unknowns ``h, x, y`` and the points ``P*`` (``X_1*`` fixed as gauge).
    ``inf`` when the heading is not identifiable (e.g. a vertical wall, Property 2).
    """
    if not sigma_px > 0:
        raise ValueError(f"sigma_px must be > 0, got {sigma_px!r}")
    return float(heading_crlb_batch(np.asarray(P_star, float)[None], np.asarray(pose, float)[None],
                                    sigma_px, fu, fv)[0])
