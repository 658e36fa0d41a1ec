"""Numba kernels of the front-end: the palette look-up scan, the per-blob colour weights and
moments, and the full-area estimate of a blob cut by the image border.

Colours are compared in the chroma plane (grey removed): ``c1 = (R - G)/sqrt(2)``,
``c2 = (R + G - 2B)/sqrt(6)``.  On a grey background a pixel that a disc of colour ``p``
covers by a fraction ``a`` has chroma ``a * chroma(p)`` whatever the brightness, so the
projection ``alpha = c.p / |p|^2`` is the coverage (times the exposure gain) and the
distance to the line, ``|c x p| / |p|^2``, measures the hue error in the same units.
"""
from __future__ import annotations

import math

import numpy as np
from vservo_gym.core.jit import njit

_R2, _R6 = 1.0 / math.sqrt(2.0), 1.0 / math.sqrt(6.0)
_WEIGHT_SLACK = 0.1  # hue slack of the edge weights (alpha units): noise dominates faint edge pixels
_WEIGHT_FLOOR = 0.05  # edge weights below this are taken for background noise
_OTHER_CHROMA = 0.3  # a pixel this saturated in another hue is another disc (or a blend with one)


def chroma(rgb: np.ndarray) -> np.ndarray:
    """``(..., 2)`` chroma of ``(..., 3)`` RGB values."""
    rgb = np.asarray(rgb, np.float64)
    return np.stack([(rgb[..., 0] - rgb[..., 1]) * _R2, (rgb[..., 0] + rgb[..., 1] - 2.0 * rgb[..., 2]) * _R6], -1)


def lookup_table(pal: np.ndarray, alpha_min: float, hue_tol: float) -> np.ndarray:
    """(32768,) uint8 class (0 = none, ``k + 1`` = palette colour ``k``) of each RGB cell of
    5 bits per channel, classified at the cell's centre: the colour with the largest
    ``alpha`` among those with ``alpha >= alpha_min`` and hue error ``<= hue_tol * alpha``."""
    i = np.arange(32768)
    rgb = np.stack([(i >> 10) & 31, (i >> 5) & 31, i & 31], -1) * 8.0 + 4.0
    c = chroma(rgb)
    p2 = (pal * pal).sum(1)
    along = (c @ pal.T) / p2
    perp = np.abs(c[:, :1] * pal[:, 1] - c[:, 1:] * pal[:, 0]) / p2
    ok = (along >= alpha_min) & (perp <= hue_tol * along)
    best = np.where(ok, along, -np.inf).argmax(1)
    return np.where(ok.any(1), best + 1, 0).astype(np.uint8)


@njit(cache=True, error_model="numpy")
def scan(img, lut, stride, stats):
    """Look every ``stride``-th pixel of every ``stride``-th row up in ``lut``; ``stats[k]``
    = (count, x_min, x_max, y_min, y_max) of the hits of class ``k + 1``."""
    for k in range(stats.shape[0]):
        stats[k, 0], stats[k, 1], stats[k, 2], stats[k, 3], stats[k, 4] = 0, 1 << 30, -1, 1 << 30, -1
    H, W = img.shape[0], img.shape[1]
    flat = img.reshape(-1)  # flat indexing: a third faster than img[y, x, c]
    for y in range(0, H, stride):
        i0 = y * W * 3
        for i in range(i0, i0 + 3 * W, 3 * stride):
            lab = lut[((np.int64(flat[i]) >> 3) << 10) | ((np.int64(flat[i + 1]) >> 3) << 5) | (np.int64(flat[i + 2]) >> 3)]
            if lab:
                x = (i - i0) // 3
                s = stats[lab - 1]
                s[0] += 1
                s[1], s[2], s[3], s[4] = min(s[1], x), max(s[2], x), min(s[3], y), max(s[4], y)


