"""The vectorised path of :mod:`vservo_gym.vision.estimation` on point-major ``(N, B)`` arrays."""
from __future__ import annotations

import math

import numpy as np

from vservo_gym.vision.estimation.core import (
    MODEL_ROTATION, STATUS_DEGENERATE, STATUS_INSUFFICIENT, STATUS_OK, STATUS_TWO_POINT,
    MotionEstimateBatch, _FTOL, _NEAR, _chi2_quantile, _select_z,
)

# ----------------------------------------------------------------------------- batched path
# Point-major arrays (N, B): sums over points are numpy reductions over axis 0, which add the
# rows in order, so every value is computed with the same operations in the same order as
# the scalar path (invisible points contribute exact zeros).  The few transcendental
# functions whose numpy and libm/Python results may differ in the last bit (atan2, atan,
# acos, hypot) are evaluated with :mod:`math` on the (B,) vectors; sin and cos are numpy's.
def _s0(a: np.ndarray) -> np.ndarray:
    """Sum over points (axis 0) adding the rows in order, as the scalar path does (numpy
    switches to pairwise summation when the array has a single column)."""
    if a.shape[1] != 1:
        if a.shape[0] >= 8 and not a.flags.c_contiguous:  # pairwise on F order as well
            a = np.ascontiguousarray(a)
        return a.sum(0)
    acc = 0.0
    for v in a[:, 0].tolist():
        acc += v
    return np.array([acc])


def _vm(f, *arrs) -> np.ndarray:
    return np.array(list(map(f, *(a.ravel().tolist() for a in arrs))), float).reshape(arrs[0].shape)


def _wrapv(a: np.ndarray) -> np.ndarray:
    return _vm(math.atan2, np.sin(a), np.cos(a))


def _cf_vec(r, y, ys, q, use):
    """Vectorised :func:`_cf_single` with references r (B,)."""
    N, B = y.shape
    col = np.arange(B)
    qi, yi, ysi = q[r, col], y[r, col], ys[r, col]
    w = use.copy()
    w[r, col] = False
    a = np.where(w, qi * (yi * ys + 1.0) - q * (ysi * y + 1.0), 0.0)
    b = np.where(w, q * (y - ysi) - qi * (yi - ys), 0.0)
    c = np.where(w, (yi - y) * qi * q + (ysi - ys), 0.0)
    M11, M12, M22 = _s0(a * a), _s0(a * b), _s0(b * b)
    r1, r2 = -_s0(a * c), -_s0(b * c)
    det = M11 * M22 - M12 * M12
    half_tr = 0.5 * (M11 + M22)
    dM = M11 - M22
    lmax = half_tr + np.sqrt(np.maximum(0.25 * (dM * dM) + M12 * M12, 0.0))
    good = det > 0
    dsafe = np.where(good, det, 1.0)
    xi1 = np.where(good, (M22 * r1 - M12 * r2) / dsafe, 0.0)
    xi2 = np.where(good, (M11 * r2 - M12 * r1) / dsafe, 1.0)
    e0, e1 = M12, lmax - M11
    f0, f1 = lmax - M22, M12
    pick = np.abs(e0) + np.abs(e1) > np.abs(f0) + np.abs(f1)
    e0, e1 = np.where(pick, e0, f0), np.where(pick, e1, f1)
    nrm = _vm(math.hypot, e0, e1)
    pos = nrm > 0
    ns = np.where(pos, nrm, 1.0)
    e0, e1 = np.where(pos, e0 / ns, 1.0), np.where(pos, e1 / ns, 0.0)
    p = a * e0 + b * e1
    s_par = _s0(p * p)
    p = b * e0 - a * e1
    s_perp = _s0(p * p)
    sp = s_par > 0
    ratio = np.where(sp, np.sqrt(s_perp) / np.sqrt(np.where(sp, s_par, 1.0)), 0.0)
    lp = lmax > 0
    proj = np.where(lp, (e0 * r1 + e1 * r2) / np.where(lp, lmax, 1.0), 0.0)
    return (_vm(math.atan2, xi1, xi2), ratio, (_s0(a), _s0(b), _s0(c)),
            _vm(math.atan2, proj * e0, proj * e1))


