"""Field specs: each config field's type, bounds, unit, openness and whether None or inf is
allowed, declared once in the dataclass's field metadata.

From the specs come the checks (:func:`validate`, called by each config's ``__post_init__``,
in the one-line wording of :mod:`vservo_gym.core.checks`), the range table of the class
docstring (:func:`specified` fills its ``{spec_table}`` line), the README's table
(:func:`markdown_rows`, via ``python -m vservo_gym.tools.spec_tables``) and the test matrix
(``tests/test_field_specs.py``: values just inside and outside the bounds, a wrong type, NaN,
from the specs alone).  A rule that involves two fields (``min_visible`` at most the number of
features) stays explicit code after :func:`validate`, and its spec is ``custom`` (words only).

Example::

    >>> import dataclasses
    >>> from vservo_gym.core import fields as F
    >>> @F.specified()
    ... @dataclasses.dataclass(frozen=True)
    ... class Step:
    ...     '''A step.
    ...
    ...     {spec_table}
    ...     '''
    ...     dt: float = F.real(0.1, 0.0, 1.0, low_open=True, unit="seconds")
    ...     def __post_init__(self) -> None:
    ...         F.validate(self)
    >>> Step(dt=1).dt
    1.0
    >>> Step(dt=0)
    Traceback (most recent call last):
    ...
    ValueError: dt must be in (0, 1] (seconds), got 0
"""
from __future__ import annotations

import dataclasses
import functools
import math
import textwrap
from typing import Any, Callable

import numpy as np

from vservo_gym.core import checks

__all__ = ["Spec", "real", "integer", "boolean", "choice", "instance", "pair", "reals", "custom", "same_as", "spec_of", "specs",
           "check", "validate", "label", "describe", "specified", "markdown_rows"]

KINDS = ("real", "int", "bool", "choice", "instance", "pair", "reals", "custom")


@dataclasses.dataclass(frozen=True)
class Spec:
    """What one field accepts.  ``kind`` is one of :data:`KINDS`; ``low``/``high`` bound a
    real (``low_open``/``high_open``: the end excluded), an int, each entry of a ``pair`` or
    ``reals``; ``inf_ok``: ``+inf`` too; ``none_ok``: None too, said in the message as
    ``"None or ..."`` when ``none_said`` (the policies' wording) or not (put it in ``unit``);
    ``sizes``: the fewest and most entries of ``reals``; ``ordered``: a ``pair`` has low <= high;
    ``name``: the field's name in messages (default: the class prefix + the field name);
    ``doc``: its meaning, for the tables; ``accepts``: the allowed values in words, for a
    ``custom`` field (checked by explicit code); ``store``: keep the canonical value."""

    kind: str
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    unit: str = ""
    inf_ok: bool = False
    none_ok: bool = False
    none_said: bool = True
    options: tuple[str, ...] = ()
    cls: type | None = None
    sizes: tuple[int, int] = (2, 2)
    ordered: bool = True
    name: str = ""
    doc: str = ""
    accepts: str = ""
    store: bool = True

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"spec kind must be one of {KINDS}, got {self.kind!r}")


def _field(default: Any, spec: Spec, factory: Callable[[], Any] | None = None) -> Any:
    meta = {"spec": spec}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def real(default: Any, low: float = -math.inf, high: float = math.inf, **kw: Any) -> Any:
    """A real-number field (stored as ``float``; None or inf as the spec allows)."""
    return _field(default, Spec("real", low, high, **kw))


def integer(default: Any, low: int, high: int, **kw: Any) -> Any:
    """An int field in ``[low, high]`` (not a bool, not ``2.0``)."""
    return _field(default, Spec("int", low, high, **kw))


def boolean(default: Any, **kw: Any) -> Any:
    """A bool field (numpy's bool too; not 0/1, not a string)."""
    return _field(default, Spec("bool", **kw))


def choice(default: Any, options: tuple[str, ...], **kw: Any) -> Any:
    """A string among ``options``."""
    return _field(default, Spec("choice", options=tuple(options), **kw))


def instance(default: Any, cls: type, factory: Callable[[], Any] | None = None, **kw: Any) -> Any:
    """An instance of ``cls`` (None with ``none_ok``); ``factory`` builds the default."""
    return _field(default, Spec("instance", cls=cls, **kw), factory)


def pair(default: Any, low: float, high: float, **kw: Any) -> Any:
    """Two reals in ``[low, high]`` (low <= high unless ``ordered=False``), stored as a tuple of floats."""
    return _field(default, Spec("pair", low, high, **kw))


def reals(default: Any, low: float, high: float, sizes: tuple[int, int], **kw: Any) -> Any:
    """``sizes[0]`` to ``sizes[1]`` reals, each as :func:`real`, stored as a tuple of floats."""
    return _field(default, Spec("reals", low, high, sizes=sizes, **kw))


