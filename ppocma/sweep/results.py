"""A sweep folder's ``results.csv``: one row per run (its state, score, steps and times), written
atomically and merged under a lock with other drivers' rows, read back, and each spec's coverage of it.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any, Sequence

from ppocma.sweep.rundirs import LOCKS, finished_here, json_budget, run_lock
from ppocma.sweep.spec import Run, Spec, format_value, grid_options
from ppocma.utils.fileio import atomic_path

RESULTS = "results.csv"


FIXED_COLUMNS = ("name", "env", "method", "seed", "status", "error", "score", "steps", "iterations",
                 "wall_time", "cpu_time", "attempts", "run_dir")


def run_summary(run_dir: Path) -> dict[str, Any]:
    from ppocma.runs.progress import read_progress

    rows = read_progress(run_dir / "progress.csv")
    last = rows[-1] if rows else {}
    return {"score": last.get("mean_return", math.nan), "steps": last.get("total_steps", 0),
            "iterations": last.get("iteration", 0), "wall_time": last.get("wall_time", math.nan),
            "cpu_time": last.get("cpu_time", math.nan)}


def _setting_columns() -> list[str]:
    return sorted(grid_options())


def _settings_of(run: Run, run_dir: Path) -> dict[str, Any]:
    """Every setting of a run: its run.json config's value for each train option the method takes
    (defaults included), else the grid's; empty for options the method does not take."""
    from ppocma.runs.options import OVERRIDES, method_options

    takes = method_options(run.method)
    config = {}
    try:
        config = json.loads((run_dir / "run.json").read_text()).get("config", {})
    except (OSError, ValueError):
        pass
    grid = dict(run.settings)
    out = {}
    for opt in _setting_columns():
        if opt not in takes:
            out[opt] = ""
        elif opt in grid:
            out[opt] = grid[opt]
        else:
            out[opt] = config.get(OVERRIDES.get(opt, opt), "")
    return out


def mismatch(run: Run, run_dir: Path, budget: int | None = None) -> str | None:
    """Why an existing finished run directory is not this run (different env, method, seed, step
    budget or a grid setting), or None.  ``budget``: the run's step budget as its checkpoint records
    it (:func:`ppocma.sweep.rundirs.run_state`); default, or when it records none, its run.json's.
    A run of a larger budget has passed this run's steps but is another experiment (its last
    iterations differ, and its score is not at this budget)."""
    from ppocma.runs.options import OVERRIDES

    try:
        info = json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError) as exc:
        return f"{run_dir / 'run.json'}: not readable ({exc})"
    if not isinstance(info, dict):
        return f"{run_dir / 'run.json'}: not a JSON object; expected the run's provenance written by `ppocma train`"
    diffs = []
    for what, want, got in (("env", run.env, info.get("env_id")), ("method", run.method, info.get("method")),
                            ("seed", run.seed, info.get("seed"))):
        if want != got:
            diffs.append(f"{what} {got!r} (the spec's: {want!r})")
    budget = budget if budget is not None else json_budget(info)
    if budget is not None and budget != run.steps:
        diffs.append(f"step budget {budget} (the spec's: {run.steps})")
    config = info.get("config", {})
    if not isinstance(config, dict):
        config = {}
    for key, value in run.settings:
        fieldname = OVERRIDES.get(key)
        if fieldname and fieldname in config and config[fieldname] != value:
            diffs.append(f"{key} {config[fieldname]!r} (the spec's: {value!r})")
    if diffs:
        return (f"{run_dir} exists with other settings: {'; '.join(diffs)}. Move it away, or rename it")
    return None


def result_row(run: Run, out: Path, status: str, error: str = "", attempts: int = 0,
         run_dir: str | None = None) -> dict[str, Any]:
    """A results row of ``run``; ``run_dir``: the directory under ``out`` that holds it, when that is
    not its own (a finished run with the same settings under another name, :func:`same_runs`)."""
    row = {"name": run.name, "env": run.env, "method": run.method, "seed": run.seed, "status": status,
           "error": error, "score": math.nan, "steps": 0, "iterations": 0, "wall_time": math.nan,
           "cpu_time": math.nan, "attempts": attempts, "run_dir": run_dir or run.name}
    run_dir = out / row["run_dir"]
    if (run_dir / "progress.csv").is_file():
        try:
            row.update(run_summary(run_dir))
        except ValueError:
            pass
    row.update(_settings_of(run, run_dir))
    return row


def row_dir(row: dict[str, Any]) -> str:
    """The directory (under the table's DIR) that holds a results row's run: its ``run_dir``, which for a
    run made once for two names (:func:`same_runs`) is the other name's; a row without one, its name."""
    return row.get("run_dir") or row["name"]


