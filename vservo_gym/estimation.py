"""Planar two-view motion estimation (Section III of Zhang, Fang, Liu, T-RO 2011).

Frames as in :mod:`vservo_gym.camera` (x forward, y left, z up).  The estimator returns
the paper's ``theta`` of Eq. (7), ``P = R(theta) P* + T``, which is **minus the heading**
``h`` of the current camera in ``F*``, and the scaled translation ``T / X_ref*``.

Pipeline (all vectorised over a leading batch axis; the single-call API wraps B = 1):

1. Closed form, Eqs. (21)-(28): coefficients ``a_1j, b_1j, c_1j`` (22)-(24) over pairs
   ``(ref, j)``, the rank condition (28), least squares on ``[sin, cos]``, ``atan2``; the
   scaled translation from (15)-(16).  The reference point is the usable point with the
   largest ``min(|z|, |z*|)``, because ``z*/z`` enters every coefficient.
2. Levenberg-Marquardt on the reprojection error (29) in the current image over all
   visible points.  Eq. (29) has one ``T/X_i*`` per point; to make the unknowns consistent
   we use ``p = (theta, t_x, t_y, rho_j)`` with ``t = T / X_ref*`` and the depth ratios
   ``rho_j = X_ref* / X_j*`` (``rho_ref = 1``), so that by (11)-(12)
   ``y_j = (sin + y_j* cos + rho_j t_y) / D_j``, ``z_j = z_j* / D_j``,
   ``D_j = cos - y_j* sin + rho_j t_x``.  The normal equations are reduced to 3x3 by the
   Schur complement of the (diagonal) depth-ratio block.  LM starts from several
   ``theta`` guesses (closed forms with the three best reference points, the pure-rotation
   fit, ``prev_theta``) and keeps the lowest cost: one start leaves a heavy error tail.
3. Two points (25)-(26): both roots; the one nearest ``prev_theta`` (angle-wrapped) is
   kept, or the one nearer 0 without ``prev_theta``.

Degeneracies (status codes, :data:`STATUS_NAMES`): fewer than 2 finite visible points, or
fewer than 2 with ``|z|, |z*| >= z_min`` -> ``"insufficient"``; two points on one vertical
line (Property 1) or the rank condition (28) failing while the pure-rotation model does not
fit (Property 2, one vertical plane) -> ``"degenerate"``.  Zero translation makes (28)
rank 1 too; it is recognised by the pure-rotation fit (``y = tan(theta + atan y*)``) and
reported ``"ok"``.  Non-finite input rows are treated as not visible (no ValueError;
they can lead to ``"insufficient"``).  When the status is not ok/two_point, ``theta`` is
``prev_theta`` if given else 0.0, ``t_scaled`` is 0, ``depth_ratios`` 0 and ``residual``
``inf``: never NaN.

Example::

    >>> import numpy as np
    >>> from vservo_gym.camera import points_in_camera, normalize
    >>> P_star = np.array([[2., .3, -.4], [2.5, -.2, .3], [3., .1, -.2], [2.2, -.4, -.5]])
    >>> pose = np.array([-1.0, 0.2, 0.3])
    >>> m, _ = normalize(points_in_camera(P_star, pose))
    >>> m_star, _ = normalize(P_star)
    >>> est = estimate_motion(m, m_star)
    >>> est.status, round(est.theta, 9)
    ('ok', -0.3)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "STATUS_OK", "STATUS_TWO_POINT", "STATUS_DEGENERATE", "STATUS_INSUFFICIENT",
    "STATUS_NAMES", "REASONS", "EstimatorOptions", "MotionEstimate", "MotionEstimateBatch",
    "pair_coefficients", "two_point_roots", "predict_image", "closed_form_motion",
    "estimate_motion", "estimate_motion_batch",
]

STATUS_OK, STATUS_TWO_POINT, STATUS_DEGENERATE, STATUS_INSUFFICIENT = 0, 1, 2, 3
STATUS_NAMES: tuple[str, ...] = ("ok", "two_point", "degenerate", "insufficient")
#: Messages by reason code (``MotionEstimateBatch.reason``); 0 = nothing wrong.
REASONS: tuple[str, ...] = (
    "",
    "fewer than 2 finite visible points",
    "fewer than 2 points with |z| and |z*| >= z_min (points at the camera height)",
    "two points on one vertical line (Property 1): a_12 = b_12 = c_12 = 0",
    "rank condition (28) fails: points on one vertical plane (Property 2)",
)


@dataclass(frozen=True)
class EstimatorOptions:
    """Thresholds (normalized units unless said otherwise).

    z_min: points with ``|z|`` or ``|z*|`` below it are left out of the closed form (``z*/z``
        blows up); they still enter the LM reprojection error, which has no division by z.
    tol_rank: (28) fails when ``sigma_min / sigma_max`` of the stacked ``[a b]`` is below it.
    tol_vert: two points are on one vertical line when ``|y_1 - y_2|`` and
        ``|y_1* - y_2*|`` are both below it.
    noise_tol: RMS residual under which the pure-rotation model is accepted when (28) fails.
    max_iter: LM iterations; n_refs: reference points used for closed-form LM starts.
    doubt_dtheta, doubt_ratio: the first LM start (closed form, best reference) is doubtful,
        and the other starts are run, when LM moved theta by more than ``doubt_dtheta``
        rad, did not converge, or the sigma ratio of (28) is below ``doubt_ratio``.
    """

    z_min: float = 0.01
    tol_rank: float = 1e-9
    tol_vert: float = 1e-3
    noise_tol: float = 3e-3
    max_iter: int = 25
    n_refs: int = 3
    doubt_dtheta: float = 0.01
    doubt_ratio: float = 0.05


DEFAULT_OPTIONS = EstimatorOptions()


@dataclass(frozen=True)
class MotionEstimate:
    """One estimate.  ``theta`` = Eq. (7)'s angle (= -heading); ``t_scaled`` = ``(t_x, t_y)``
    of ``T / X_ref*``; ``depth_ratios[j]`` = ``X_ref* / X_j*`` (0 where not estimated);
    ``residual`` = RMS reprojection error (29) in normalized units (inf when not fitted)."""

    theta: float
    t_scaled: np.ndarray
    ref_index: int
    depth_ratios: np.ndarray
    residual: float
    status: str
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status in ("ok", "two_point")


@dataclass(frozen=True)
class MotionEstimateBatch:
    """Batched estimates: fields as :class:`MotionEstimate` with a leading axis B;
    ``status`` is an int code array (names in :data:`STATUS_NAMES`), ``reason`` indexes
    :data:`REASONS`."""

    theta: np.ndarray
    t_scaled: np.ndarray
    ref_index: np.ndarray
    depth_ratios: np.ndarray
    residual: np.ndarray
    status: np.ndarray
    reason: np.ndarray

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    def item(self, b: int) -> MotionEstimate:
        return MotionEstimate(
            theta=float(self.theta[b]), t_scaled=self.t_scaled[b].copy(),
            ref_index=int(self.ref_index[b]), depth_ratios=self.depth_ratios[b].copy(),
            residual=float(self.residual[b]), status=STATUS_NAMES[int(self.status[b])],
            message=REASONS[int(self.reason[b])],
        )


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def pair_coefficients(m: np.ndarray, m_star: np.ndarray, i: int) -> tuple[np.ndarray, ...]:
    """Coefficients ``a_ij, b_ij, c_ij`` of Eqs. (22)-(24) for the pairs ``(i, j)``, all j.

    ``a sin(theta) + b cos(theta) + c = 0`` (21) holds for the true theta.  Needs
    ``z_i, z_j != 0``; the entry ``j = i`` is 0.
    """
    m, m_star = np.asarray(m, float), np.asarray(m_star, float)
    q = m_star[:, 1] / m[:, 1]
    y, ys = m[:, 0], m_star[:, 0]
    a = q[i] * (y[i] * ys + 1.0) - q * (ys[i] * y + 1.0)
    b = q * (y - ys[i]) - q[i] * (y[i] - ys)
    c = (y[i] - y) * q[i] * q + (ys[i] - ys)
    return a, b, c


def two_point_roots(a: float, b: float, c: float) -> tuple[float, float]:
    """Both roots of ``a sin + b cos + c = 0`` (25) with (26): ``theta = phi +- acos(-c/r)``,
    ``r = hypot(a, b)``, ``phi = atan2(a, b)`` (``-c/r`` clipped to [-1, 1] under noise)."""
    r = np.hypot(a, b)
    phi = np.arctan2(a, b)
    d = np.arccos(np.clip(-c / r, -1.0, 1.0)) if r > 0 else 0.0
    return float(_wrap(phi + d)), float(_wrap(phi - d))


def predict_image(theta: np.ndarray, t_scaled: np.ndarray, depth_ratios: np.ndarray,
                  m_star: np.ndarray) -> np.ndarray:
    """Current normalized ``(y, z)`` predicted by Eqs. (11)-(12) with ``T/X_j* = rho_j t``.

    Shapes: theta ``(...)``, t_scaled ``(..., 2)``, depth_ratios ``(..., N)``,
    m_star ``(..., N, 2)``.
    """
    theta = np.asarray(theta, float)[..., None]
    t = np.asarray(t_scaled, float)
    rho = np.asarray(depth_ratios, float)
    c, s = np.cos(theta), np.sin(theta)
    ys, zs = m_star[..., 0], m_star[..., 1]
    D = c - ys * s + rho * t[..., 0:1]
    return np.stack([(s + ys * c + rho * t[..., 1:2]) / D, zs / D], axis=-1)


# ----------------------------------------------------------------------------- internals
def _take(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    return np.take_along_axis(a, idx[:, None], axis=1)[:, 0]


def _closed_form_theta(y, ys, q, use, r):
    """LS of (27) over pairs (r, j); returns theta, sigma ratio of (28), the summed pair
    (a, b, c) (the single pair when only two points are usable) and the min-norm theta."""
    qi, yi, ysi = _take(q, r)[:, None], _take(y, r)[:, None], _take(ys, r)[:, None]
    a = qi * (yi * ys + 1.0) - q * (ysi * y + 1.0)
    b = q * (y - ysi) - qi * (yi - ys)
    c = (yi - y) * qi * q + (ysi - ys)
    w = use.copy()
    np.put_along_axis(w, r[:, None], False, axis=1)
    a, b, c = a * w, b * w, c * w
    M11, M12, M22 = (a * a).sum(1), (a * b).sum(1), (b * b).sum(1)
    r1, r2 = -(a * c).sum(1), -(b * c).sum(1)
    det = M11 * M22 - M12 * M12
    half_tr = 0.5 * (M11 + M22)
    disc = np.sqrt(np.maximum(0.25 * (M11 - M22) ** 2 + M12 * M12, 0.0))
    lmax = half_tr + disc
    with np.errstate(divide="ignore", invalid="ignore"):
        good = det > 0
        xi1 = np.where(good, (M22 * r1 - M12 * r2) / np.where(good, det, 1.0), 0.0)
        xi2 = np.where(good, (M11 * r2 - M12 * r1) / np.where(good, det, 1.0), 1.0)
        # dominant right singular vector of the stacked [a b]
        ev = np.stack([M12, lmax - M11], -1)
        ev_alt = np.stack([lmax - M22, M12], -1)
        ev = np.where((np.abs(ev).sum(-1) > np.abs(ev_alt).sum(-1))[:, None], ev, ev_alt)
        nrm = np.hypot(ev[:, 0], ev[:, 1])
        ev = np.where((nrm > 0)[:, None], ev / np.where(nrm > 0, nrm, 1.0)[:, None], [1.0, 0.0])
        # sigma ratio of (28) from the projections themselves (no cancellation in M)
        p_par = a * ev[:, 0:1] + b * ev[:, 1:2]
        p_perp = b * ev[:, 0:1] - a * ev[:, 1:2]
        s_par = np.sqrt((p_par * p_par).sum(1))
        ratio = np.where(s_par > 0, np.sqrt((p_perp * p_perp).sum(1)) / np.where(s_par > 0, s_par, 1.0), 0.0)
        # min-norm solution along the dominant direction (exact for pure rotation)
        proj = np.where(lmax > 0, (ev[:, 0] * r1 + ev[:, 1] * r2) / np.where(lmax > 0, lmax, 1.0), 0.0)
    theta = np.arctan2(xi1, xi2)
    theta_mn = np.arctan2(proj * ev[:, 0], proj * ev[:, 1])
    return theta, ratio, (a.sum(1), b.sum(1), c.sum(1)), theta_mn


def _translation(theta, y, ys, q, k):
    """``T / X_k*`` from Eqs. (15)-(16) at point k (per batch element)."""
    c, s = np.cos(theta), np.sin(theta)
    qk, yk, ysk = _take(q, k), _take(y, k), _take(ys, k)
    return np.stack([qk - c + ysk * s, yk * qk - s - ysk * c], -1)


def _init_from_theta(theta, y, ys, q, use, r):
    """Full LM start from a theta guess: t at the reference (15)-(16), rho_j by projecting
    each point's own ``T/X_j*`` on ``t``."""
    t = _translation(theta, y, ys, q, r)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    tj = np.stack([q - c + ys * s, y * q - s - ys * c], -1)
    tt = (t * t).sum(-1)[:, None]
    rho = np.where(use & (tt > 1e-12), (tj * t[:, None, :]).sum(-1) / np.maximum(tt, 1e-12), 1.0)
    rho = np.clip(rho, 0.05, 20.0)
    np.put_along_axis(rho, r[:, None], 1.0, axis=1)
    return t, rho


