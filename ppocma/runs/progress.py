"""A run's ``progress.csv`` and ``run.json``: the per-iteration log (written row by row, read
back tolerating a torn last line), the run clock, and the returns at a step count that the
curves and tables compare runs by.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ppocma.runs.rundir import PROGRESS, RUN_JSON, CheckpointError
from ppocma.utils.fileio import atomic_write

CSV_COLUMNS = ("iteration", "total_steps", "mean_return", "median_return", "policy_std", "critic_loss",
               "wall_time", "cpu_time")


LEGACY_CSV_COLUMNS = CSV_COLUMNS[:-1]
"""The header of logs written before ``cpu_time``: they read with ``cpu_time`` NaN, and a resume
rewrites them with the full header."""


TIME_COLUMNS = ("wall_time", "cpu_time")
"""The columns that depend on the machine and its load, not on what was trained."""


def read_progress(path: str | os.PathLike, strict: bool = False) -> list[dict[str, float]]:
    """Rows of a ``progress.csv`` as dicts of floats (``iteration``/``total_steps`` as ints).

    A torn last line (a kill while it was written) is skipped unless ``strict``; any other
    malformed row raises :class:`CheckpointError` naming the file and the line.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read the progress log ({exc}); expected a CSV written by "
                              "`ppocma train`") from exc
    lines = text.splitlines(keepends=True)
    header = lines[0].strip().split(",") if lines else []
    if header not in (list(CSV_COLUMNS), list(LEGACY_CSV_COLUMNS)):
        raise CheckpointError(f"{path}: not a ppocma progress log; expected the header {','.join(CSV_COLUMNS)}")
    columns = tuple(header)
    rows = []
    for k, line in enumerate(lines[1:], start=2):
        torn = not line.endswith("\n")
        parts = line.strip().split(",")
        try:
            if len(parts) != len(columns):
                raise ValueError(f"{len(parts)} fields")
            row = {c: float(v) for c, v in zip(columns, parts)}
        except ValueError as exc:
            if torn and k == len(lines) and not strict:
                break
            raise CheckpointError(f"{path}, line {k}: malformed row {line.strip()!r} ({exc}); expected "
                                  f"{len(columns)} numbers") from None
        if torn and k == len(lines) and not strict:
            break  # complete-looking but unterminated: the write may have been cut inside a number
        row["iteration"], row["total_steps"] = int(row["iteration"]), int(row["total_steps"])
        row.setdefault("cpu_time", math.nan)
        rows.append(row)
    return rows


def without_times(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rows`` of a progress log without :data:`TIME_COLUMNS`: what two runs of the same settings on
    the same machine share to the bit, whatever the load (a resumed run and an uninterrupted one, a
    retrained run and the one it replaces)."""
    return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in rows]


def format_row(row: dict[str, Any]) -> str:
    return ",".join(repr(int(row[c])) if c in ("iteration", "total_steps") else repr(float(row[c]))
                    for c in CSV_COLUMNS) + "\n"


def log_digest(rows: Sequence[dict[str, Any]]) -> str:
    """SHA-256 of a log's rows as :func:`format_row` writes them (the header left out): what a
    checkpoint records of the log it was written after, so that a resume can tell the run's own log
    from another's or an edited one."""
    h = hashlib.sha256()
    for r in rows:
        h.update(format_row(r).encode())
    return h.hexdigest()


def check_log_digest(path: Path, keep: Sequence[dict[str, Any]], iteration: int, check: Any) -> bool:
    """Refuse a log whose rows up to a checkpoint at ``iteration`` are not the ones it was written
    after: ``check`` is the checkpoint's ``meta["log"]`` (``{"iteration", "sha256"}`` of
    :func:`log_digest` over the rows then written).  Returns False, checking nothing, when the
    checkpoint records no digest for this iteration (one from before it, or whose digest an older
    version carried over from an earlier iteration); the caller then checks what it can."""
    if not (isinstance(check, dict) and check.get("iteration") == iteration):
        return False
    if log_digest(keep) != check.get("sha256"):
        raise CheckpointError(
            f"{path}: its rows up to iteration {iteration} are not the ones the checkpoint was written after "
            "(their SHA-256 differs from the one the checkpoint records): another run's log, or edited rows. "
            "Nothing was changed; put the run's own log back, or start a new run")
    return True


class RunClock:
    """The two times a run's ``progress.csv`` adds up over its segments: ``wall_time`` (seconds) and
    ``cpu_time`` (CPU seconds of this process's threads and of the child processes passed to
    :meth:`read`, the collection workers; a worker that has exited keeps its last reading).  CPU time
    does not grow while a run waits for a core, so it prices a run on a loaded machine where the wall
    time does not.  ``wall0``/``cpu0`` are what earlier segments took (``cpu0`` NaN: unknown, for a
    run begun before ``cpu_time`` was logged, and then every reading is NaN)."""

    def __init__(self, wall0: float = 0.0, cpu0: float = 0.0):
        self.wall0, self.cpu0 = float(wall0), float(cpu0)
        self._wall, self._cpu = time.perf_counter(), time.process_time()
        self._children: dict[int, float] = {}

    def read(self, pids: Sequence[int] = ()) -> tuple[float, float]:
        """``(wall_time, cpu_time)`` now, each summed over the run's segments."""
        import psutil

        for pid in pids:
            try:
                t = psutil.Process(pid).cpu_times()
            except psutil.Error:  # exited: its last reading stays counted
                continue
            self._children[pid] = t.user + t.system
        cpu = time.process_time() - self._cpu + sum(self._children.values())
        return self.wall0 + (time.perf_counter() - self._wall), self.cpu0 + cpu


class ProgressLog:
    """``progress.csv``: appended and fsync'ed once per iteration.

    ``keep`` are the rows a resumed run keeps; if the file holds anything else (a row past the
    checkpoint, a torn line), the first :meth:`append` rewrites it atomically, so that nothing is
    changed on disk before the first resumed iteration has finished.  A log that is a link (or a
    hard link of another name) is rewritten the same way, into a file of its own: rows are never
    appended through a link to wherever it points.
    """

    def __init__(self, path: Path, keep: list[dict[str, Any]] | None = None, fresh: bool = False):
        self.path = path
        self.keep = list(keep or [])
        self._sha = hashlib.sha256("".join(format_row(r) for r in self.keep).encode())
        if fresh or path.is_symlink() or path.stat().st_nlink != 1:
            self._rewrite = True
        else:
            expected = "".join([",".join(CSV_COLUMNS) + "\n"] + [format_row(r) for r in self.keep])
            self._rewrite = path.read_text() != expected

    def append(self, row: dict[str, Any]) -> None:
        if self._rewrite:
            text = ",".join(CSV_COLUMNS) + "\n" + "".join(format_row(r) for r in self.keep) + format_row(row)
            atomic_write(self.path, text.encode())
            self._rewrite = False
        else:  # O_NOFOLLOW: a link put in its place meanwhile fails the append instead of taking it
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_NOFOLLOW | os.O_CLOEXEC)
            with open(fd, "a") as fh:
                fh.write(format_row(row))
                fh.flush()
                os.fsync(fh.fileno())
        self.keep.append(row)
        self._sha.update(format_row(row).encode())

    def digest(self) -> str:
        """:func:`log_digest` of the rows written so far."""
        return self._sha.copy().hexdigest()


