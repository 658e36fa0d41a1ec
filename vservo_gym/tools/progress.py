"""Progress bars whose rate and ETA leave out the kernels' compile time.

On a fresh install the first episodes wait for numba to compile the kernels (seconds, once
per install; :mod:`vservo_gym.core.jit` prints a notice).  A plain ``tqdm`` bar counts that
wait in its rate, and its first ETA read hours.  :func:`progress_bar` is ``tqdm.auto.tqdm``
that moves its clock past the time spent compiling (:func:`vservo_gym.core.jit.compile_seconds`)
before each update.
"""
from __future__ import annotations

from typing import Any

from tqdm.auto import tqdm

from vservo_gym.core.jit import compile_seconds

__all__ = ["progress_bar", "CompileAwareBar"]


class CompileAwareBar(tqdm):
    """``tqdm`` whose elapsed time, rate and ETA exclude the package's compile time."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._compiled = compile_seconds()
        super().__init__(*args, **kwargs)

    def _skip_compile(self) -> None:
        now = compile_seconds()
        if now > self._compiled and not self.disable:
            self.start_t += now - self._compiled  # the elapsed time (the average rate) and the
            self.last_print_t += now - self._compiled  # interval since the last draw (the smoothed rate)
        self._compiled = now

    def update(self, n: float = 1) -> bool | None:
        self._skip_compile()
        return super().update(n)


def progress_bar(**kwargs: Any) -> CompileAwareBar:
    """A :class:`CompileAwareBar` with ``tqdm``'s keyword arguments."""
    return CompileAwareBar(**kwargs)