def _init_vec(theta, y, ys, q, use, r):
    """Vectorised :func:`_init_single`: tx, ty (B,), rho (N, B)."""
    B = theta.shape[0]
    col = np.arange(B)
    c, s = np.cos(theta), np.sin(theta)
    qr, yr, ysr = q[r, col], y[r, col], ys[r, col]
    tx = qr - c + ysr * s
    ty = yr * qr - s - ysr * c
    tt = tx * tx + ty * ty
    ok = tt > 1e-12
    v = ((q - c + ys * s) * tx + (y * q - s - ys * c) * ty) / np.where(ok, tt, 1.0)
    rho = np.where(use & ok, np.clip(v, 0.05, 20.0), 1.0)
    rho[r, col] = 1.0
    return tx, ty, rho


def _cost_vec(theta, tx, ty, rho, y, z, ys, zs, vis):
    c, s = np.cos(theta), np.sin(theta)
    D = c - ys * s + rho * tx
    pos = D > 1e-9
    Ds = np.where(pos, D, 1.0)
    ry = y - (s + ys * c + rho * ty) / Ds
    rz = z - zs / Ds
    tot = _s0(np.where(vis, ry * ry + rz * rz, 0.0))
    return np.where((~pos & vis).any(0), np.inf, tot)


def _lm_vec(theta, tx, ty, rho, y, z, ys, zs, vis, free, max_iter, near=None):
    """Vectorised :func:`_lm_single`; rows that stop are written back and dropped.
    ``near``: None or three (B,) arrays."""
    B = theta.shape[0]
    th_o, tx_o, ty_o, rho_o = theta.copy(), tx.copy(), ty.copy(), rho.copy()
    cost_o = _cost_vec(theta, tx, ty, rho, y, z, ys, zs, vis)
    conv_o = np.ones(B, bool)
    act = np.flatnonzero(np.isfinite(cost_o))
    conv_o[act] = False
    if act.size == 0 or max_iter <= 0:
        return th_o, tx_o, ty_o, rho_o, cost_o, conv_o
    full = act.size == B
    sub = (lambda a_: a_) if full else (lambda a_: a_.take(act, axis=1))  # noqa: E731
    th, txa, tya, cst = th_o[act], tx_o[act], ty_o[act], cost_o[act]
    rh, Y, Z, YS, ZS, VIS, FR = (sub(a_) for a_ in (rho_o, y, z, ys, zs, vis, free))
    if full:
        rh = rh.copy()
    lam = np.full(act.size, 1e-4)
    if near is not None:
        n0, n1, n2 = (a_[act] for a_ in near)
    for it in range(max_iter):
        c, s = np.cos(th), np.sin(th)
        P, Q = s + YS * c, c - YS * s
        D = Q + rh * txa
        iD = np.where(VIS, 1.0 / np.where(D > 1e-9, D, 1.0), 0.0)
        yh = (P + rh * tya) * iD
        zh = ZS * iD
        ry, rz = Y - yh, Z - zh
        Jy2 = rh * iD
        Jy0 = (Q + yh * P) * iD
        Jy1 = -(yh * Jy2)
        Jz0 = zh * P * iD
        Jz1 = -(zh * Jy2)
        U00 = _s0(Jy0 * Jy0 + Jz0 * Jz0)
        U01 = _s0(Jy0 * Jy1 + Jz0 * Jz1)
        U02 = _s0(Jy0 * Jy2)
        U11 = _s0(Jy1 * Jy1 + Jz1 * Jz1)
        U12 = _s0(Jy1 * Jy2)
        U22 = _s0(Jy2 * Jy2)
        g0 = _s0(Jy0 * ry + Jz0 * rz)
        g1 = _s0(Jy1 * ry + Jz1 * rz)
        g2 = _s0(Jy2 * ry)
        TI = txa * iD
        Jry = np.where(FR, tya * iD - yh * TI, 0.0)
        Jrz = np.where(FR, -(zh * TI), 0.0)
        W0 = Jy0 * Jry + Jz0 * Jrz
        W1 = Jy1 * Jry + Jz1 * Jrz
        W2 = Jy2 * Jry
        gr = Jry * ry + Jrz * rz
        Vd = (Jry * Jry + Jrz * Jrz) * (1.0 + lam) + lam * 1e-9
        v0, v1, v2 = W0 / Vd, W1 / Vd, W2 / Vd
        S00 = U00 - _s0(v0 * W0) + lam * (U00 + 1e-9)
        S01 = U01 - _s0(v0 * W1)
        S02 = U02 - _s0(v0 * W2)
        S11 = U11 - _s0(v1 * W1) + lam * (U11 + 1e-9)
        S12 = U12 - _s0(v1 * W2)
        S22 = U22 - _s0(v2 * W2) + lam * (U22 + 1e-9)
        g0 = g0 - _s0(v0 * gr)
        g1 = g1 - _s0(v1 * gr)
        g2 = g2 - _s0(v2 * gr)
        C00 = S11 * S22 - S12 * S12
        C01 = S02 * S12 - S01 * S22
        C02 = S01 * S12 - S02 * S11
        det = S00 * C00 + S01 * C01 + S02 * C02
        okd = (det != 0.0) & np.isfinite(det)
        det = np.where(okd, det, 1.0)
        C11 = S00 * S22 - S02 * S02
        C12 = S01 * S02 - S00 * S12
        C22 = S00 * S11 - S01 * S01
        d0 = np.where(okd, (C00 * g0 + C01 * g1 + C02 * g2) / det, 0.0)
        d1 = np.where(okd, (C01 * g0 + C11 * g1 + C12 * g2) / det, 0.0)
        d2 = np.where(okd, (C02 * g0 + C12 * g1 + C22 * g2) / det, 0.0)
        rho_n = np.where(FR, np.clip(rh + (gr - (W0 * d0 + W1 * d1 + W2 * d2)) / Vd, 1e-3, 1e3), rh)
        step = np.maximum(np.maximum(np.abs(d0), np.abs(d1)), np.abs(d2))
        th_n, tx_n, ty_n = th + d0, txa + d1, tya + d2
        c_n = _cost_vec(th_n, tx_n, ty_n, rho_n, Y, Z, YS, ZS, VIS)
        acc = c_n < cst
        done = np.where(acc, ((cst - c_n) <= _FTOL * cst + 1e-30) | ((step < 1e-7) & (c_n > 0.5 * cst)),
                        np.abs(c_n - cst) <= 1e-9 * cst)
        th = np.where(acc, th_n, th)
        txa = np.where(acc, tx_n, txa)
        tya = np.where(acc, ty_n, tya)
        rh = np.where(acc, rho_n, rh)
        cst = np.where(acc, c_n, cst)
        lam = np.where(acc, lam * 0.2, lam * 8.0)
        done |= (lam > 1e10) | (c_n < 1e-28)
        if near is not None:
            nr = (np.abs(th - n0) < _NEAR) & (np.abs(txa - n1) < _NEAR) & (np.abs(tya - n2) < _NEAR)
            cst = np.where(nr, np.inf, cst)
            done |= nr
        last = it == max_iter - 1
        if done.any() or last:
            out = act if last else act[done]
            sel = slice(None) if last else done
            th_o[out], tx_o[out], ty_o[out], cost_o[out] = th[sel], txa[sel], tya[sel], cst[sel]
            rho_o[:, out] = rh[:, sel]
            conv_o[out] = done[sel]
            if last:
                break
            keep = ~done
            act = act[keep]
            if act.size == 0:
                break
            th, txa, tya, cst, lam = th[keep], txa[keep], tya[keep], cst[keep], lam[keep]
            if near is not None:
                n0, n1, n2 = n0[keep], n1[keep], n2[keep]
            rh, Y, Z, YS, ZS, VIS, FR = (a_.compress(keep, axis=1) for a_ in (rh, Y, Z, YS, ZS, VIS, FR))
    return th_o, tx_o, ty_o, rho_o, cost_o, conv_o