def _cost(theta, t, rho, y, z, ys, zs, w):
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    D = c - ys * s + rho * t[:, 0:1]
    N = s + ys * c + rho * t[:, 1:2]
    bad = ((D <= 1e-9) & w).any(1)
    D = np.where(D > 1e-9, D, 1.0)
    ry, rz = (y - N / D) * w, (z - zs / D) * w
    return np.where(bad, np.inf, (ry * ry + rz * rz).sum(1))


def _lm_step(theta, t, rho, lam, y, z, ys, zs, wf, free):
    """One damped Gauss-Newton step (Schur complement of the rho block); returns the
    candidate parameters and the step size."""
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    tx, ty = t[:, 0:1], t[:, 1:2]
    D = c - ys * s + rho * tx
    iD = wf / np.where(D > 1e-9, D, 1.0)  # visibility weight folded into 1/D
    yh = (s + ys * c + rho * ty) * iD
    zh = zs * iD
    r = np.concatenate([y * wf - yh, z * wf - zh], 1)  # (B, 2N)
    dD = -s - ys * c
    # Jacobian of (11)-(12) w.r.t. (theta, tx, ty); rows y_1..y_N, z_1..z_N
    J = np.empty(r.shape + (3,))
    n = y.shape[1]
    J[:, :n, 0] = (c - ys * s) * iD - yh * dD * iD
    J[:, :n, 1] = -yh * rho * iD
    J[:, :n, 2] = rho * iD
    J[:, n:, 0] = -zh * dD * iD
    J[:, n:, 1] = -zh * rho * iD
    J[:, n:, 2] = 0.0
    Jry = (ty * iD - yh * tx * iD) * free
    Jrz = -zh * tx * iD * free
    Jt = J.transpose(0, 2, 1)
    U = Jt @ J
    gg = (Jt @ r[..., None])[..., 0]
    W = J[:, :n] * Jry[..., None] + J[:, n:] * Jrz[..., None]  # (B, N, 3)
    V = Jry * Jry + Jrz * Jrz
    gr = Jry * r[:, :n] + Jrz * r[:, n:]
    l1 = lam[:, None]
    Vd = V * (1.0 + l1) + l1 * 1e-9 + (~free)
    dgU = U[:, [0, 1, 2], [0, 1, 2]]
    Wv = W / Vd[..., None]
    S = U - Wv.transpose(0, 2, 1) @ W
    S[:, [0, 1, 2], [0, 1, 2]] += lam[:, None] * (dgU + 1e-9)
    rhs = gg - (Wv * gr[..., None]).sum(1)
    dg = np.linalg.solve(S, rhs[..., None])[..., 0]
    dr = (gr - (W @ dg[..., None])[..., 0]) / Vd * free
    step = np.abs(dg).max(1)  # rho may crawl along flat directions: judge (theta, t)
    return theta + dg[:, 0], t + dg[:, 1:], np.clip(rho + dr, 1e-3, 1e3), step


