"""The estimator's one code path: numba-compiled, one problem per row of a batch.

:func:`estimate_rows` runs the pipeline of :mod:`vservo_gym.vision.estimation` (closed form,
multi-start Levenberg-Marquardt on (29), model selection, two-point roots) for every row
``b`` of ``(B, N, 2)`` inputs; a single estimate is a batch of one, so single and batched
answers are the same code.  Options arrive packed in a float64 vector (:func:`pack_options`).
"""
from __future__ import annotations

import math
import types

import numpy as np
from numba import njit, prange

from vservo_gym.vision.estimation.core import (
    _FTOL, _NEAR, MODEL_PLANAR, MODEL_ROTATION, STATUS_DEGENERATE, STATUS_INSUFFICIENT, STATUS_OK, STATUS_TWO_POINT,
    _select_z,
)

__all__ = ["estimate_rows", "estimate_row", "pack_options"]

(O_ZMIN, O_TOL_RANK, O_TOL_VERT, O_NOISE_TOL, O_MAX_ITER, O_N_REFS, O_DOUBT_DTHETA, O_DOUBT_RATIO, O_MODEL_SEL,
 O_NOISE_SIGMA, O_SELECT_Z) = range(11)


def pack_options(o) -> np.ndarray:
    """:class:`~vservo_gym.vision.estimation.core.EstimatorOptions` as the kernel's vector."""
    return np.array([o.z_min, o.tol_rank, o.tol_vert, o.noise_tol, o.max_iter, o.n_refs, o.doubt_dtheta,
                     o.doubt_ratio, o.model_selection, -1.0 if o.noise_sigma is None else o.noise_sigma, _select_z(o)])


@njit(cache=True)
def _wrap1(a):
    return math.atan2(math.sin(a), math.cos(a))


@njit(cache=True)
def _pair(r, j, y, ys, q):
    """Coefficients (22)-(24) of the pair (r, j)."""
    qi, yi, ysi, qj, yj, ysj = q[r], y[r], ys[r], q[j], y[j], ys[j]
    return (qi * (yi * ysj + 1.0) - qj * (ysi * yj + 1.0), qj * (yj - ysi) - qi * (yi - ysj),
            (yi - yj) * qi * qj + (ysi - ysj))


