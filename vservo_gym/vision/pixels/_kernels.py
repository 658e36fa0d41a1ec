"""Numba kernels of the renderer: the exact image of a disc (a conic), its anti-aliased
rasterisation, the counter-based sensor noise.  All serial: on the 2-core development
machine, loaded by other jobs, numba's OpenMP pool took 5 ms to copy a 256-frame 84x84
batch that one thread copies in 0.4 ms (its threads spin waiting for a core).

Pixel convention (OpenCV's): pixel ``(row r, column c)`` is the unit square centred on
``(u, v) = (c, r)``; the image covers ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``.

The image of a disc (centre ``C``, unit normal ``n``, radius ``r``, all in the camera frame)
is the set of rays ``d`` that hit it: the ray meets the disc's plane at ``d (n.C)/(n.d)``,
inside when ``|d (n.C) - C (n.d)|^2 <= r^2 (n.d)^2``, i.e. ``d^T Qc d <= 0`` with
``Qc = k^2 I - k (C n^T + n C^T) + (|C|^2 - r^2) n n^T``, ``k = n.C``.  With
``d = (1, (u0 - u)/fu, (v0 - v)/fv)`` this is a conic in the pixels, an ellipse when the
whole disc is in front of the camera (the renderer checks ``min X > min_depth``).
Coordinates are taken relative to the projected centre (conditioning: the terms stay O(1)).
"""
from __future__ import annotations

import math

import numpy as np
from vservo_gym.core.jit import njit

from vservo_gym.vision.hashing import GOLD as _GOLD, M1 as _M1, MASK as _MASK, MC as _MC, fmix32 as _fmix32

_S32 = np.uint64(32)
_B255 = np.uint64(255)


@njit(cache=True, error_model="numpy")
def noise_base(seed, counter):
    """The hash state of frame ``(seed, counter)`` (both uint64): the noise of a frame is a
    pure function of these two numbers and the pixel index (the idea of ``sim.noise``)."""
    h = _fmix32(((counter & _MASK) * _MC & _MASK) ^ (seed & _MASK))
    return _fmix32(h ^ (seed >> _S32) ^ (((counter >> _S32) * _M1) & _MASK))


@njit(cache=True, error_model="numpy")
def disc_conic(C, n, r, fu, fv, u0, v0, q):
    """Fill ``q = [q00, q01, q11, q02, q12, q22]`` (``Q(du, dv) = q00 du^2 + 2 q01 du dv +
    q11 dv^2 + 2 q02 du + 2 q12 dv + q22``, negative inside, ``q22 = -1``) of the disc's image
    in coordinates relative to its projected centre; return that centre ``(uc, vc)`` and
    ``ok`` (False when the image is degenerate: edge-on disc, or not an ellipse)."""
    cx, cy, cz = C[0], C[1], C[2]
    nx, ny, nz = n[0], n[1], n[2]
    uc, vc = u0 - fu * cy / cx, v0 - fv * cz / cx
    k = nx * cx + ny * cy + nz * cz
    cc = cx * cx + cy * cy + cz * cz - r * r
    # Qc[i][j] = k^2 delta_ij - k (C_i n_j + n_i C_j) + cc n_i n_j; the columns of G
    # (d = G (du, dv, 1)) are (0, -1/fu, 0), (0, 0, -1/fv), (1, cy/cx, cz/cx)
    q11c = k * k - 2.0 * k * cy * ny + cc * ny * ny
    q22c = k * k - 2.0 * k * cz * nz + cc * nz * nz
    q12c = -k * (cy * nz + ny * cz) + cc * ny * nz
    q01c = -k * (cx * ny + nx * cy) + cc * nx * ny
    q02c = -k * (cx * nz + nx * cz) + cc * nx * nz
    q00c = k * k - 2.0 * k * cx * nx + cc * nx * nx
    a, b = cy / cx, cz / cx
    ifu, ifv = 1.0 / fu, 1.0 / fv
    # Qc g2 (g2 = (1, a, b)), then the entries g_i^T Qc g_j
    h0 = q00c + q01c * a + q02c * b
    h1 = q01c + q11c * a + q12c * b
    h2 = q02c + q12c * a + q22c * b
    s = h0 + a * h1 + b * h2  # Q at the projected centre
    if not (s < 0.0) or abs(k) < 1e-12 * (abs(cx) + abs(cy) + abs(cz)):
        return uc, vc, False
    q[0] = -(q11c * ifu * ifu) / s
    q[1] = -(q12c * ifu * ifv) / s
    q[2] = -(q22c * ifv * ifv) / s
    q[3] = -(-ifu * h1) / s
    q[4] = -(-ifv * h2) / s
    q[5] = -1.0
    ok = q[0] > 0.0 and q[0] * q[2] - q[1] * q[1] > 0.0
    return uc, vc, ok


