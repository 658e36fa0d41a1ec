"""Comparison two-view estimators with the interface of :mod:`vservo_gym.vision.estimation`.

* :func:`estimate_homography` -- ``cv2.findHomography`` (plain least squares) and
  ``cv2.decomposeHomographyMat``; meaningful only for coplanar points.
* :func:`estimate_essential` -- ``cv2.findEssentialMat`` (LMedS) and ``cv2.recoverPose``;
  needs >= 5 points.
* :func:`estimate_planar_essential` -- linear planar-motion essential matrix (>= 3 points).

OpenCV's camera frame is x right, y down, z forward; ours (:mod:`vservo_gym.vision.camera`) is
x forward, y left, z up.  ``P_cv = C P`` with ``C = [[0,-1,0],[0,0,-1],[1,0,0]]``, so the
normalized image point is ``(x_cv, y_cv) = (-y, -z)`` and a rotation maps as
``R = C^T R_cv C``.  Rotations are projected on planar motion by
``theta = atan2(R10 - R01, R00 + R11)`` (nearest rotation about z).

Planar essential matrix (derived in our frames): with ``P = R(theta) P* + T``,
``T = (t_x, t_y, 0)`` and ``m = [1, y, z]``, ``m^T [T]_x R m* = 0`` where
``E = [[0, 0, e1], [0, 0, e2], [e3, e4, 0]]``, ``e1 = t_y``, ``e2 = -t_x``,
``e3 = t_x sin - t_y cos``, ``e4 = t_x cos + t_y sin``; each point gives the row
``[z*, y z*, z, z y*] . e = 0``.  Then ``e4 - i e3 = (t_x + i t_y) exp(-i theta)``, which
fixes theta independently of the sign and scale of ``e``.

Example::

    >>> import numpy as np
    >>> from vservo_gym.vision.camera import points_in_camera, normalize
    >>> P = np.array([[2., .3, -.4], [2.5, -.2, .3], [3., .1, -.2], [2.2, -.4, -.5]])
    >>> m, _ = normalize(points_in_camera(P, np.array([-1.0, 0.2, 0.3])))
    >>> ms, _ = normalize(P)
    >>> round(estimate_planar_essential(m, ms).theta, 9)
    -0.3
"""
from __future__ import annotations

import cv2
import numpy as np

from vservo_gym.vision.estimation import MotionEstimate

__all__ = ["estimate_homography", "estimate_essential", "estimate_planar_essential"]

_C = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def _prep(m, m_star, visible):
    m, m_star = np.asarray(m, float), np.asarray(m_star, float)
    if m.ndim != 2 or m.shape[1] != 2 or m_star.shape != m.shape:
        raise ValueError(f"m and m_star must both have shape (N, 2), got {m.shape}, {m_star.shape}")
    vis = np.ones(len(m), bool) if visible is None else np.asarray(visible, bool).copy()
    vis &= np.isfinite(m).all(1) & np.isfinite(m_star).all(1)
    return m, m_star, vis


def _fail(n: int, status: str, message: str, prev_theta: float | None) -> MotionEstimate:
    return MotionEstimate(theta=0.0 if prev_theta is None else float(prev_theta),
                          t_scaled=np.zeros(2), ref_index=0, depth_ratios=np.zeros(n),
                          residual=float("inf"), status=status, message=message)


def _planar_theta(R_cv: np.ndarray) -> tuple[float, float]:
    """theta of the nearest rotation about our z and how far ``R`` is from planar."""
    R = _C.T @ R_cv @ _C
    theta = float(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1]))
    c, s = np.cos(theta), np.sin(theta)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return theta, float(np.linalg.norm(R - Rz))