@njit(cache=True)
def _closed_form(r, y, ys, q, use):
    """Closed form (25)-(28) with reference r: (theta, sigma ratio of (28), a2, b2, c2, the
    minimum-norm angle)."""
    N = y.shape[0]
    M11 = M12 = M22 = r1 = r2 = a2 = b2 = c2 = 0.0
    for j in range(N):
        if use[j] and j != r:
            a, b, c = _pair(r, j, y, ys, q)
            a2 += a
            b2 += b
            c2 += c
            M11 += a * a
            M12 += a * b
            M22 += b * b
            r1 += a * c
            r2 += b * c
    r1, r2 = -r1, -r2
    det = M11 * M22 - M12 * M12
    half_tr = 0.5 * (M11 + M22)
    dM = M11 - M22
    lmax = half_tr + math.sqrt(max(0.25 * (dM * dM) + M12 * M12, 0.0))
    if det > 0:
        xi1, xi2 = (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det
    else:
        xi1, xi2 = 0.0, 1.0
    e0, e1 = M12, lmax - M11
    f0, f1 = lmax - M22, M12
    if not abs(e0) + abs(e1) > abs(f0) + abs(f1):
        e0, e1 = f0, f1
    nrm = math.hypot(e0, e1)
    if nrm > 0:
        e0, e1 = e0 / nrm, e1 / nrm
    else:
        e0, e1 = 1.0, 0.0
    s_par = s_perp = 0.0
    for j in range(N):
        if use[j] and j != r:
            a, b, _ = _pair(r, j, y, ys, q)
            p = a * e0 + b * e1
            s_par += p * p
            p = b * e0 - a * e1
            s_perp += p * p
    ratio = math.sqrt(s_perp) / math.sqrt(s_par) if s_par > 0 else 0.0
    proj = (e0 * r1 + e1 * r2) / lmax if lmax > 0 else 0.0
    return math.atan2(xi1, xi2), ratio, a2, b2, c2, math.atan2(proj * e0, proj * e1)


@njit(cache=True)
def _init(theta, y, ys, q, use, r, rho):
    """Translation and depth ratios consistent with ``theta`` (from (15)-(16)); fills rho."""
    c, s = math.cos(theta), math.sin(theta)
    tx = q[r] - c + ys[r] * s
    ty = y[r] * q[r] - s - ys[r] * c
    tt = tx * tx + ty * ty
    rho[:] = 1.0
    if tt > 1e-12:
        for j in range(y.shape[0]):
            if use[j]:
                v = ((q[j] - c + ys[j] * s) * tx + (y[j] * q[j] - s - ys[j] * c) * ty) / tt
                rho[j] = 0.05 if v < 0.05 else (20.0 if v > 20.0 else v)
    rho[r] = 1.0
    return tx, ty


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
def _lm(theta, tx, ty, rho, y, z, ys, zs, vis, r0, max_iter, has_near, nth, ntx, nty, work):
    """Levenberg-Marquardt on (29) in ``(theta, t, rho_j)`` (steps by :func:`_lm_step`);
    rho updated in place.  Returns (theta, tx, ty, cost, converged).  With ``has_near`` the
    run stops with cost inf once it comes within ``_NEAR`` of the earlier solution
    ``(nth, ntx, nty)`` (it can only repeat it)."""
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


@njit(cache=True)
def _rot_fit(y, ys, vis):
    sa = ca = 0.0
    for j in range(y.shape[0]):
        if vis[j]:
            ang = math.atan(y[j]) - math.atan(ys[j])
            sa += math.sin(ang)
            ca += math.cos(ang)
    return math.atan2(sa, ca)


@njit(cache=True)
def _select_rotation(cost_p, cost_r, n, opt):
    """The model selection rule of :class:`EstimatorOptions` (``n >= 3`` visible points)."""
    sig = opt[O_NOISE_SIGMA]
    s2 = 2.0 * sig * sig if sig >= 0 else 0.0
    est = cost_p / (n - 2)
    if est > s2:
        s2 = est
    k = n + 1
    a = 2.0 / (9.0 * k)  # chi-square quantile by Wilson-Hilferty
    b = 1.0 - a + opt[O_SELECT_Z] * math.sqrt(a)
    return cost_r - cost_p <= k * (b * b * b) * s2


@njit(cache=True)
def _refine(theta_cf, ratio, two, status, root_far, theta_rot, has_rot, theta_mn, prev, has_prev, order, n_use,
            y, z, ys, zs, q, use, vis, r0, opt, rho, work):
    """Multi-start LM from the closed form; returns (theta, tx, ty, cost); rho filled."""
    N = y.shape[0]
    max_iter = int(opt[O_MAX_ITER])
    tx, ty = _init(theta_cf, y, ys, q, use, r0, rho)
    theta, tx, ty, cost, conv = _lm(theta_cf, tx, ty, rho, y, z, ys, zs, vis, r0, max_iter, False, 0.0, 0.0, 0.0, work)
    doubt = status != STATUS_TWO_POINT and (
        not conv or abs(_wrap1(theta - theta_cf)) > opt[O_DOUBT_DTHETA] or ratio < opt[O_DOUBT_RATIO]
        or not math.isfinite(cost) or two)
    if not doubt:
        return theta, tx, ty, cost
    n_refs = int(opt[O_N_REFS])
    starts = np.empty(n_refs + 1)
    for k in range(1, n_refs):
        starts[k - 1] = _closed_form(order[min(k, N - 1)], y, ys, q, use)[0] if n_use > k + 1 else theta_cf
    if two:
        starts[n_refs - 1] = root_far
    else:
        starts[n_refs - 1] = theta_rot if has_rot else _rot_fit(y, ys, vis)
    starts[n_refs] = prev if has_prev else theta_mn
    rho_s, rho_b = work[6], work[7]
    best_cost, bt, btx, bty = math.inf, 0.0, 0.0, 0.0
    found = False
    for th_s in starts:
        if th_s == theta_cf:  # a start equal to the first one repeats its run exactly
            continue
        sx, sy = _init(th_s, y, ys, q, use, r0, rho_s)
        th, rx, ry, c, _ = _lm(th_s, sx, sy, rho_s, y, z, ys, zs, vis, r0, max_iter, conv, theta, tx, ty, work)
        if math.isfinite(c) and (not found or c < best_cost):
            found, best_cost, bt, btx, bty = True, c, th, rx, ry
            rho_b[:] = rho_s
    if found and best_cost < cost:
        theta, tx, ty, cost = bt, btx, bty, best_cost
        rho[:] = rho_b
    return theta, tx, ty, cost


@njit(cache=True)
def _two_point(y, ys, use, a2, b2, c2, ref_ang, opt):
    """Two usable points, (25)-(26): (degenerate, the root nearer ``ref_ang``, the other);
    degenerate on one vertical line (Property 1)."""
    ylo, yhi, ylos, yhis = np.inf, -np.inf, np.inf, -np.inf
    for j in range(y.shape[0]):
        if use[j]:
            ylo, yhi, ylos, yhis = min(ylo, y[j]), max(yhi, y[j]), min(ylos, ys[j]), max(yhis, ys[j])
    rr = math.hypot(a2, b2)
    if (yhi - ylo < opt[O_TOL_VERT] and yhis - ylos < opt[O_TOL_VERT]) or rr <= 1e-14:
        return True, 0.0, 0.0
    phi = math.atan2(a2, b2)
    v = -c2 / (rr if rr > 0 else 1.0)
    dd = math.acos(-1.0 if v < -1.0 else (1.0 if v > 1.0 else v))
    root_a, root_b = _wrap1(phi + dd), _wrap1(phi - dd)
    if abs(_wrap1(root_a - ref_ang)) <= abs(_wrap1(root_b - ref_ang)):
        return False, root_a, root_b
    return False, root_b, root_a


@njit(cache=True)
def _estimate_one(m, ms, visible, prev, refine, opt, rho, work):
    """One problem (row); returns (theta, tx, ty, ref_index, residual, status, reason, model),
    rho filled (0 where not visible)."""
    N = m.shape[0]
    y, z, ys, zs = m[:, 0], m[:, 1], ms[:, 0], ms[:, 1]
    vis = visible
    has_prev = math.isfinite(prev)
    fallback = prev if has_prev else 0.0
    zmin = opt[O_ZMIN]
    use = np.empty(N, np.bool_)
    q, score = np.zeros(N), np.empty(N)
    n_vis = n_use = 0
    for j in range(N):
        use[j] = vis[j] and abs(z[j]) >= zmin and abs(zs[j]) >= zmin
        n_vis += vis[j]
        n_use += use[j]
        if use[j]:
            q[j] = zs[j] / z[j]
        score[j] = -min(abs(z[j]), abs(zs[j])) if use[j] else 1.0
    rho[:] = 0.0
    if n_vis < 2:
        return fallback, 0.0, 0.0, 0, math.inf, STATUS_INSUFFICIENT, 1, MODEL_PLANAR
    if n_use < 2:
        return fallback, 0.0, 0.0, 0, math.inf, STATUS_INSUFFICIENT, 2, MODEL_PLANAR
    order = np.argsort(score, kind="mergesort")  # stable: best reference first
    r0 = order[0]
    theta0, ratio, a2, b2, c2, theta_mn = _closed_form(r0, y, ys, q, use)
    status, model = STATUS_OK, MODEL_PLANAR
    two = n_use == 2
    pure_rot, has_rot, theta_rot, root_far = False, False, 0.0, 0.0
    if two:
        degenerate, theta_cf, root_far = _two_point(y, ys, use, a2, b2, c2, prev if has_prev else 0.0, opt)
        if degenerate:
            return fallback, 0.0, 0.0, 0, math.inf, STATUS_DEGENERATE, 3, MODEL_PLANAR
        if n_vis == 2:
            status = STATUS_TWO_POINT
    else:
        theta_cf = theta0
        if ratio < opt[O_TOL_RANK]:  # n_use >= 3 here
            theta_rot, has_rot = _rot_fit(y, ys, vis), True
            ones = work[6]
            ones[:] = 1.0
            rot_cost = _cost(theta_rot, 0.0, 0.0, ones, y, z, ys, zs, vis)
            pure_rot = math.sqrt(rot_cost / max(2 * n_vis, 1)) < opt[O_NOISE_TOL]
            if not pure_rot:
                return fallback, 0.0, 0.0, 0, math.inf, STATUS_DEGENERATE, 4, MODEL_PLANAR
            theta_cf = theta_rot
    if refine:
        theta, tx, ty, cost = _refine(theta_cf, ratio, two, status, root_far, theta_rot, has_rot, theta_mn, prev,
                                      has_prev, order, n_use, y, z, ys, zs, q, use, vis, r0, opt, rho, work)
        if not math.isfinite(cost):
            theta = theta_cf
            tx, ty = _init(theta_cf, y, ys, q, use, r0, rho)
            cost = _cost(theta, tx, ty, rho, y, z, ys, zs, vis)
        if opt[O_MODEL_SEL] != 0 and status == STATUS_OK and n_vis >= 3 and math.isfinite(cost):
            th_r, cost_r = _rot_lm(theta_rot if has_rot else _rot_fit(y, ys, vis), y, z, ys, zs, vis,
                                   int(opt[O_MAX_ITER]))
            if math.isfinite(cost_r) and _select_rotation(cost, cost_r, n_vis, opt):
                theta, tx, ty, cost, model = th_r, 0.0, 0.0, cost_r, MODEL_ROTATION
                rho[:] = 1.0
    else:
        theta = theta_cf
        tx, ty = _init(theta, y, ys, q, use, r0, rho)
        if pure_rot:
            tx = ty = 0.0
        cost = _cost(theta, tx, ty, rho, y, z, ys, zs, vis)
    residual = math.sqrt(cost / max(2 * n_vis, 1)) if math.isfinite(cost) else math.inf
    if not math.isfinite(residual):
        residual = math.inf
    for j in range(N):
        if not vis[j]:
            rho[j] = 0.0
    return _wrap1(theta), tx, ty, r0, residual, status, 0, model


def _rows(m, ms, vis, prev, refine, opt, theta, t, ref, rho, residual, status, reason, model):
    B, N = vis.shape
    for b in prange(B):
        work = np.empty((8, N))
        mb, msb, vb = np.empty((N, 2)), np.empty((N, 2)), np.empty(N, np.bool_)
        for j in range(N):  # non-finite rows count as not visible; invisible rows enter as 0
            ok = vis[b, j] and math.isfinite(m[b, j, 0]) and math.isfinite(m[b, j, 1]) and \
                math.isfinite(ms[b, j, 0]) and math.isfinite(ms[b, j, 1])
            vb[j] = ok
            for d in range(2):
                mb[j, d] = m[b, j, d] if ok else 0.0
                msb[j, d] = ms[b, j, d] if ok else 0.0
        th, tx, ty, r0, res, st, rs, md = _estimate_one(mb, msb, vb, prev[b], refine, opt, rho[b], work)
        theta[b], t[b, 0], t[b, 1], ref[b], residual[b], status[b], reason[b], model[b] = th, tx, ty, r0, res, st, rs, md


_serial = njit(cache=True)(_rows)
_parallel_rows = types.FunctionType(_rows.__code__, _rows.__globals__, "_rows_parallel")
_parallel_rows.__qualname__ = "_rows_parallel"  # numba's cache is keyed by name: keep the builds apart
_parallel = njit(cache=True, parallel=True)(_parallel_rows)
PARALLEL_MIN_ROWS = 32


def estimate_rows(m, ms, vis, prev, refine, opt, theta, t, ref, rho, residual, status, reason, model):
    """Estimate every row ``b`` of ``m``, ``ms`` ``(B, N, 2)`` with ``vis`` ``(B, N)`` and
    ``prev`` ``(B,)`` (NaN: none) into the output arrays (rows on all cores from
    ``PARALLEL_MIN_ROWS``; each row's answer does not depend on the batch)."""
    f = _parallel if vis.shape[0] >= PARALLEL_MIN_ROWS else _serial
    f(m, ms, vis, prev, refine, opt, theta, t, ref, rho, residual, status, reason, model)


@njit(cache=True)
def estimate_row(m, ms, vis, prev, refine, opt, rho):
    """:func:`estimate_rows` for one ``(N, 2)`` problem, the answer as scalars
    ``(theta, tx, ty, ref_index, residual, status, reason, model)`` and ``rho`` filled."""
    theta, t, ref = np.empty(1), np.empty((1, 2)), np.empty(1, np.intp)
    residual, status, reason, model = np.empty(1), np.empty(1, np.int8), np.empty(1, np.int8), np.empty(1, np.int8)
    _serial(m.reshape(1, m.shape[0], 2), ms.reshape(1, m.shape[0], 2), vis.reshape(1, -1), np.array([prev]), refine,
            opt, theta, t, ref, rho.reshape(1, -1), residual, status, reason, model)
    return theta[0], t[0, 0], t[0, 1], ref[0], residual[0], status[0], reason[0], model[0]
