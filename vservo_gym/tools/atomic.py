"""Atomic result files: write to a temporary file in the destination's folder, flush it to
disk, then :func:`os.replace` it into place, so that an interrupted run never leaves a
half-written file and readers never see one.

A replaced file keeps its permissions (a new one gets 0666 less the umask, which is
never changed: ``os.umask`` is process-wide).  Destinations are regular files only.  A symlink is written *through*: its target is
replaced and the link kept.  A named pipe, a device, a socket or a folder is refused with
a ``ValueError`` that names it (replacing ``/dev/full`` or a pipe with a file would
silently lose the output).  :func:`check_destination` applies the same rules without
writing, so a command can refuse a bad ``--json`` before it spends minutes on the work.

Example::

    >>> import os, tempfile
    >>> from vservo_gym.tools.atomic import write_text
    >>> p = write_text(os.path.join(tempfile.mkdtemp(), "out", "a.txt"), "done\\n")
    >>> open(p).read()
    'done\\n'
    >>> write_text("", "x")
    Traceback (most recent call last):
    ...
    ValueError: output path is empty
"""
from __future__ import annotations

import os
import secrets
import stat
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

__all__ = ["atomic_path", "check_destination", "write_text", "write_bytes", "save_figure"]


def check_destination(path: str | os.PathLike) -> Path:
    """The regular file that writing ``path`` would replace (a symlink resolved to its
    target), or ``ValueError`` when ``path`` is empty, names a folder, a pipe, a device or
    a socket, or when a part of its folder is an existing non-folder.  Creates nothing."""
    if path is None or str(path) == "":
        raise ValueError("output path is empty")
    text = os.fspath(path)
    if text.endswith((os.sep, os.altsep or os.sep)) or os.path.basename(text) in (".", ".."):
        raise ValueError(f"output path {text!r} names a folder (it ends in {os.sep!r}, '.' or '..'), not a file")
    real = Path(os.path.realpath(os.fspath(path)))  # write through symlinks (also dangling ones)
    if real.exists():
        mode = os.stat(real).st_mode
        if stat.S_ISDIR(mode):
            raise ValueError(f"output path {os.fspath(path)!r} is a folder, not a file")
        if not stat.S_ISREG(mode):
            kind = "named pipe" if stat.S_ISFIFO(mode) else "device" if (stat.S_ISCHR(mode) or stat.S_ISBLK(mode)) else "socket or special file"
            raise ValueError(f"output path {os.fspath(path)!r} is a {kind}; results are written to regular files only")
    parent = real.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"output path {os.fspath(path)!r}: {parent} is not a folder")
    return real


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # some platforms cannot open folders; the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


_ALPHABET = "abcdefghijklmnopqrstuvwxyz0123456789_"  # tempfile.mkstemp's, so that its temporaries' pattern still applies


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        return 255


def temp_name(target: Path, suffix: str = "") -> str:
    """A temporary's name for ``target``: ``.<name>.<8 random>.tmp`` (or the given suffix)
    like ``tempfile.mkstemp``'s, with ``<name>`` cut short where the whole would pass the
    folder's NAME_MAX (a name of ~240+ characters plus the random part overflowed it)."""
    suffix = suffix if len(suffix) <= 16 else ""
    suffix = suffix or ".tmp"
    room = _name_max(target.parent) - len(f"..{'x' * 8}{suffix}".encode())
    stem = target.name.encode()[:max(room, 1)].decode(errors="ignore")
    return f".{stem}.{''.join(secrets.choice(_ALPHABET) for _ in range(8))}{suffix}"


def _create_temp(target: Path, suffix: str) -> str:
    """A new empty temporary beside ``target``, created with mode 0666 so that the kernel
    applies the umask (and default ACLs): reading the umask with ``os.umask`` would change
    it for every thread of the process meanwhile."""
    for _ in range(100):
        tmp = str(target.parent / temp_name(target, suffix))
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666))
            return tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name in {target.parent}")


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[str]:
    """Yield a temporary path beside ``path``'s target (creating its folder); when the
    block ends without an exception the file is flushed to disk and replaces the target,
    otherwise it is deleted.  The result keeps the mode of the file it replaces (a 0600
    secret stays 0600, a 0755 script 0755); a new file gets 0666 less the umask.
    ``suffix`` keeps an extension for writers that infer the format from it (matplotlib, OpenCV)."""
    real = check_destination(path)
    real.parent.mkdir(parents=True, exist_ok=True)
    tmp = _create_temp(real, suffix)
    try:
        try:  # no wider than the file it replaces while the data is written (a 0600 secret is not 0644 meanwhile)
            os.chmod(tmp, (stat.S_IMODE(os.stat(real).st_mode) & stat.S_IMODE(os.stat(tmp).st_mode)) | stat.S_IRUSR | stat.S_IWUSR)
        except FileNotFoundError:
            pass
        yield tmp
        with open(tmp, "rb+") as f:  # the data must be on disk before the rename makes it visible
            os.fsync(f.fileno())
        check_destination(path)  # refuse a pipe or device that appeared meanwhile
        try:
            os.chmod(tmp, stat.S_IMODE(os.stat(real).st_mode))  # keep the replaced file's permissions
        except FileNotFoundError:
            pass
        os.replace(tmp, real)
        _fsync_dir(real.parent)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically; returns the path."""
    return write_bytes(path, text.encode("utf-8"))


def save_figure(fig: Any, path: str | os.PathLike, **savefig_kwargs: Any) -> Path:
    """``fig.savefig`` to ``path`` atomically (the format from ``path``'s extension)."""
    path = Path(path)
    with atomic_path(path, suffix=path.suffix) as tmp:
        fig.savefig(tmp, **savefig_kwargs)
    return path
