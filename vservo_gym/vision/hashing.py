"""The integer hash behind every counter-based random number of the project: murmur3's
32-bit finalizer, on uint64 values below 2**32 (products stay below 2**64, so numba keeps
the type and plain Python, ``NUMBA_DISABLE_JIT=1``, never overflows).

Used by the measurement noise of the simulator (:mod:`vservo_gym.sim.noise`) and the sensor
noise of the camera images (:mod:`vservo_gym.vision.pixels`).

    >>> int(fmix32(np.uint64(1)))
    1364076727
"""
from __future__ import annotations

import numpy as np
from vservo_gym.core.jit import njit

__all__ = ["fmix32", "MASK", "M1", "M2", "MC", "GOLD"]

MASK = np.uint64(0xFFFFFFFF)
M1 = np.uint64(0x85EBCA6B)
M2 = np.uint64(0xC2B2AE35)
MC = np.uint64(0x27D4EB2F)  #: multiplier of a counter before it is mixed in
GOLD = np.uint64(0x9E3779B9)  #: step between the hash inputs of consecutive slots
_S13, _S16 = np.uint64(13), np.uint64(16)


@njit(cache=True, inline="always")
def fmix32(h):
    """murmur3's finalizer of the 32-bit value ``h`` (a uint64 below 2**32)."""
    h ^= h >> _S16
    h = (h * M1) & MASK
    h ^= h >> _S13
    h = (h * M2) & MASK
    h ^= h >> _S16
    return h