def custom(default: Any, accepts: str, factory: Callable[[], Any] | None = None, **kw: Any) -> Any:
    """A field checked by the class's own code (a rule across fields); ``accepts`` words it for the tables."""
    return _field(default, Spec("custom", accepts=accepts, **kw), factory)


def same_as(cls: type, name: str, default: Any = dataclasses.MISSING) -> Any:
    """A field that accepts what field ``name`` of ``cls`` accepts (its spec, not a copy of
    its bounds), e.g. an agent's ``v_max`` is a :class:`RobotLimits` ``v_max``."""
    return _field(default, spec_of(cls, name))


def spec_of(cls: type, name: str) -> Spec:
    """The spec of field ``name`` of the dataclass ``cls``."""
    for f in dataclasses.fields(cls):
        if f.name == name and "spec" in f.metadata:
            return f.metadata["spec"]
    raise KeyError(f"{cls.__name__} has no spec'd field {name!r}")


def specs(cls: type) -> dict[str, Spec]:
    """Every spec'd field of ``cls``, in declaration order."""
    return {f.name: f.metadata["spec"] for f in dataclasses.fields(cls) if "spec" in f.metadata}


def label(cls: type, name: str) -> str:
    """The name of field ``name`` in ``cls``'s messages."""
    return spec_of(cls, name).name or getattr(cls, "__spec_prefix__", "") + name


def _real(spec: Spec, value: Any, name: str) -> float | None:
    if value is None and spec.none_ok:
        return None
    try:
        return checks.real(value, name, spec.low, spec.high, low_open=spec.low_open, high_open=spec.high_open,
                           unit=spec.unit, inf_ok=spec.inf_ok)
    except (TypeError, ValueError) as err:
        if not (spec.none_ok and spec.none_said):
            raise
        raise type(err)(str(err).replace(" must be ", " must be None or ", 1)) from None


@functools.lru_cache(maxsize=None)
def _reals_parts(spec: Spec) -> tuple[str, Spec]:
    """The words of a ``reals`` spec and the spec of each entry (worked out once per spec)."""
    lo, hi = spec.sizes
    n = f"{lo}" if lo == hi else f"{lo} to {hi}"
    what = (f"{'None or ' if spec.none_ok else ''}a sequence of {n} reals "
            f"{checks.interval(spec.low, spec.high, spec.low_open)}{checks._suffix(spec.unit)}")
    return what, dataclasses.replace(spec, kind="real", none_ok=False)


def _reals(spec: Spec, value: Any, name: str) -> tuple[float, ...] | None:
    if value is None and spec.none_ok:
        return None
    what, each = _reals_parts(spec)
    if isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype.kind in "iuf":
        value = tuple(value.tolist())
    if not isinstance(value, (tuple, list)):
        raise TypeError(f"{name} must be {what}, got {checks._got(value)}")
    if not spec.sizes[0] <= len(value) <= spec.sizes[1]:
        raise ValueError(f"{name} must be {what}, got {checks._got(value)} ({len(value)} entries)")
    try:
        return tuple(check(each, x, name) for x in value)
    except (TypeError, ValueError) as err:
        raise type(err)(f"{name} must be {what}, got {checks._got(value)}") from None


def check(spec: Spec, value: Any, name: str) -> Any:
    """``value`` in its canonical type, or ``TypeError``/``ValueError`` naming ``name``."""
    kind = spec.kind
    if kind == "real":
        if value is None and spec.none_ok:
            return None
        if not (spec.none_ok and spec.none_said):
            return checks.real(value, name, spec.low, spec.high, low_open=spec.low_open, high_open=spec.high_open,
                               unit=spec.unit, inf_ok=spec.inf_ok)
        return _real(spec, value, name)
    if kind == "int":
        return checks.integer(value, name, int(spec.low), int(spec.high), spec.unit)
    if kind == "bool":
        return checks.boolean(value, name)
    if kind == "choice":
        return checks.choice(value, name, spec.options)
    if kind == "instance":
        return checks.instance(value, name, spec.cls, none_ok=spec.none_ok)
    if kind == "pair":
        return checks.real_pair(value, name, spec.low, spec.high, spec.unit, ordered=spec.ordered)
    if kind == "reals":
        return _reals(spec, value, name)
    return value  # custom: the class's own code


@functools.lru_cache(maxsize=None)
def _plan(cls: type) -> tuple[tuple[str, Spec, str], ...]:
    """``(field, spec, name in messages)`` of each checked field of ``cls``, worked out once per class."""
    prefix = getattr(cls, "__spec_prefix__", "")
    return tuple((f.name, f.metadata["spec"], f.metadata["spec"].name or prefix + f.name)
                 for f in dataclasses.fields(cls) if "spec" in f.metadata and f.metadata["spec"].kind != "custom")


