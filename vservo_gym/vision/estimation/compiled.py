"""The estimator's one code path: numba-compiled, one problem per row of a batch.

:func:`estimate_rows` runs the pipeline of :mod:`vservo_gym.vision.estimation` (closed form,
multi-start Levenberg-Marquardt on (29), model selection, two-point roots) for every row
``b`` of ``(B, N, 2)`` inputs; a single estimate is a batch of one, so single and batched
answers are the same code.  Options arrive packed in a float64 vector (:func:`pack_options`).
"""
from __future__ import annotations

import math
import types
from collections import namedtuple

import numpy as np
from numba import prange

from vservo_gym.core.jit import njit

from vservo_gym.core.geometry import wrap_atan2
from vservo_gym.core.layout import Layout
from vservo_gym.vision.estimation.core import (
    MODEL_PLANAR, MODEL_ROTATION, REASON_AT_HORIZON, REASON_CURRENT_COLLAPSED, REASON_DESIRED_COLLAPSED,
    REASON_FEW_POINTS, REASON_NO_FIT, REASON_NONFINITE, REASON_OUTLIER, REASON_VERTICAL_LINE, REASON_VERTICAL_PLANE,
    STATUS_DEGENERATE,
    STATUS_INSUFFICIENT, STATUS_OK, STATUS_TWO_POINT, _select_z, spread_threshold,
)
from vservo_gym.vision.estimation.lm import RowPoints, _cost, _lm, _rot_lm

__all__ = ["estimate_rows", "estimate_row", "pack_options", "OPTIONS", "RefineStart", "RowPoints"]

#: the kernel's options vector (:func:`pack_options`): ``noise_sigma`` -1 for None, ``select_z``
#: the normal quantile of ``select_alpha``, ``min_spread`` the collapse threshold (:func:`spread_threshold`)
OPTIONS = Layout("z_min", "tol_rank", "tol_vert", "noise_tol", "max_iter", "n_refs", "doubt_dtheta", "doubt_ratio",
                 "model_selection", "noise_sigma", "select_z", "min_spread", "max_view", "outlier_residual")
O = OPTIONS.at  # a global namedtuple: numba compiles opt[O.max_iter] as opt[4]

#: what the closed form hands the refinement (:func:`_refine`): its angle ``theta_cf`` and
#: sigma ratio (28), two usable points (``two``, the far root ``root_far``), the status so far,
#: the pure-rotation fit (``has_rot``, ``theta_rot``), the minimum-norm angle ``theta_mn``, the
#: previous estimate (``has_prev``, ``prev``), the usable count ``n_use`` and the reference ``r0``
RefineStart = namedtuple("RefineStart", ("theta_cf", "ratio", "two", "status", "root_far", "theta_rot", "has_rot",
                                         "theta_mn", "prev", "has_prev", "n_use", "r0"))


def pack_options(o) -> np.ndarray:
    """:class:`~vservo_gym.vision.estimation.core.EstimatorOptions` as the kernel's vector (:data:`OPTIONS`)."""
    return OPTIONS.pack(z_min=o.z_min, tol_rank=o.tol_rank, tol_vert=o.tol_vert, noise_tol=o.noise_tol,
                        max_iter=o.max_iter, n_refs=o.n_refs, doubt_dtheta=o.doubt_dtheta, doubt_ratio=o.doubt_ratio,
                        model_selection=o.model_selection,
                        noise_sigma=-1.0 if o.noise_sigma is None else o.noise_sigma, select_z=_select_z(o),
                        min_spread=spread_threshold(o), max_view=o.max_view, outlier_residual=o.outlier_residual)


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
    sig = opt[O.noise_sigma]
    s2 = 2.0 * sig * sig if sig >= 0 else 0.0
    est = cost_p / (n - 2)
    if est > s2:
        s2 = est
    k = n + 1
    a = 2.0 / (9.0 * k)  # chi-square quantile by Wilson-Hilferty
    b = 1.0 - a + opt[O.select_z] * math.sqrt(a)
    return cost_r - cost_p <= k * (b * b * b) * s2


