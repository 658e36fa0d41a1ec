"""Planar two-view motion estimation (Section III of Zhang, Fang, Liu, T-RO 2011).

Frames as in :mod:`vservo_gym.camera` (x forward, y left, z up).  The estimator returns
the paper's ``theta`` of Eq. (7), ``P = R(theta) P* + T``, which is **minus the heading**
``h`` of the current camera in ``F*``, and the scaled translation ``T / X_ref*``.

Two implementations of one algorithm: :func:`estimate_motion` (and batches of up to
``_SINGLE_MAX_B`` rows) run a scalar path on Python floats, cheaper than numpy for one small
problem; larger batches run a vectorised path on point-major ``(N, B)`` arrays (3x3 normal
equations solved by Cramer's rule, finished rows dropped from the LM loop).  Both do the
same floating-point operations in the same order, so they agree to the last bit where libm
and numpy agree (sin, cos); see the comments at ``_s0`` and ``_vm``.

Pipeline:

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
   The further starts run only where the first is doubtful (``EstimatorOptions``); one that
   comes within ``_NEAR`` of a converged first solution is stopped (it can only repeat it).
3. Model selection (refined path, ``n >= 3`` visible points, status ok): the rotation-only
   model (t = 0, Gauss-Newton on theta) replaces the planar fit when a likelihood-ratio test
   says the planar model's extra parameters only fit noise (rule and defaults in
   :class:`EstimatorOptions`; the chosen model is reported in ``model``).  With 4 points and
   noise the planar fit of a pure rotation otherwise trades rotation for a small lateral
   translation (1-2 deg heading errors).
4. Two points (25)-(26): both roots; the one nearest ``prev_theta`` (angle-wrapped) is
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

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

__all__ = [
    "STATUS_OK", "STATUS_TWO_POINT", "STATUS_DEGENERATE", "STATUS_INSUFFICIENT",
    "STATUS_NAMES", "REASONS", "MODEL_PLANAR", "MODEL_ROTATION", "MODEL_NAMES", "EstimatorOptions", "MotionEstimate", "MotionEstimateBatch",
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
MODEL_PLANAR, MODEL_ROTATION = 0, 1
#: Names by model code (``MotionEstimateBatch.model``): the full planar model (Eq. (29): theta,
#: t, depth ratios) or the rotation-only model chosen by the model selection (t = 0).
MODEL_NAMES: tuple[str, ...] = ("planar", "rotation")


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
        rad, did not converge, or the sigma ratio of (28) is below ``doubt_ratio``.  A further
        start is cut short once it comes within ``_NEAR`` of the first solution.
    model_selection, noise_sigma, select_alpha: choice between the full planar model and the
        rotation-only model ``y = (sin + y* cos) / (cos - y* sin)``, ``z = z* / (cos - y* sin)``
        (t = 0), made after the refinement for answers with status ``ok`` and ``n >= 3``
        visible points (refined path only; the closed form is left as the paper has it).
        With ``C_p`` the cost (sum of squares of (29)) of the planar fit (``n + 2`` parameters)
        and ``C_r`` that of the rotation fit (1 parameter, Gauss-Newton from the
        ``atan``-average), the rotation model is chosen when

            ``C_r - C_p <= chi2_{n+1}(1 - select_alpha) * s2``,
            ``s2 = max(2 noise_sigma^2, C_p / (n - 2))``

        a likelihood-ratio test of the ``n + 1`` extra parameters at level ``select_alpha``
        (chi-square quantile by Wilson-Hilferty).  ``s2`` is the variance of one residual
        coordinate: ``noise_sigma`` is the noise of each image in normalized units (pixels
        / focal length; 2 sigma^2 because both images are noisy), a floor under the estimate
        from the planar residual (``2n - (n + 2) = n - 2`` degrees of freedom: too few to rely
        on alone for small n, and the planar fit at t = 0 over-fits the noise, so that an
        F-test on it fails).  ``noise_sigma=None`` uses the residual estimate alone.
        Defaults: ``noise_sigma = 4e-4`` (0.3 px at f = 750 px), ``select_alpha = 1e-4``
        (threshold 26 s2 for 4 points, 34 s2 for 8).  Trade-off: with 4 points 1.35-1.7 m
        ahead at 0.3 px a lateral translation of 7 cm is never taken for a rotation
        (``C_r`` ~ 290 true noise variances, noise-free), one of 2 cm (~23) may be, with a
        heading bias of 0.7 deg, the planar model's own CRLB there.  The answer reports the
        model chosen; with the rotation model ``t_scaled = 0`` and the depth ratios
        (unobservable at t = 0) are 1.
    """

    z_min: float = 0.01
    tol_rank: float = 1e-9
    tol_vert: float = 1e-3
    noise_tol: float = 3e-3
    max_iter: int = 25
    n_refs: int = 3
    doubt_dtheta: float = 0.01
    doubt_ratio: float = 0.05
    model_selection: bool = True
    noise_sigma: float | None = 4e-4
    select_alpha: float = 1e-4


DEFAULT_OPTIONS = EstimatorOptions()


@dataclass(frozen=True)
class MotionEstimate:
    """One estimate.  ``theta`` = Eq. (7)'s angle (= -heading); ``t_scaled`` = ``(t_x, t_y)``
    of ``T / X_ref*``; ``depth_ratios[j]`` = ``X_ref* / X_j*`` (0 where not estimated);
    ``residual`` = RMS reprojection error (29) in normalized units (inf when not fitted);
    ``model`` = the model of the answer, ``"planar"`` or ``"rotation"`` (t = 0, chosen by the
    model selection of :class:`EstimatorOptions`)."""

    theta: float
    t_scaled: np.ndarray
    ref_index: int
    depth_ratios: np.ndarray
    residual: float
    status: str
    message: str = ""
    model: str = "planar"

    @property
    def ok(self) -> bool:
        return self.status in ("ok", "two_point")


