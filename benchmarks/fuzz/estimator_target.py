"""Target ``estimator``: estimate_motion / estimate_motion_batch on random, extreme, collapsed, duplicated, partly visible
and malformed point sets with random EstimatorOptions."""
from __future__ import annotations

import math

import numpy as np

from vservo_gym.core.geometry import wrap_angle_atan2

from .harness import INF, NAN, clear_error, exc_text, record, show


_EST_CHOICES = {"z_min": [1e-300, 1e-6, 0.01, 1.0], "tol_rank": [0.0, 1e-15, 0.5, 1.0], "tol_vert": [0.0, 1e-3, 1.0], "noise_tol": [0.0, 1.0],
                "max_iter": [1, 300], "n_refs": [1, 64], "doubt_dtheta": [0.0, math.pi], "doubt_ratio": [0.0, 1.0], "model_selection": [False],
                "noise_sigma": [None, 1e-300, 0.999], "select_alpha": [1e-15, 0.999], "min_spread": [0.0, 1e300]}


def _est_inputs(r):
    """One random estimator call: (single, args, kwargs, bad argument or None, tags)."""
    from vservo_gym.vision.camera import normalize, points_in_camera
    from vservo_gym.vision.estimation import DEFAULT_OPTIONS, EstimatorOptions

    single, N = r.random() < 0.6, int(r.integers(2, 9))
    B = 1 if single else int(r.integers(1, 5))
    X = r.uniform(1, 4, (B, N))
    P = np.stack([X, r.uniform(-1, 1, (B, N)) * X / 2.5, r.choice([-1, 1], (B, N)) * r.uniform(0.05, 0.6, (B, N))], -1)
    pose = np.column_stack([r.uniform(-2, 0.5, B), r.uniform(-0.5, 0.5, B), r.uniform(-0.5, 0.5, B)])
    m, ms = normalize(points_in_camera(P, pose))[0], normalize(P)[0]
    tags, bad, vis, prev, refine, opts = [], [], None, None, True, DEFAULT_OPTIONS
    if r.random() < 0.5:
        m, ms = m + r.normal(0, 4e-4, m.shape), ms + r.normal(0, 4e-4, ms.shape)
    if r.random() < 0.25:
        for _ in range(int(r.integers(1, 4))):
            at = (int(r.integers(B)), int(r.integers(N)), int(r.integers(2)))
            (m if r.random() < 0.5 else ms)[at] = r.choice([1e76, -1e76, 1e300, -1e300, INF, -INF, NAN, 1.5e6, 1e-300, 0.0])
        tags.append("extreme values")
    for name, img in (("desired", ms), ("current", m)):
        if r.random() < 0.08:
            img[:] = img[:, :1]
            tags.append(f"{name} collapsed")
    if r.random() < 0.1:
        i, j = r.integers(N, size=2)
        m[:, j], ms[:, j] = m[:, i], ms[:, i]
        tags.append("duplicate points")
    if r.random() < 0.4:
        vis = r.random((B, N)) < r.uniform(0.2, 1.0)
        vis = [vis, vis.astype(np.int8), vis.astype(float), vis * 2, vis - 0.5][int(r.choice(5, p=[0.4, 0.3, 0.2, 0.05, 0.05]))]
        bad += ["visible"] if vis.dtype.kind != "b" and not np.isin(vis, (0, 1)).all() else []
        tags.append(f"mask {vis.dtype}")
    if r.random() < 0.3:
        prev = [0.3, NAN, INF, 1e300, np.full(B + 1, 0.1), "x", True][int(r.integers(7))]
        bad += ["prev_theta"] if isinstance(prev, (str, bool)) or (np.ndim(prev) and len(prev) != B) or (single and np.ndim(prev)) else []
        tags.append(f"prev_theta {show(prev)}")
    if r.random() < 0.15:
        refine = [False, False, 1, "yes", None][int(r.integers(5))]
        bad += [] if isinstance(refine, bool) else ["refine"]
    if r.random() < 0.3:
        kw = {k: c[int(r.integers(len(c)))] for k, c in _EST_CHOICES.items() if r.random() < 0.3}
        opts = EstimatorOptions(**kw) if r.random() < 0.85 else [{}, None, "fast"][int(r.integers(3))]
        bad += [] if isinstance(opts, EstimatorOptions) else ["options"]
        tags.append(f"options {kw if isinstance(opts, EstimatorOptions) else show(opts)}")
    if r.random() < 0.12:
        what = int(r.integers(6))
        m, ms, vis = ((m[..., :1].repeat(3, -1), ms, vis), (m, ms[:, :-1] if N > 2 else ms[..., :1], vis), (m, ms, np.ones((B, N + 1), bool)),
                      (m.astype(object), ms, vis), (m.astype(str), ms, vis), (m.astype(complex), ms, vis))[what]
        bad.append(("m", "m_star", "visible", "m", "m", "m")[what])
        tags.append(("m (..., 3)", "m_star shape", "visible shape", "object m", "str m", "complex m")[what])
    if single:
        m, ms, vis = m[0], ms[0], None if vis is None else vis[0]
    return single, (m, ms, vis, prev), {"refine": refine, "options": opts}, bad, ", ".join(tags) or "plain"


