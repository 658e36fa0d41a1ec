"""Counter-based random numbers for the measurement model.

When an env is seeded (``reset(seed=...)``, or its first reset), it draws one 64-bit
*stream key* from its ``np_random``; episode ``n`` of the stream has the key
:func:`episode_key` ``(stream, n)``, and every random number of the episode is a pure
function of ``(episode key, counter, slot)`` (a murmur3-style integer hash): frame ``t``
uses counter ``t``; the desired image, the start jitter and the random scene use reserved
counters near ``2**32``.  This is what lets one compiled kernel serve the single env and
the vector env with the same trajectories for the same seeds, autoresets included: an
env's numbers depend only on its own stream, episode and step, never on the batch, and
an autoreset needs no call back into Python.

The functions are numba ``@njit`` and callable from Python as well.

Example::

    >>> import numpy as np
    >>> from vservo_gym.sim.noise import hash_base, uniform64
    >>> base = hash_base(np.uint64(1), np.uint64(2), np.uint64(0))
    >>> u = [uniform64(base, j) for j in range(4)]
    >>> all(0.0 < x < 1.0 for x in u), u == [uniform64(base, j) for j in range(4)]
    (True, True)
"""
from __future__ import annotations

import numpy as np
from vservo_gym.core.jit import njit

from vservo_gym.vision.hashing import GOLD as _GOLD, MASK as _MASK, MC as _MC, fmix32 as _fmix32

__all__ = ["draw_key", "episode_key", "hash_base", "bits", "uniform64", "uniform32", "DESIRED_COUNTER", "JITTER_COUNTER", "SCENE_COUNTER",
           "RANDOMIZE_COUNTER"]

# Counters reserved for the episode's one-off draws (steps count from 0, far below them).
DESIRED_COUNTER = 0xFFFFFFFF  #: noise of the desired image
JITTER_COUNTER = 0xFFFFFFFE  #: start jitter of a fixed scene
RANDOMIZE_COUNTER = 0xFFFFFFFD  #: the episode's domain-randomized parameters (vservo_gym.sim.randomize)
SCENE_COUNTER = 0xFFFFFFF0  #: random-scene candidates use SCENE_COUNTER - k, k = 0, 1, ...

# uint64 arithmetic on values below 2**32 (vservo_gym.vision.hashing)
_S8 = np.uint64(8)
_INV24 = 1.0 / 16777216.0


def draw_key(rng: np.random.Generator) -> tuple[int, int]:
    """One stream key, two uint32 halves of one raw 64-bit draw of ``rng``'s bit generator
    (20x cheaper than ``rng.integers``, which matters when thousands of envs reset)."""
    raw = int(rng.bit_generator.random_raw())
    return raw & 0xFFFFFFFF, raw >> 32


@njit(cache=True)
def hash_base(k0, k1, counter):
    """The per-(key, counter) state of the hash: one finalizer round mixes both."""
    return _fmix32(((np.uint64(counter) * _MC) & _MASK) ^ np.uint64(k0)) ^ np.uint64(k1)


@njit(cache=True)
def bits(base, slot):
    """uint32 hash of slot ``slot`` under ``hash_base(key, counter)`` (as a uint64)."""
    return _fmix32((base + np.uint64(slot) * _GOLD) & _MASK)


@njit(cache=True)
def episode_key(s0, s1, episode):
    """The key ``(k0, k1)`` of episode ``episode`` of the stream ``(s0, s1)``."""
    base = hash_base(s0, s1, episode)
    return bits(base, 0), bits(base, 1)


@njit(cache=True)
def uniform64(base, slot):
    """float64 uniform in the open interval (0, 1), 24 random bits."""
    return float(bits(base, slot) >> _S8) * _INV24 + 0.5 * _INV24


@njit(cache=True)
def uniform32(base, slot):
    """float32 uniform in (0, 1), 24 random bits (exact in float32)."""
    return (np.float32(bits(base, slot) >> _S8) + np.float32(0.5)) * np.float32(_INV24)
