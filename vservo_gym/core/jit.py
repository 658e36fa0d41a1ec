"""numba's ``njit`` as every compiled function of the package uses it.

* **Cached.**  ``njit(cache=True)`` keeps the machine code in numba's cache (``__pycache__``
  next to the source, or ``NUMBA_CACHE_DIR``), so only the first process after an install
  compiles.  Where no cache directory can be written, numba raises at import; :func:`njit`
  compiles without a cache instead and warns once (:class:`CacheUnavailableWarning`): every
  process then compiles again, which is slow but not wrong.
* **A first-run notice.**  The first compile of one of the package's functions in a process
  writes one line to stderr (``VSERVO_GYM_QUIET=1`` silences it), so that a first
  ``gym.make`` or a progress bar that stalls for seconds says why.
* :func:`compile_seconds`: the time this process spent compiling the package's functions;
  progress bars (:mod:`vservo_gym.tools.progress`) leave it out of their rate and ETA.
"""
from __future__ import annotations

import os
import sys
import time
import warnings
from typing import Any, Callable

import numba
from numba.core import event

__all__ = ["njit", "compile_seconds", "CacheUnavailableWarning", "NOTICE", "cache_dir"]

#: the notice, once per process, at the first compile of one of the package's functions
NOTICE = ("vservo-gym: compiling the simulation kernels, once per install (about 10-30 s; "
          "later runs load them from numba's cache in {where})")
_PACKAGE = __name__.split(".")[0]


class CacheUnavailableWarning(UserWarning):
    """No numba cache directory can be written: the kernels compile in every process."""


def cache_dir() -> str:
    """Where numba keeps the package's compiled code: ``NUMBA_CACHE_DIR`` if set, else the
    ``__pycache__`` folders of the package (numba's user-wide cache where those are read-only)."""
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return numba.config.CACHE_DIR or f"the __pycache__ folders of {package}"


class _CompileClock(event.Listener):
    """Times the outermost compiles of the package's functions and shows the notice at the first."""

    def __init__(self) -> None:
        self.seconds, self.depth, self.started, self.shown = 0.0, 0, 0.0, False

    @staticmethod
    def _ours(ev: event.Event) -> bool:
        disp = (ev.data or {}).get("dispatcher")
        return getattr(getattr(disp, "py_func", None), "__module__", "").startswith(_PACKAGE + ".")

    def on_start(self, ev: event.Event) -> None:
        if not self._ours(ev):
            return
        if self.depth == 0:
            self.started = time.perf_counter()
            if not self.shown:
                self.shown = True
                if os.environ.get("VSERVO_GYM_QUIET", "") in ("", "0"):
                    print(NOTICE.format(where=cache_dir()), file=sys.stderr, flush=True)
        self.depth += 1

    def on_end(self, ev: event.Event) -> None:
        if not self._ours(ev) or self.depth == 0:
            return
        self.depth -= 1
        if self.depth == 0:
            self.seconds += time.perf_counter() - self.started


_CLOCK = _CompileClock()
event.register("numba:compile", _CLOCK)  # numba fires it for compiles only, not for loads from its cache


def compile_seconds() -> float:
    """Seconds this process has spent compiling the package's functions (0 on a warm cache),
    a compile in progress included."""
    if _CLOCK.depth:
        return _CLOCK.seconds + time.perf_counter() - _CLOCK.started
    return _CLOCK.seconds


_warned = False


def njit(*args: Any, cache: bool = True, **options: Any) -> Callable:
    """``numba.njit`` (same arguments, signatures included; ``cache=True`` by default), falling
    back to no cache with one :class:`CacheUnavailableWarning` where numba finds no writable
    cache directory."""
    if args and callable(args[0]):  # bare @njit
        return njit(*args[1:], cache=cache, **options)(args[0])

    def decorate(func: Callable) -> Callable:
        global _warned
        try:
            return numba.njit(*args, cache=cache, **options)(func)
        except RuntimeError as e:  # numba: "cannot cache function ...: no locator available for file ..."
            if not cache or "no locator available" not in str(e):
                raise
            if not _warned:
                _warned = True
                warnings.warn(f"vservo-gym: numba cannot write a cache ({e}); the kernels compile in every process "
                              "(set NUMBA_CACHE_DIR to a writable folder to keep them)", CacheUnavailableWarning, stacklevel=2)
            return numba.njit(*args, cache=False, **options)(func)

    return decorate
