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
(every process of some process groups), :func:`family` (this process's other threads and all its
descendants: a test that waits for a thread of its own and the processes it drives, such as a local
Ray's), or None for this process's other threads alone.  Linux only (it reads ``/proc``).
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


THREADS = -1
"""In what a watch returns: this process's threads other than the calling one, and its reaped children."""


def family() -> Callable[[], list[int]]:
    """This process's other threads and all its descendants."""
    kids = tree(os.getpid())
    return lambda: [THREADS] + kids()[1:]


def usage(watch: Callable[[], Iterable[int]] | None) -> tuple[float, bool]:
    """(CPU seconds used so far, whether any is runnable) of the watched processes (None: THREADS)."""
    cpu, busy = 0.0, False
    for pid in ([THREADS] if watch is None else watch()):
        if pid == THREADS:
            me = threading.get_native_id()
            for tid in os.listdir("/proc/self/task"):
                if int(tid) != me and (s := _stat(f"/proc/self/task/{tid}/stat")) is not None:
                    cpu, busy = cpu + s[2], busy or s[0] in "RD"
            whole = _stat("/proc/self/stat")
            cpu += whole[3] if whole else 0.0
        elif (s := _stat(f"/proc/{pid}/stat")) is not None:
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


def run(cmd: list[str], *, cpu: float, hang: float = HANG, watch: Callable[[], Iterable[int]] | None = None,
        **kwargs) -> subprocess.CompletedProcess:
    """``subprocess.run(cmd, capture_output=True, text=True, **kwargs)``, waiting on the command's
    progress (:func:`until` on its process tree, or on ``watch`` when the work is done elsewhere, as
    a Ray driver's is) instead of a ``timeout``; on a runaway or a hang the tree is killed and
    AssertionError names the command."""
    import tempfile

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, **kwargs)
        waited = until(lambda: proc.poll() is not None, watch or tree(proc.pid), cpu=cpu, hang=hang)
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


def ended(proc) -> bool:
    """Whether a ``subprocess.Popen`` or ``multiprocessing.Process`` has ended."""
    return proc.poll() is not None if hasattr(proc, "poll") else proc.exitcode is not None


def finish(*procs, cpu: float, hang: float = HANG) -> None:
    """Wait for the processes (``Popen`` or ``multiprocessing.Process``) to end, on their progress
    (:func:`until` on their trees); on a runaway or a hang AssertionError says which."""
    watch = tree(*(p.pid for p in procs))
    waited = until(lambda: all(ended(p) for p in procs), watch, cpu=cpu, hang=hang)
    assert waited, f"processes {[p.pid for p in procs]} did not end: {waited}"
    for p in procs:
        p.wait() if hasattr(p, "poll") else p.join()


def communicate(proc: subprocess.Popen, *, cpu: float, hang: float = HANG) -> tuple:
    """``proc.communicate()`` (reading its pipes meanwhile, so that it never blocks on a full one),
    waiting on its progress instead of a timeout; on a runaway or a hang AssertionError says so."""
    box: list = []
    reader = threading.Thread(target=lambda: box.append(proc.communicate()), daemon=True)
    reader.start()
    waited = until(lambda: not reader.is_alive(), tree(proc.pid), cpu=cpu, hang=hang)
    assert waited, f"process {proc.pid} did not end: {waited}"
    reader.join()
    return box[0]


def settled(wait: Callable[[float], bool], *, cpu: float = 120, hang: float = HANG) -> Waited:
    """Call ``wait(timeout)`` (a method such as ``DidacticViewer.wait`` that returns False on its
    timeout) with short timeouts until it returns True, as long as this process's threads and
    descendants make progress; a stand-in for ``wait(60)`` that load cannot defeat."""
    return until(lambda: wait(0.1), family(), cpu=cpu, hang=hang, poll=0)


def patient(call: Callable[[], object], *, cpu: float = 60, hang: float = HANG):
    """``call()``, called again while it raises TimeoutError (``call`` passes a short timeout of its
    own, e.g. ``lambda: client.recv(timeout=1)``), as long as this process's threads and descendants
    make progress; a stand-in for one long timeout that load cannot defeat.  Returns what it returned."""
    box: list = []

    def attempt() -> bool:
        try:
            box.append(call())
            return True
        except TimeoutError:
            return False
        except OSError as e:  # urllib wraps a connect timeout in URLError
            if isinstance(getattr(e, "reason", None), TimeoutError):
                return False
            raise
    waited = until(attempt, family(), cpu=cpu, hang=hang, poll=0)
    assert waited, f"{call} kept timing out: {waited}"
    return box[0]