def read_run(run_dir: str | os.PathLike) -> dict[str, Any]:
    """``run.json`` and ``progress.csv`` of a run as ``{"run": dict, "rows": list, "columns": {name: array}}``.

    What :func:`ppocma_viz.curves.learning_curves` reads; it needs no checkpoint.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise CheckpointError(f"{run_dir}: no such run directory; expected one written by `ppocma train --out`")
    rows = read_progress(run_dir / PROGRESS)
    info: dict[str, Any] = {}
    if (run_dir / RUN_JSON).is_file():
        try:
            info = json.loads((run_dir / RUN_JSON).read_text())
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"{run_dir / RUN_JSON}: not readable JSON ({exc})") from exc
    columns = {c: np.array([r[c] for r in rows], dtype=np.float64) for c in CSV_COLUMNS}
    return {"run": info, "rows": rows, "columns": columns, "path": str(run_dir)}


def row_at(rows: list[dict[str, float]], steps: float) -> dict[str, float] | None:
    """The logged row of the iteration in which a run reached ``steps`` simulator steps (the first
    whose ``total_steps`` is at least ``steps``), or None if the run has not got there.

    "The mean return at 1M steps" in the benchmarks and the book is ``row_at(rows, 1e6)["mean_return"]``.
    """
    return next((r for r in rows if r["total_steps"] >= steps), None)


def comparison_window(run_dirs: Sequence[str | os.PathLike]) -> int:
    """The window of :func:`mean_return_at` for comparing these runs: the largest N (``iteration_budget``)
    among those of ours (an outside baseline's rollout is not an N of ours); 0 if there are none."""
    from ppocma.baselines import METHODS

    infos = [read_run(p)["run"] for p in run_dirs]
    return max((int(i["config"]["iteration_budget"]) for i in infos if i.get("method") not in METHODS), default=0)


def mean_return_at(rows: list[dict[str, float]], steps: float, window: float = 0) -> float | None:
    """A run's mean return at ``steps`` simulator steps, over a window of ``window`` steps: the mean of
    ``mean_return`` over the rows logged in the last ``window`` steps up to and including the row of
    the iteration that reached ``steps`` (:func:`row_at`); ``window=0`` is that row alone.  None if
    the run has not got there.

    Methods log rows over different spans: an iteration of N steps for ours (PPO at N 2000, PPO-CMA-m
    at 8000 on the suite), a 512-step rollout for SB3's PPO on Humanoid.  One row of a short span
    holds few episodes, so its return is noisier than a long one's.  Comparing methods at the same
    ``window`` (the largest N among them) gives each about as many simulator steps of episodes.  The
    rows are weighted alike, not by their episodes (the log does not count them).
    """
    last = row_at(rows, steps)
    if last is None:
        return None
    lo = last["total_steps"] - window
    return float(np.mean([r["mean_return"] for r in rows
                          if r is last or lo < r["total_steps"] <= last["total_steps"]]))


def returns_at(run_dirs: Sequence[str | os.PathLike], steps: float, window: float = 0) -> np.ndarray:
    """Each run's :func:`mean_return_at` ``steps`` over ``window`` steps, for the runs that got there."""
    vals = [mean_return_at(read_run(p)["rows"], steps, window) for p in run_dirs]
    return np.array([v for v in vals if v is not None])