@dataclass(frozen=True)
class MotionEstimateBatch:
    """Batched estimates: fields as :class:`MotionEstimate` with a leading axis B;
    ``status`` is an int code array (names in :data:`STATUS_NAMES`), ``reason`` indexes
    :data:`REASONS`, ``model`` is an int code array (names in :data:`MODEL_NAMES`; 0 =
    planar also where no answer was fitted; None is read as all planar)."""

    theta: np.ndarray
    t_scaled: np.ndarray
    ref_index: np.ndarray
    depth_ratios: np.ndarray
    residual: np.ndarray
    status: np.ndarray
    reason: np.ndarray
    model: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    def item(self, b: int) -> MotionEstimate:
        return MotionEstimate(
            theta=float(self.theta[b]), t_scaled=self.t_scaled[b].copy(),
            ref_index=int(self.ref_index[b]), depth_ratios=self.depth_ratios[b].copy(),
            residual=float(self.residual[b]), status=STATUS_NAMES[int(self.status[b])],
            message=REASONS[int(self.reason[b])],
            model=MODEL_NAMES[0 if self.model is None else int(self.model[b])],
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


# ----------------------------------------------------------------------------- scalar path
# The same algorithm as the batched code above, written with Python floats for one problem:
# for N up to a few dozen points this is far cheaper than ~60 numpy calls per LM iteration.
# Invisible points contribute exact zeros to every sum of the batched code and are dropped.
_SINGLE_MAX_N = 48  # above this the batched numpy code (B = 1) is used
_SINGLE_MAX_B = 24  # batches up to this size run the scalar path row by row (faster below ~30)
_FTOL = 1e-10  # LM stops when the cost decreased by less than this fraction
_NEAR = 1e-2  # a further LM start within this of the first solution (theta, t) is cut short
# LM stopping: cost decrease below _FTOL (relative), or a step below 1e-7 in (theta, t) while
# the cost no longer halves (on noise-free data the cost keeps dropping fast: go on to exact)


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


def _chi2_quantile(k, z):
    """Wilson-Hilferty approximation of the chi-square quantile with k degrees of freedom at
    the standard-normal quantile z (relative error ~2% at k = 5, 1e-4)."""
    a = 2.0 / (9.0 * k)
    b = 1.0 - a + z * math.sqrt(a)
    return k * (b * b * b)


def _select_z(o):
    return NormalDist().inv_cdf(1.0 - o.select_alpha)


def _select_rotation(cost_p, cost_r, n, o, z):
    """The model selection rule of :class:`EstimatorOptions` (``n >= 3`` visible points)."""
    s2 = 2.0 * o.noise_sigma * o.noise_sigma if o.noise_sigma is not None else 0.0
    est = cost_p / (n - 2)
    if est > s2:
        s2 = est
    return cost_r - cost_p <= _chi2_quantile(n + 1, z) * s2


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


def _batch_from_single(m, ms, vis, prev, refine, o) -> MotionEstimateBatch:
    """Small B: the scalar path row by row (inputs as cleaned by :func:`_as_batch`)."""
    B, N, _ = m.shape
    out = [_estimate_single(m[b].tolist(), ms[b].tolist(), vis[b].tolist(),
                            float(prev[b]), refine, o) for b in range(B)]
    return MotionEstimateBatch(
        theta=np.array([r[0] for r in out], float).reshape(B),
        t_scaled=np.array([r[1] for r in out], float).reshape(B, 2),
        ref_index=np.array([r[2] for r in out], np.intp).reshape(B),
        depth_ratios=np.array([r[3] for r in out], float).reshape(B, N),
        residual=np.array([r[4] for r in out], float).reshape(B),
        status=np.array([r[5] for r in out], np.int8).reshape(B),
        reason=np.array([r[6] for r in out], np.int8).reshape(B),
        model=np.array([r[7] for r in out], np.int8).reshape(B))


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
    if B <= _SINGLE_MAX_B and N <= _SINGLE_MAX_N:
        return _batch_from_single(m, ms, vis, prev, refine, o)
    return _estimate_vec(m, ms, vis, prev, refine, o)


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
    N = m.shape[0]
    vis = None if visible is None else np.asarray(visible, bool)
    if vis is not None and vis.shape != (N,):
        raise ValueError(f"visible must have shape {(N,)}, got {vis.shape}")
    if N > _SINGLE_MAX_N:
        prev = None if prev_theta is None else np.array([float(prev_theta)])
        return estimate_motion_batch(m[None], m_star[None], None if vis is None else vis[None],
                                     prev, refine=refine, options=options).item(0)
    th, t, r0, rho, res, st, rs, md = _estimate_single(
        m.tolist(), m_star.tolist(), None if vis is None else vis.tolist(),
        None if prev_theta is None else float(prev_theta), refine, options)
    return MotionEstimate(theta=th, t_scaled=np.array(t), ref_index=r0, depth_ratios=np.array(rho),
                          residual=res, status=STATUS_NAMES[st], message=REASONS[rs],
                          model=MODEL_NAMES[md])


def closed_form_motion(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray | None = None,
                       prev_theta: float | None = None, *,
                       options: EstimatorOptions = DEFAULT_OPTIONS) -> MotionEstimate:
    """The closed form alone: Eqs. (22)-(28) and (15)-(16) (two roots: (25)-(26))."""
    return estimate_motion(m, m_star, visible, prev_theta, refine=False, options=options)