@njit(cache=True, error_model="numpy")
def roi_classes(roi, p1, p2, alpha_min, hue_tol, alpha, mask, other):
    """Over an RGB ``roi``: ``alpha`` (float32) = the signed projection on palette colour
    ``(p1, p2)`` where the hue fits (hue error within ``hue_tol * |alpha| + slack``), NaN
    elsewhere; ``mask`` = True where the pixel is of that colour (``alpha >= alpha_min``, hue
    error within ``hue_tol * alpha``); ``other`` = True where it is saturated (chroma >= 0.3
    of the palette colour's) in another hue: another disc, or the blend of this disc's edge
    with another one (the sign of an occlusion)."""
    inv = 1.0 / (p1 * p1 + p2 * p2)
    sat2 = _OTHER_CHROMA * _OTHER_CHROMA / inv
    for y in range(roi.shape[0]):
        for x in range(roi.shape[1]):
            r, g, b = float(roi[y, x, 0]), float(roi[y, x, 1]), float(roi[y, x, 2])
            c1, c2 = (r - g) * _R2, (r + g - 2.0 * b) * _R6
            a = (c1 * p1 + c2 * p2) * inv
            e = abs(c1 * p2 - c2 * p1) * inv
            # the hue fits, or the pixel is faint (background); not the opposite hue
            fits = e <= hue_tol * abs(a) + _WEIGHT_SLACK and a > -_WEIGHT_SLACK
            mask[y, x] = a >= alpha_min and e <= hue_tol * a
            alpha[y, x] = a if fits else np.nan
            other[y, x] = not fits and c1 * c1 + c2 * c2 >= sat2


@njit(cache=True, error_model="numpy")
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True, error_model="numpy")
def _join(labels, parent, y, x, best):
    """Merge the component of pixel ``(y, x)`` (if inside and labelled) with ``best``."""
    if x < 0 or x >= labels.shape[1] or labels[y, x] == 0:
        return best
    r = _find(parent, labels[y, x])
    if best == 0 or r == best:
        return r
    lo, hi = min(r, best), max(r, best)
    parent[hi] = lo
    return lo


@njit(cache=True, error_model="numpy")
def _components(mask, labels, parent, area):
    """8-connected components of ``mask`` (two passes, union-find): ``labels`` gets each
    pixel's root (0 = background), ``area[root]`` its size; returns the largest root, its
    area, the second largest area and the number of components."""
    h, w = mask.shape
    n = 0
    for y in range(h):
        for x in range(w):
            labels[y, x] = 0
            if not mask[y, x]:
                continue
            best = 0  # the neighbours already labelled: W, NW, N, NE
            best = _join(labels, parent, y, x - 1, best)
            if y > 0:
                best = _join(labels, parent, y - 1, x - 1, best)
                best = _join(labels, parent, y - 1, x, best)
                best = _join(labels, parent, y - 1, x + 1, best)
            if best == 0:
                n += 1
                parent[n] = n
                area[n] = 0
                best = n
            labels[y, x] = best
    big, a1, a2, count = 0, 0, 0, 0
    for y in range(h):
        for x in range(w):
            if labels[y, x]:
                r = _find(parent, labels[y, x])
                labels[y, x] = r
                area[r] += 1
    for r in range(1, n + 1):
        if parent[r] == r:
            count += 1
            if area[r] > a1:
                big, a1, a2 = r, area[r], a1
            elif area[r] > a2:
                a2 = area[r]
    return big, a1, a2, count


@njit(cache=True, error_model="numpy")
def _dilate(labels, comp, r, tmp, ring):
    """``ring`` = the component ``comp`` dilated by a (2r+1)^2 square: separable running
    counts, O(1) per pixel whatever ``r``."""
    h, w = labels.shape
    for y in range(h):
        c = 0
        for x in range(min(r, w)):
            c += labels[y, x] == comp
        for x in range(w):
            if x + r < w:
                c += labels[y, x + r] == comp
            if x - r - 1 >= 0:
                c -= labels[y, x - r - 1] == comp
            tmp[y, x] = c
    cnt = np.zeros(w, np.int64)
    for y in range(min(r, h)):
        for x in range(w):
            cnt[x] += tmp[y, x] > 0
    for y in range(h):
        for x in range(w):
            if y + r < h:
                cnt[x] += tmp[y + r, x] > 0
            if y - r - 1 >= 0:
                cnt[x] -= tmp[y - r - 1, x] > 0
            ring[y, x] = cnt[x] > 0


