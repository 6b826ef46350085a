"""Waiting on progress, not on the wall clock.

A test that waits for another process (or for a thread of its own) must not give up after a fixed
number of seconds: on a busy machine, or for a process at nice 19, any such guess can be missed by a
process that is working as it should (issue 29: the lanes at nice 19 took 191 s of wall for 14.8 s of
CPU).  :func:`until` waits as long as the processes it watches are working, and gives up only on

- a runaway: they have used more CPU seconds than the work can take (``cpu``), which load does not
  change, or
- a hang: none of them has gained CPU time or been runnable (waiting for a core, or in the kernel)
  for ``hang`` seconds of wall; a process that load starves is runnable, so load cannot cause this.

The watched processes are given by a function returning their pids (read again at every poll, so
that processes started meanwhile count): :func:`tree` (a process and its descendants), :func:`groups`
(every process of some process groups), or None for this process's own other threads (a test that
waits for a background thread).  Linux only (it reads ``/proc``), like the tests that use it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

HANG = 300.0
"""Seconds of wall in which nothing watched ran nor was runnable: only a hang looks like that."""

_TICK = os.sysconf("SC_CLK_TCK")


def _stat(path: str) -> tuple[str, int, float, float] | None:
    """(state, process group, own CPU s, reaped children's CPU s) from a /proc stat file."""
    try:
        text = Path(path).read_text()
    except OSError:
        return None
    f = text[text.rindex(")") + 2:].split()
    return f[0], int(f[2]), (int(f[11]) + int(f[12])) / _TICK, (int(f[13]) + int(f[14])) / _TICK


def tree(*pids: int) -> Callable[[], list[int]]:
    """The processes ``pids`` and all their descendants."""
    import psutil

    def read() -> list[int]:
        out = []
        for pid in pids:
            try:
                p = psutil.Process(pid)
                out += [pid] + [c.pid for c in p.children(recursive=True)]
            except psutil.Error:
                pass
        return out
    return read


def groups(pgids: Iterable[int]) -> Callable[[], list[int]]:
    """Every process in the process groups ``pgids`` (e.g. detached ones, whose parent is init)."""
    pgids = set(pgids)

    def read() -> list[int]:
        out = []
        for d in os.listdir("/proc"):
            if d.isdigit() and (s := _stat(f"/proc/{d}/stat")) is not None and s[1] in pgids:
                out.append(int(d))
        return out
    return read


def usage(watch: Callable[[], Iterable[int]] | None) -> tuple[float, bool]:
    """(CPU seconds used so far, whether any is runnable) of the watched processes; for None, this
    process's threads other than the calling one, and its reaped children."""
    if watch is None:
        me, cpu, busy = threading.get_native_id(), 0.0, False
        for tid in os.listdir("/proc/self/task"):
            if int(tid) != me and (s := _stat(f"/proc/self/task/{tid}/stat")) is not None:
                cpu, busy = cpu + s[2], busy or s[0] in "RD"
        whole = _stat("/proc/self/stat")
        return cpu + (whole[3] if whole else 0.0), busy
    cpu, busy = 0.0, False
    for pid in watch():
        if (s := _stat(f"/proc/{pid}/stat")) is not None:
            cpu, busy = cpu + s[2] + s[3], busy or s[0] in "RD"
    return cpu, busy


@dataclass
class Waited:
    """What :func:`until` saw; true when the condition came true."""

    ok: bool
    why: str
    cpu: float
    wall: float

    def __bool__(self) -> bool:
        return self.ok

    def __str__(self) -> str:
        return f"{self.why} (after {self.cpu:.1f} CPU s of the watched processes, {self.wall:.0f} s of wall)"


def until(done: Callable[[], object], watch: Callable[[], Iterable[int]] | None = None, *, cpu: float,
          hang: float = HANG, poll: float = 0.05) -> Waited:
    """Poll ``done()`` until it is true, as long as the watched processes make progress; see the
    module docstring.  ``cpu`` is the CPU seconds they may use from now on: set it to several times
    what the awaited work takes, so that only a runaway reaches it."""
    t0 = time.monotonic()
    used0, _ = usage(watch)
    best, last_progress = used0, t0
    while True:
        if done():
            return Waited(True, "done", best - used0, time.monotonic() - t0)
        now = time.monotonic()
        used, busy = usage(watch)
        if used > best or busy:
            best, last_progress = max(best, used), now
        if best - used0 > cpu:
            return Waited(False, f"runaway: more than {cpu:g} CPU s used and still not done", best - used0, now - t0)
        if now - last_progress > hang:
            return Waited(False, f"hang: nothing watched ran or was runnable for {hang:g} s", best - used0, now - t0)
        time.sleep(poll)


def run(cmd: list[str], *, cpu: float, hang: float = HANG, **kwargs) -> subprocess.CompletedProcess:
    """``subprocess.run(cmd, capture_output=True, text=True, **kwargs)``, waiting on the command's
    progress (:func:`until` on its process tree) instead of a ``timeout``; on a runaway or a hang the
    tree is killed and AssertionError names the command."""
    import tempfile

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, **kwargs)
        waited = until(lambda: proc.poll() is not None, tree(proc.pid), cpu=cpu, hang=hang)
        if not waited:
            kill_tree(proc.pid)
            proc.wait()
        out.seek(0), err.seek(0)
        got = subprocess.CompletedProcess(cmd, proc.returncode, out.read(), err.read())
    assert waited, f"{cmd}: {waited}; stderr: {got.stderr[-2000:]}"
    return got


def kill_tree(pid: int) -> None:
    """SIGKILL a process and its descendants (what a test started and must not leave behind)."""
    for p in reversed(tree(pid)()):
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