@njit(cache=True, error_model="numpy")
def conic_extent(q):
    """Half-open local bounding box ``(du_lo, du_hi, dv_lo, dv_hi)`` of the ellipse ``q``
    (tangent lines from the dual conic, the adjugate)."""
    a00 = q[2] * q[5] - q[4] * q[4]
    a11 = q[0] * q[5] - q[3] * q[3]
    a22 = q[0] * q[2] - q[1] * q[1]
    a02 = q[1] * q[4] - q[3] * q[2]
    a12 = q[1] * q[3] - q[0] * q[4]
    du = math.sqrt(max(a02 * a02 - a00 * a22, 0.0))
    dv = math.sqrt(max(a12 * a12 - a11 * a22, 0.0))
    return (a02 - du) / a22, (a02 + du) / a22, (a12 - dv) / a22, (a12 + dv) / a22


@njit(cache=True, error_model="numpy")
def ellipse_centre_area(q):
    """Centre offset ``(du, dv)`` from the projected centre and the area (px^2) of ``q``."""
    det = q[0] * q[2] - q[1] * q[1]
    du = -(q[2] * q[3] - q[1] * q[4]) / det
    dv = -(q[0] * q[4] - q[1] * q[3]) / det
    val = q[5] + q[3] * du + q[4] * dv  # Q at the centre (negative)
    return du, dv, math.pi * (-val) / math.sqrt(det)


@njit(cache=True, error_model="numpy")
def drawable(C, n, r, min_depth):
    """The whole disc lies beyond the plane ``X = min_depth`` (its nearest point is at
    ``X = C_x - r sqrt(1 - n_x^2)``)."""
    return C[0] - r * math.sqrt(max(1.0 - n[0] * n[0], 0.0)) > min_depth


@njit(cache=True, inline="always", error_model="numpy")
def _coverage(q, du, dv, aa):
    """Coverage of the pixel whose centre is at ``(du, dv)`` from the projected centre:
    ``clamp(0.5 - s)``, ``s`` the signed distance (px) to the ellipse to second order along
    the gradient (exact for straight edges, a box-filtered edge for curved ones)."""
    q00, q01, q11, q02, q12, q22 = q[0], q[1], q[2], q[3], q[4], q[5]
    Q = q00 * du * du + 2.0 * q01 * du * dv + q11 * dv * dv + 2.0 * q02 * du + 2.0 * q12 * dv + q22
    if not aa:
        return 1.0 if Q <= 0.0 else 0.0
    gx = 2.0 * (q00 * du + q01 * dv + q02)
    gy = 2.0 * (q01 * du + q11 * dv + q12)
    g2 = gx * gx + gy * gy
    if Q * Q >= 2.25 * g2:  # more than 1.5 px from the edge (first order)
        return 0.0 if Q >= 0.0 else 1.0
    g = math.sqrt(g2)
    kk = (q00 * gx * gx + 2.0 * q01 * gx * gy + q11 * gy * gy) / g2
    disc = g2 - 4.0 * kk * Q
    s = 2.0 * Q / (g + math.sqrt(disc)) if disc > 0.0 else Q / g
    return min(max(0.5 - s, 0.0), 1.0)