def _lm(theta, t, rho, y, z, ys, zs, w, free, max_iter):
    """Vectorised LM on (29); iterates only on the problems not yet converged.

    ``w`` (B, N) visibility, ``free`` (B, N) where rho_j is a free parameter.
    """
    theta, t, rho = theta.copy(), t.copy(), rho.copy()
    lam = np.full(theta.shape[0], 1e-4)
    cost = _cost(theta, t, rho, y, z, ys, zs, w)
    act = np.flatnonzero(np.isfinite(cost))
    wf = w.astype(float)
    for _ in range(max_iter):
        if act.size == 0:
            break
        th_a, t_a, rho_a, c_a, l_a = theta[act], t[act], rho[act], cost[act], lam[act]
        data = (y[act], z[act], ys[act], zs[act])
        th_n, t_n, rho_n, step = _lm_step(th_a, t_a, rho_a, l_a, *data, wf[act], free[act])
        c_n = _cost(th_n, t_n, rho_n, *data, w[act])
        acc = c_n < c_a
        theta[act] = np.where(acc, th_n, th_a)
        t[act] = np.where(acc[:, None], t_n, t_a)
        rho[act] = np.where(acc[:, None], rho_n, rho_a)
        cost[act] = np.where(acc, c_n, c_a)
        l_a = np.where(acc, l_a * 0.2, l_a * 8.0)
        lam[act] = l_a
        # converged: tiny decrease, tiny step, or a rejection within rounding of the cost
        done = (acc & (((c_a - c_n) <= 1e-10 * c_a + 1e-30) | (step < 1e-7))) | (
            ~acc & (np.abs(c_n - c_a) <= 1e-9 * c_a)) | (l_a > 1e10) | (c_n < 1e-28)
        act = act[~done]
    conv = np.ones(theta.shape[0], bool)
    conv[act] = False
    return theta, t, rho, cost, conv


