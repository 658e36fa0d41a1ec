"""Scalar twins of the batched randomness and math, for :mod:`vservo_gym.sim_scalar`.

Pure-Python transcriptions that give bit-identical results to their numpy originals:
the counter hash of :mod:`vservo_gym.noise` (:func:`bits`, :func:`uniform`,
:func:`uniform32`), the random-scene sampler :func:`vservo_gym.scenes.sample_random_points`
(:func:`sample_random_points1`), :func:`vservo_gym.sim.wrap_angle` (:func:`wrap`), and
``cos``/``sin`` checked at import against numpy's (numpy's are called on the scalar where a
platform's libm differs).  ``tests/test_sim_scalar.py`` holds each twin to its original.
"""
from __future__ import annotations

import math

import numpy as np

from .scenes import _SCENE_COUNTER

__all__ = ["bits", "uniform", "uniform32", "sample_random_points1", "wrap", "cos", "sin"]

_MASK = 0xFFFFFFFF
_PI = math.pi
_TWO_PI = 2 * math.pi


# --------------------------------------------------------------------------- hash (reference)
def _fmix32(h: int) -> int:
    h ^= h >> 16
    h = (h * 0x85EBCA6B) & _MASK
    h ^= h >> 13
    h = (h * 0xC2B2AE35) & _MASK
    h ^= h >> 16
    return h


def bits(key: tuple[int, int], counter: int, n: int) -> list[int]:
    """Pure-Python :func:`vservo_gym.noise._bits` for one env: ``n`` uint32 hashes."""
    base = _fmix32(((counter & _MASK) * 0x27D4EB2F & _MASK) ^ key[0]) ^ key[1]
    return [_fmix32((base + k * 0x9E3779B9) & _MASK) for k in range(n)]


def uniform(key: tuple[int, int], counter: int, n: int) -> list[float]:
    """Pure-Python :func:`vservo_gym.noise.uniform` (float64, exact)."""
    return [(b >> 8) * (1.0 / 16777216.0) + (0.5 / 16777216.0) for b in bits(key, counter, n)]


def uniform32(key: tuple[int, int], counter: int, n: int) -> list[float]:
    """Pure-Python :func:`vservo_gym.noise.uniform32`: the float32 values as floats.
    ``(k + 0.5)`` is rounded to float32 (24 bits: ties to even for ``k >= 2**23``)."""
    out = []
    for b in bits(key, counter, n):
        k = b >> 8
        v = k + 0.5 if k < 0x800000 else float(k + (k & 1))  # round-half-even to 24 bits
        out.append(v * (1.0 / 16777216.0))
    return out


# --------------------------------------------------------------------------- random scene


def sample_random_points1(key: tuple[int, int], n_features: int, spec, camera, min_depth: float, batch: int = 4):
    """:func:`vservo_gym.scenes.sample_random_points` for one key, in scalars: the same
    candidates (counter ``_SCENE_COUNTER - k``, ``batch`` per counter, ``3N + 3`` uniforms
    each), the same visibility test (pixels, margins) at the goal and at the start, the
    same first accepted candidate.  Returns ``(points [(x, y, z)] * N, (x, y, h))``."""
    N = n_features
    lo = (spec.x_range[0], spec.y_range[0], spec.z_range[0])
    span = (spec.x_range[1] - lo[0], spec.y_range[1] - lo[1], spec.z_range[1] - lo[2])
    slo = (spec.start_x[0], spec.start_y[0], spec.start_h[0])
    sspan = (spec.start_x[1] - slo[0], spec.start_y[1] - slo[1], spec.start_h[1] - slo[2])
    mah = spec.min_abs_height
    fu, fv, u0, v0 = camera.fu, camera.fv, camera.u0, camera.v0
    mu, mv = camera.margin_px
    u_hi, v_hi = camera.width - mu, camera.height - mv
    per = 3 * N + 3
    k0, k1 = key
    for k in range(max(1, -(-spec.max_tries // batch))):
        counter = (_SCENE_COUNTER - k) & _MASK
        base = _fmix32((counter * 0x27D4EB2F & _MASK) ^ k0) ^ k1
        for b in range(batch):
            u = [(_fmix32((base + j * 0x9E3779B9) & _MASK) >> 8) * (1.0 / 16777216.0) + (0.5 / 16777216.0)
                 for j in range(b * per, (b + 1) * per)]
            pts = []
            for i in range(N):
                px = lo[0] + span[0] * u[3 * i]
                py = lo[1] + span[1] * u[3 * i + 1]
                pz = lo[2] + span[2] * u[3 * i + 2]
                if abs(pz) < mah:
                    pz = (1.0 if pz >= 0 else -1.0) * mah
                pts.append((px, py, pz))
            start = (slo[0] + sspan[0] * u[3 * N], slo[1] + sspan[1] * u[3 * N + 1], slo[2] + sspan[2] * u[3 * N + 2])
            ok = True
            for x, y, h in ((0.0, 0.0, 0.0), start):  # camera.points_in_camera, normalize, in_field_of_view
                c, s = _cos(h), _sin(h)
                for px, py, pz in pts:
                    dx, dy = px - x, py - y
                    X = c * dx + s * dy
                    Y = -s * dx + c * dy
                    inv = 1.0 / X if X > 0 else 0.0
                    uu = u0 - fu * (Y * inv)
                    vv = v0 - fv * (pz * inv)
                    if not (X > min_depth and uu >= mu and uu <= u_hi and vv >= mv and vv <= v_hi):
                        ok = False
                        break
                if not ok:
                    break
            if ok:
                return pts, start
    raise ValueError(
        f"random scene: no draw in {spec.max_tries} tries had all {n_features} points visible at the goal "
        "and at the start; widen the image or narrow RandomSceneSpec"
    )


# --------------------------------------------------------------------------- libm
def _agrees(f, g, *args: np.ndarray) -> bool:
    ref = g(*args)
    return all(f(*(float(a[i]) for a in args)) == ref[i] for i in range(ref.size))


def _calibrate():
    """The scalar functions that equal numpy's float64 ``cos`` and ``sin`` here."""
    rng = np.random.default_rng(12345)
    x = np.concatenate([rng.uniform(-8, 8, 1500), rng.uniform(-1e-3, 1e-3, 300), rng.uniform(-400, 400, 300),
                        [0.0, -0.0, 1e-300, 2.0**-500, 3.0, 4.0, 1e300]])
    cos = math.cos if _agrees(math.cos, np.cos, x) else (lambda a: float(np.cos(a)))
    sin = math.sin if _agrees(math.sin, np.sin, x) else (lambda a: float(np.sin(a)))
    return cos, sin


_cos, _sin = _calibrate()


def wrap(a: float) -> float:
    """:func:`vservo_gym.sim.wrap_angle` of a float (Python's ``%`` is numpy's ``remainder``)."""
    return (a + _PI) % _TWO_PI - _PI


cos, sin = _cos, _sin
