"""The scalar (Python floats) path of :mod:`vservo_gym.vision.estimation`, for one problem."""
from __future__ import annotations

import math

from vservo_gym.vision.estimation.core import (
    MODEL_PLANAR, MODEL_ROTATION, STATUS_DEGENERATE, STATUS_INSUFFICIENT, STATUS_OK, STATUS_TWO_POINT,
    _FTOL, _NEAR, _select_rotation, _select_z,
)

# ----------------------------------------------------------------------------- scalar path
# The same algorithm as the batched code (batched.py), written with Python floats for one problem:
# for N up to a few dozen points this is far cheaper than ~60 numpy calls per LM iteration.
# Invisible points contribute exact zeros to every sum of the batched code and are dropped.
def _cf_single(r, y, ys, q, use, N):
    """Scalar :func:`_closed_form_theta` with reference r."""
    qi, yi, ysi = q[r], y[r], ys[r]
    A, Bc, C = [], [], []
    for j in range(N):
        if use[j] and j != r:
            qj, yj, ysj = q[j], y[j], ys[j]
            A.append(qi * (yi * ysj + 1.0) - qj * (ysi * yj + 1.0))
            Bc.append(qj * (yj - ysi) - qi * (yi - ysj))
            C.append((yi - yj) * qi * qj + (ysi - ysj))
    M11 = M12 = M22 = r1 = r2 = a2 = b2 = c2 = 0.0
    for a, b, c in zip(A, Bc, C):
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
    for a, b in zip(A, Bc):
        p = a * e0 + b * e1
        s_par += p * p
        p = b * e0 - a * e1
        s_perp += p * p
    ratio = math.sqrt(s_perp) / math.sqrt(s_par) if s_par > 0 else 0.0
    proj = (e0 * r1 + e1 * r2) / lmax if lmax > 0 else 0.0
    return (math.atan2(xi1, xi2), ratio, (a2, b2, c2),
            math.atan2(proj * e0, proj * e1))


def _init_single(theta, y, ys, q, use, r, N):
    """Scalar :func:`_init_from_theta`: (tx, ty, rho list)."""
    c, s = math.cos(theta), math.sin(theta)
    tx = q[r] - c + ys[r] * s
    ty = y[r] * q[r] - s - ys[r] * c
    tt = tx * tx + ty * ty
    rho = [1.0] * N
    if tt > 1e-12:
        for j in range(N):
            if use[j]:
                v = ((q[j] - c + ys[j] * s) * tx + (y[j] * q[j] - s - ys[j] * c) * ty) / tt
                rho[j] = 0.05 if v < 0.05 else (20.0 if v > 20.0 else v)
    rho[r] = 1.0
    return tx, ty, rho


def _cost_single(theta, tx, ty, rho, pts):
    """Scalar :func:`_cost` over the visible points ``pts`` = [(j, y, z, ys, zs, free)]."""
    c, s = math.cos(theta), math.sin(theta)
    tot = 0.0
    for j, yj, zj, ysj, zsj, _ in pts:
        rj = rho[j]
        D = c - ysj * s + rj * tx
        if D <= 1e-9:
            return math.inf
        ry = yj - (s + ysj * c + rj * ty) / D
        rz = zj - zsj / D
        tot += ry * ry + rz * rz
    return tot


