"""Types, constants and the small closed-form pieces of the estimator
(Eqs. (11)-(12), (22)-(26)); see :mod:`vservo_gym.vision.estimation`."""
from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from vservo_gym.core.geometry import wrap_angle_atan2
from vservo_gym.core import fields as F


STATUS_OK, STATUS_TWO_POINT, STATUS_DEGENERATE, STATUS_INSUFFICIENT = 0, 1, 2, 3
STATUS_NAMES: tuple[str, ...] = ("ok", "two_point", "degenerate", "insufficient")
#: Normalized coordinates beyond this (a point within 1e-6 rad of the image plane, outside any
#: camera's view) count as not visible, like non-finite ones: it keeps every product of the
#: estimator (up to ~coordinate^4 / z_min) far from overflow.
MAX_COORD = 1e6
(REASON_FEW_POINTS, REASON_AT_HORIZON, REASON_VERTICAL_LINE, REASON_VERTICAL_PLANE, REASON_DESIRED_COLLAPSED,
 REASON_CURRENT_COLLAPSED, REASON_NO_FIT, REASON_NONFINITE, REASON_OUTLIER) = range(1, 10)
#: Messages by reason code (``MotionEstimateBatch.reason``); 0 = nothing wrong.
REASONS: tuple[str, ...] = (
    "",
    "fewer than 2 visible points with finite coordinates within the field of view (|y|, |z| <= max_view)",
    "fewer than 2 points with |z| and |z*| >= z_min (points at the camera height)",
    "two points on one vertical line (Property 1): a_12 = b_12 = c_12 = 0",
    "rank condition (28) fails: points on one vertical plane (Property 2)",
    "desired image collapsed: the visible features span less than min_spread * noise_sigma",
    "current image collapsed: the visible features span less than min_spread * noise_sigma",
    "no fit keeps every visible point in front of the camera: the residual (29) is not finite",
    "non-finite result (overflow) in theta, t or the depth ratios",
    "outlier: a point's reprojection residual exceeds outlier_residual and no single point left out explains the rest",
)
MODEL_PLANAR, MODEL_ROTATION = 0, 1
#: Names by model code (``MotionEstimateBatch.model``): the full planar model (Eq. (29): theta,
#: t, depth ratios) or the rotation-only model chosen by the model selection (t = 0).
MODEL_NAMES: tuple[str, ...] = ("planar", "rotation")


@F.specified()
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
    min_spread: an image (desired or current) whose visible features span less than
        ``min_spread * noise_sigma`` in both y and z is ``degenerate``: collapsed to (nearly)
        one point, the features' relative positions are noise and any fit is arbitrary (yet
        LM would report it ``ok``).  Default 3: 1.2e-3 (0.9 px at f = 750 px) with the default
        noise_sigma, features within about a pixel; real images span ~100 times more, and
        two points 8-10 sigma apart still give two-point answers within ~1 deg, so the
        threshold is kept below that.  With ``noise_sigma=None`` it is ``tol_vert`` (two
        points closer than it in y are on one vertical line); 0 turns the check off.
    max_view: the field of view of any camera, in normalized units: a row with ``|y|`` or
        ``|z|`` above it in either image (more than ``atan(max_view)`` off the optical axis,
        78.7 deg at the default 5; the paper's cameras see 0.5) cannot be a visible point and
        counts as not visible, like a non-finite one.  Without it one such outlier row (10 to
        1e6) gave status ok with the angle wrong by up to 154 deg.
    outlier_residual: after the refinement (status ok; the closed form is left as the paper has
        it, its residuals are not least squares), a visible point whose reprojection residual
        ``|(y, z) - predicted|`` of (29) exceeds it is an outlier (for the rotation model: also in
        the planar fit, which holds the translation the rotation model leaves out).  With ``n >= 4`` visible points
        each one is left out in turn; if exactly one such refit keeps every residual within it,
        that answer is returned (the point gets depth ratio 0, like a hidden one), else the
        status is ``degenerate`` (reason outlier): a wrong point must not give a confident
        answer.  With 3 points an outlier can only be detected, and with 2 not even that (the
        fit is exact).  Default 0.02 (15 px at f = 750 px, 50 default ``noise_sigma``): no inlier
        fit was flagged in our sweeps (25,600 random scenes at 0-1.5 px of noise; the analytic
        policy's episodes at 0.3-2 px); raise it for noisier images; ``inf`` turns it off.

    Every field is checked on construction (TypeError for a wrong type, ValueError out of
    range; a bool is not a number), from the field specs:

    {spec_table}

    >>> EstimatorOptions(select_alpha=0.0)
    Traceback (most recent call last):
    ...
    ValueError: select_alpha must be in [1e-15, 1), got 0.0
    """

    z_min: float = F.real(0.01, 0.0, 1.0, low_open=True, doc="``z*/z`` is divided by it")
    tol_rank: float = F.real(1e-9, 0.0, 1.0)
    tol_vert: float = F.real(1e-3, 0.0, 1.0)
    noise_tol: float = F.real(3e-3, 0.0, 1.0)
    max_iter: int = F.integer(25, 1, 300, doc="more LM iterations can underflow the damping")
    n_refs: int = F.integer(3, 1, 64)
    doubt_dtheta: float = F.real(0.01, 0.0, math.pi)
    doubt_ratio: float = F.real(0.05, 0.0, 1.0)
    model_selection: bool = F.boolean(True)
    noise_sigma: float | None = F.real(4e-4, 0.0, 1.0, low_open=True, high_open=True, none_ok=True, none_said=False)
    select_alpha: float = F.real(1e-4, 1e-15, 1.0, high_open=True,
                                 doc="``1 - select_alpha`` must stay below 1 in float64 for the quantile")
    min_spread: float = F.real(3.0, 0.0, math.inf)
    max_view: float = F.real(5.0, 0.0, MAX_COORD, low_open=True, doc=":data:`MAX_COORD`")
    outlier_residual: float = F.real(0.02, 0.0, math.inf, low_open=True, high_open=True, inf_ok=True, doc="inf: the test off")

    def __post_init__(self) -> None:
        F.validate(self)  # normalised (numpy scalars -> float/int/bool): one hash per value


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
    return float(wrap_angle_atan2(phi + d)), float(wrap_angle_atan2(phi - d))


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



# ----------------------------------------------------------------------------- LM settings
_FTOL = 1e-10  # LM stops when the cost decreased by less than this fraction
_NEAR = 1e-2  # a further LM start within this of the first solution (theta, t) is cut short
# LM stopping: cost decrease below _FTOL (relative), or a step below 1e-7 in (theta, t) while
# the cost no longer halves (on noise-free data the cost keeps dropping fast: go on to exact)


# ----------------------------------------------------------------------------- model selection
def _select_z(o):
    return NormalDist().inv_cdf(1.0 - o.select_alpha)


def spread_threshold(o: EstimatorOptions) -> float:
    """The span below which an image counts as collapsed (``min_spread`` of :class:`EstimatorOptions`)."""
    if o.min_spread == 0.0:
        return 0.0
    return o.tol_vert if o.noise_sigma is None else o.min_spread * o.noise_sigma
