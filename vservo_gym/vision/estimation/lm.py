"""The iterative refinements of the estimator (numba): Levenberg-Marquardt on the
reprojection error (29) of the planar model, and Gauss-Newton on the rotation-only model
(see :mod:`vservo_gym.vision.estimation`, steps 2-3)."""
from __future__ import annotations

import math
from collections import namedtuple

from vservo_gym.core.jit import njit

from vservo_gym.vision.estimation.core import _FTOL, _NEAR

#: one row's points (a namedtuple numba passes by value): current ``(y, z)``, desired
#: ``(ys, zs)``, the closed form's ``q = zs / z``, usable by it (``use``), visible (``vis``)
RowPoints = namedtuple("RowPoints", ("y", "z", "ys", "zs", "q", "use", "vis"))


@njit(cache=True)
def _cost(theta, tx, ty, rho, y, z, ys, zs, vis):
    """Sum of squares of (29) over the visible points."""
    c, s = math.cos(theta), math.sin(theta)
    tot = 0.0
    for j in range(y.shape[0]):
        if vis[j]:
            D = c - ys[j] * s + rho[j] * tx
            if D <= 1e-9:
                return math.inf
            ry = y[j] - (s + ys[j] * c + rho[j] * ty) / D
            rz = z[j] - zs[j] / D
            tot += ry * ry + rz * rz
    return tot


@njit(cache=True)
def _lm_step(theta, tx, ty, rho, y, z, ys, zs, vis, r0, lam, work):
    """One damped Gauss-Newton step of (29) in ``(theta, tx, ty)``, the depth-ratio block
    eliminated by its Schur complement (its terms kept in ``work`` for the rho update)."""
    W0a, W1a, W2a, gra, Vda = work[0], work[1], work[2], work[3], work[4]
    c, s = math.cos(theta), math.sin(theta)
    U00 = U01 = U02 = U11 = U12 = U22 = g0 = g1 = g2 = 0.0
    T00 = T01 = T02 = T11 = T12 = T22 = h0 = h1 = h2 = 0.0
    l1 = 1.0 + lam
    l9 = lam * 1e-9
    for j in range(y.shape[0]):
        if not vis[j]:
            continue
        rj, ysj, zsj = rho[j], ys[j], zs[j]
        P, Q = s + ysj * c, c - ysj * s
        D = Q + rj * tx
        iD = 1.0 / D if D > 1e-9 else 1.0
        yh = (P + rj * ty) * iD
        zh = zsj * iD
        ry, rz = y[j] - yh, z[j] - zh
        Jy2 = rj * iD  # Jacobian of (11)-(12) w.r.t. (theta, tx, ty) (dD/dtheta = -P)
        Jy0 = (Q + yh * P) * iD
        Jy1 = -(yh * Jy2)
        Jz0 = zh * P * iD
        Jz1 = -(zh * Jy2)
        U00 += Jy0 * Jy0 + Jz0 * Jz0
        U01 += Jy0 * Jy1 + Jz0 * Jz1
        U02 += Jy0 * Jy2
        U11 += Jy1 * Jy1 + Jz1 * Jz1
        U12 += Jy1 * Jy2
        U22 += Jy2 * Jy2
        g0 += Jy0 * ry + Jz0 * rz
        g1 += Jy1 * ry + Jz1 * rz
        g2 += Jy2 * ry
        if j != r0:  # w.r.t. rho_j, eliminated by the Schur complement
            TI = tx * iD
            Jry = ty * iD - yh * TI
            Jrz = -(zh * TI)
            W0, W1, W2 = Jy0 * Jry + Jz0 * Jrz, Jy1 * Jry + Jz1 * Jrz, Jy2 * Jry
            gr = Jry * ry + Jrz * rz
            Vd = (Jry * Jry + Jrz * Jrz) * l1 + l9
            W0a[j], W1a[j], W2a[j], gra[j], Vda[j] = W0, W1, W2, gr, Vd
            v0, v1, v2 = W0 / Vd, W1 / Vd, W2 / Vd
            T00 += v0 * W0
            T01 += v0 * W1
            T02 += v0 * W2
            T11 += v1 * W1
            T12 += v1 * W2
            T22 += v2 * W2
            h0 += v0 * gr
            h1 += v1 * gr
            h2 += v2 * gr
    S00 = U00 - T00 + lam * (U00 + 1e-9)
    S01, S02 = U01 - T01, U02 - T02
    S11 = U11 - T11 + lam * (U11 + 1e-9)
    S12 = U12 - T12
    S22 = U22 - T22 + lam * (U22 + 1e-9)
    g0, g1, g2 = g0 - h0, g1 - h1, g2 - h2
    C00 = S11 * S22 - S12 * S12  # symmetric 3x3 solve by the adjugate (Cramer's rule)
    C01 = S02 * S12 - S01 * S22
    C02 = S01 * S12 - S02 * S11
    det = S00 * C00 + S01 * C01 + S02 * C02
    if not (det != 0.0 and math.isfinite(det)):
        return 0.0, 0.0, 0.0
    C11 = S00 * S22 - S02 * S02
    C12 = S01 * S02 - S00 * S12
    C22 = S00 * S11 - S01 * S01
    return ((C00 * g0 + C01 * g1 + C02 * g2) / det, (C01 * g0 + C11 * g1 + C12 * g2) / det,
            (C02 * g0 + C12 * g1 + C22 * g2) / det)