def write_results(path: str | os.PathLike, rows: Sequence[dict[str, Any]]) -> None:
    """Write the results table (one row per run) atomically."""
    columns = list(FIXED_COLUMNS[:4]) + _setting_columns() + list(FIXED_COLUMNS[4:])
    with atomic_path(path, durable=True) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({k: format_value(v) if isinstance(v, (bool, float)) and not (isinstance(v, float) and
                            math.isnan(v)) else ("" if isinstance(v, float) else v) for k, v in r.items()})


def save_results(out: str | os.PathLike, rows: Sequence[dict[str, Any]],
                 steps: dict[str, int] | None = None) -> list[dict[str, Any]]:
    """Put one sweep's ``rows`` into ``out/results.csv`` and keep every other row there as it is now;
    return the rows as saved.

    Sweeps of several specs may share one DIR (the Humanoid specs do), at the same time too, so the
    other rows are re-read at every save, under an exclusive lock on ``out/.locks/results.csv.lock``:
    a sweep that kept the table it read when it started would write its stale copy back over the
    rows that the others finished since.  (The lock is named after the table, which no run can be.)

    Two drivers may also sweep the same spec at once (``--serial`` in two shells), each training the
    runs the other has not claimed.  ``steps`` (run name -> its step budget): a ``pending`` row of
    ours then gives way to the table's ``finished`` row of that name when the run's directory holds
    a finished run of that budget (the other driver trained it since this one started)."""
    out = Path(out)
    names = {r["name"] for r in rows}
    with run_lock(out / LOCKS, RESULTS, timeout=120.0, holder="another sweep still writes the results table"):
        table = []
        if (out / RESULTS).is_file():
            try:
                table = read_results(out / RESULTS)
            except ValueError:
                table = []
        theirs = {r["name"]: r for r in table if r["name"] in names}
        mine = []
        for r in rows:
            t = theirs.get(r["name"])
            if (steps and r["status"] == "pending" and t is not None and t["status"] == "finished"
                    and r["name"] in steps and finished_here(out / row_dir(t), steps[r["name"]])):
                r = t
            mine.append(r)
        write_results(out / RESULTS, [r for r in table if r["name"] not in names] + mine)
    return mine


def read_results(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Rows of a ``results.csv``, numbers as numbers (settings a method does not take stay ``""``;
    ``cpu_time`` is NaN where unknown: a run begun before it was logged, or a table from before)."""
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the results table ({exc.strerror or exc}); expected the "
                         f"{RESULTS} written by `ppocma sweep`") from None
    if rows and not {"env", "method", "seed", "status", "score"} <= set(rows[0]):
        raise ValueError(f"{path}: not a ppocma sweep results table; expected the columns env, method, seed, "
                         "status, score, ...")
    text = {"name", "env", "method", "status", "error", "run_dir"}
    for r in rows:
        if r.get("cpu_time", "") == "":
            r["cpu_time"] = math.nan
        for k, v in r.items():
            if k in text or v == "":
                continue
            if v in ("true", "false"):
                r[k] = v == "true"
                continue
            try:
                f = float(v)
                r[k] = int(f) if f == int(f) and "." not in v and "e" not in v.lower() else f
            except ValueError:
                pass
    return rows


def coverage(spec: Spec, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """How much of ``spec`` a results table holds (one table may hold the runs of several specs that
    share a DIR, and a sweep still under way leaves ``pending`` rows).

    Returns ``{"runs": how many runs the spec has, "finished", "pending", "failed", "missing": the
    names of its runs in each state, in the spec's order ("missing": not in the table at all),
    "rows": the table's finished rows of this spec, "complete": every run finished, "envs": the
    spec's envs on which every cell (a method with its grid settings) has at least one finished
    seed, "envs_rows": the finished rows of those envs}``.  A row counts as this spec's run by its
    name (the run directory's name, :func:`run_name`).  Scores normalised per task (the Appendix's)
    compare like with like only over ``envs``: a task where one method has no finished run yet would
    normalise the other method's seeds against each other alone."""
    by_name = {r.get("name"): r for r in rows}
    out: dict[str, Any] = {"runs": 0, "finished": [], "pending": [], "failed": [], "missing": [], "rows": []}
    cells: dict[str, dict[tuple, bool]] = {}
    for run in spec.runs():
        out["runs"] += 1
        row = by_name.get(run.name)
        state = "missing" if row is None else row.get("status", "")
        state = state if state in ("finished", "failed", "missing") else "pending"
        out[state].append(run.name)
        cell = cells.setdefault(run.env, {})
        key = (run.method, run.settings)
        cell[key] = cell.get(key, False) or state == "finished"
        if state == "finished":
            out["rows"].append(row)
    out["complete"] = len(out["finished"]) == out["runs"]
    out["envs"] = [env for env in spec.envs if all(cells[env].values())]
    done = set(out["finished"])
    out["envs_rows"] = [by_name[run.name] for run in spec.runs() if run.env in out["envs"] and run.name in done]
    return out