def _finish(theta: float, t: np.ndarray, m: np.ndarray, ms: np.ndarray, vis: np.ndarray,
            ref: int) -> MotionEstimate:
    """Pack a result; the residual is the planar reprojection (11)-(12) with the depth
    ratios of each point fitted by (15)-(16)-style projection."""
    c, s = np.cos(theta), np.sin(theta)
    y, z, ys, zs = m[:, 0], m[:, 1], ms[:, 0], ms[:, 1]
    with np.errstate(all="ignore"):
        q = np.where(np.abs(z) > 1e-12, zs / np.where(np.abs(z) > 1e-12, z, 1.0), 1.0)
        tj = np.stack([q - c + ys * s, y * q - s - ys * c], 1)
        tt = float(t @ t)
        rho = np.where(vis, (tj @ t) / tt if tt > 1e-12 else 1.0, 0.0)
        D = c - ys * s + rho * t[0]
        pred = np.stack([(s + ys * c + rho * t[1]) / D, zs / D], 1)
        res = float(np.sqrt(np.mean((pred[vis] - m[vis]) ** 2)))
    return MotionEstimate(theta=theta, t_scaled=np.asarray(t, float), ref_index=int(ref),
                          depth_ratios=np.where(np.isfinite(rho), rho, 0.0),
                          residual=res if np.isfinite(res) else float("inf"), status="ok")


def estimate_homography(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray | None = None,
                        prev_theta: float | None = None) -> MotionEstimate:
    """Homography from desired to current image (>= 4 points), decomposed with K = I; the
    solution is chosen among the visible-point-consistent ones by the planar-motion
    constraint (rotation closest to a rotation about z, translation closest to horizontal).
    ``t_scaled = T / X_ref*`` with ``X_ref* = d / (n . m*_ref)`` (d = plane distance)."""
    m, ms, vis = _prep(m, m_star, visible)
    n = len(m)
    if vis.sum() < 4:
        return _fail(n, "insufficient", "homography needs >= 4 visible points", prev_theta)
    idx = np.flatnonzero(vis)
    src = np.ascontiguousarray(-ms[idx], dtype=np.float64)  # (x_cv, y_cv) = (-y, -z)
    dst = np.ascontiguousarray(-m[idx], dtype=np.float64)
    H, _ = cv2.findHomography(src, dst, 0)
    if H is None or not np.all(np.isfinite(H)):
        return _fail(n, "degenerate", "findHomography failed", prev_theta)
    _, Rs, ts, ns = cv2.decomposeHomographyMat(H, np.eye(3))
    cand = list(range(len(Rs)))
    try:
        keep = cv2.filterHomographyDecompByVisibleRefpoints(
            Rs, ns, src.reshape(-1, 1, 2), dst.reshape(-1, 1, 2))
        if keep is not None and len(keep):
            cand = [int(k) for k in np.ravel(keep)]
    except cv2.error:
        pass
    ref = int(idx[np.argmax(np.abs(ms[idx, 1]))])
    mref_cv = np.array([-ms[ref, 0], -ms[ref, 1], 1.0])
    best, best_score = None, np.inf
    for k in cand:
        theta, off = _planar_theta(Rs[k])
        t_cv = np.ravel(ts[k])
        score = off + abs(t_cv[1]) / (np.linalg.norm(t_cv) + 1e-12)
        if score < best_score:
            best, best_score = (theta, t_cv, np.ravel(ns[k])), score
    if best is None:
        return _fail(n, "degenerate", "no valid homography decomposition", prev_theta)
    theta, t_cv, nrm = best
    t = (_C.T @ t_cv) * float(nrm @ mref_cv)  # T/d -> T/X_ref*
    return _finish(theta, t[:2], m, ms, vis, ref)


