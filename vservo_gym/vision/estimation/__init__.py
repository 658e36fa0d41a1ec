"""Planar two-view motion estimation (Section III of Zhang, Fang, Liu, T-RO 2011).

Frames as in :mod:`vservo_gym.vision.camera` (x forward, y left, z up).  The estimator returns
the paper's ``theta`` of Eq. (7), ``P = R(theta) P* + T``, which is **minus the heading**
``h`` of the current camera in ``F*``, and the scaled translation ``T / X_ref*``.

One code path: :mod:`~vservo_gym.vision.estimation.compiled` (numba) solves one problem
per row of a batch; :func:`estimate_motion` is a batch of one, so a single estimate and the
same row of a batch are the same answer, bit for bit.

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

Degeneracies (status codes, :data:`STATUS_NAMES`; the reason in ``message``/``reason``,
:data:`REASONS`): fewer than 2 visible points, or fewer than 2 with ``|z|, |z*| >= z_min`` ->
``"insufficient"``; a desired or current image collapsed to (nearly) one point (span below
``min_spread * noise_sigma``, :class:`EstimatorOptions`), two points on one vertical line
(Property 1) or the rank condition (28) failing while the pure-rotation model does not fit
(Property 2, one vertical plane) -> ``"degenerate"``.  Zero translation makes (28) rank 1
too; it is recognised by the pure-rotation fit (``y = tan(theta + atan y*)``) and reported
``"ok"``.  Input rows that are not finite or beyond ``max_view`` (5: outside any camera's
field of view; at most :data:`MAX_COORD`, 1e6) in either image are treated as not visible
(no ValueError; they can lead to ``"insufficient"``).  Outliers (refined path): a point
farther than ``outlier_residual`` from the fit is left out when exactly one refit without a
single point fits the rest (``n >= 4``), else the answer is ``"degenerate"`` (reason
outlier); see :class:`EstimatorOptions`.
``"ok"`` and ``"two_point"`` promise finite outputs: an answer with a non-finite theta, t,
depth ratio or residual (no fit keeps every point in front of the camera; overflow) is
``"degenerate"`` instead.  When the status is not ok/two_point,
``theta`` is ``prev_theta`` if given (and finite) else 0.0, ``t_scaled`` is 0,
``depth_ratios`` 0, ``ref_index`` 0, ``model`` planar and ``residual`` ``inf``: never NaN.
Inputs of the wrong shape or type raise ValueError naming the argument (``options`` not an
:class:`EstimatorOptions`, or ``refine`` not a bool: TypeError).

Example::

    >>> import numpy as np
    >>> from vservo_gym.vision.camera import points_in_camera, normalize
    >>> P_star = np.array([[2., .3, -.4], [2.5, -.2, .3], [3., .1, -.2], [2.2, -.4, -.5]])
    >>> pose = np.array([-1.0, 0.2, 0.3])
    >>> m, _ = normalize(points_in_camera(P_star, pose))
    >>> m_star, _ = normalize(P_star)
    >>> est = estimate_motion(m, m_star)
    >>> est.status, round(est.theta, 9)
    ('ok', -0.3)
"""
from __future__ import annotations


import numpy as np

from vservo_gym.vision.estimation.compiled import estimate_row, estimate_rows, pack_options
from vservo_gym.vision.estimation.core import (
    DEFAULT_OPTIONS, MAX_COORD, MODEL_NAMES, MODEL_PLANAR, MODEL_ROTATION, REASON_AT_HORIZON, REASON_CURRENT_COLLAPSED,
    REASON_DESIRED_COLLAPSED, REASON_FEW_POINTS, REASON_NO_FIT, REASON_NONFINITE, REASON_VERTICAL_LINE, REASON_VERTICAL_PLANE,
    REASONS, STATUS_DEGENERATE, STATUS_INSUFFICIENT, STATUS_NAMES, STATUS_OK, STATUS_TWO_POINT, EstimatorOptions,
    MotionEstimate, MotionEstimateBatch, pair_coefficients, predict_image, two_point_roots,
)