def _rot_cost_vec(theta, y, z, ys, zs, vis):
    """Vectorised :func:`_rot_cost_single`."""
    c, s = np.cos(theta), np.sin(theta)
    D = c - ys * s
    pos = D > 1e-9
    Ds = np.where(pos, D, 1.0)
    ry = y - (s + ys * c) / Ds
    rz = z - zs / Ds
    tot = _s0(np.where(vis, ry * ry + rz * rz, 0.0))
    return np.where((~pos & vis).any(0), np.inf, tot)


def _rot_lm_vec(theta, y, z, ys, zs, vis, max_iter):
    """Vectorised :func:`_rot_lm_single` (rows that stop are frozen)."""
    th = theta.copy()
    cost = _rot_cost_vec(th, y, z, ys, zs, vis)
    act = np.isfinite(cost)
    with np.errstate(all="ignore"):
        for _ in range(max_iter):
            if not act.any():
                break
            c, s = np.cos(th), np.sin(th)
            Q = c - ys * s
            iD = 1.0 / np.where(vis & act, Q, 1.0)
            yh = (s + ys * c) * iD
            zh = zs * iD
            J0 = 1.0 + yh * yh
            J1 = zh * yh
            H = _s0(np.where(vis, J0 * J0 + J1 * J1, 0.0))
            g = _s0(np.where(vis, J0 * (y - yh) + J1 * (z - zh), 0.0))
            d = g / np.where(act, H, 1.0)
            th_n = th + d
            c_n = _rot_cost_vec(th_n, y, z, ys, zs, vis)
            acc = act & (c_n < cost)
            stop = ~acc | (np.abs(d) < 1e-12) | (cost - c_n <= _FTOL * cost)
            th = np.where(acc, th_n, th)
            cost = np.where(acc, c_n, cost)
            act &= ~stop
    return th, cost