def validate(obj: Any) -> None:
    """Check every spec'd field of the frozen dataclass ``obj`` in declaration order and
    store its canonical value (``custom`` fields are left to the caller's code)."""
    for name, spec, label in _plan(type(obj)):
        value = check(spec, getattr(obj, name), label)
        if spec.store:
            object.__setattr__(obj, name, value)  # checks.put: a frozen dataclass


def _num(x: float) -> str:
    if x == math.pi or x == -math.pi:
        return "-pi" if x < 0 else "pi"
    if float(x).is_integer():
        k = round(math.log10(abs(x))) if x else 0
        return f"{'-' if x < 0 else ''}1e{k}" if abs(x) >= 1e5 and abs(x) == 10.0 ** k else str(int(x))
    return f"{x:g}".replace("e+0", "e").replace("e+", "e")


def _range(low: float, high: float, low_open: bool = False, high_open: bool = False) -> str:
    """``[0, 1]``, ``(0, pi]``, ``>= 0``, ``real`` (for the tables)."""
    return checks.interval(low, high, low_open, high_open, num=_num, unbounded="real", prefix="")


def describe(spec: Spec) -> str:
    """What ``spec`` accepts, in words (the tables' column)."""
    kind, unit = spec.kind, (f" {spec.unit}" if spec.unit else "")
    none = " or None" if spec.none_ok and "None" not in spec.unit else ""
    if kind == "real":
        text = f"{_range(spec.low, spec.high, spec.low_open, spec.high_open)}{' or inf' if spec.inf_ok else ''}{unit}{none}"
    elif kind == "int":
        text = f"int in {_range(spec.low, spec.high)}{unit}" if spec.low != spec.high - 1 else \
            f"int, {_num(spec.low)} or {_num(spec.high)}{unit}"
    elif kind == "bool":
        text = "bool"
    elif kind == "choice":
        names = [f"``{o!r}``" for o in spec.options]
        text = " or ".join(names) if len(names) <= 2 else ", ".join(names[:-1]) + " or " + names[-1]
    elif kind == "instance":
        text = f"{'an' if spec.cls.__name__[0] in 'AEIOU' else 'a'} {spec.cls.__name__}{none}"
    elif kind == "pair":
        text = f"(low, high), each in {_range(spec.low, spec.high)}{unit}" + (", low <= high" if spec.ordered else "")
    elif kind == "reals":
        lo, hi = spec.sizes
        n = f"{lo}" if lo == hi else f"{lo} to {hi}"
        text = f"{n} reals, each in {_range(spec.low, spec.high, spec.low_open)}{unit}{none}"
    else:
        text = spec.accepts
    return f"{text}; {spec.doc}" if spec.doc else text


def _rst_table(cls: type, indent: str) -> str:
    rows = [(f"``{name}``", describe(spec)) for name, spec in specs(cls).items()]
    w0 = max(len(r[0]) for r in rows)
    width = max(40, 100 - len(indent) - w0 - 2)  # a long description continues on lines with an empty first column
    body = [f"{indent}{(a if i == 0 else '').ljust(w0)}  {line}".rstrip()
            for a, b in rows for i, line in enumerate(textwrap.wrap(b, width, break_on_hyphens=False))]
    w1 = max(len(line) for line in body) - len(indent) - w0 - 2
    rule = f"{indent}{'=' * w0}  {'=' * w1}"
    return "\n".join([rule, *body, rule])


def specified(prefix: str = "") -> Callable[[type], type]:
    """Class decorator (above ``@dataclass``): ``prefix`` names the fields in the messages
    (``"camera "`` gives ``"camera fu must be ..."``) and the docstring's ``{spec_table}``
    line becomes the table of every spec'd field (the docs cannot drift from the checks)."""
    def wrap(cls: type) -> type:
        cls.__spec_prefix__ = prefix
        doc = cls.__doc__ or ""
        if "{spec_table}" in doc:
            lines = doc.split("\n")
            i = next(k for k, line in enumerate(lines) if "{spec_table}" in line)
            indent = lines[i][: len(lines[i]) - len(lines[i].lstrip())]
            lines[i] = _rst_table(cls, indent)
            cls.__doc__ = "\n".join(lines)
        return cls
    return wrap


def _shown(value: Any) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return f"{value:.1f}" if value.is_integer() else f"{value:.4g}"
    if dataclasses.is_dataclass(value):
        return f"{type(value).__name__}()"
    return repr(value)


def markdown_rows(obj: Any, names: list[str] | None = None) -> list[str]:
    """README table rows ``| `name` | `default` | accepts |`` of the fields ``names`` (default:
    every spec'd field) of the dataclass instance ``obj`` (its values are the defaults shown)."""
    table = specs(type(obj))
    rows = []
    for name in names or list(table):
        text = describe(table[name]).replace("``", "`")
        rows.append(f"| `{name}` | `{_shown(getattr(obj, name))}` | {text} |")
    return rows
