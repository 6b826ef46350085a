"""A run directory's housekeeping: one writer at a time, the run's id, and what a kill leaves behind.

:func:`ppocma.runs.train_run` holds :class:`RunLock` for the whole run, for a new run and a resume
alike.  The lock is an ``flock`` on ``RUN_DIR/train.lock``, which holds the writer's PID; the kernel
drops an ``flock`` when its process dies, so a lock file left by a killed run does not block the
next start (the file is then just stale, and the next holder rewrites it).  A second writer gets
:class:`RunBusyError` naming the holder's PID.  The lock file is opened without following a link
and rewritten only when it holds a lock's PID line (:func:`ppocma.utils.lockfile.open_lock`): a
``train.lock`` planted as a link to, or a hard link of, another file is refused and left alone.

Under the lock, :func:`remove_temporaries` deletes the ``*.tmp`` files a kill in the middle of an
atomic write leaves beside ``checkpoint.pt``, ``progress.csv`` or ``run.json`` (up to a
checkpoint's size each), and :func:`state` tells a directory holding a run from one a run stopped
in before its first checkpoint (``run.json`` and maybe ``progress.csv``, no ``checkpoint.pt``),
which loses nothing by starting over.

This module only looks at file names; it never imports torch.
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import uuid
from pathlib import Path

from ppocma.utils.lockfile import open_lock, write_lock

LOCK = "train.lock"
CHECKPOINT = "checkpoint.pt"
PROGRESS = "progress.csv"
RUN_JSON = "run.json"
RUN_FILES = (CHECKPOINT, PROGRESS, RUN_JSON)
_TMP = re.compile(r"^(checkpoint\.pt|progress\.csv|run\.json)\..+\.tmp$")
"""Names :func:`ppocma.utils.fileio.atomic_path` gives its temporary files beside the run's files."""


class RunBusyError(ValueError):
    """Another process holds the run directory's lock; the message names its PID."""


def new_run_id() -> str:
    """A fresh run id (32 hex digits) written into ``run.json`` and every checkpoint of the run."""
    return uuid.uuid4().hex


def is_temporary(name: str) -> bool:
    return bool(_TMP.match(name))


def _ignored(name: str) -> bool:
    return name == LOCK or is_temporary(name)


def state(out: Path) -> str:
    """What ``out`` holds, ignoring the lock file and leftover temporaries.

    ``"none"`` (missing or empty), ``"run"`` (a checkpoint, or a log of more than one row),
    ``"stuck"`` (``run.json`` and at most one row of ``progress.csv``, no checkpoint: a run
    stopped in its first iteration, nothing to lose), ``"files"``
    (anything else: not ours to touch), or ``"not-a-directory"``.
    """
    out = Path(out)
    if not out.exists():
        return "none"
    if not out.is_dir():
        return "not-a-directory"
    names = {p.name for p in out.iterdir() if not _ignored(p.name)}
    if not names:
        return "none"
    if CHECKPOINT in names and names <= set(RUN_FILES):
        return "run"
    if RUN_JSON in names and names <= {RUN_JSON, PROGRESS}:
        return "stuck" if _rows(out / PROGRESS) <= 1 else "run"  # rows without a checkpoint: not ours to drop
    return "files"


def _rows(path: Path) -> int:
    """Data rows of a progress log (lines after the header), 0 when it is missing."""
    try:
        with open(path, "rb") as fh:
            return max(0, sum(1 for line in fh if line.strip()) - 1)
    except FileNotFoundError:
        return 0


def remove_temporaries(out: Path) -> tuple[int, int]:
    """Delete the temporaries of interrupted atomic writes in ``out``; (files, bytes) removed.

    Call it only while holding :class:`RunLock`: a running writer's temporaries look the same.
    """
    count = size = 0
    for p in Path(out).iterdir():
        if is_temporary(p.name) and p.is_file():
            try:
                size += p.stat().st_size
                p.unlink()
                count += 1
            except FileNotFoundError:  # pragma: no cover - removed meanwhile
                pass
    return count, size


