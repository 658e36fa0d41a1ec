"""Named layouts of flat float64 vectors: the compiled kernels' parameters and state.

A numba kernel takes its parameters as one float64 vector (one argument, cheap to pass,
and a ``(B, P)`` matrix for per-env parameters), but a reader wants names.  A
:class:`Layout` is the one ordered field list from which both come: ``layout.at`` is a
namedtuple of the fields' start indices, which numba freezes as compile-time constants
(bound to a module global, ``I = P.at``, ``p[I.dt]`` compiles to the same load as
``p[0]``; numba cannot read the attribute of a :class:`Layout` object itself), and :meth:`Layout.pack` /
:meth:`Layout.unpack` fill and read a vector by name, so that no index is written twice.

Example::

    >>> P = Layout("dt", ("start", 3), "v_max")
    >>> P.at.start, P.at.v_max, P.size
    (1, 4, 5)
    >>> p = P.pack(dt=0.1, start=(1.0, 2.0, 3.0), v_max=0.5)
    >>> p.tolist()
    [0.1, 1.0, 2.0, 3.0, 0.5]
    >>> P.unpack(p)["start"].tolist()
    [1.0, 2.0, 3.0]
"""
from __future__ import annotations

import collections
from typing import Any, Mapping

import numpy as np

__all__ = ["Layout"]


class Layout:
    """An ordered list of named fields of a float64 vector.

    :param fields: a name (one value) or ``(name, width)`` per field, in vector order.
    :raises ValueError: a repeated name, a width below 1, or a name that is not an identifier.
    """

    def __init__(self, *fields: str | tuple[str, int]) -> None:
        names, widths = [], []
        for f in fields:
            name, width = (f, 1) if isinstance(f, str) else f
            if not name.isidentifier() or name.startswith("_"):
                raise ValueError(f"layout field name must be an identifier not starting with '_', got {name!r}")
            if name in names:
                raise ValueError(f"layout field {name!r} is declared twice")
            if int(width) < 1:
                raise ValueError(f"layout field {name!r} must have width >= 1, got {width!r}")
            names.append(name)
            widths.append(int(width))
        self.names: tuple[str, ...] = tuple(names)
        self.widths: dict[str, int] = dict(zip(names, widths))
        starts = np.concatenate([[0], np.cumsum(widths)[:-1]]).astype(int).tolist() if names else []
        #: the start index of every field, by name (a namedtuple: numba reads it as constants)
        self.at = collections.namedtuple("At", names)(*starts)
        self.size: int = int(sum(widths))

    def __repr__(self) -> str:
        return "Layout(" + ", ".join(n if w == 1 else f"({n!r}, {w})" for n, w in self.widths.items()) + ")"

    def slice(self, name: str) -> slice:
        """The indices of field ``name``."""
        start = getattr(self.at, name)
        return slice(start, start + self.widths[name])

    def pack(self, out: np.ndarray | None = None, **values: Any) -> np.ndarray:
        """A vector (or ``out``, filled in place) with every field set from ``values``.

        :raises TypeError: a field missing or an unknown name.
        :raises ValueError: a value whose size is not the field's width.
        """
        missing, unknown = set(self.names) - set(values), set(values) - set(self.names)
        if missing or unknown:
            raise TypeError(f"Layout.pack: missing fields {sorted(missing)}, unknown fields {sorted(unknown)}")
        row: list[float] = []  # one list, one array write: a vector packed per env and episode stays cheap
        for name in self.names:
            value, width = values[name], self.widths[name]
            if width == 1 and isinstance(value, (int, float, np.number, np.bool_)):
                row.append(float(value))
                continue
            v = np.asarray(value, dtype=np.float64).ravel()
            if v.size != width:
                raise ValueError(f"layout field {name!r} has width {width}, got {v.size} values")
            row.extend(v.tolist())
        if out is None:
            return np.array(row, dtype=np.float64)
        out[...] = row
        return out

    def unpack(self, vector: np.ndarray) -> Mapping[str, Any]:
        """The fields of ``vector`` by name: floats for width 1, arrays (copies) otherwise."""
        v = np.asarray(vector, dtype=np.float64)
        if v.shape[-1] != self.size:
            raise ValueError(f"a vector of this layout has {self.size} values, got shape {v.shape}")
        return {n: (float(v[getattr(self.at, n)]) if v.ndim == 1 and w == 1 else v[..., self.slice(n)].copy())
                for n, w in self.widths.items()}
