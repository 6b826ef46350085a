"""``ppocma ship SWEEP_DIR DEST --spec S.toml``: a sweep's finished runs, ready to publish with their provenance.

    ppocma sweep book/results/specs/suite.toml --out runs/mujoco
    ppocma ship runs/mujoco book/results/mujoco --spec book/results/specs/suite.toml

A sweep's folder holds full checkpoints (hundreds of MB for Humanoid) and the scratch of unfinished
runs.  What a book or a paper needs is smaller: per finished run of the named specs its
``progress.csv`` and ``run.json``, a slim checkpoint (:func:`ppocma.train.slim_copy`) only for the
runs named with ``--checkpoint``, the spec's rows of ``results.csv`` (unfinished runs stay in it
with their status, so a reader sees what is missing; a run the sweep made once for two names,
:func:`ppocma.sweep.same_runs`, is shipped once, in the folder its ``run_dir`` names), and ``PROVENANCE.md``: the commands that
made and shipped them, and per run its command, commit, date, machine, resumes and result.

A run made or resumed by a commit with uncommitted changes (``-dirty``) is refused, naming the run
and the commit: a shipped result must be reproducible from a clean commit.  Nothing in DEST is
written until every run has been checked, and each file is written atomically, so a refused or
interrupted ship leaves DEST as it was or with whole files.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Any, Sequence

from ppocma.utils.fileio import atomic_path

PROVENANCE = "PROVENANCE.md"


SHIPPED_FILES = ("progress.csv", "run.json")


class ShipError(ValueError):
    """A sweep folder that cannot be shipped as asked (a dirty run, an unknown checkpoint name...)."""


def _commits(run: dict[str, Any]) -> list[str]:
    return [str(run.get("commit", "unknown"))] + [str(r.get("commit", "unknown")) for r in run.get("resumes", [])]


def _expected(specs: Sequence[str | Path]) -> list[str]:
    from ppocma.sweep.spec import load_spec

    names: list[str] = []
    for s in specs:
        for run in load_spec(s).runs():
            if run.name not in names:
                names.append(run.name)
    return names


def plan(sweep_dir: str | Path, specs: Sequence[str | Path], checkpoints: Sequence[str] = ()) -> dict[str, Any]:
    """What :func:`ship` would ship: ``{"rows", "finished", "missing", "checkpoints"}``; raises
    :class:`ShipError` for a dirty run, a checkpoint name that is not a finished run, or no table."""
    from ppocma.sweep.results import RESULTS, read_results, row_dir

    sweep_dir = Path(sweep_dir)
    if not (sweep_dir / RESULTS).is_file():
        raise ShipError(f"{sweep_dir}: no {RESULTS}; ship a folder that `ppocma sweep --out` wrote")
    names = _expected(specs)
    table = {r["name"]: r for r in read_results(sweep_dir / RESULTS)}
    rows = [table[n] for n in names if n in table]
    finished = [r["name"] for r in rows if r["status"] == "finished"]
    dirs = {r["name"]: row_dir(r) for r in rows}  # a run made once for two names: one dir
    for name in finished:
        run_json = sweep_dir / dirs[name] / "run.json"
        if not run_json.is_file() or not (sweep_dir / dirs[name] / "progress.csv").is_file():
            raise ShipError(f"{sweep_dir / dirs[name]}: marked finished in {RESULTS} but has no run.json/progress.csv")
        dirty = [c for c in _commits(json.loads(run_json.read_text())) if c.endswith("-dirty") or c == "unknown"]
        if dirty:
            raise ShipError(f"{sweep_dir / dirs[name]}: made or resumed by {dirty[0]}, not a clean commit; re-run it "
                            "from a clean checkout (a shipped result must be reproducible)")
    bad = [c for c in checkpoints if c not in finished]
    if bad:
        raise ShipError(f"--checkpoint {bad[0]!r} is not a finished run of these specs; finished: "
                        f"{', '.join(finished) or 'none'}")
    return {"rows": rows, "expected": names, "finished": finished, "dirs": {n: dirs[n] for n in finished},
            "missing": [n for n in names if n not in finished], "checkpoints": list(checkpoints)}


def provenance_markdown(dest: str | Path, rows: Sequence[dict[str, Any]], specs: Sequence[str | Path],
                        sweep_dir: str | Path, checkpoints: Sequence[str] = (),
                        expected: Sequence[str] | None = None) -> str:
    """``PROVENANCE.md`` of a shipped folder: the commands, then one section per shipped run.

    ``expected`` names every run of the specs (default: those in ``rows``); a run the sweep has not
    listed yet (its spec not started) is counted and listed as "not started"."""
    from ppocma.sweep.results import row_dir as folder

    dest = Path(dest)
    spec_args = " ".join(f"--spec {s}" for s in specs)
    ck_args = "".join(f" --checkpoint {c}" for c in checkpoints)
    shipped = [r for r in rows if r.get("status", "finished") == "finished" and (dest / folder(r) / "run.json").is_file()]
    commits = sorted({c for r in shipped for c in _commits(json.loads((dest / folder(r) / "run.json").read_text()))})
    lines = [f"# Provenance of {dest.name}", "",
             "Made by the project's own `ppocma sweep` and shipped by `ppocma ship` (`ppocma.ship`):", "",
             "```text"]
    lines += [f"ppocma sweep {s} --out {sweep_dir}" for s in specs]
    lines += [f"ppocma ship {sweep_dir} {dest} {spec_args}{ck_args}", "```", "",
              f"One directory per finished run with its `progress.csv` (one row per iteration) and `run.json` "
              f"(command, full config, commit, date, machine, resumes); `results.csv` has a row per run of "
              f"the specs, finished or not.  Every run was made from a clean commit: {', '.join(c[:12] for c in commits) or 'none'}.",
              ""]
    if checkpoints:
        lines += [f"Slim checkpoints (`ppocma.train.slim_copy`, no history buffer): {', '.join(checkpoints)}.", ""]
    by_name = {r["name"]: r for r in rows}
    expected = list(expected) if expected is not None else list(by_name)
    missing = [n for n in expected if by_name.get(n, {}).get("status") != "finished"]
    lines += [f"{len(shipped)} of {len(expected)} runs are finished and shipped."]
    if missing:
        lines += ["Not finished yet (the same `ppocma sweep` commands complete them; finished runs are kept):", ""]
        lines += [f"- {n}: {by_name[n]['status']}, {int(by_name[n].get('steps') or 0)} steps" if n in by_name
                  else f"- {n}: not started" for n in missing]
    lines.append("")
    for r in shipped:
        run = json.loads((dest / folder(r) / "run.json").read_text())
        m = run.get("machine", {})
        lines += [f"## {r['name']}", ""]
        if folder(r) != r["name"]:
            lines.append(f"- the same run as `{folder(r)}`, in that folder: every setting is equal (env, method, seed, "
                         "steps, workers, threads and the full config; `ppocma.sweep.same_runs`), so it was trained once")
        lines.append(f"- command: `{' '.join(run.get('command', []))}`")
        for res in run.get("resumes", []):
            there = res.get("machine", {})
            elsewhere = ("" if not there or _same_kernels(there, m) else
                         f"; on another machine, whose floating-point kernels differ: {_machine_words(there)}")
            lines.append(f"- resumed at iteration {res.get('from_iteration')} ({res.get('date')}, commit "
                         f"{res.get('commit')}{elsewhere}): `{' '.join(res.get('command', []))}`")
        lines += [f"- commit: {run.get('commit')}", f"- date: {run.get('date')}", f"- machine: {_machine_words(m)}",
                  f"- result: {r.get('iterations')} iterations, {r.get('steps')} steps, score (mean return of the "
                  f"last iteration) {float(r['score']):.1f}, wall time {float(r['wall_time']):.0f} s", ""]
    return "\n".join(lines)


def _same_kernels(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two machines of a run's record ran the same floating-point kernels: the same
    :func:`ppocma.numerics.fingerprint` and libraries; where one was recorded before the fingerprint
    existed, the same uname stands in for it."""
    key = "numerics" if a.get("numerics") and b.get("numerics") else "uname"
    return all(a.get(k) == b.get(k) for k in (key, "torch", "mujoco", "torch_threads"))