@njit(cache=True)
def _refine(start, pts, order, opt, rho, work):
    """Multi-start LM from the closed form (``start``, a :data:`RefineStart`) on the row's
    points ``pts`` (:data:`RowPoints`); ``order`` the references, best first; returns
    (theta, tx, ty, cost); rho filled."""
    theta_cf, ratio, two, status, root_far, theta_rot, has_rot, theta_mn, prev, has_prev, n_use, r0 = start
    y, z, ys, zs, q, use, vis = pts
    N = y.shape[0]
    max_iter = int(opt[O.max_iter])
    tx, ty = _init(theta_cf, y, ys, q, use, r0, rho)
    theta, tx, ty, cost, conv = _lm(theta_cf, tx, ty, rho, pts, r0, max_iter, (False, 0.0, 0.0, 0.0), work)
    doubt = status != STATUS_TWO_POINT and (
        not conv or abs(wrap_atan2(theta - theta_cf)) > opt[O.doubt_dtheta] or ratio < opt[O.doubt_ratio]
        or not math.isfinite(cost) or two)
    if not doubt:
        return theta, tx, ty, cost
    n_refs = int(opt[O.n_refs])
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
        th, rx, ry, c, _ = _lm(th_s, sx, sy, rho_s, pts, r0, max_iter, (conv, theta, tx, ty), work)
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
    if (yhi - ylo < opt[O.tol_vert] and yhis - ylos < opt[O.tol_vert]) or rr <= 1e-14:
        return True, 0.0, 0.0
    phi = math.atan2(a2, b2)
    v = -c2 / (rr if rr > 0 else 1.0)
    dd = math.acos(-1.0 if v < -1.0 else (1.0 if v > 1.0 else v))
    root_a, root_b = wrap_atan2(phi + dd), wrap_atan2(phi - dd)
    if abs(wrap_atan2(root_a - ref_ang)) <= abs(wrap_atan2(root_b - ref_ang)):
        return False, root_a, root_b
    return False, root_b, root_a


@njit(cache=True)
def _spread(a, b, vis):
    """Extent of the visible points of one image: the larger of the ranges of ``a`` and ``b``."""
    alo, ahi, blo, bhi = np.inf, -np.inf, np.inf, -np.inf
    for j in range(a.shape[0]):
        if vis[j]:
            alo, ahi, blo, bhi = min(alo, a[j]), max(ahi, a[j]), min(blo, b[j]), max(bhi, b[j])
    return max(ahi - alo, bhi - blo)


@njit(cache=True)
def _screen(y, z, ys, zs, vis, opt, use, q, score):
    """Points usable by the closed form (``use``, ``q = z*/z``, reference ``score``) and the
    failures found before any fit: (n_vis, n_use, status, reason), reason 0 if none."""
    zmin = opt[O.z_min]
    n_vis = n_use = 0
    for j in range(y.shape[0]):
        use[j] = vis[j] and abs(z[j]) >= zmin and abs(zs[j]) >= zmin
        n_vis += vis[j]
        n_use += use[j]
        if use[j]:
            q[j] = zs[j] / z[j]
        score[j] = -min(abs(z[j]), abs(zs[j])) if use[j] else 1.0
    if n_vis < 2:
        return n_vis, n_use, STATUS_INSUFFICIENT, REASON_FEW_POINTS
    if n_use < 2:
        return n_vis, n_use, STATUS_INSUFFICIENT, REASON_AT_HORIZON
    # an image collapsed to (nearly) one point fixes no geometry, yet LM would fit it "ok"
    if _spread(ys, zs, vis) < opt[O.min_spread]:
        return n_vis, n_use, STATUS_DEGENERATE, REASON_DESIRED_COLLAPSED
    if _spread(y, z, vis) < opt[O.min_spread]:
        return n_vis, n_use, STATUS_DEGENERATE, REASON_CURRENT_COLLAPSED
    return n_vis, n_use, STATUS_OK, 0


@njit(cache=True)
def _finish(theta, tx, ty, r0, cost, status, model, n_vis, vis, rho, fallback):
    """The answer as :func:`_estimate_one` returns it, or a ``degenerate`` one where any output
    is not finite (overflow, or no fit keeps every point in front of the camera): status ok
    promises finite outputs."""
    residual = math.sqrt(cost / max(2 * n_vis, 1)) if math.isfinite(cost) else math.inf
    reason = 0 if math.isfinite(theta) and math.isfinite(tx) and math.isfinite(ty) else REASON_NONFINITE
    for j in range(rho.shape[0]):
        if not vis[j]:
            rho[j] = 0.0
        elif not math.isfinite(rho[j]):
            reason = REASON_NONFINITE
    if reason == 0 and not math.isfinite(residual):
        reason = REASON_NO_FIT
    if reason != 0:
        rho[:] = 0.0
        return fallback, 0.0, 0.0, 0, math.inf, STATUS_DEGENERATE, reason, MODEL_PLANAR
    return wrap_atan2(theta), tx, ty, r0, residual, status, 0, model