def remove_stuck(out: Path) -> list[str]:
    """Delete the files of a run that never wrote a checkpoint (see :func:`state`); their names."""
    removed = []
    for name in (PROGRESS, RUN_JSON):
        p = Path(out) / name
        if p.is_file():
            p.unlink()
            removed.append(name)
    return removed


class RunLock:
    """An exclusive ``flock`` on ``RUN_DIR/train.lock`` for as long as the ``with`` block runs.

    Entering raises :class:`RunBusyError` at once (it never waits) when another process holds it,
    naming that process's PID.  Leaving removes the lock file (while still holding it, so a
    process that opened the old file notices the change of inode and tries again).
    """

    def __init__(self, run_dir: str | os.PathLike):
        self.path = Path(run_dir) / LOCK
        self._fd: int | None = None

    def __enter__(self) -> "RunLock":
        for _ in range(10):
            try:
                fd, _ = open_lock(self.path)  # no link, no other file's contents (a planted train.lock)
            except FileNotFoundError:  # the previous holder removed it between our two opens: try again
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _read_pid(fd)
                os.close(fd)
                if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise
                raise RunBusyError(
                    f"{self.path.parent}: in use by another writer (PID {holder or 'unknown'} holds {LOCK}); "
                    "only one `ppocma train` may write a run directory at a time. Wait for it to finish or "
                    "stop it, then --resume") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path, follow_symlinks=False).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # the previous holder removed the file after we opened it: take the new one
                os.close(fd)
                continue
            try:
                write_lock(fd, f"{os.getpid()}\n")
            except OSError:  # a full disk: leave no empty lock file behind (it is ours while we hold it)
                self.path.unlink(missing_ok=True)
                os.close(fd)
                raise
            self._fd = fd
            return self
        raise RunBusyError(f"{self.path}: could not take the lock (it kept changing); try again")  # pragma: no cover

    def __exit__(self, *exc) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)  # closing drops the flock
            self._fd = None


def holder(run_dir: str | os.PathLike) -> int | None:
    """The PID holding ``run_dir``'s lock, or None when no live process holds it (never blocks)."""
    path = Path(run_dir) / LOCK
    try:  # never through a link, and never waiting on a planted FIFO
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return _read_pid(fd) or -1
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def refuse_if_busy(run_dir: str | os.PathLike) -> None:
    """Raise :class:`RunBusyError` naming the PID if a live process holds ``run_dir``'s lock."""
    pid = holder(run_dir)
    if pid is not None:
        raise RunBusyError(
            f"{run_dir}: in use by another writer (PID {pid if pid > 0 else 'unknown'} holds {LOCK}); only one "
            "`ppocma train` may write a run directory at a time. Wait for it to finish or stop it, then --resume")


def _read_pid(fd: int, tries: int = 20) -> int | None:
    """The PID in a lock file; a holder writes it just after taking the lock, so wait a moment for it."""
    import time

    for _ in range(tries):
        try:
            text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
        except OSError:  # pragma: no cover
            return None
        if text.isdigit():
            return int(text)
        time.sleep(0.01)
    return None


class CheckpointError(ValueError):
    """A run directory is missing, corrupt or incompatible; the message names the path."""


def existing_run(out: Path) -> bool:
    """True when ``out`` holds something a new run must not overwrite (a run stopped before its
    first checkpoint, a stale lock and leftover temporaries do not count; see :mod:`ppocma.runs.rundir`)."""
    return state(out) not in ("none", "stuck")


def refuse_existing(out: Path) -> None:
    refuse_if_busy(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; expected a new or empty directory")
    if existing_run(out):
        what = "a run" if (out / CHECKPOINT).exists() or (out / PROGRESS).exists() else "files"
        raise ValueError(f"--out {out} already holds {what}; pass --resume to continue it, or choose a new "
                         "or empty directory")
