"""Writing files so that a failure or a kill never leaves a half-written file in place."""

from __future__ import annotations

import contextlib
import errno
import os
import sys
import tempfile
from pathlib import Path
from typing import Iterator


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp", durable: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` to write to; when the block ends normally the file
    gets the usual permissions (0666 less the umask) and is renamed over ``path``, and when it
    raises the temporary file is removed and ``path`` is untouched.

    ``suffix`` ends the temporary name (writers that pick a format by extension need the real
    one).  ``durable=True`` also fsyncs the file before the rename and the folder after it, so the
    new file survives a crash of the machine, not only of the process (checkpoints, logs).
    """
    path = Path(path)
    try:
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=f"{path.name}.", suffix=suffix)
    except OSError as exc:  # name the file the caller asked for, not the temporary one
        raise OSError(exc.errno, exc.strerror, str(path)) from exc
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        if durable:
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if durable:
        _fsync_dir(path.parent)


def check_writable(path: str | os.PathLike) -> None:
    """Raise ``OSError`` naming ``path`` unless a file can be created beside it (before long work
    whose result would otherwise be lost at the end: a read-only folder, one under a file, a name
    too long, a place like /proc or /sys)."""
    path = Path(path)
    try:
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=f"{path.name[:200]}.", suffix=".probe")
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from exc
    os.close(fd)
    os.unlink(name)
    if len(path.name.encode()) > 255:
        raise OSError(errno.ENAMETOOLONG, "File name too long", str(path))


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


_HINTS = {
    errno.ENOSPC: "no space left on device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied (not writable or not readable by this user)",
    errno.EPERM: "operation not permitted",
    errno.ENAMETOOLONG: "file name too long (at most 255 bytes a name, 4096 a path)",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.ENOENT: "no such file or folder",
    errno.EISDIR: "is a folder, expected a file",
}


def describe_os_error(exc: OSError) -> str:
    """One line for a failed file operation: the path and what went wrong, in words."""
    what = _HINTS.get(exc.errno or -1)
    if what is None:
        what = (exc.strerror or str(exc) or type(exc).__name__).lower()
    elif exc.strerror and exc.errno and exc.strerror != os.strerror(exc.errno):
        what += f" ({exc.strerror})"  # a detail of the caller's, e.g. torch.save's own words
    if exc.filename is None:
        return what
    name = str(exc.filename)
    if name.startswith(("/proc/", "/sys/")):
        what += " (/proc and /sys are the kernel's views, not a place for files)"
    if len(name) > 120:
        name = f"{name[:60]}...{name[-40:]}"
    return f"{name}: {what}"


SIGPIPE_STATUS = 141
"""The exit status a shell gives a process that SIGPIPE ended (128 + 13)."""


def reader_gone() -> int:
    """For a command line's ``except BrokenPipeError``: stdout's reader went away (``ppocma ... | head``),
    which is no error of the command's. Later output goes to ``/dev/null``, so that Python's flush at
    exit does not fail again; returns :data:`SIGPIPE_STATUS`, the status other Unix tools end with."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return SIGPIPE_STATUS


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename it over ``path``."""
    with atomic_path(path, durable=True) as tmp:
        tmp.write_bytes(data)