@njit(cache=True)
def _estimate_one(m, ms, visible, prev, refine, opt, rho, work):
    """One problem (row); returns (theta, tx, ty, ref_index, residual, status, reason, model),
    rho filled (0 where not visible)."""
    N = m.shape[0]
    y, z, ys, zs = m[:, 0], m[:, 1], ms[:, 0], ms[:, 1]
    vis = visible
    has_prev = math.isfinite(prev)
    fallback = prev if has_prev else 0.0
    use = np.empty(N, np.bool_)
    q, score = np.zeros(N), np.empty(N)
    rho[:] = 0.0
    n_vis, n_use, status, reason = _screen(y, z, ys, zs, vis, opt, use, q, score)
    if reason != 0:
        return fallback, 0.0, 0.0, 0, math.inf, status, reason, MODEL_PLANAR
    order = np.argsort(score, kind="mergesort")  # stable: best reference first
    r0 = order[0]
    theta0, ratio, a2, b2, c2, theta_mn = _closed_form(r0, y, ys, q, use)
    model = MODEL_PLANAR
    two = n_use == 2
    pure_rot, has_rot, theta_rot, root_far = False, False, 0.0, 0.0
    if two:
        degenerate, theta_cf, root_far = _two_point(y, ys, use, a2, b2, c2, prev if has_prev else 0.0, opt)
        if degenerate:
            return fallback, 0.0, 0.0, 0, math.inf, STATUS_DEGENERATE, REASON_VERTICAL_LINE, MODEL_PLANAR
        if n_vis == 2:
            status = STATUS_TWO_POINT
    else:
        theta_cf = theta0
        if ratio < opt[O.tol_rank]:  # n_use >= 3 here
            theta_rot, has_rot = _rot_fit(y, ys, vis), True
            ones = work[6]
            ones[:] = 1.0
            rot_cost = _cost(theta_rot, 0.0, 0.0, ones, y, z, ys, zs, vis)
            pure_rot = math.sqrt(rot_cost / max(2 * n_vis, 1)) < opt[O.noise_tol]
            if not pure_rot:
                return fallback, 0.0, 0.0, 0, math.inf, STATUS_DEGENERATE, REASON_VERTICAL_PLANE, MODEL_PLANAR
            theta_cf = theta_rot
    if refine:
        start = RefineStart(theta_cf, ratio, two, status, root_far, theta_rot, has_rot, theta_mn, prev, has_prev, n_use, r0)
        theta, tx, ty, cost = _refine(start, RowPoints(y, z, ys, zs, q, use, vis), order, opt, rho, work)
        if not math.isfinite(cost):
            theta = theta_cf
            tx, ty = _init(theta_cf, y, ys, q, use, r0, rho)
            cost = _cost(theta, tx, ty, rho, y, z, ys, zs, vis)
        if opt[O.model_selection] != 0 and status == STATUS_OK and n_vis >= 3 and math.isfinite(cost):
            th_r, cost_r = _rot_lm(theta_rot if has_rot else _rot_fit(y, ys, vis), y, z, ys, zs, vis,
                                   int(opt[O.max_iter]))
            if math.isfinite(cost_r) and _select_rotation(cost, cost_r, n_vis, opt):
                theta, tx, ty, cost, model = th_r, 0.0, 0.0, cost_r, MODEL_ROTATION
                rho[:] = 1.0
    else:
        theta = theta_cf
        tx, ty = _init(theta, y, ys, q, use, r0, rho)
        if pure_rot:
            tx = ty = 0.0
        cost = _cost(theta, tx, ty, rho, y, z, ys, zs, vis)
    return _finish(theta, tx, ty, r0, cost, status, model, n_vis, vis, rho, fallback)