__all__ = [
    "STATUS_OK", "STATUS_TWO_POINT", "STATUS_DEGENERATE", "STATUS_INSUFFICIENT", "STATUS_NAMES", "REASONS",
    "REASON_FEW_POINTS", "REASON_AT_HORIZON", "REASON_VERTICAL_LINE", "REASON_VERTICAL_PLANE", "REASON_DESIRED_COLLAPSED",
    "REASON_CURRENT_COLLAPSED", "REASON_NO_FIT", "REASON_NONFINITE", "MAX_COORD",
    "MODEL_PLANAR", "MODEL_ROTATION", "MODEL_NAMES", "EstimatorOptions", "MotionEstimate", "MotionEstimateBatch",
    "pair_coefficients", "two_point_roots", "predict_image", "closed_form_motion",
    "estimate_motion", "estimate_motion_batch", "pose_from_motion",
]


def _array(name, x, kinds, shape_txt):
    """``x`` as an array of one of the dtype kinds, else ValueError naming ``name``."""
    try:
        a = np.asarray(x)
    except (ValueError, TypeError) as e:  # ragged nesting
        raise ValueError(f"{name} must be an array of shape {shape_txt}, got {type(x).__name__}: {e}") from None
    if a.dtype.kind not in kinds:
        raise ValueError(f"{name} must be a real {'mask' if 'b' in kinds else 'array'} of shape {shape_txt}, got dtype {a.dtype}")
    return a


def _images(m, m_star, ndim):
    """The two images as float64, ``m`` of shape ``(N, 2)`` (ndim 2) or ``(B, N, 2)`` (3), ``m_star`` alike."""
    shape_txt = "(N, 2)" if ndim == 2 else "(B, N, 2)"
    m = _array("m", m, "iuf", shape_txt)
    if m.ndim != ndim or m.shape[-1] != 2:
        raise ValueError(f"m must have shape {shape_txt}, got {m.shape}")
    m_star = _array("m_star", m_star, "iuf", shape_txt)
    if m_star.shape != m.shape:
        raise ValueError(f"m_star must have the shape of m, {m.shape}, got {m_star.shape}")
    return np.ascontiguousarray(m, dtype=np.float64), np.ascontiguousarray(m_star, dtype=np.float64)


def _visible(visible, shape):
    """The mask: bools, or numbers 0/1 (e.g. the env's int8), of exactly ``shape``."""
    if visible is None:
        return np.ones(shape, bool)
    v = _array("visible", visible, "biuf", str(shape))
    if v.shape != shape:
        raise ValueError(f"visible must have shape {shape}, got {v.shape}")
    if v.dtype.kind != "b" and not ((v == 0) | (v == 1)).all():
        raise ValueError("visible must hold bools or 0/1, got other values")
    return np.ascontiguousarray(v, dtype=bool)


def _prev(prev_theta, B):
    """``(B,)`` previous estimates, NaN meaning none; a scalar or a length-1 array broadcasts."""
    if prev_theta is None:
        return np.full(B, np.nan)
    p = _array("prev_theta", prev_theta, "iuf", f"() or ({B},)")
    if p.shape not in ((), (1,), (B,)):
        raise ValueError(f"prev_theta must be None, a number or of shape ({B},), got shape {p.shape}")
    return np.ascontiguousarray(np.broadcast_to(p.astype(np.float64), (B,)))


def _flags(refine, options):
    if not isinstance(refine, (bool, np.bool_)):
        raise TypeError(f"refine must be a bool, got {refine!r}")
    if not isinstance(options, EstimatorOptions):
        raise TypeError(f"options must be an EstimatorOptions, got {type(options).__name__}")


def _as_batch(m, m_star, visible, prev_theta):
    m, m_star = _images(m, m_star, 3)
    B, N, _ = m.shape
    return m, m_star, _visible(visible, (B, N)), _prev(prev_theta, B)


def _options(o: EstimatorOptions) -> np.ndarray:
    if o not in _PACKED:
        _PACKED[o] = pack_options(o)
    return _PACKED[o]


_PACKED: dict[EstimatorOptions, np.ndarray] = {}