def _as_batch(m, m_star, visible, prev_theta):
    m = np.asarray(m, dtype=float)
    m_star = np.asarray(m_star, dtype=float)
    if m.ndim != 3 or m.shape[-1] != 2 or m_star.shape != m.shape:
        raise ValueError(f"m and m_star must both have shape (B, N, 2), got {m.shape}, {m_star.shape}")
    B, N, _ = m.shape
    vis = np.ones((B, N), bool) if visible is None else np.asarray(visible, bool)
    if vis.shape != (B, N):
        raise ValueError(f"visible must have shape {(B, N)}, got {vis.shape}")
    prev = np.full(B, np.nan) if prev_theta is None else np.broadcast_to(
        np.asarray(prev_theta, float), (B,)).copy()
    vis = vis & np.isfinite(m).all(-1) & np.isfinite(m_star).all(-1)
    m = np.where(vis[..., None], m, 0.0)
    m_star = np.where(vis[..., None], m_star, 0.0)
    return m, m_star, vis, prev


def estimate_motion_batch(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray | None = None,
                          prev_theta: np.ndarray | None = None, *, refine: bool = True,
                          options: EstimatorOptions = DEFAULT_OPTIONS) -> MotionEstimateBatch:
    """Vectorised estimator over a leading axis B (see the module docstring).

    Args:
        m, m_star: ``(B, N, 2)`` normalized ``(y, z)`` in the current / desired image.
        visible: ``(B, N)`` bool (default all); non-finite rows are treated as invisible.
        prev_theta: ``(B,)`` previous estimates, NaN meaning none (or None).
        refine: False returns the closed form of Eqs. (22)-(28), (15)-(16) only.
    """
    o = options
    m, ms, vis, prev = _as_batch(m, m_star, visible, prev_theta)
    B, N, _ = m.shape
    y, z, ys, zs = m[..., 0], m[..., 1], ms[..., 0], ms[..., 1]
    use = vis & (np.abs(z) >= o.z_min) & (np.abs(zs) >= o.z_min)
    n_vis, n_use = vis.sum(1), use.sum(1)
    q = np.where(use, zs / np.where(use, z, 1.0), 0.0)
    has_prev = np.isfinite(prev)

    # references: usable points by decreasing min(|z|, |z*|)
    score = np.where(use, np.minimum(np.abs(z), np.abs(zs)), -1.0)
    order = np.argsort(-score, axis=1, kind="stable")
    r0 = order[:, 0]

    theta0, ratio, (a2, b2, c2), theta_mn = _closed_form_theta(y, ys, q, use, r0)
    # pure-rotation model: y = tan(theta + atan(y*)); mean angle over visible points
    ang = np.where(vis, np.arctan(y) - np.arctan(ys), 0.0)
    theta_rot = np.arctan2(np.sin(ang).sum(1), np.cos(ang).sum(1))
    zero_rho = np.ones((B, N))
    rot_rms = np.sqrt(_cost(theta_rot, np.zeros((B, 2)), zero_rho, y, z, ys, zs, vis)
                      / np.maximum(2 * n_vis, 1))

    status = np.full(B, STATUS_OK, np.int8)
    reason = np.zeros(B, np.int8)
    two = n_use == 2
    # Property 1 for the usable pair
    y_u = np.where(use, y, np.nan)
    ys_u = np.where(use, ys, np.nan)
    with np.errstate(invalid="ignore"):
        vline = two & ((np.nanmax(y_u, 1, initial=-np.inf) - np.nanmin(y_u, 1, initial=np.inf) < o.tol_vert)
                       & (np.nanmax(ys_u, 1, initial=-np.inf) - np.nanmin(ys_u, 1, initial=np.inf) < o.tol_vert)
                       | (np.hypot(a2, b2) <= 1e-14))
    rank_def = (n_use >= 3) & (ratio < o.tol_rank)
    pure_rot = rank_def & (rot_rms < o.noise_tol)
    # two usable points: both roots of (25)+(26), continuity with prev_theta
    rr = np.hypot(a2, b2)
    phi = np.arctan2(a2, b2)
    dd = np.arccos(np.clip(-c2 / np.where(rr > 0, rr, 1.0), -1.0, 1.0))
    root_a, root_b = _wrap(phi + dd), _wrap(phi - dd)
    ref_ang = np.where(has_prev, prev, 0.0)
    pick_a = np.abs(_wrap(root_a - ref_ang)) <= np.abs(_wrap(root_b - ref_ang))
    root_near = np.where(pick_a, root_a, root_b)
    root_far = np.where(pick_a, root_b, root_a)

    theta_cf = np.where(two, root_near, np.where(pure_rot, theta_rot, theta0))
    status[two & (n_vis == 2)] = STATUS_TWO_POINT
    status[vline] = STATUS_DEGENERATE
    reason[vline] = 3
    degenerate = rank_def & ~pure_rot
    status[degenerate] = STATUS_DEGENERATE
    reason[degenerate] = 4
    few = n_use < 2
    status[few] = STATUS_INSUFFICIENT
    reason[few] = 2
    status[n_vis < 2] = STATUS_INSUFFICIENT
    reason[n_vis < 2] = 1
    good = status <= STATUS_TWO_POINT

    r0 = np.where(good, r0, 0)
    free = vis.copy()
    np.put_along_axis(free, r0[:, None], False, axis=1)
    if refine:
        # LM starts (S, B): closed forms with other references, rotation fit, prev_theta
        starts = [theta_cf]
        for k in range(1, o.n_refs):
            rk = order[:, min(k, N - 1)]
            thk = _closed_form_theta(y, ys, q, use, rk)[0]
            starts.append(np.where(n_use > k + 1, thk, theta_cf))
        starts.append(np.where(two, root_far, theta_rot))
        starts.append(np.where(has_prev, prev, theta_mn))
        # with exactly two visible points the fit is exact: keep the continuity root
        starts = [np.where(status == STATUS_TWO_POINT, theta_cf, s_) for s_ in starts]
        # first start for all; the other starts only where it is doubtful
        t_1, rho_1 = _init_from_theta(theta_cf, y, ys, q, use, r0)
        theta, t, rho, cost, conv = _lm(theta_cf, t_1, rho_1, y, z, ys, zs, vis, free, o.max_iter)
        doubt = good & (status != STATUS_TWO_POINT) & (
            ~conv | (np.abs(_wrap(theta - theta_cf)) > o.doubt_dtheta) | (ratio < o.doubt_ratio)
            | ~np.isfinite(cost) | two)
        d = np.flatnonzero(doubt)
        if d.size:
            S = len(starts) - 1
            th_s = np.concatenate([s_[d] for s_ in starts[1:]])
            rep = lambda a_: np.concatenate([a_[d]] * S)  # noqa: E731
            Y, Z, YS, ZS, Q, USE, VIS, FREE, R0 = map(rep, (y, z, ys, zs, q, use, vis, free, r0))
            t_s, rho_s = _init_from_theta(th_s, Y, YS, Q, USE, R0)
            th_s, t_s, rho_s, cost_s, _ = _lm(th_s, t_s, rho_s, Y, Z, YS, ZS, VIS, FREE, o.max_iter)
            cost_s = np.where(np.isfinite(cost_s), cost_s, np.inf).reshape(S, d.size)
            best = np.argmin(cost_s, axis=0)
            idx = best * d.size + np.arange(d.size)
            better = cost_s[best, np.arange(d.size)] < cost[d]
            dd_ = d[better]
            theta[dd_], t[dd_], rho[dd_] = th_s[idx][better], t_s[idx][better], rho_s[idx][better]
            cost[dd_] = cost_s[best, np.arange(d.size)][better]
        # a start that never left an infeasible region: fall back to the closed form
        fail = ~np.isfinite(cost)
        if fail.any():
            t_c, rho_c = _init_from_theta(theta_cf, y, ys, q, use, r0)
            theta, t, rho = np.where(fail, theta_cf, theta), np.where(fail[:, None], t_c, t), \
                np.where(fail[:, None], rho_c, rho)
            cost = np.where(fail, _cost(theta, t, rho, y, z, ys, zs, vis), cost)
    else:
        theta = theta_cf
        t, rho = _init_from_theta(theta, y, ys, q, use, r0)
        t = np.where(pure_rot[:, None], 0.0, t)
        cost = _cost(theta, t, rho, y, z, ys, zs, vis)
    residual = np.sqrt(cost / np.maximum(2 * n_vis, 1))
    residual = np.where(np.isfinite(residual), residual, np.inf)
    theta = np.where(good, _wrap(theta), np.where(has_prev, prev, 0.0))
    t = np.where(good[:, None], t, 0.0)
    rho = np.where(good[:, None] & vis, rho, 0.0)
    residual = np.where(good, residual, np.inf)
    return MotionEstimateBatch(theta=theta, t_scaled=t, ref_index=r0, depth_ratios=rho,
                               residual=residual, status=status, reason=reason)