def estimate_essential(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray | None = None,
                       prev_theta: float | None = None, threshold: float = 2e-3) -> MotionEstimate:
    """Essential matrix (``cv2.findEssentialMat``) and ``cv2.recoverPose`` (chirality),
    projected on planar motion; needs >= 5 points.  OpenCV has no plain least-squares mode,
    and LMedS is unusable with few points (any 5-point solution fits 5 of 8 points exactly,
    so a wrong E has median residual 0): RANSAC with ``threshold`` (normalized units, the
    distance to the epipolar line; 2e-3 = 1.4 px at f = 700) is used.  The scale ``X_ref*``
    is triangulated from the recovered unit translation."""
    m, ms, vis = _prep(m, m_star, visible)
    n = len(m)
    if vis.sum() < 5:
        return _fail(n, "insufficient", "essential matrix needs >= 5 visible points", prev_theta)
    idx = np.flatnonzero(vis)
    p1 = np.ascontiguousarray(-ms[idx], dtype=np.float64)
    p2 = np.ascontiguousarray(-m[idx], dtype=np.float64)
    K = np.eye(3)
    E, mask = cv2.findEssentialMat(p1, p2, K, method=cv2.RANSAC, prob=0.999,
                                threshold=threshold)
    if E is None or E.shape[0] < 3 or not np.all(np.isfinite(E)):
        return _fail(n, "degenerate", "findEssentialMat failed", prev_theta)
    best, best_key = None, None
    h1 = np.concatenate([p1, np.ones((len(p1), 1))], 1)
    h2 = np.concatenate([p2, np.ones((len(p2), 1))], 1)
    inl = np.ravel(mask).astype(bool) if mask is not None else np.ones(len(p1), bool)
    if inl.sum() >= 8:
        # OpenCV does not re-fit E on the inliers; a loose 5-point sample can pass every
        # threshold yet be far off: least-squares 8-point fit on the inliers, projected on
        # the essential manifold (two equal singular values)
        A = (h2[inl][:, :, None] * h1[inl][:, None, :]).reshape(-1, 9)
        E8 = np.linalg.svd(A)[2][-1].reshape(3, 3)
        u, _, vt = np.linalg.svd(E8)
        E = np.vstack([u @ np.diag([1.0, 1.0, 0.0]) @ vt, E])
    for k in range(E.shape[0] // 3):
        Ek = E[3 * k:3 * k + 3]
        n_in, R_cv, t_cv, _ = cv2.recoverPose(Ek, p1, p2, K)
        theta, off = _planar_theta(R_cv)
        # several E may come back: prefer the best epipolar fit, then chirality, planarity
        alg = float(np.median(np.abs(np.einsum("ni,ij,nj->n", h2, Ek, h1))))
        key = (round(alg, 9), -int(n_in), off, k)
        if best_key is None or key < best_key:
            best, best_key = (theta, np.ravel(t_cv)), key
    theta, t_cv = best
    ref = int(idx[np.argmax(np.abs(ms[idx, 1]))])
    c, s = np.cos(theta), np.sin(theta)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T = _C.T @ t_cv
    T[2] = 0.0
    # X m = X* R m* + T  ->  least squares for (X*, X) at the reference point
    mr, msr = np.array([1.0, *m[ref]]), np.array([1.0, *ms[ref]])
    A = np.stack([R @ msr, -mr], 1)
    sol, *_ = np.linalg.lstsq(A, -T, rcond=None)
    Xs = sol[0] if abs(sol[0]) > 1e-12 else 1.0
    return _finish(theta, T[:2] / Xs, m, ms, vis, ref)


def estimate_planar_essential(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray | None = None,
                              prev_theta: float | None = None) -> MotionEstimate:
    """Linear planar essential matrix (4 unknowns up to scale) by SVD, >= 3 points (see the
    module docstring); the translation ``T/X_ref*`` then follows from Eqs. (15)-(16)."""
    m, ms, vis = _prep(m, m_star, visible)
    n = len(m)
    if vis.sum() < 3:
        return _fail(n, "insufficient", "planar essential matrix needs >= 3 visible points",
                     prev_theta)
    y, z, ys, zs = m[vis, 0], m[vis, 1], ms[vis, 0], ms[vis, 1]
    A = np.stack([zs, y * zs, z, z * ys], 1)
    A = A / np.maximum(np.linalg.norm(A, axis=1, keepdims=True), 1e-300)
    _, sv, Vt = np.linalg.svd(A, full_matrices=True)
    svf = np.zeros(4)
    svf[:len(sv)] = sv
    if svf[0] == 0 or svf[2] / svf[0] < 1e-9:
        return _fail(n, "degenerate", "planar essential: null space of dimension > 1 "
                     "(zero translation or points on one vertical plane)", prev_theta)
    e1, e2, e3, e4 = Vt[-1]
    ratio = complex(e4, -e3) / complex(-e2, e1)
    theta = float(-np.angle(ratio))
    idx = np.flatnonzero(vis)
    ref = int(idx[np.argmax(np.minimum(np.abs(ms[idx, 1]), np.abs(m[idx, 1])))])
    c, s = np.cos(theta), np.sin(theta)
    q = ms[ref, 1] / m[ref, 1] if m[ref, 1] != 0 else 1.0
    t = np.array([q - c + ms[ref, 0] * s, m[ref, 0] * q - s - ms[ref, 0] * c])  # (16), (15)
    return _finish(theta, t, m, ms, vis, ref)