@njit(cache=True, error_model="numpy")
def _draw_disc(img, C, n, col, cam, r, min_depth, aa, mu, mv, q):
    """Blend one disc into ``img`` (H, W, 3) uint8 with its :func:`_coverage`, averaged over
    the exposure when its image moves by ``(mu, mv)`` px during it: samples at most 1 px
    apart, centred on the frame time (a smear whose centroid is the still one's)."""
    if not drawable(C, n, r, min_depth):
        return
    uc, vc, ok = disc_conic(C, n, r, cam[0], cam[1], cam[2], cam[3], q)
    if not ok:
        return
    H, W = img.shape[0], img.shape[1]
    length = math.sqrt(mu * mu + mv * mv)
    ns = 1 if length < 0.5 else int(math.ceil(length)) + 1
    du0, du1, dv0, dv1 = conic_extent(q)
    hu, hv = 0.5 * abs(mu) if ns > 1 else 0.0, 0.5 * abs(mv) if ns > 1 else 0.0
    # a pixel centre more than 0.5 px outside the swept ellipse gets no coverage
    x0, x1 = max(int(math.ceil(uc + du0 - 0.5 - hu)), 0), min(int(math.floor(uc + du1 + 0.5 + hu)), W - 1)
    y0, y1 = max(int(math.ceil(vc + dv0 - 0.5 - hv)), 0), min(int(math.floor(vc + dv1 + 0.5 + hv)), H - 1)
    for y in range(y0, y1 + 1):
        for x in range(x0, x1 + 1):
            if ns == 1:
                cov = _coverage(q, x - uc, y - vc, aa)
            else:
                cov = 0.0
                for k in range(ns):
                    t = (k + 0.5) / ns - 0.5
                    cov += _coverage(q, x - uc - t * mu, y - vc - t * mv, aa)
                cov /= ns
            if cov <= 0.0:
                continue
            for c in range(3):
                p = float(img[y, x, c])
                img[y, x, c] = np.uint8(p + cov * (col[c] - p) + 0.5)


@njit(cache=True, error_model="numpy")
def render_frames(P, Nrm, cols, bg, cam, r, min_depth, aa, motion, out):
    """Frames ``out[b]`` (B, H, W, 3): the background ``bg`` (H, W, 3), then the discs of
    ``P[b]``/``Nrm[b]`` (B, N, 3) in colours ``cols`` (N, 3) far to near (painter's order
    by the depth of the centres), each smeared by its image motion ``motion[b, j]`` (px over
    the exposure; zeros: still).  ``cam = (fu, fv, u0, v0)``."""
    B, N = P.shape[0], P.shape[1]
    q = np.empty(6)
    order = np.empty(N, np.int64)
    flat, src = out.reshape(B, -1), bg.reshape(-1)
    for b in range(B):
        row = flat[b]
        for i in range(src.size):  # a flat loop: LLVM makes it a memcpy (slice assignment is 10x slower)
            row[i] = src[i]
        for j in range(N):  # insertion sort, far to near (N is small)
            k = j
            while k > 0 and P[b, order[k - 1], 0] < P[b, j, 0]:
                order[k] = order[k - 1]
                k -= 1
            order[k] = j
        for jj in range(N):
            j = order[jj]
            _draw_disc(out[b], P[b, j], Nrm[b, j], cols[j], cam, r, min_depth, aa, motion[b, j, 0], motion[b, j, 1], q)


@njit(cache=True, error_model="numpy")
def noise_bases(seeds, counters):
    """:func:`noise_base` of each frame (uint64 arrays of the same length)."""
    out = np.empty(seeds.shape[0], np.uint64)
    for b in range(seeds.shape[0]):
        out[b] = noise_base(seeds[b], counters[b])
    return out