@njit(cache=True, error_model="numpy")
def _background_level(alpha, labels, comp, ring, other, mask):
    """The least-squares plane ``b0 + b1 x + b2 y`` through ``alpha`` of the box's background
    pixels (outside ``ring``, not ``other``, not ``mask``) -- a textured background's faint
    tint, to first order; a constant when too few pixels fit a plane -- and the largest
    ``alpha`` of the blob."""
    s00 = s01 = s02 = s11 = s12 = s22 = t0 = t1 = t2 = 0.0
    top = 0.0
    for y in range(alpha.shape[0]):
        for x in range(alpha.shape[1]):
            a = alpha[y, x]
            if labels[y, x] == comp:
                top = max(top, a)
            if ring[y, x] or other[y, x] or mask[y, x] or a != a:
                continue
            fx, fy = float(x), float(y)
            s00 += 1.0
            s01 += fx
            s02 += fy
            s11 += fx * fx
            s12 += fx * fy
            s22 += fy * fy
            t0 += a
            t1 += a * fx
            t2 += a * fy
    if s00 < 3.0:
        return 0.0, 0.0, 0.0, top
    # Cramer's rule on the 3x3 normal equations
    c00, c01, c02 = s11 * s22 - s12 * s12, s02 * s12 - s01 * s22, s01 * s12 - s02 * s11
    det = s00 * c00 + s01 * c01 + s02 * c02
    if s00 < 12.0 or not abs(det) > 1e-6 * s00 * s11 * s22:
        return t0 / s00, 0.0, 0.0, top
    c11, c12, c22 = s00 * s22 - s02 * s02, s01 * s02 - s00 * s12, s00 * s11 - s01 * s01
    b0 = (c00 * t0 + c01 * t1 + c02 * t2) / det
    b1 = (c01 * t0 + c11 * t1 + c12 * t2) / det
    b2 = (c02 * t0 + c12 * t1 + c22 * t2) / det
    return b0, b1, b2, top


@njit(cache=True, error_model="numpy")
def _moments(alpha, labels, comp, ring, other, bg, top, subpixel, x0, y0, W, H, col, row, wts):
    """Weights over ``ring``: ``min((alpha - bg) / level, 1)`` (floored), ``level`` the blob's
    plateau (the mean of ``alpha - bg`` over its pixels above 0.8 of ``top``), or 1 on the
    blob itself (not ``subpixel``).  Adds them to ``col``/``row`` (image indices) and writes
    them to ``wts`` (box indices, 0 elsewhere); returns
    ``(m00, m10, m01, level, cut_left, cut_right, cut_top, cut_bottom, touches_other)``."""
    h, w = alpha.shape
    b0, b1, b2 = bg
    s, n = 0.0, 0
    for y in range(h):
        for x in range(w):
            if labels[y, x] == comp and alpha[y, x] >= 0.8 * top:
                s += alpha[y, x] - (b0 + b1 * x + b2 * y)
                n += 1
    level = s / max(n, 1)
    m00 = m10 = m01 = 0.0
    cl = cr = ct = cb = touch = False
    for y in range(h):
        for x in range(w):
            wts[y, x] = 0.0
            if not ring[y, x]:
                continue
            touch |= other[y, x]
            if subpixel:
                q = (alpha[y, x] - (b0 + b1 * x + b2 * y)) / level
                if not q > _WEIGHT_FLOOR:  # NaN (another hue) fails too
                    continue
                q = min(q, 1.0)
            elif labels[y, x] == comp:
                q = 1.0
            else:
                continue
            u, v = x + x0, y + y0
            wts[y, x] = q
            m00 += q
            m10 += q * u
            m01 += q * v
            col[u] += q
            row[v] += q
            if q >= 0.25:
                cl |= u == 0
                cr |= u == W - 1
                ct |= v == 0
                cb |= v == H - 1
    return m00, m10, m01, level, cl, cr, ct, cb, touch


