"""The run directories in a sweep folder: where each stands (new, partial, finished, stale), which
one already holds a run under another name, and the per-run locks that keep two drivers apart.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Sequence

from ppocma.sweep.spec import IDENTITY, Run, plain_json, planned_identity
from ppocma.utils.lockfile import lock_folder, open_lock, write_lock

LOCKS = ".locks"


RUN_FILES = ("progress.csv", "run.json", "checkpoint.pt")


class RunBusy(RuntimeError):
    """Another live process holds a run's lock (it is training the run): raised by :func:`run_task`
    with ``claim=True`` instead of waiting, so a serial sweep can take its next run meanwhile."""


def run_state(run_dir: str | os.PathLike, steps: int) -> dict[str, Any]:
    """What a run directory holds: ``{"state": "new" | "stale" | "partial" | "finished", ...}``.

    ``finished``: its checkpoint has reached ``steps``, its checksum holds and its log has reached
    them too, or, in a shipped copy (``ppocma ship``: the log and run.json, no checkpoint,
    ``"log_only": True``), its log has, in more than one iteration; ``partial``: a checkpoint short
    of it (``slim`` says whether it is a slim copy, which cannot resume); ``stale``: a run killed
    before its first checkpoint (only ``run.json`` and an empty log, or a log row past no
    checkpoint), or a copy of a shorter run's log; ``new``: nothing there.  ``budget``: the step
    budget the run was last given (:func:`run_budget`), which a finished run of another spec
    may exceed (:func:`finished_here` and :func:`ppocma.sweep.results.mismatch` compare it).

    A checkpoint that does not load, a finished one whose checksum fails, and a finished one
    without a log that reaches ``steps`` raise :class:`ppocma.runs.rundir.CheckpointError` naming
    the path (callers count the run as damaged).
    """
    import torch

    from ppocma.runs.checkpoint import read_checkpoint, verify_checksum
    from ppocma.runs.progress import read_progress
    from ppocma.runs.rundir import CheckpointError

    run_dir = Path(run_dir)
    ck = run_dir / "checkpoint.pt"
    log = run_dir / "progress.csv"
    if not ck.is_file():
        if not run_dir.exists() or not any(run_dir.iterdir()):
            return {"state": "new"}
        try:
            rows = read_progress(log) if log.is_file() and (run_dir / "run.json").is_file() else []
        except ValueError:
            rows = []
        if len(rows) > 1 and rows[-1]["total_steps"] >= steps:
            return {"state": "finished", "total_steps": int(rows[-1]["total_steps"]), "slim": True,
                    "log_only": True, "budget": json_budget(_run_json(run_dir))}
        return {"state": "stale"}
    try:  # mmap: only the small meta dict is read, not a Humanoid history of hundreds of MB
        payload = torch.load(ck, weights_only=True, map_location="cpu", mmap=True)
        meta = payload["meta"]
        total = int(meta["total_steps"])
    except Exception:
        read_checkpoint(run_dir)  # raises CheckpointError naming the path
        raise
    budget = meta.get("steps")
    if isinstance(budget, bool) or not isinstance(budget, int):
        budget = json_budget(_run_json(run_dir))
    out = {"state": "finished" if total >= steps else "partial", "total_steps": total,
           "slim": bool(meta.get("slim", False)), "budget": budget}
    if out["state"] == "finished":  # what a sweep records and ships: its checksum and its log must hold
        verify_checksum(payload, ck)
        rows = read_progress(log) if log.is_file() else []
        if not rows or rows[-1]["total_steps"] < total:
            raise CheckpointError(
                f"{log}: " + ("missing" if not log.is_file() else f"its last row is at {rows[-1]['total_steps']} "
                              "steps" if rows else "no rows")
                + f", but the checkpoint beside it is at {total} steps; a finished run's log holds every "
                "iteration up to its checkpoint (the score comes from it). Put the run's own log back, or "
                "move the run away")
    return out


def _run_json(run_dir: Path) -> Any:
    try:
        return json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError):
        return None


def json_budget(info: Any) -> int | None:
    """The step budget in a parsed ``run.json``: its last resume's ``steps`` (a resume may raise the
    budget), else the run's own; None when it names none."""
    if not isinstance(info, dict):
        return None
    resumes = info.get("resumes")
    for r in reversed(resumes if isinstance(resumes, list) else []):
        if isinstance(r, dict) and isinstance(r.get("steps"), int) and not isinstance(r["steps"], bool):
            return r["steps"]
    value = info.get("steps")
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def recorded_identity(run_dir: str | os.PathLike) -> dict[str, Any] | None:
    """The :data:`IDENTITY` fields of a run directory's ``run.json``; None if it has none, or if a
    resume changed its step budget (its numbers may then differ from a run started with that budget)."""
    try:
        info = json.loads((Path(run_dir) / "run.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(info, dict):
        return None
    # run.json before format 2 named no workers (there were none: W = 1 trains the same numbers) and
    # kept the torch threads in its machine record, where ppocma train's resume also finds them
    info.setdefault("workers", 1)
    info.setdefault("threads", (info.get("machine") or {}).get("torch_threads", 1))
    if any(k not in info for k in IDENTITY):
        return None
    if any(r.get("steps", info["steps"]) != info["steps"] for r in info.get("resumes") or []):
        return None
    return plain_json({k: info[k] for k in IDENTITY})


def same_runs(out: str | os.PathLike, runs: Sequence[Run]) -> dict[str, str]:
    """``{run name: directory}``: for each of ``runs`` that has no directory of its own under ``out``,
    the finished run directory there with its identity (:func:`planned_identity`) under another name,
    if there is one (the first by name)."""
    out = Path(out)
    wanted = {}
    for run in runs:
        if not (out / run.name).exists():
            ident = planned_identity(run)
            if ident is not None:
                wanted[run.name] = (run, json.dumps(ident, sort_keys=True))
    if not wanted:
        return {}
    have: dict[str, list[str]] = {}
    for d in sorted(p for p in out.iterdir() if p.is_dir() and p.name != LOCKS):
        ident = recorded_identity(d)
        if ident is not None:
            have.setdefault(json.dumps(ident, sort_keys=True), []).append(d.name)
    found = {}
    for name, (run, key) in wanted.items():
        for d in have.get(key, []):
            if finished_here(out / d, run.steps):
                found[name] = d
                break
    return found


def finished_here(run_dir: Path, steps: int) -> bool:
    """Whether ``run_dir`` holds a finished run of the budget ``steps`` (:func:`run_state`, shipped
    copies too): not a longer run that has passed ``steps`` on its way to its own budget."""
    try:
        state = run_state(run_dir, steps)
    except Exception:  # a damaged checkpoint is nobody's twin
        return False
    return state["state"] == "finished" and state.get("budget") in (None, steps)


def clear_stale(run_dir: Path) -> None:
    """Remove what a run killed before its first checkpoint left (``ppocma train`` refuses a
    non-empty --out); anything else in the directory is an error, and is kept."""
    from ppocma.runs import rundir
    from ppocma.runs.progress import read_progress
    from ppocma.runs.rundir import CheckpointError

    known = {"run.json", "progress.csv", rundir.LOCK}  # a killed run leaves its (unheld) lock file too
    other = [p.name for p in run_dir.iterdir() if p.name not in known and not rundir.is_temporary(p.name)]
    if other:
        raise CheckpointError(f"{run_dir}: holds {', '.join(sorted(other))} but no checkpoint.pt; expected a "
                              "ppocma train run directory. Move it away, or choose another --out")
    log = run_dir / "progress.csv"
    rows = read_progress(log) if log.is_file() and log.stat().st_size else []
    if len(rows) > 1:  # a kill before the first checkpoint leaves at most the first iteration's row
        raise CheckpointError(f"{run_dir}: a log of {len(rows)} iterations but no checkpoint.pt, so it cannot be "
                              "resumed (a copy of logs only, e.g. book/results?); it is left as it is. Move it "
                              "away, or choose another --out")
    for p in run_dir.iterdir():
        p.unlink()


@contextmanager
def run_lock(lock_dir: Path, name: str, timeout: float = 300.0,
              holder: str = "another process still trains this run") -> Iterator[Path]:
    """An exclusive ``flock`` on ``lock_dir/name.lock`` holding the owner's pid (waits up to
    ``timeout`` s for a leftover writer of a killed driver to die; ``timeout=0``: raises
    :class:`RunBusy` at once, naming the holder, when another process has it).

    The lock file is opened without following a link, and a file there that is not a lock (a link,
    another file's hard link, other contents) is refused and left as it was
    (:func:`ppocma.utils.lockfile.open_lock`); so is a ``lock_dir`` that is a link."""
    path = lock_folder(lock_dir) / f"{name}.lock"
    fd, _ = open_lock(path)
    deadline = time.monotonic() + timeout
    try:
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if timeout <= 0:
                    owner = os.pread(fd, 300, 0).decode("utf-8", "replace").split()
                    who = f"pid {owner[0]} on {owner[1]}" if len(owner) == 2 else "another process"
                    raise RunBusy(f"{path} is held by {who}") from None
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{path}: {holder} after {timeout:.0f} s")
                time.sleep(0.2)
        write_lock(fd, f"{os.getpid()} {socket.gethostname()}\n")
        yield path
    finally:
        os.close(fd)