def _lm_single(theta, tx, ty, rho, pts, max_iter, near=None):
    """Scalar :func:`_lm` (same steps, acceptance and stopping rules); rho is updated in
    place.  Returns theta, tx, ty, rho, cost, converged.  ``near`` = (theta, tx, ty) of an
    earlier solution: the run stops with cost inf once it comes within ``_NEAR`` of it
    (another start falling into the basin already explored can only repeat it)."""
    lam = 1e-4
    cost = _cost_single(theta, tx, ty, rho, pts)
    if not math.isfinite(cost):
        return theta, tx, ty, rho, cost, True
    cos, sin = math.cos, math.sin
    for _ in range(max_iter):
        c, s = cos(theta), sin(theta)
        U00 = U01 = U02 = U11 = U12 = U22 = g0 = g1 = g2 = 0.0
        T00 = T01 = T02 = T11 = T12 = T22 = h0 = h1 = h2 = 0.0
        Wd = []
        l1 = 1.0 + lam
        l9 = lam * 1e-9
        for j, yj, zj, ysj, zsj, fr in pts:
            rj = rho[j]
            P, Q = s + ysj * c, c - ysj * s
            D = Q + rj * tx
            iD = 1.0 / D if D > 1e-9 else 1.0
            yh = (P + rj * ty) * iD
            zh = zsj * iD
            ry, rz = yj - yh, zj - zh
            # Jacobian of (11)-(12) w.r.t. (theta, tx, ty) (dD/dtheta = -P)
            Jy2 = rj * iD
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
            if fr:  # w.r.t. rho_j, eliminated by the Schur complement
                TI = tx * iD
                Jry = ty * iD - yh * TI
                Jrz = -(zh * TI)
                W0, W1, W2 = Jy0 * Jry + Jz0 * Jrz, Jy1 * Jry + Jz1 * Jrz, Jy2 * Jry
                gr = Jry * ry + Jrz * rz
                Vd = (Jry * Jry + Jrz * Jrz) * l1 + l9
                Wd.append((j, W0, W1, W2, gr, Vd))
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
        # symmetric 3x3 solve by the adjugate (Cramer's rule)
        C00 = S11 * S22 - S12 * S12
        C01 = S02 * S12 - S01 * S22
        C02 = S01 * S12 - S02 * S11
        det = S00 * C00 + S01 * C01 + S02 * C02
        if det != 0.0 and math.isfinite(det):
            C11 = S00 * S22 - S02 * S02
            C12 = S01 * S02 - S00 * S12
            C22 = S00 * S11 - S01 * S01
            d0 = (C00 * g0 + C01 * g1 + C02 * g2) / det
            d1 = (C01 * g0 + C11 * g1 + C12 * g2) / det
            d2 = (C02 * g0 + C12 * g1 + C22 * g2) / det
        else:
            d0 = d1 = d2 = 0.0
        rho_n = rho.copy()
        for j, W0, W1, W2, gr, Vd in Wd:
            v = rho[j] + (gr - (W0 * d0 + W1 * d1 + W2 * d2)) / Vd
            rho_n[j] = 1e-3 if v < 1e-3 else (1e3 if v > 1e3 else v)
        step = max(abs(d0), abs(d1), abs(d2))
        th_n, tx_n, ty_n = theta + d0, tx + d1, ty + d2
        c_n = _cost_single(th_n, tx_n, ty_n, rho_n, pts)
        c_a = cost
        acc = c_n < c_a
        if acc:
            theta, tx, ty, rho, cost = th_n, tx_n, ty_n, rho_n, c_n
            lam *= 0.2
            done = (c_a - c_n) <= _FTOL * c_a + 1e-30 or (step < 1e-7 and c_n > 0.5 * c_a)
        else:
            lam *= 8.0
            done = abs(c_n - c_a) <= 1e-9 * c_a
        if (near is not None and abs(theta - near[0]) < _NEAR and abs(tx - near[1]) < _NEAR
                and abs(ty - near[2]) < _NEAR):
            return theta, tx, ty, rho, math.inf, True
        if done or lam > 1e10 or c_n < 1e-28:
            return theta, tx, ty, rho, cost, True
    return theta, tx, ty, rho, cost, False


def _rot_cost_single(theta, pts):
    """Cost (sum of squares of (29)) of the rotation-only model (t = 0) at ``theta``."""
    c, s = math.cos(theta), math.sin(theta)
    tot = 0.0
    for _, yj, zj, ysj, zsj, _ in pts:
        D = c - ysj * s
        if D <= 1e-9:
            return math.inf
        ry = yj - (s + ysj * c) / D
        rz = zj - zsj / D
        tot += ry * ry + rz * rz
    return tot