def _est_problem(rows: list, m, ms, vis, opts) -> str | None:
    """What is wrong with the estimates (MotionEstimate per row) of valid inputs, or None."""
    from vservo_gym.vision.estimation.core import spread_threshold

    m, ms = np.asarray(m, float).reshape(len(rows), -1, 2), np.asarray(ms, float).reshape(len(rows), -1, 2)
    vis = np.ones(m.shape[:2], bool) if vis is None else np.asarray(vis).reshape(m.shape[:2]).astype(bool)
    for b, e in enumerate(rows):
        st, vals = e.status, np.r_[e.theta, e.t_scaled, e.depth_ratios]
        if e.ok and not (np.isfinite(vals).all() and np.isfinite(e.residual)):
            return f"row {b}: status {st} with non-finite output theta={e.theta} t={e.t_scaled} residual={e.residual}"
        if np.isnan(vals).any():
            return f"row {b}: NaN in a {st} answer"
        use = vis[b] & np.isfinite(m[b]).all(1) & np.isfinite(ms[b]).all(1) & (np.abs(m[b]) <= 1e6).all(1) & (np.abs(ms[b]) <= 1e6).all(1)
        flat = use.sum() >= 2 and any((np.ptp(img[b][use], axis=0) == 0).all() for img in (m, ms))
        if e.ok and flat and spread_threshold(opts) > 0:
            return f"row {b}: a collapsed image (all visible points identical) reported {st}"
    return None


def gen_estimator(rng, scale) -> list:
    """One seed per estimator call; then ``("outlier", seed)`` cases with a known truth."""
    seeds = list(rng.integers(0, 2**63, max(1, round(20000 * scale))))
    return seeds + [("outlier", int(s)) for s in rng.integers(0, 2**63, max(1, round(2000 * scale)))]


MAX_DEG = 3.0  #: a status ok/two_point answer further than this from the true heading is silent bad


def _outlier_case(s: int):
    """A scene seen from a known pose (exact projections, or 1e-4 noise), then one row of the current or the desired
    image replaced by coordinates of magnitude 10..1e6: (m, m_star, true theta, label)."""
    from vservo_gym.vision.camera import normalize, points_in_camera

    r = np.random.default_rng(s)
    N = int(r.integers(4, 9))
    X = r.uniform(1.5, 4, N)
    P = np.stack([X, r.uniform(-1, 1, N) * X / 2.5, r.choice([-1, 1], N) * r.uniform(0.1, 0.6, N)], -1)
    pose = np.array([r.uniform(-1.5, 0.3), r.uniform(-0.4, 0.4), r.uniform(-0.4, 0.4)])
    m, ms = normalize(points_in_camera(P, pose))[0], normalize(P)[0]
    if r.random() < 0.5:
        m, ms = m + r.normal(0, 1e-4, m.shape), ms + r.normal(0, 1e-4, ms.shape)
    img, i = ("desired", ms) if r.random() < 0.5 else ("current", m), int(r.integers(N))
    row = r.choice([-1, 1], 2) * 10 ** r.uniform(1, 6, 2)
    if r.random() < 0.3:
        row[int(r.integers(2))] = img[1][i, 0]  # only one coordinate wild
    img[1][i] = row
    return m, ms, -pose[2], i, f"N={N}, {img[0]} row {i} = ({row[0]:.3g}, {row[1]:.3g})"


def run_outlier(s: int):
    from vservo_gym.vision.estimation import estimate_motion

    m, ms, truth, i, label = _outlier_case(s)
    at = "estimate_motion(outlier row)"
    try:
        e = estimate_motion(m, ms)
    except Exception as exc:
        return record("clear" if clear_error(exc, ["m", "m_star", "outlier"]) else "unclear", at, label, exc_text(exc))
    err = _deg(e.theta - truth)
    if not e.ok or err <= MAX_DEG:
        return record("ok" if e.ok else "clear", at, label, f"status {e.status}, heading error {err:.2f} deg")
    # status ok and off: the outlier's fault only where the inliers alone answer better (a 3-point scene can be
    # ill-conditioned by itself: then the answer must be the inliers' one, i.e. the outlier was left out)
    keep = np.arange(len(m)) != i
    ref = estimate_motion(m[keep], ms[keep])
    if ref.ok and _deg(e.theta - ref.theta) <= 0.1:
        return record("ok", at, label, f"outlier left out: the inliers alone give the same {err:.1f} deg (ill-conditioned scene)")
    return record("silent_bad", at, label, f"status {e.status} with heading error {err:.1f} deg (theta {e.theta:.3f}, true {truth:.3f}; "
                                           f"inliers alone: {ref.status}, {_deg(ref.theta - truth):.1f} deg)")


def _deg(dtheta: float) -> float:
    return abs(math.degrees(float(wrap_angle_atan2(dtheta))))


def run_estimator(s, ctx):
    from vservo_gym.vision.estimation import estimate_motion, estimate_motion_batch

    if isinstance(s, tuple):
        return run_outlier(s[1])
    r = np.random.default_rng(s)
    single, args, kw, bad, tags = _est_inputs(r)
    at = ("estimate_motion" if single else "estimate_motion_batch") + (f"({'=..., '.join(bad)}=...)" if bad else "")
    try:
        est = (estimate_motion if single else estimate_motion_batch)(*args, **kw)
    except Exception as e:
        cat = "clear" if bad and clear_error(e, bad) else "unclear"
        return record(cat, at, tags, ("" if bad else "valid input rejected: ") + exc_text(e))
    if bad:
        return record("silent_bad", at, tags, f"invalid {', '.join(bad)} accepted")
    prob = _est_problem([est] if single else [est.item(b) for b in range(len(est))], args[0], args[1], args[2], kw["options"])
    if not prob and single and r.random() < 0.1:
        b = estimate_motion_batch(args[0][None], args[1][None], None if args[2] is None else np.asarray(args[2])[None],
                                  None if args[3] is None else np.asarray(args[3], float).reshape(1), **kw)
        same = np.array_equal(b.theta[0], est.theta, equal_nan=True) and np.array_equal(b.t_scaled[0], est.t_scaled, equal_nan=True)
        prob = None if same else f"single theta {est.theta!r} != batch row {b.theta[0]!r}"
    return record("silent_bad" if prob else "ok", at, tags, prob or "")
