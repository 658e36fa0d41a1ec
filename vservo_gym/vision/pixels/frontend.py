"""The paper's feature front-end (Sec. VI-B): colour thresholding, blobs, centroids.

:func:`extract` measures the image position of each coloured disc:

1. **threshold** -- one compiled pass looks every ``scan_stride``-th pixel of every
   ``scan_stride``-th row up in a table of the palette (5 bits per channel, built once per
   palette): a pixel is of colour ``k`` when its chroma (grey removed) lies along colour
   ``k``'s within ``hue_tolerance`` and at ``alpha >= alpha_min`` of its length (see
   :mod:`._blobs`: ``alpha`` is the coverage, so the test ignores brightness, exposure and
   grey textures).  This gives each colour's bounding box.  A disc is found for sure when its
   image holds a stride x stride square (radius >= stride / sqrt 2: 2.1 px at the default 3,
   a 3 cm disc up to 11 m at f = 800 px).  Measured at 780x582 against ``cv2.GaussianBlur``
   5x5 of the frame (``benchmarks/pixels.py``, 2 loaded cores): this pass at stride 1 takes
   0.9-1.1 blurs, four ``cv2.inRange`` (one per colour) 1.2-2.2, with
   ``cv2.connectedComponentsWithStats`` on each mask 12-14; at stride 3, 0.08-0.13;
2. **blobs** -- in the box widened by ``stride + ring + 1`` px each pixel is classified
   exactly and split into 8-connected components (compiled union-find: on these small boxes
   it beat ``cv2.connectedComponentsWithStats`` + ``cv2.dilate``, whose per-call cost was
   40-60 us a blob on this 2-core machine);
3. **association by colour** -- feature ``k`` is the largest blob of colour ``k``.  A
   second blob of at least ``ambiguity_ratio`` of its area is a mis-association risk: the
   feature is reported not visible (``reason 'ambiguous'``), since a wrong point hurts the
   estimator more than a missing one; smaller ones are ignored as specks (counted in
   ``info['n_blobs']``).  So is a blob of two touching or overlapping discs of one colour
   (merged into one, its centroid between them): one disc's image is convex, so its chord
   profile along the major axis is unimodal, and a dip between two lobes of more than
   ``merge_dip`` (0.15) of the peak (``info['waist']``) is two discs.  Measured: single discs
   (any tilt, blur, noise, texture, motion blur) dip at most 0.06; touching pairs of radius
   >= 6 px at least 0.25; pairs overlapping by a quarter radius (centres 1.75 r apart) mostly
   above 0.15; heavier overlaps (centroid within about r/2 of a disc) and discs below ~4 px
   radius can pass;
4. **sub-pixel centroid** -- intensity weighting over the anti-aliased or blurred edge:
   weights ``min((alpha - bg) / level, 1)`` over the blob dilated by ``ring`` px, where
   ``level`` is the blob's plateau and ``bg`` a plane fitted to the box's background (a
   textured background's faint tint would otherwise pull the centroid); weights below 0.05
   are dropped as noise.  The centroid is the area centroid of the disc's image, the
   ellipse's centre: it differs from the projection of the 3-D centre by the perspective
   bias (for 3 cm discs seen up to 45 deg off their normal at f = 800 px: median 0.16 px,
   max 0.44 px at 1-1.5 m; 0.04 / 0.12 px at 2-3 m; falling as 1/X^2);
5. **visibility** -- not visible when the blob is missing, ambiguous, smaller than
   ``min_area`` px (weighted), cut (below), or its centroid outside the image shrunk by
   ``cam.margin_px`` (as :func:`~vservo_gym.vision.camera.in_field_of_view`).  A blob is
   cut when it reaches the image border or lies beside another colour (``occluded``: a
   pixel saturated in another hue within ``ring`` px).  Its full area is estimated, and it
   stays visible if its weighted area is at least ``min_visible_fraction`` of that:

   * one border: from the chord profile perpendicular to it (the column or row sums of
     the weights), fitted by ``c(t)^2 = quadratic(t)``, exact for any ellipse whether or
     not its centre is visible (:func:`._blobs.profile_area`; within 0.01 of the true
     fraction for a 12 px disc);
   * two borders, or another disc: the larger of an ellipse (``cv2.fitEllipse``) and a
     circle fitted to the free contour (away from the borders and the other colour).  An
     ellipse fitted to a short arc shrinks across it; the circle errs on the safe side.

   A cut blob kept visible has a biased centroid (the centroid of its visible part: about
   2 px for a 12 px disc 80 % visible); ``info['fraction']`` and ``info['cut']`` say so.

Invisible features get ``uv = 0`` and ``visible = False`` (the env's convention, never NaN).

Example::

    >>> import numpy as np
    >>> from vservo_gym.vision.camera import CameraIntrinsics
    >>> from vservo_gym.vision.pixels.render import ImageOptions, render, feature_colours
    >>> cam = CameraIntrinsics(fu=800., fv=800., u0=390., v0=291., width=780, height=582)
    >>> P, n = np.array([[2.0, 0.1, 0.05], [2.5, -0.2, 0.0]]), np.array([[1.0, 0, 0], [1.0, 0, 0]])
    >>> img = render(P, n, cam, ImageOptions())
    >>> uv, vis, info = extract(img, cam, feature_colours(ImageOptions(), 3))
    >>> uv.round(2).tolist(), vis.tolist(), info["reason"]
    ([[350.0, 271.0], [454.0, 291.0], [0.0, 0.0]], [True, True, False], ['ok', 'ok', 'missing'])
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from vservo_gym.core.geometry import wrap_angle
from vservo_gym.core import fields as F
from vservo_gym.vision import checks
from vservo_gym.vision.camera import CameraIntrinsics
from vservo_gym.vision.pixels import _blobs

__all__ = ["FrontendOptions", "check_colours", "extract"]


@F.specified(prefix="frontend ")
@dataclass(frozen=True)
class FrontendOptions:
    """Thresholds of :func:`extract` (see the module docstring).

    Allowed (``TypeError`` for a wrong type, ``ValueError`` outside; from the field specs):

    {spec_table}
    """

    alpha_min: float = F.real(0.55, 0.0, 1.0, low_open=True, high_open=True,
                              doc="the colour threshold, a fraction of the palette colour's chroma; 0.55 keeps a "
                                  "50/50 blend of two default colours out of every class")
    hue_tolerance: float = F.real(0.5, 0.0, 1.0, low_open=True, doc="tangent of the largest hue error")
    min_area: float = F.real(10.0, 0.0, 1e6, unit="pixels")
    min_visible_fraction: float = F.real(0.8, 0.0, 1.0)
    ambiguity_ratio: float = F.real(0.5, 0.0, 1.0, low_open=True)
    subpixel: bool = F.boolean(True, doc="False: the plain centroid of the thresholded pixels")
    scan_stride: int = F.integer(3, 1, 4, unit="pixels", doc="discs of radius below ``stride / sqrt 2`` px may be missed")
    ring: int = F.integer(2, 0, 4, unit="pixels",
                          doc="how far beyond the threshold the edge weights reach, and the reach of the occlusion "
                              "test; 2 covers a blur of sigma 1; a wider blur only loses symmetric tails")
    merge_dip: float = F.real(0.15, 0.0, 1.0, low_open=True,
                              doc="step 3: a blob whose chord profile dips between two lobes by more than this "
                                  "fraction of its peak is two merged same-colour discs; 1 turns the test off")

    def __post_init__(self) -> None:
        F.validate(self)


@dataclass(frozen=True)
class _Palette:
    chroma: np.ndarray  # (K, 2)
    lut: np.ndarray  # (32768,) uint8


def _palette_key(colours) -> tuple:
    try:
        a = np.asarray(colours)
        if a.dtype.kind in "iuf" and a.ndim == 2 and a.shape[1] == 3:
            return tuple(tuple(r) for r in a.tolist())
    except (TypeError, ValueError):
        pass
    checks.real_array(colours, "extract colours", (None, 3), 0, 255, "RGB")  # words the error
    raise ValueError(f"extract colours must be an (N, 3) array of RGB values, got {checks._got(colours)}")


_MIN_CHROMA = 20.0  # RGB units: below it a colour is (nearly) grey


def check_colours(colours, hue_tolerance: float = FrontendOptions.hue_tolerance, name: str = "extract colours") -> np.ndarray:
    """The palette rule of :func:`extract` (one home: the extractor and the env's make-time
    check both call it): ``colours`` (N, 3) RGB, 1 to 255 of them, each saturated (chroma >=
    20: a grey one cannot be separated from the grey background and ground) and every two
    at least ``2 atan(hue_tolerance)`` apart in hue (53 deg at the default 0.5: features are
    told apart by colour only).  Returns them as float64; a one-line ``ValueError`` naming
    ``name[i]`` (and ``name[j]``) otherwise.

    >>> check_colours([(234, 22, 128), (230, 30, 120)], name="image_options.colours")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: image_options.colours[0] (234, 22, 128) and image_options.colours[1] (230, 30, 120) are too similar: they ...
    """
    a = checks.real_array(colours, name, (None, 3), 0, 255, "RGB")
    if not 1 <= len(a) <= 255:
        raise ValueError(f"{name} must hold 1 to 255 colours, got {len(a)}")
    rgb = [tuple(int(v) if v == int(v) else float(v) for v in row) for row in a.tolist()]
    c = _blobs.chroma(a)
    norm = np.hypot(c[:, 0], c[:, 1])
    if (norm < _MIN_CHROMA).any():
        i = int(np.flatnonzero(norm < _MIN_CHROMA)[0])
        raise ValueError(f"{name}[{i}] {rgb[i]} is (nearly) grey (chroma {norm[i]:.0f} < {_MIN_CHROMA:.0f}): the front-end "
                         "thresholds colour against the grey background and ground and cannot separate it from them; "
                         "use saturated colours")
    ang = np.arctan2(c[:, 1], c[:, 0])
    gap = np.abs(wrap_angle(ang[:, None] - ang[None])) + np.eye(len(a)) * 10
    least = 2 * math.atan(hue_tolerance)
    if (gap < least).any():
        i, j = sorted(np.unravel_index(gap.argmin(), gap.shape))
        same = "are the same colour: they" if rgb[i] == rgb[j] else "are too similar: they"
        raise ValueError(f"{name}[{i}] {rgb[i]} and {name}[{j}] {rgb[j]} {same} differ in hue by {np.degrees(gap[i, j]):.0f} deg, "
                         f"less than the minimum {np.degrees(least):.0f} deg (twice the front-end's hue_tolerance {hue_tolerance:g}): "
                         "features are told apart by colour only")
    return a


@functools.lru_cache(maxsize=16)
def _palette(key: tuple, alpha_min: float, hue_tol: float) -> _Palette:
    c = _blobs.chroma(check_colours(key, hue_tol))
    return _Palette(c, _blobs.lookup_table(c, alpha_min, hue_tol))


def _check_image(image, cam: CameraIntrinsics) -> np.ndarray:
    checks.instance(cam, "extract cam", CameraIntrinsics)
    shape = (cam.height, cam.width, 3)
    if not (isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.shape == shape):
        got = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else checks._got(image)
        raise ValueError(f"extract image must be an RGB uint8 array of shape {shape} (the camera's), got {got}")
    return np.ascontiguousarray(image)


def extract(image: np.ndarray, cam: CameraIntrinsics, colours, options: FrontendOptions = FrontendOptions()):
    """Measure the discs of ``colours`` (N, 3) RGB (one per feature, all different) in the
    RGB ``image`` (H, W, 3) uint8 of camera ``cam``.

    Returns ``(uv, visible, info)``: ``uv`` (N, 2) float64 pixels (0 where not visible),
    ``visible`` (N,) bool, ``info`` a dict of (N,) arrays -- ``area`` (weighted px),
    ``fraction`` (estimated visible fraction, 1 if not cut), ``cut`` (touches the border or
    another colour), ``occluded`` (touches another colour), ``ambiguous``, ``n_blobs``, ``waist``
    (the dip between two lobes, ``merge_dip``) -- and ``reason``, a list of ``'ok'``, ``'missing'``, ``'small'``, ``'ambiguous'``, ``'cut'``,
    ``'margin'``.
    """
    checks.instance(options, "extract options", FrontendOptions)
    img = _check_image(image, cam)
    pal = _palette(_palette_key(colours), options.alpha_min, options.hue_tolerance)
    N, W, H = len(pal.chroma), cam.width, cam.height
    stats, res = np.empty((N, 5), np.int64), np.empty((N, 17))
    cols, rows = np.empty((N, W)), np.empty((N, H))
    _blobs.scan(img, pal.lut, options.scan_stride, stats)
    _blobs.measure_all(img, pal.chroma, stats, options.alpha_min, options.hue_tolerance, options.ring,
                       options.scan_stride + options.ring + 1, options.subpixel, res, cols, rows)
    fraction = np.empty(N)
    _blobs.fractions(res, cols, rows, fraction)
    for k in np.flatnonzero(np.isnan(fraction)):  # rare: two borders or another colour cut the blob
        area = _ellipse_area(img, int(k), pal, options, cam, res[k, 12:16].astype(int))
        fraction[k] = min(res[k, 0] / area, 1.0) if area > 0 else 0.0
    uv, code, flags = np.empty((N, 2)), np.empty(N, np.int64), np.empty((N, 3), bool)
    _blobs.decide(res, fraction, options.min_area, options.min_visible_fraction, options.ambiguity_ratio, options.merge_dip,
                  *cam.margin_px, W, H, uv, code, flags)
    info = {"area": res[:, 0], "fraction": fraction, "cut": flags[:, 0], "occluded": flags[:, 1], "ambiguous": flags[:, 2],
            "n_blobs": res[:, 9].astype(np.int64), "waist": res[:, 16], "reason": [_REASONS[c] for c in code.tolist()]}
    return uv, code == 0, info


_REASONS = ("ok", "missing", "ambiguous", "small", "cut", "margin")


def _ellipse_area(img, k: int, pal: _Palette, o: FrontendOptions, cam: CameraIntrinsics, box) -> float:
    """Full area of a blob cut by two borders or by another disc: the larger of the ellipse
    (``cv2.fitEllipse``) and the circle (algebraic least squares) fitted to its free contour,
    the boundary pixels away from the image border and from other colours (nan with fewer
    than 6).  An ellipse fitted to a short arc shrinks across it; the circle does not, and
    the larger area errs on the safe side (a lower visible fraction).  The contour runs
    through boundary pixel centres, half a pixel inside the edge: the radii get it back."""
    x0, y0, x1, y1 = box
    h, w = y1 - y0, x1 - x0
    alpha, mask, other = np.empty((h, w), np.float32), np.empty((h, w), bool), np.empty((h, w), bool)
    _blobs.roi_classes(img[y0:y1, x0:x1], pal.chroma[k, 0], pal.chroma[k, 1], o.alpha_min, o.hue_tolerance, alpha, mask, other)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=8)
    if n < 2:
        return math.nan
    blob = (labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts = max(contours, key=len)[:, 0, :]
    size = 2 * max(o.ring, 1) + 1  # the blend of opposite hues is grey: not "other", but beside it
    near = cv2.dilate(other.view(np.uint8), np.ones((size, size), np.uint8))
    x, y = pts[:, 0] + x0, pts[:, 1] + y0
    free = (x > 0) & (x < cam.width - 1) & (y > 0) & (y < cam.height - 1) & (near[pts[:, 1], pts[:, 0]] == 0)
    if free.sum() < 6:
        return math.nan
    p = pts[free].astype(np.float64)
    (_, _), (a, b), _ = cv2.fitEllipse(p.astype(np.float32))
    (D, E, F), *_ = np.linalg.lstsq(np.column_stack([p, np.ones(len(p))]), -(p * p).sum(1), rcond=None)
    r = math.sqrt(max((D * D + E * E) / 4.0 - F, 0.0))
    return max(math.pi / 4.0 * (a + 1.0) * (b + 1.0), math.pi * (r + 0.5) ** 2)