@njit(cache=True)
def _lm(theta, tx, ty, rho, pts, r0, max_iter, near, work):
    """Levenberg-Marquardt on (29) in ``(theta, t, rho_j)`` (steps by :func:`_lm_step`) on the
    row's points ``pts`` (:data:`RowPoints`), reference ``r0``; rho updated in place.  Returns
    (theta, tx, ty, cost, converged).  ``near = (has_near, nth, ntx, nty)``: with ``has_near``
    the run stops with cost inf once it comes within ``_NEAR`` of the earlier solution
    ``(nth, ntx, nty)`` (it can only repeat it)."""
    y, z, ys, zs, vis = pts.y, pts.z, pts.ys, pts.zs, pts.vis
    has_near, nth, ntx, nty = near
    W0a, W1a, W2a, gra, Vda, rho_n = work[0], work[1], work[2], work[3], work[4], work[5]
    lam = 1e-4
    cost = _cost(theta, tx, ty, rho, y, z, ys, zs, vis)
    if not math.isfinite(cost):
        return theta, tx, ty, cost, True
    for _ in range(max_iter):
        d0, d1, d2 = _lm_step(theta, tx, ty, rho, y, z, ys, zs, vis, r0, lam, work)
        rho_n[:] = rho
        for j in range(y.shape[0]):
            if vis[j] and j != r0:
                v = rho[j] + (gra[j] - (W0a[j] * d0 + W1a[j] * d1 + W2a[j] * d2)) / Vda[j]
                rho_n[j] = 1e-3 if v < 1e-3 else (1e3 if v > 1e3 else v)
        step = max(abs(d0), abs(d1), abs(d2))
        th_n, tx_n, ty_n = theta + d0, tx + d1, ty + d2
        c_n = _cost(th_n, tx_n, ty_n, rho_n, y, z, ys, zs, vis)
        c_a = cost
        if c_n < c_a:
            theta, tx, ty, cost = th_n, tx_n, ty_n, c_n
            rho[:] = rho_n
            lam *= 0.2
            done = (c_a - c_n) <= _FTOL * c_a + 1e-30 or (step < 1e-7 and c_n > 0.5 * c_a)
        else:
            lam *= 8.0
            done = abs(c_n - c_a) <= 1e-9 * c_a
        if has_near and abs(theta - nth) < _NEAR and abs(tx - ntx) < _NEAR and abs(ty - nty) < _NEAR:
            return theta, tx, ty, math.inf, True
        if done or lam > 1e10 or c_n < 1e-28:
            return theta, tx, ty, cost, True
    return theta, tx, ty, cost, False


@njit(cache=True)
def _rot_cost(theta, y, z, ys, zs, vis):
    """Cost of the rotation-only model (t = 0) at ``theta``."""
    c, s = math.cos(theta), math.sin(theta)
    tot = 0.0
    for j in range(y.shape[0]):
        if vis[j]:
            D = c - ys[j] * s
            if D <= 1e-9:
                return math.inf
            ry = y[j] - (s + ys[j] * c) / D
            rz = z[j] - zs[j] / D
            tot += ry * ry + rz * rz
    return tot


@njit(cache=True)
def _rot_lm(theta, y, z, ys, zs, vis, max_iter):
    """Gauss-Newton on the rotation-only model (``dy/dtheta = 1 + y^2``, ``dz/dtheta = z y``);
    a step is kept only if it lowers the cost.  Returns theta, cost."""
    cost = _rot_cost(theta, y, z, ys, zs, vis)
    if not math.isfinite(cost):
        return theta, cost
    for _ in range(max_iter):
        c, s = math.cos(theta), math.sin(theta)
        H = g = 0.0
        for j in range(y.shape[0]):
            if vis[j]:
                iD = 1.0 / (c - ys[j] * s)
                yh = (s + ys[j] * c) * iD
                zh = zs[j] * iD
                J0 = 1.0 + yh * yh
                J1 = zh * yh
                H += J0 * J0 + J1 * J1
                g += J0 * (y[j] - yh) + J1 * (z[j] - zh)
        d = g / H
        th_n = theta + d
        c_n = _rot_cost(th_n, y, z, ys, zs, vis)
        if not c_n < cost:
            break
        c_a = cost
        theta, cost = th_n, c_n
        if abs(d) < 1e-12 or c_a - c_n <= _FTOL * c_a:
            break
    return theta, cost