def _rot_lm_single(theta, pts, max_iter):
    """Gauss-Newton on the rotation-only model (one unknown, ``dy/dtheta = 1 + y^2``,
    ``dz/dtheta = z y``); a step is kept only if it lowers the cost.  Returns theta, cost."""
    cost = _rot_cost_single(theta, pts)
    if not math.isfinite(cost):
        return theta, cost
    for _ in range(max_iter):
        c, s = math.cos(theta), math.sin(theta)
        H = g = 0.0
        for _, yj, zj, ysj, zsj, _ in pts:
            iD = 1.0 / (c - ysj * s)
            yh = (s + ysj * c) * iD
            zh = zsj * iD
            J0 = 1.0 + yh * yh
            J1 = zh * yh
            H += J0 * J0 + J1 * J1
            g += J0 * (yj - yh) + J1 * (zj - zh)
        d = g / H
        th_n = theta + d
        c_n = _rot_cost_single(th_n, pts)
        if not c_n < cost:
            break
        c_a = cost
        theta, cost = th_n, c_n
        if abs(d) < 1e-12 or c_a - c_n <= _FTOL * c_a:
            break
    return theta, cost


def _wrap1(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _estimate_single(m, m_star, visible, prev_theta, refine, o):
    """One problem with Python floats; returns the fields of :class:`MotionEstimate` as
    (theta, (tx, ty), ref_index, rho list, residual, status code, reason code, model code)."""
    N = len(m)
    isf = math.isfinite
    y, z, ys, zs = [0.0] * N, [0.0] * N, [0.0] * N, [0.0] * N
    vis = [False] * N
    for j in range(N):
        (a, b), (c, d) = m[j], m_star[j]
        if (visible is None or visible[j]) and isf(a) and isf(b) and isf(c) and isf(d):
            vis[j] = True
            y[j], z[j], ys[j], zs[j] = a, b, c, d
    has_prev = prev_theta is not None and isf(prev_theta)
    fallback = prev_theta if has_prev else 0.0
    zmin = o.z_min
    use = [vis[j] and abs(z[j]) >= zmin and abs(zs[j]) >= zmin for j in range(N)]
    n_vis, n_use = sum(vis), sum(use)
    if n_vis < 2:
        return fallback, (0.0, 0.0), 0, [0.0] * N, math.inf, STATUS_INSUFFICIENT, 1, MODEL_PLANAR
    if n_use < 2:
        return fallback, (0.0, 0.0), 0, [0.0] * N, math.inf, STATUS_INSUFFICIENT, 2, MODEL_PLANAR
    q = [zs[j] / z[j] if use[j] else 0.0 for j in range(N)]
    score = [min(abs(z[j]), abs(zs[j])) if use[j] else -1.0 for j in range(N)]
    order = sorted(range(N), key=lambda j: -score[j])  # stable, as the batched argsort
    r0 = order[0]
    theta0, ratio, (a2, b2, c2), theta_mn = _cf_single(r0, y, ys, q, use, N)
    pts = [(j, y[j], z[j], ys[j], zs[j], j != r0) for j in range(N) if vis[j]]

    def rot_fit():
        sa = ca = 0.0
        for j in range(N):
            if vis[j]:
                ang = math.atan(y[j]) - math.atan(ys[j])
                sa += math.sin(ang)
                ca += math.cos(ang)
        return math.atan2(sa, ca)

    status, reason, model = STATUS_OK, 0, MODEL_PLANAR
    two = n_use == 2
    pure_rot = False
    theta_rot = None
    if two:
        uy = [y[j] for j in range(N) if use[j]]
        uys = [ys[j] for j in range(N) if use[j]]
        rr = math.hypot(a2, b2)
        if ((max(uy) - min(uy) < o.tol_vert and max(uys) - min(uys) < o.tol_vert)
                or rr <= 1e-14):
            return fallback, (0.0, 0.0), 0, [0.0] * N, math.inf, STATUS_DEGENERATE, 3, MODEL_PLANAR
        phi = math.atan2(a2, b2)
        v = -c2 / (rr if rr > 0 else 1.0)
        dd = math.acos(-1.0 if v < -1.0 else (1.0 if v > 1.0 else v))
        root_a, root_b = _wrap1(phi + dd), _wrap1(phi - dd)
        ref_ang = prev_theta if has_prev else 0.0
        if abs(_wrap1(root_a - ref_ang)) <= abs(_wrap1(root_b - ref_ang)):
            theta_cf, root_far = root_a, root_b
        else:
            theta_cf, root_far = root_b, root_a
        if n_vis == 2:
            status = STATUS_TWO_POINT
    else:
        theta_cf = theta0
        if ratio < o.tol_rank:  # n_use >= 3 here
            theta_rot = rot_fit()
            rot_cost = _cost_single(theta_rot, 0.0, 0.0, [1.0] * N, pts)
            pure_rot = math.sqrt(rot_cost / max(2 * n_vis, 1)) < o.noise_tol
            if not pure_rot:
                return fallback, (0.0, 0.0), 0, [0.0] * N, math.inf, STATUS_DEGENERATE, 4, MODEL_PLANAR
            theta_cf = theta_rot
    if refine:
        tx, ty, rho = _init_single(theta_cf, y, ys, q, use, r0, N)
        theta, tx, ty, rho, cost, conv = _lm_single(theta_cf, tx, ty, rho, pts, o.max_iter)
        doubt = status != STATUS_TWO_POINT and (
            not conv or abs(_wrap1(theta - theta_cf)) > o.doubt_dtheta or ratio < o.doubt_ratio
            or not isf(cost) or two)
        if doubt:
            near = (theta, tx, ty) if conv else None  # not converged: let others polish it
            starts = []
            for k in range(1, o.n_refs):
                starts.append(_cf_single(order[min(k, N - 1)], y, ys, q, use, N)[0]
                              if n_use > k + 1 else theta_cf)
            if two:
                starts.append(root_far)
            else:
                starts.append(theta_rot if theta_rot is not None else rot_fit())
            starts.append(prev_theta if has_prev else theta_mn)
            best = None
            for th_s in starts:
                # a start equal to the first one repeats its run exactly: never better
                if th_s == theta_cf:
                    res = None
                else:
                    t_s = _init_single(th_s, y, ys, q, use, r0, N)
                    res = _lm_single(th_s, *t_s, pts, o.max_iter, near)
                    if not isf(res[4]):
                        res = None
                if res is not None and (best is None or res[4] < best[4]):
                    best = res
            if best is not None and best[4] < cost:
                theta, tx, ty, rho, cost = best[:5]
        if not isf(cost):
            theta = theta_cf
            tx, ty, rho = _init_single(theta_cf, y, ys, q, use, r0, N)
            cost = _cost_single(theta, tx, ty, rho, pts)
        if o.model_selection and status == STATUS_OK and n_vis >= 3 and isf(cost):
            th_r, cost_r = _rot_lm_single(theta_rot if theta_rot is not None else rot_fit(), pts,
                                          o.max_iter)
            if isf(cost_r) and _select_rotation(cost, cost_r, n_vis, o, _select_z(o)):
                theta, tx, ty, rho, cost, model = th_r, 0.0, 0.0, [1.0] * N, cost_r, MODEL_ROTATION
    else:
        theta = theta_cf
        tx, ty, rho = _init_single(theta, y, ys, q, use, r0, N)
        if pure_rot:
            tx = ty = 0.0
        cost = _cost_single(theta, tx, ty, rho, pts)
    residual = math.sqrt(cost / max(2 * n_vis, 1)) if isf(cost) else math.inf
    if not isf(residual):
        residual = math.inf
    rho = [rho[j] if vis[j] else 0.0 for j in range(N)]
    return _wrap1(theta), (tx, ty), r0, rho, residual, status, reason, model