def _machine_words(m: dict[str, Any]) -> str:
    cpu = f"; {m['cpu']} ({m.get('cpu_capability', '?')}), numerics {m.get('numerics', '?')}" if m.get("cpu") else ""
    return (f"{m.get('uname', '?')}; {m.get('cores', '?')} cores{cpu}; python {m.get('python', '?')}, "
            f"torch {m.get('torch', '?')}, gymnasium {m.get('gymnasium', '?')}, mujoco {m.get('mujoco', '?')}; "
            f"torch threads {m.get('torch_threads', '?')}")


def ship(sweep_dir: str | Path, dest: str | Path, specs: Sequence[str | Path], checkpoints: Sequence[str] = (),
         log=print) -> dict[str, Any]:
    """Copy the finished runs of ``specs`` from ``sweep_dir`` to ``dest`` (see the module docstring)."""
    from ppocma.runs.checkpoint import slim_copy
    from ppocma.runs.rundir import CHECKPOINT
    from ppocma.sweep.results import RESULTS, write_results

    sweep_dir, dest = Path(sweep_dir), Path(dest)
    p = plan(sweep_dir, specs, checkpoints)
    dest.mkdir(parents=True, exist_ok=True)
    for name in p["finished"]:
        d = p["dirs"][name]
        (dest / d).mkdir(exist_ok=True)
        for f in SHIPPED_FILES:
            with atomic_path(dest / d / f) as tmp:
                shutil.copyfile(sweep_dir / d / f, tmp)
        if name in checkpoints:
            with tempfile.TemporaryDirectory() as t:
                slim = slim_copy(sweep_dir / d, Path(t) / "slim")
                with atomic_path(dest / d / CHECKPOINT) as tmp:
                    shutil.copyfile(slim / CHECKPOINT, tmp)
    write_results(dest / RESULTS, p["rows"])
    text = provenance_markdown(dest, p["rows"], [str(s) for s in specs], sweep_dir, checkpoints, p["expected"])
    with atomic_path(dest / PROVENANCE) as tmp:
        Path(tmp).write_text(text)
    log(f"ppocma ship: {len(p['finished'])} of {len(p['expected'])} runs shipped to {dest}"
        + (f"; not finished: {len(p['missing'])}" if p["missing"] else ""))
    return p


def shipped_runs(folder: str | Path, specs: Sequence[str | Path]) -> dict[str, dict[str, Any]]:
    """Per spec, its runs shipped in ``folder``: ``{spec stem: {"finished": [run dirs], "missing":
    [names], "expected": n}}``.  A run counts as finished when ``results.csv`` says so
    (:func:`ppocma.sweep.coverage`) and its log is there; a folder not shipped yet has every run missing."""
    from ppocma.sweep.results import RESULTS, coverage, read_results, row_dir
    from ppocma.sweep.spec import load_spec

    folder = Path(folder)
    rows = read_results(folder / RESULTS) if (folder / RESULTS).is_file() else []
    dirs = {r["name"]: row_dir(r) for r in rows}
    out = {}
    for s in specs:
        spec = load_spec(s)
        names = [r.name for r in spec.runs()]
        done = [n for n in coverage(spec, rows)["finished"] if (folder / dirs[n] / "progress.csv").is_file()]
        out[Path(s).stem] = {"finished": [folder / dirs[n] for n in done],
                             "missing": [n for n in names if n not in done], "expected": len(names)}
    return out


__all__ = ["PROVENANCE", "ShipError", "plan", "provenance_markdown", "ship", "shipped_runs"]