@njit(cache=True)
def _worst_point(theta, tx, ty, rho, m, ms, vis):
    """The largest reprojection residual ``|(y, z) - predicted|`` of (29) over the visible
    points (inf where one is not in front of the camera)."""
    c, s = math.cos(theta), math.sin(theta)
    worst = 0.0
    for j in range(m.shape[0]):
        if vis[j]:
            D = c - ms[j, 0] * s + rho[j] * tx
            if D <= 1e-9:
                return math.inf
            worst = max(worst, math.hypot(m[j, 0] - (s + ms[j, 0] * c + rho[j] * ty) / D, m[j, 1] - ms[j, 1] / D))
    return worst


@njit(cache=True)
def _fits(ans, rho, m, ms, vis, prev, refine, opt, tmp, work):
    """Whether every visible point lies within ``outlier_residual`` of the answer ``ans`` (rho
    its depth ratios), or, for the rotation model (whose residuals also hold the translation it
    leaves out: 0.01-0.02 near the goal at 2 px of noise), of the planar fit."""
    lim = opt[O.outlier_residual]
    if not _worst_point(ans[0], ans[1], ans[2], rho, m, ms, vis) > lim:
        return True
    if ans[7] != MODEL_ROTATION:
        return False
    planar = opt.copy()
    planar[O.model_selection] = 0.0
    p = _estimate_one(m, ms, vis, prev, refine, planar, tmp, work)
    return p[5] == STATUS_OK and not _worst_point(p[0], p[1], p[2], tmp, m, ms, vis) > lim


@njit(cache=True)
def _estimate_checked(m, ms, vis, prev, refine, opt, rho, work):
    """:func:`_estimate_one` with the outlier test of ``outlier_residual`` (refined path): an ok
    answer with a point far off the fit is replaced by the one refit without a single point
    that fits the rest (``n >= 4``), else by ``degenerate`` (reason outlier).  ``m``, ``ms``,
    ``vis`` are the row's own copies (a left-out point is hidden and zeroed, then restored)."""
    ans = _estimate_one(m, ms, vis, prev, refine, opt, rho, work)
    N = m.shape[0]
    tmp = np.empty(N)
    if not refine or ans[5] != STATUS_OK or _fits(ans, rho, m, ms, vis, prev, refine, opt, tmp, work):
        return ans
    rho_j, rho_best = np.empty(N), np.empty(N)
    best, found = ans, 0
    if vis.sum() >= 4:
        for j in range(N):
            if not vis[j]:
                continue
            keep = (m[j, 0], m[j, 1], ms[j, 0], ms[j, 1])
            vis[j] = False
            m[j, 0] = m[j, 1] = ms[j, 0] = ms[j, 1] = 0.0
            a = _estimate_one(m, ms, vis, prev, refine, opt, rho_j, work)
            if a[5] == STATUS_OK and _fits(a, rho_j, m, ms, vis, prev, refine, opt, tmp, work):
                best, found = a, found + 1
                rho_best[:] = rho_j
            vis[j] = True
            m[j, 0], m[j, 1], ms[j, 0], ms[j, 1] = keep
    if found == 1:
        rho[:] = rho_best
        return best
    rho[:] = 0.0
    return prev if math.isfinite(prev) else 0.0, 0.0, 0.0, 0, math.inf, STATUS_DEGENERATE, REASON_OUTLIER, MODEL_PLANAR


def _rows(m, ms, vis, prev, refine, opt, theta, t, ref, rho, residual, status, reason, model):
    B, N = vis.shape
    for b in prange(B):
        work = np.empty((8, N))
        mb, msb, vb = np.empty((N, 2)), np.empty((N, 2)), np.empty(N, np.bool_)
        lim = opt[O.max_view]
        for j in range(N):  # rows not finite or outside any field of view count as not visible; invisible rows enter as 0
            ok = vis[b, j] and abs(m[b, j, 0]) <= lim and abs(m[b, j, 1]) <= lim and \
                abs(ms[b, j, 0]) <= lim and abs(ms[b, j, 1]) <= lim
            vb[j] = ok
            for d in range(2):
                mb[j, d] = m[b, j, d] if ok else 0.0
                msb[j, d] = ms[b, j, d] if ok else 0.0
        th, tx, ty, r0, res, st, rs, md = _estimate_checked(mb, msb, vb, prev[b], refine, opt, rho[b], work)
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
