"""Lock files and private folders that a planted link or file cannot turn against the user.

A lock file lives in a folder others may have written to (a run directory received from someone, a
shared sweep folder, a scratch folder on a cluster node), so :func:`open_lock` opens it without
following a symbolic link (``O_NOFOLLOW``) and refuses anything that is not a lock: not a regular
file, a file with a second hard link (its contents are another name's too), or one holding more
than a lock's one short line.  It creates the file when missing; a file it did not create is only
rewritten once it has been checked.  :func:`private_folder` makes (or checks) a folder of this user
that no other user can write to, for the scratch folders under a shared ``$TMPDIR``.
"""

from __future__ import annotations

import errno
import os
import re
import stat
from pathlib import Path

LOCK_TEXT = re.compile(rb"^(\d+( [^\s]+)?)?\s*$")
"""What a lock file may hold: nothing, a PID, or a PID and a host name, on one line."""

MAX_LOCK_BYTES = 300
"""A lock's line is a PID and a host name (at most 255 bytes); a longer file is not a lock."""


class LockFileError(ValueError):
    """A lock file (or a private folder) that is not what it should be; the message names the path."""


def _refuse(path: Path, why: str, fix: str) -> LockFileError:
    return LockFileError(f"{path}: {why}; refusing to use it as a lock. {fix}")


def open_lock(path: str | os.PathLike) -> tuple[int, bool]:
    """Open (or create) the lock file ``path`` for reading and writing; ``(fd, created)``.

    Refuses (:class:`LockFileError`) a symbolic link, anything but a regular file, a file with
    other hard links, a file owned by another user, and one whose contents are not a lock's
    (:data:`LOCK_TEXT`); such a file is left exactly as it was.
    """
    path = Path(path)
    flags = os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK  # NONBLOCK: a planted FIFO never hangs
    created = True
    try:
        fd = os.open(path, flags | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        created = False
        try:
            fd = os.open(path, flags)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise _refuse(path, "is a symbolic link", "Remove the link (a lock file is never a link)") from None
            raise  # ENOENT: removed meanwhile by its holder, the caller tries again
    try:
        if not created:
            _check_lock(fd, path)
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd, created


def _check_lock(fd: int, path: Path) -> None:
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        raise _refuse(path, "is not a regular file", "Remove it")
    if st.st_nlink != 1:
        raise _refuse(path, f"has {st.st_nlink} hard links (its contents are another file's too)",
                      "Remove it (a lock file has one name)")
    if st.st_uid != os.geteuid():
        raise _refuse(path, f"is owned by uid {st.st_uid}, not this user (uid {os.geteuid()})", "Remove it")
    head = os.pread(fd, MAX_LOCK_BYTES + 1, 0)
    if len(head) > MAX_LOCK_BYTES or st.st_size > MAX_LOCK_BYTES or not LOCK_TEXT.match(head):
        raise _refuse(path, f"holds {st.st_size} bytes that are not a lock's PID line",
                      "Move it away (it is left as it was)")


def write_lock(fd: int, text: str) -> None:
    """Replace the contents of an open lock file (checked by :func:`open_lock`) with ``text``."""
    data = text.encode()
    os.ftruncate(fd, 0)
    if os.pwrite(fd, data, 0) != len(data):  # pragma: no cover - a short write of a few bytes
        raise OSError(errno.ENOSPC, "No space left on device")
    os.fsync(fd)


def lock_folder(path: str | os.PathLike) -> Path:
    """``mkdir -p`` a folder of lock files, refusing one that is a symbolic link (its locks would be
    made wherever the link points)."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    if path.is_symlink() or not path.is_dir():
        raise LockFileError(f"{path}: a folder of lock files is a symbolic link or not a folder; refusing to "
                            "make locks through it. Remove it")
    return path


def private_folder(path: str | os.PathLike, hint: str = "") -> Path:
    """Make ``path`` (and missing parents) with mode 0700, or check the one there: a real folder
    (not a link), owned by this user, writable by no one else.  Raises :class:`LockFileError`
    naming the path and who owns it for a folder that fails (another user may have planted it);
    ``hint`` says how to use another place."""
    path = Path(path)
    try:
        os.makedirs(path.parent, exist_ok=True)
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    st = os.lstat(path)
    why = None
    if stat.S_ISLNK(st.st_mode):
        why = "is a symbolic link"
    elif not stat.S_ISDIR(st.st_mode):
        why = "is not a folder"
    elif st.st_uid != os.geteuid():
        why = f"is owned by uid {st.st_uid}, not this user (uid {os.geteuid()}); another user may have made it"
    elif st.st_mode & 0o022:
        why = f"is writable by other users (mode {stat.S_IMODE(st.st_mode):04o})"
    if why:
        raise LockFileError(f"{path}: {why}; refusing to keep runs and locks in it. Remove it"
                            + (f", or {hint}" if hint else ""))
    return path
