"""Output checks of the long commands, made before the work: :func:`check_writable` probes a
destination the way :mod:`vservo_gym.tools.atomic` will write it (its folder created, a temporary
file created there and removed), so that ``--json /proc/nope/x.json`` or ``--out /proc/c`` is
refused in one line before any episode instead of after all of them.

:func:`remove_stale_temps` deletes the temporaries of a target that a killed writer left
behind (a SIGKILL between the atomic writer's temporary file and its rename cannot be caught).

    >>> import os, tempfile
    >>> d = tempfile.mkdtemp()
    >>> str(check_writable(os.path.join(d, "sub", "x.json"), "--json")).endswith("x.json")
    True
    >>> os.listdir(os.path.join(d, "sub"))
    []
"""
from __future__ import annotations

import os
import re
import time
from pathlib import Path

from vservo_gym.tools.atomic import atomic_path, check_destination

__all__ = ["check_writable", "check_folder", "remove_stale_temps", "STARTED"]

STARTED = time.time()  #: when this process imported the module: temporaries older than that are not its own


class _Probe(Exception):
    """Raised inside :func:`atomic_path` to abort the probe: the temporary file is removed, the target untouched."""


def check_writable(path: str | os.PathLike, flag: str) -> Path:
    """The destination of ``path`` after a probe write, or ``ValueError("<flag> <path>: <why>")``
    (an empty path, a folder, a device, a folder that cannot be created, no permission)."""
    remove_stale_temps(path)
    try:
        with atomic_path(path):
            raise _Probe
    except _Probe:
        pass
    except ValueError as exc:
        raise ValueError(f"{flag}: {exc}") from None
    except OSError as exc:
        raise ValueError(f"{flag} {os.fspath(path)!r}: cannot write there ({exc.strerror or exc})") from None
    return check_destination(path)


def check_folder(folder: str | os.PathLike, flag: str, names: tuple[str, ...] = ("summary.json",)) -> Path:
    """``folder`` created and a probe write of each of ``names`` in it (:func:`check_writable`), or one-line ``ValueError``."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{flag} {os.fspath(folder)!r} exists and is not a folder")
    for name in names:
        check_writable(folder / name, flag)
    return folder


def remove_stale_temps(path: str | os.PathLike, before: float | None = None) -> list[Path]:
    """Delete the atomic writer's temporaries of ``path`` (``.<name>.<8 random>.tmp`` in its folder,
    :func:`vservo_gym.tools.atomic.temp_name`) last modified before ``before`` (default: this
    process's start, :data:`STARTED`).  A live
    writer's temporary exists for one write (milliseconds) and is fresher than that; an older
    one is left by a killed process.  Returns the deleted paths."""
    try:
        real = check_destination(path)
    except ValueError:
        return []
    before = STARTED if before is None else before
    # the atomic writer's names (tempfile.mkstemp's pattern): "." + the name, cut where the whole would pass
    # the folder's NAME_MAX, "." + 8 of [a-z0-9_], the suffix (".tmp" or the target's extension)
    ext = "|".join(re.escape(s) for s in dict.fromkeys((".tmp", real.suffix)) if s)
    pattern = re.compile(r"\.(?P<stem>.+)\.[a-z0-9_]{8}(" + ext + r")$")
    try:
        name_max = int(os.pathconf(real.parent, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        name_max = 255

    def ours(entry: str) -> bool:
        m = pattern.match(entry)
        if m is None:
            return False
        stem = m.group("stem")  # the whole name, or a prefix of it that filled NAME_MAX (less a cut UTF-8 char)
        return stem == real.name or (real.name.startswith(stem) and len(entry.encode()) >= name_max - 3)
    removed: list[Path] = []
    try:
        entries = list(os.scandir(real.parent))
    except OSError:
        return []
    for e in entries:
        if not ours(e.name) or not e.is_file(follow_symlinks=False):
            continue
        try:
            if e.stat(follow_symlinks=False).st_mtime < before:
                os.unlink(e.path)
                removed.append(Path(e.path))
        except OSError:  # gone meanwhile, or not ours to delete
            continue
    return removed