_LOBE_ELONGATION = 1.5  # variance ratio below which a blob is round: one disc (two would lie nearly on top)
_LOBE_MIN_AREA = 40.0  # px: smaller blobs have too few chords to tell (two discs of 3 px radius)
_LOBE_BIN = 2.0  # px: profile bins; 1 px bins alias along slanted axes (pixel centres project unevenly)


@njit(cache=True, error_model="numpy")
def _waist(wts, m00, cx, cy):
    """How far the weights ``wts`` (centroid ``(cx, cy)``, box indices) dip between two lobes, as
    a fraction of the peak of their chord profile along the major axis (0: none).  The
    image of one disc is an ellipse, convex also where the border clips it, so its chord
    profile is concave along any direction (never below the smaller of its maxima on either
    side; blur and motion smear keep it unimodal).  Two touching or overlapping same-colour
    discs merge into one blob whose profile along its major axis dips between their centres
    (to nearly 0 where they touch).  Blobs below ``_LOBE_MIN_AREA`` px or elongated less than
    ``_LOBE_ELONGATION`` give 0.  Each weight is split between its two nearest ``_LOBE_BIN``
    bins, then smoothed by [1, 2, 1]."""
    h, w = wts.shape
    s20 = s11 = s02 = 0.0
    for y in range(h):
        for x in range(w):
            q = wts[y, x]
            if q > 0.0:
                dx, dy = x - cx, y - cy
                s20 += q * dx * dx
                s11 += q * dx * dy
                s02 += q * dy * dy
    half, diff = 0.5 * (s20 + s02), math.sqrt(0.25 * (s20 - s02) ** 2 + s11 * s11)
    if not m00 >= _LOBE_MIN_AREA or not half + diff > _LOBE_ELONGATION * (half - diff):
        return 0.0
    ang = 0.5 * math.atan2(2.0 * s11, s20 - s02)
    ux, uy = math.cos(ang) / _LOBE_BIN, math.sin(ang) / _LOBE_BIN
    off = 0.5 * (h + w) / _LOBE_BIN + 3.0
    raw = np.zeros(int(2.0 * off) + 4)
    for y in range(h):
        for x in range(w):
            q = wts[y, x]
            if q > 0.0:
                t = (x - cx) * ux + (y - cy) * uy + off
                i = int(math.floor(t))
                f = t - i
                raw[i] += q * (1.0 - f)
                raw[i + 1] += q * f
    n = raw.shape[0]
    prof = np.zeros(n)
    for i in range(1, n - 1):
        prof[i] = 0.25 * raw[i - 1] + 0.5 * raw[i] + 0.25 * raw[i + 1]
    right = np.zeros(n + 1)  # right[i] = max(prof[i:])
    for i in range(n - 1, -1, -1):
        right[i] = max(right[i + 1], prof[i])
    left, dip = 0.0, 0.0
    for i in range(1, n - 1):
        left = max(left, prof[i - 1])
        dip = max(dip, min(left, right[i + 1]) - prof[i])
    return dip / right[0] if right[0] > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def measure_all(img, pal, stats, alpha_min, hue_tol, ring_r, pad, subpixel, res, cols, rows):
    """Per colour ``k`` with hits in ``stats`` (from :func:`scan`): classify its widened box,
    take the largest 8-connected blob, weight its dilation by ``ring_r`` px after removing
    the background's tint (:func:`_background_level`, :func:`_moments`).  ``res[k]`` =
    (m00, m10, m01, level, cut_left, cut_right, cut_top, cut_bottom, touches_other, n_blobs,
    area_1, area_2, x0, y0, x1, y1, waist (:func:`_waist`));
    ``cols[k]``/``rows[k]`` get the column/row sums of the weights (image indices)."""
    H, W = img.shape[0], img.shape[1]
    res[:, :] = 0.0
    cols[:, :] = 0.0
    rows[:, :] = 0.0
    for k in range(pal.shape[0]):
        if stats[k, 0] == 0:
            continue
        x0, x1 = max(stats[k, 1] - pad, 0), min(stats[k, 2] + pad + 1, W)
        y0, y1 = max(stats[k, 3] - pad, 0), min(stats[k, 4] + pad + 1, H)
        h, w = y1 - y0, x1 - x0
        alpha, mask, other = np.empty((h, w), np.float32), np.empty((h, w), np.bool_), np.empty((h, w), np.bool_)
        roi_classes(img[y0:y1, x0:x1], pal[k, 0], pal[k, 1], alpha_min, hue_tol, alpha, mask, other)
        labels, parent, area = np.empty((h, w), np.int64), np.empty(h * w + 1, np.int64), np.empty(h * w + 1, np.int64)
        comp, a1, a2, count = _components(mask, labels, parent, area)
        res[k, 9], res[k, 10], res[k, 11], res[k, 12], res[k, 13], res[k, 14], res[k, 15] = count, a1, a2, x0, y0, x1, y1
        if comp == 0:
            continue
        ring, tmp, wts = np.empty((h, w), np.bool_), np.empty((h, w), np.int64), np.empty((h, w))
        _dilate(labels, comp, ring_r, tmp, ring)
        b0, b1, b2, top = _background_level(alpha, labels, comp, ring, other, mask)
        m00, m10, m01, level, cl, cr, ct, cb, touch = _moments(alpha, labels, comp, ring, other, (b0, b1, b2), top, subpixel,
                                                               x0, y0, W, H, cols[k], rows[k], wts)
        res[k, 0], res[k, 1], res[k, 2], res[k, 3] = m00, m10, m01, level
        res[k, 4], res[k, 5], res[k, 6], res[k, 7], res[k, 8] = cl, cr, ct, cb, touch
        res[k, 16] = _waist(wts, m00, m10 / m00 - x0, m01 / m00 - y0) if m00 > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def saturation(img, out):
    """``out`` = ``max(R, G, B) - min(R, G, B)``: the colour discs bright on a dark grey
    background (proportional to the coverage on the edges), the image the tracker follows."""
    for y in range(img.shape[0]):
        for x in range(img.shape[1]):
            r, g, b = img[y, x, 0], img[y, x, 1], img[y, x, 2]
            out[y, x] = max(r, g, b) - min(r, g, b)


