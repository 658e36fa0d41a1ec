"""Counter-based random numbers for the measurement model.

Each episode draws one 64-bit key from the env's ``np_random`` at reset; the noise of
frame ``t`` is then a pure function of ``(key, t, slot)`` (a murmur3-style integer hash).
This is what lets the batched :class:`~vservo_gym.envs.vector.ParkingVectorEnv` produce
exactly the single env's trajectories for the same seeds without one generator call per
sub-env per step: every env's stream depends only on its own key and step counter.

Example::

    >>> import numpy as np
    >>> from vservo_gym.noise import uniform, normal
    >>> key = np.array([[1, 2]], dtype=np.uint32)
    >>> u = uniform(key, np.array([0], dtype=np.uint32), 4)
    >>> u.shape, bool(((u > 0) & (u < 1)).all())
    ((1, 4), True)
    >>> bool((normal(key, np.array([3], np.uint32), 8) == normal(key, np.array([3], np.uint32), 8)).all())
    True
"""
from __future__ import annotations

import numpy as np

__all__ = ["draw_key", "uniform", "uniform32", "normal"]

_M1 = np.uint32(0x85EBCA6B)
_M2 = np.uint32(0xC2B2AE35)
_GOLD = np.uint32(0x9E3779B9)


def draw_key(rng: np.random.Generator) -> np.ndarray:
    """One episode key, ``(2,)`` uint32: one raw 64-bit draw of ``rng``'s bit generator
    (20x cheaper than ``rng.integers``, which matters when thousands of envs reset)."""
    raw = int(rng.bit_generator.random_raw())
    return np.array([raw & 0xFFFFFFFF, raw >> 32], dtype=np.uint32)


def _fmix32(h: np.ndarray) -> np.ndarray:
    h ^= h >> np.uint32(16)
    h *= _M1
    h ^= h >> np.uint32(13)
    h *= _M2
    h ^= h >> np.uint32(16)
    return h


def _bits(key: np.ndarray, counter: np.ndarray, n: int) -> np.ndarray:
    """``(B, n)`` uint32 hashes of (key ``(B, 2)``, counter ``(B,)``, slot ``0..n-1``)."""
    # One finalizer round per env (cheap, (B,)) mixes key and counter; one round per
    # slot decorrelates the n outputs.
    base = _fmix32(counter.astype(np.uint32) * np.uint32(0x27D4EB2F) ^ key[:, 0]) ^ key[:, 1]
    return _fmix32(base[:, None] + np.arange(n, dtype=np.uint32) * _GOLD)


def uniform(key: np.ndarray, counter: np.ndarray, n: int) -> np.ndarray:
    """``(B, n)`` float64 uniform in the open interval (0, 1)."""
    return (_bits(key, counter, n) >> np.uint32(8)).astype(np.float64) * (1.0 / 16777216.0) + (0.5 / 16777216.0)


def uniform32(key: np.ndarray, counter: np.ndarray, n: int) -> np.ndarray:
    """``(B, n)`` float32 uniform in (0, 1) with 24 random bits (exact in float32)."""
    u = (_bits(key, counter, n) >> np.uint32(8)).astype(np.float32)
    u += np.float32(0.5)
    u *= np.float32(1.0 / 16777216.0)
    return u


def normal(key: np.ndarray, counter: np.ndarray, n: int) -> np.ndarray:
    """``(B, n)`` standard normals by Box-Muller (``n`` even or odd)."""
    half = (n + 1) // 2
    u = uniform(key, counter, 2 * half)
    r = np.sqrt(-2.0 * np.log(u[:, :half]))
    a = (2.0 * np.pi) * u[:, half:]
    return np.concatenate([r * np.cos(a), r * np.sin(a)], axis=1)[:, :n]