def _select_rotation_vec(cost_p, cost_r, n, o):
    """Vectorised :func:`_select_rotation`."""
    s2 = 2.0 * o.noise_sigma * o.noise_sigma if o.noise_sigma is not None else 0.0
    s2 = np.maximum(s2, cost_p / (n - 2))
    z = _select_z(o)
    q = _vm(lambda k: _chi2_quantile(k, z), n + 1)
    return cost_r - cost_p <= q * s2


def _estimate_vec(m, ms, vis_b, prev, refine, o) -> MotionEstimateBatch:
    """Vectorised :func:`_estimate_single` (inputs as cleaned by :func:`_as_batch`)."""
    B, N, _ = m.shape
    y, z = np.ascontiguousarray(m[..., 0].T), np.ascontiguousarray(m[..., 1].T)
    ys, zs = np.ascontiguousarray(ms[..., 0].T), np.ascontiguousarray(ms[..., 1].T)
    vis = np.ascontiguousarray(vis_b.T)
    use = vis & (np.abs(z) >= o.z_min) & (np.abs(zs) >= o.z_min)
    n_vis, n_use = vis.sum(0), use.sum(0)
    has_prev = np.isfinite(prev)
    status = np.full(B, STATUS_OK, np.int8)
    reason = np.zeros(B, np.int8)
    out_theta = np.where(has_prev, prev, 0.0)
    out_t = np.zeros((B, 2))
    out_r0 = np.zeros(B, np.intp)
    out_rho = np.zeros((B, N))
    out_res = np.full(B, np.inf)
    out_model = np.zeros(B, np.int8)
    few = n_use < 2
    status[few] = STATUS_INSUFFICIENT
    reason[few] = np.where(n_vis[few] < 2, 1, 2)
    g = np.flatnonzero(~few)
    if g.size == 0:
        return MotionEstimateBatch(out_theta, out_t, out_r0, out_rho, out_res, status, reason, out_model)
    # from here on: the rows with at least two usable points
    y, z, ys, zs, vis, use = (a_.take(g, axis=1) for a_ in (y, z, ys, zs, vis, use))
    n_vis, n_use, prev_g, has_prev_g = n_vis[g], n_use[g], prev[g], has_prev[g]
    G = g.size
    col = np.arange(G)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(use, zs / np.where(use, z, 1.0), 0.0)
    score = np.where(use, np.minimum(np.abs(z), np.abs(zs)), -1.0)
    order = np.argsort(-score, axis=0, kind="stable")
    r0 = order[0]
    theta0, ratio, (a2, b2, c2), theta_mn = _cf_vec(r0, y, ys, q, use)
    free = vis.copy()
    free[r0, col] = False

    def rot_fit(rows):
        # (the previous code let invisible points add cos(0) = 1 to the sum: a bias to 0)
        v = vis.take(rows, axis=1)
        ang = np.where(v, _vm(math.atan, y.take(rows, axis=1)) - _vm(math.atan, ys.take(rows, axis=1)), 0.0)
        return _vm(math.atan2, _s0(np.where(v, np.sin(ang), 0.0)),
                   _s0(np.where(v, np.cos(ang), 0.0)))

    st = np.full(G, STATUS_OK, np.int8)
    rs = np.zeros(G, np.int8)
    two = n_use == 2
    theta_cf = theta0.copy()
    root_far = np.zeros(G)
    theta_rot = np.full(G, np.nan)
    pure_rot = np.zeros(G, bool)
    tw = np.flatnonzero(two)
    if tw.size:
        u = use.take(tw, axis=1)
        yt, yst = y.take(tw, axis=1), ys.take(tw, axis=1)
        rng_y = np.where(u, yt, -np.inf).max(0) - np.where(u, yt, np.inf).min(0)
        rng_ys = np.where(u, yst, -np.inf).max(0) - np.where(u, yst, np.inf).min(0)
        a_, b_, c_ = a2[tw], b2[tw], c2[tw]
        rr = _vm(math.hypot, a_, b_)
        vl = ((rng_y < o.tol_vert) & (rng_ys < o.tol_vert)) | (rr <= 1e-14)
        phi = _vm(math.atan2, a_, b_)
        dd = _vm(math.acos, np.clip(-c_ / np.where(rr > 0, rr, 1.0), -1.0, 1.0))
        ra, rb = _wrapv(phi + dd), _wrapv(phi - dd)
        ref_ang = np.where(has_prev_g[tw], prev_g[tw], 0.0)
        pa = np.abs(_wrapv(ra - ref_ang)) <= np.abs(_wrapv(rb - ref_ang))
        theta_cf[tw] = np.where(pa, ra, rb)
        root_far[tw] = np.where(pa, rb, ra)
        st[tw[n_vis[tw] == 2]] = STATUS_TWO_POINT
        st[tw[vl]], rs[tw[vl]] = STATUS_DEGENERATE, 3
    rk = np.flatnonzero(~two & (ratio < o.tol_rank))
    if rk.size:
        theta_rot[rk] = rot_fit(rk)
        rc = _cost_vec(theta_rot[rk], np.zeros(rk.size), np.zeros(rk.size), np.ones((N, rk.size)),
                       y.take(rk, axis=1), z.take(rk, axis=1), ys.take(rk, axis=1), zs.take(rk, axis=1), vis.take(rk, axis=1))
        pr = np.sqrt(rc / np.maximum(2 * n_vis[rk], 1)) < o.noise_tol
        pure_rot[rk] = pr
        theta_cf[rk[pr]] = theta_rot[rk[pr]]
        st[rk[~pr]], rs[rk[~pr]] = STATUS_DEGENERATE, 4
    status[g], reason[g] = st, rs
    ok = np.flatnonzero(st <= STATUS_TWO_POINT)
    if ok.size == 0:
        return MotionEstimateBatch(out_theta, out_t, out_r0, out_rho, out_res, status, reason, out_model)
    if ok.size < G:  # keep the answered rows only
        sel = lambda a_: a_.take(ok, axis=-1)  # noqa: E731
        y, z, ys, zs, vis, use, q, free, order = map(sel, (y, z, ys, zs, vis, use, q, free, order))
        r0, theta0, ratio, theta_mn, theta_cf, root_far, theta_rot, pure_rot, two, st, n_vis, \
            n_use, prev_g, has_prev_g = map(sel, (r0, theta0, ratio, theta_mn, theta_cf, root_far,
                                                  theta_rot, pure_rot, two, st, n_vis, n_use,
                                                  prev_g, has_prev_g))
    model_g = np.zeros(ok.size, np.int8)
    if refine:
        tx, ty, rho = _init_vec(theta_cf, y, ys, q, use, r0)
        theta, tx, ty, rho, cost, conv = _lm_vec(theta_cf, tx, ty, rho, y, z, ys, zs, vis, free,
                                                 o.max_iter)
        doubt = (st != STATUS_TWO_POINT) & (
            ~conv | (np.abs(_wrapv(theta - theta_cf)) > o.doubt_dtheta) | (ratio < o.doubt_ratio)
            | ~np.isfinite(cost) | two)
        d = np.flatnonzero(doubt)
        if d.size:
            starts = []
            for k in range(1, o.n_refs):
                thk = theta_cf[d].copy()
                more = np.flatnonzero(n_use[d] > k + 1)
                if more.size:
                    dk = d[more]
                    thk[more] = _cf_vec(order[min(k, N - 1), dk], y.take(dk, axis=1), ys.take(dk, axis=1), q.take(dk, axis=1),
                                        use.take(dk, axis=1))[0]
                starts.append(thk)
            rot = theta_rot[d].copy()
            miss = np.flatnonzero(np.isnan(rot) & ~two[d])
            if miss.size:
                rot[miss] = rot_fit(d[miss])
            starts.append(np.where(two[d], root_far[d], rot))
            starts.append(np.where(has_prev_g[d], prev_g[d], theta_mn[d]))
            S = len(starts)
            th_s = np.stack(starts)  # (S, nd)
            run = th_s != theta_cf[d]  # a start equal to the first repeats its run exactly
            ks, js = np.nonzero(run)
            rows = d[js]
            cost_s = np.full((S, d.size), np.inf)
            if rows.size:
                ts = th_s[ks, js]
                sub = lambda a_: a_.take(rows, axis=1)  # noqa: E731
                Y, Z, YS, ZS, VIS, USE, Q, FREE = map(sub, (y, z, ys, zs, vis, use, q, free))
                tx_s, ty_s, rho_s = _init_vec(ts, Y, YS, Q, USE, r0[rows])
                ts, tx_s, ty_s, rho_s, c_s, _ = _lm_vec(ts, tx_s, ty_s, rho_s, Y, Z, YS, ZS, VIS,
                                                        FREE, o.max_iter,
                                                        (np.where(conv[rows], theta[rows], np.nan),
                                                         tx[rows], ty[rows]))
                cost_s[ks, js] = np.where(np.isfinite(c_s), c_s, np.inf)
                pos = np.full((S, d.size), -1)
                pos[ks, js] = np.arange(rows.size)
                best = np.argmin(cost_s, axis=0)
                cb = cost_s[best, np.arange(d.size)]
                better = np.flatnonzero(cb < cost[d])
                if better.size:
                    pb = pos[best[better], better]
                    db = d[better]
                    theta[db], tx[db], ty[db], cost[db] = ts[pb], tx_s[pb], ty_s[pb], c_s[pb]
                    rho[:, db] = rho_s[:, pb]
        fail = np.flatnonzero(~np.isfinite(cost))
        if fail.size:
            sub = lambda a_: a_.take(fail, axis=-1)  # noqa: E731
            tf = theta_cf[fail]
            txf, tyf, rhof = _init_vec(tf, *map(sub, (y, ys, q, use, r0)))
            theta[fail], tx[fail], ty[fail], rho[:, fail] = tf, txf, tyf, rhof
            cost[fail] = _cost_vec(tf, txf, tyf, rhof, *map(sub, (y, z, ys, zs, vis)))
        if o.model_selection:
            cand = np.flatnonzero((st == STATUS_OK) & (n_vis >= 3) & np.isfinite(cost))
            if cand.size:
                sub = lambda a_: a_.take(cand, axis=-1)  # noqa: E731
                th0 = theta_rot[cand].copy()
                miss = np.flatnonzero(np.isnan(th0))
                if miss.size:
                    th0[miss] = rot_fit(cand[miss])
                th_r, cost_r = _rot_lm_vec(th0, *map(sub, (y, z, ys, zs, vis)), o.max_iter)
                with np.errstate(invalid="ignore"):
                    pick = np.isfinite(cost_r) & _select_rotation_vec(cost[cand], cost_r, n_vis[cand], o)
                rsel = cand[pick]
                theta[rsel], tx[rsel], ty[rsel], cost[rsel] = th_r[pick], 0.0, 0.0, cost_r[pick]
                rho[:, rsel] = 1.0
                model_g[rsel] = MODEL_ROTATION
    else:
        theta = theta_cf
        tx, ty, rho = _init_vec(theta, y, ys, q, use, r0)
        tx, ty = np.where(pure_rot, 0.0, tx), np.where(pure_rot, 0.0, ty)
        cost = _cost_vec(theta, tx, ty, rho, y, z, ys, zs, vis)
    fin = np.isfinite(cost)
    with np.errstate(invalid="ignore"):
        res = np.where(fin, np.sqrt(np.where(fin, cost, 0.0) / np.maximum(2 * n_vis, 1)), np.inf)
    res = np.where(np.isfinite(res), res, np.inf)
    rows = g[ok]
    out_theta[rows] = _wrapv(theta)
    out_t[rows, 0], out_t[rows, 1] = tx, ty
    out_r0[rows] = r0
    out_rho[rows] = np.where(vis, rho, 0.0).T
    out_res[rows] = res
    out_model[rows] = model_g
    return MotionEstimateBatch(out_theta, out_t, out_r0, out_rho, out_res, status, reason, out_model)