def _run(m, ms, vis, prev, refine, o) -> MotionEstimateBatch:
    """The compiled estimator over the rows of inputs checked by :func:`_as_batch`."""
    B, N, _ = m.shape
    out = MotionEstimateBatch(theta=np.empty(B), t_scaled=np.empty((B, 2)), ref_index=np.empty(B, np.intp),
                              depth_ratios=np.empty((B, N)), residual=np.empty(B), status=np.empty(B, np.int8),
                              reason=np.empty(B, np.int8), model=np.empty(B, np.int8))
    estimate_rows(m, ms, vis, prev, bool(refine), _options(o), out.theta, out.t_scaled, out.ref_index,
                  out.depth_ratios, out.residual, out.status, out.reason, out.model)
    return out


def estimate_motion_batch(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray | None = None,
                          prev_theta: np.ndarray | None = None, *, refine: bool = True,
                          options: EstimatorOptions = DEFAULT_OPTIONS) -> MotionEstimateBatch:
    """Vectorised estimator over a leading axis B (see the module docstring).

    Args:
        m, m_star: ``(B, N, 2)`` normalized ``(y, z)`` in the current / desired image.
        visible: ``(B, N)`` bool or 0/1 (default all); rows not finite or beyond ``MAX_COORD``
            are treated as invisible.
        prev_theta: ``(B,)`` previous estimates (or one number for all), NaN meaning none (or None).
        refine: False returns the closed form of Eqs. (22)-(28), (15)-(16) only.
    """
    _flags(refine, options)
    return _run(*_as_batch(m, m_star, visible, prev_theta), refine, options)


def estimate_motion(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray | None = None,
                    prev_theta: float | None = None, *, refine: bool = True,
                    options: EstimatorOptions = DEFAULT_OPTIONS) -> MotionEstimate:
    """Estimate ``theta`` (Eq. (7), = -heading) and ``T / X_ref*`` from ``(N, 2)`` normalized
    ``(y, z)`` of the current (``m``) and desired (``m_star``) images: closed form
    (22)-(28), (15)-(16), then LM on (29) (``refine=True``).  See the module docstring."""
    _flags(refine, options)
    m, m_star = _images(m, m_star, 2)
    N = m.shape[0]
    vis = _visible(visible, (N,))
    if prev_theta is not None and np.ndim(prev_theta) != 0:
        raise ValueError(f"prev_theta must be None or a number, got shape {np.shape(prev_theta)}")
    prev = _prev(prev_theta, 1)[0]
    rho = np.empty(N)
    th, tx, ty, r0, res, st, rs, md = estimate_row(m, m_star, vis, prev, bool(refine), _options(options), rho)
    return MotionEstimate(theta=th, t_scaled=np.array([tx, ty]), ref_index=int(r0), depth_ratios=rho, residual=res,
                          status=STATUS_NAMES[st], message=REASONS[rs], model=MODEL_NAMES[md])


def closed_form_motion(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray | None = None,
                       prev_theta: float | None = None, *,
                       options: EstimatorOptions = DEFAULT_OPTIONS) -> MotionEstimate:
    """The closed form alone: Eqs. (22)-(28) and (15)-(16) (two roots: (25)-(26))."""
    return estimate_motion(m, m_star, visible, prev_theta, refine=False, options=options)


def pose_from_motion(theta: np.ndarray, t_scaled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(h, c)``: heading ``h = -theta`` and position ``c = -R(h) t`` of the current camera in
    ``F*``, in units of the reference point's depth ``X_ref*`` (inverting Eq. (7),
    ``P = R(theta) P* + T``: ``T = -R(theta) c``).  ``theta`` ``(B,)``, ``t_scaled`` ``(B, 2)``.

    >>> h, c = pose_from_motion(np.array([-0.3]), np.array([[0.4073784, -0.2211761]]))
    >>> h.round(6).tolist(), (c * 2.2).round(4).tolist()   # X_ref* = 2.2 m
    ([0.3], [[-1.0, 0.2]])
    """
    h = -np.asarray(theta, dtype=float)
    t = np.asarray(t_scaled, dtype=float)
    c, s = np.cos(h), np.sin(h)
    return h, -np.stack([c * t[..., 0] - s * t[..., 1], s * t[..., 0] + c * t[..., 1]], axis=-1)