@njit(cache=True, error_model="numpy")
def _det3(a, b, c, d, e, f, g, h, i):
    """Determinant of the 3x3 matrix with rows (a, b, c), (d, e, f), (g, h, i)."""
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


@njit(cache=True, error_model="numpy")
def profile_area(c, lo, hi, reverse):
    """Full area of an ellipse from its chord profile ``c[lo:hi]`` perpendicular to one cut
    border (at ``lo``, or at ``hi - 1`` when ``reverse``).

    For any ellipse, the chord parallel to a line at distance ``t`` along its normal obeys
    ``c(t)^2 = L^2 (1 - ((t - t_c)/a)^2)``: a quadratic in ``t``.  A least-squares fit of
    ``c^2`` over the visible chords (the column or row sums of the weights, those above
    0.25 px) gives ``L`` (the longest chord, through the centre) and ``a`` (the half-width
    along ``t``) whether or not the centre is visible; the area is ``pi a L / 2 =
    (pi / 2) L^2 / sqrt(-C2)``.  The faint tip chord (partial pixels) is left out when more
    than 4 remain.  Returns nan when the fit is no ellipse (too few chords, not concave).
    """
    n, first, last = 0, -1, -1
    for i in range(lo, hi):
        if c[i] > 0.25:
            n += 1
            last = i
            if first < 0:
                first = i
    if n < 3:
        return np.nan
    tip = first if reverse else last
    s = np.zeros(5)  # sums of t^0..t^4
    r = np.zeros(3)  # sums of c^2 t^0..t^2
    for i in range(lo, hi):
        if c[i] > 0.25 and not (i == tip and n > 4):
            t, y = float(i - lo), c[i] * c[i]
            tk = 1.0
            for j in range(5):
                s[j] += tk
                if j < 3:
                    r[j] += y * tk
                tk *= t
    # normal equations for (c2, c1, c0) of c^2 = c2 t^2 + c1 t + c0, by Cramer's rule
    det = _det3(s[4], s[3], s[2], s[3], s[2], s[1], s[2], s[1], s[0])
    if not abs(det) > 0.0:
        return np.nan
    c2 = _det3(r[2], s[3], s[2], r[1], s[2], s[1], r[0], s[1], s[0]) / det
    c1 = _det3(s[4], r[2], s[2], s[3], r[1], s[1], s[2], r[0], s[0]) / det
    c0 = _det3(s[4], s[3], r[2], s[3], s[2], r[1], s[2], s[1], r[0]) / det
    if not c2 < 0.0:
        return np.nan
    L2 = c0 - c1 * c1 / (4.0 * c2)
    return math.pi / 2.0 * L2 / math.sqrt(-c2) if L2 > 0.0 else np.nan