def estimate_motion(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray | None = None,
                    prev_theta: float | None = None, *, refine: bool = True,
                    options: EstimatorOptions = DEFAULT_OPTIONS) -> MotionEstimate:
    """Estimate ``theta`` (Eq. (7), = -heading) and ``T / X_ref*`` from ``(N, 2)`` normalized
    ``(y, z)`` of the current (``m``) and desired (``m_star``) images: closed form
    (22)-(28), (15)-(16), then LM on (29) (``refine=True``).  See the module docstring."""
    m = np.asarray(m, dtype=float)
    m_star = np.asarray(m_star, dtype=float)
    if m.ndim != 2 or m.shape[-1] != 2 or m_star.shape != m.shape:
        raise ValueError(f"m and m_star must both have shape (N, 2), got {m.shape}, {m_star.shape}")
    vis = None if visible is None else np.asarray(visible, bool)[None]
    prev = None if prev_theta is None else np.array([float(prev_theta)])
    return estimate_motion_batch(m[None], m_star[None], vis, prev, refine=refine,
                                 options=options).item(0)


def closed_form_motion(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray | None = None,
                       prev_theta: float | None = None, *,
                       options: EstimatorOptions = DEFAULT_OPTIONS) -> MotionEstimate:
    """The closed form alone: Eqs. (22)-(28) and (15)-(16) (two roots: (25)-(26))."""
    return estimate_motion(m, m_star, visible, prev_theta, refine=False, options=options)