@njit(cache=True, error_model="numpy")
def sensor(img, table, bases):
    """In place on frames ``img`` (B, H, W, 3) uint8: ``x <- table[x, byte]``, ``table``
    (256, 256) uint8 the exposure and noise ``clip(gain * x + offset + 0.5 + n)`` with ``n =
    std * Phi^-1((byte + 0.5) / 256)`` for one byte of a hash: one 32-bit hash of
    ``(bases[b], index // 4)`` gives the noise of 4 consecutive values (a Gaussian quantised
    to 256 levels, truncated at +-2.9 sigma)."""
    B = img.shape[0]
    flat = img.reshape(B, -1)
    n = flat.shape[1]
    for b in range(B):
        base = bases[b]
        row = flat[b]
        for j in range(n // 4):  # whole quads: a fixed inner loop that LLVM unrolls
            h = _fmix32((base + np.uint64(j) * _GOLD) & _MASK)
            for t in range(4):
                i = 4 * j + t
                row[i] = table[row[i], (h >> np.uint64(8 * t)) & _B255]
        h = _fmix32((base + np.uint64(n // 4) * _GOLD) & _MASK)
        for i in range(n - n % 4, n):
            row[i] = table[row[i], (h >> np.uint64(8 * (i % 4))) & _B255]


@njit(cache=True, error_model="numpy")
def ellipses(P, Nrm, r, cam, min_depth, out):
    """``out[j] = (u, v, area, drawn)`` of each disc's exact image: the ellipse's centre (its
    area centroid), area (px^2, unclipped) and 1.0 if it would be drawn."""
    q = np.empty(6)
    for j in range(P.shape[0]):
        out[j, :] = 0.0
        if not drawable(P[j], Nrm[j], r, min_depth):
            continue
        uc, vc, ok = disc_conic(P[j], Nrm[j], r, cam[0], cam[1], cam[2], cam[3], q)
        if ok:
            du, dv, area = ellipse_centre_area(q)
            out[j, 0], out[j, 1], out[j, 2], out[j, 3] = uc + du, vc + dv, area, 1.0



@njit(cache=True, error_model="numpy")
def prepare(P, Nrm, out):
    """Check the flat (M, 3) arrays ``P`` and ``Nrm`` (finite, ``|x| <= 1e6``) and write the
    unit normals to ``out``; 0 if fine, 1 for a bad ``P``, 2 for a bad ``Nrm``, 3 for a
    zero normal (one pass, so that validation costs the fast render nothing)."""
    for i in range(P.shape[0]):
        s = 0.0
        for c in range(3):
            if not abs(P[i, c]) <= 1e6:
                return 1
            if not abs(Nrm[i, c]) <= 1e6:
                return 2
            s += Nrm[i, c] * Nrm[i, c]
        if not s >= 1e-18:
            return 3
        s = 1.0 / math.sqrt(s)
        for c in range(3):
            out[i, c] = Nrm[i, c] * s
    return 0


@njit(cache=True, error_model="numpy")
def image_motion(P, cmd, fu, fv, exposure, offset, out):
    """``out[b, j]``: the image displacement (px) of point ``P[b, j]`` during ``exposure``
    under ``cmd[b] = (v, w)`` (:func:`vservo_gym.vision.pixels.render.image_motion`)."""
    for b in range(P.shape[0]):
        v, w = cmd[b, 0], cmd[b, 1]
        for j in range(P.shape[1]):
            X = P[b, j, 0]
            if not X > 1e-3:
                out[b, j, 0] = out[b, j, 1] = 0.0
                continue
            y, z = P[b, j, 1] / X, P[b, j, 2] / X
            dy = -w * (1.0 + y * y) + (v * y - w * offset) / X
            dz = -z * (w * y - v / X)
            out[b, j, 0], out[b, j, 1] = -fu * dy * exposure, -fv * dz * exposure