@njit(cache=True, error_model="numpy")
def fractions(res, cols, rows, out):
    """``out[k]``: 1 for a blob not cut, the visible fraction from :func:`profile_area` for
    one cut by one border only, nan where the ellipse fit must decide (two borders, or
    another colour), 0 when missing or when the profile fit fails."""
    for k in range(res.shape[0]):
        cl, cr, ct, cb, touch = res[k, 4] > 0, res[k, 5] > 0, res[k, 6] > 0, res[k, 7] > 0, res[k, 8] > 0
        sides = cl + cr + ct + cb
        if res[k, 10] == 0:
            out[k] = 0.0
        elif touch or sides > 1:
            out[k] = np.nan
        elif sides == 0:
            out[k] = 1.0
        else:
            x0, y0, x1, y1 = int(res[k, 12]), int(res[k, 13]), int(res[k, 14]), int(res[k, 15])
            area = profile_area(cols[k], x0, x1, cr) if cl or cr else profile_area(rows[k], y0, y1, cb)
            out[k] = min(res[k, 0] / area, 1.0) if area > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def decide(res, fraction, min_area, min_fraction, ambiguity, merge_dip, mu, mv, W, H, uv, code, flags):
    """Per feature: ``uv`` (0 unless visible), ``code`` (0 ok, 1 missing, 2 ambiguous, 3
    small, 4 cut, 5 outside the margins; the first that applies), ``flags`` = (cut,
    occluded, ambiguous)."""
    for k in range(res.shape[0]):
        m00, found = res[k, 0], res[k, 10] > 0
        # a second blob as large, or two discs merged into one (a waist): which is the feature is unknown
        amb = found and (res[k, 9] > 1 and res[k, 11] >= ambiguity * res[k, 10] or res[k, 16] > merge_dip)
        flags[k, 0] = found and (res[k, 4] + res[k, 5] + res[k, 6] + res[k, 7] + res[k, 8]) > 0
        flags[k, 1] = found and res[k, 8] > 0
        flags[k, 2] = amb
        u, v = (res[k, 1] / m00, res[k, 2] / m00) if m00 > 0 else (0.0, 0.0)
        c = 0
        if not found:
            c = 1
        elif amb:
            c = 2
        elif not m00 >= max(min_area, 1e-9):
            c = 3
        elif not fraction[k] >= min_fraction:
            c = 4
        elif not (mu <= u <= W - mu and mv <= v <= H - mv):
            c = 5
        code[k] = c
        uv[k, 0], uv[k, 1] = (u, v) if c == 0 else (0.0, 0.0)
