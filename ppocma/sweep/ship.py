"""``ppocma ship SWEEP_DIR DEST --spec S.toml``: a sweep's finished runs, ready to publish with their provenance.

    ppocma sweep book/results/specs/suite.toml --out runs/mujoco
    ppocma ship runs/mujoco book/results/mujoco --spec book/results/specs/suite.toml

A sweep's folder holds full checkpoints (hundreds of MB for Humanoid) and the scratch of unfinished
runs.  What a book or a paper needs is smaller: per finished run of the named specs its
``progress.csv`` and ``run.json``, a slim checkpoint (:func:`ppocma.runs.slim_copy`) only for the
runs named with ``--checkpoint``, the spec's rows of ``results.csv`` (unfinished runs stay in it
with their status, so a reader sees what is missing; a run the sweep made once for two names,
:func:`ppocma.sweep.same_runs`, is shipped once, in the folder its ``run_dir`` names), and ``PROVENANCE.md``: the commands that
made and shipped them, and per run its command, commit, date, machine, resumes and result.

A run made or resumed by a commit with uncommitted changes (``-dirty``) is refused, naming the run
and the commit: a shipped result must be reproducible from a clean commit.  Nothing in DEST is
written until every run has been checked, and each file is written atomically, so a refused or
interrupted ship leaves DEST as it was or with whole files.

Every path ship reads or writes is resolved and refused unless it lies inside SWEEP_DIR or DEST:
a ``run_dir`` of ``results.csv`` must name a folder directly under SWEEP_DIR (not ``../x``, not an
absolute path), and neither a run folder nor a file in it may be a link that leads outside.  DEST
may not be SWEEP_DIR or lie inside it, and a DEST whose ``results.csv`` lists runs of other specs
is refused (ship them all in one command), so that no shipped run is left unlisted.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any, Sequence

from ppocma.sweep.spec import MAX_RUNS
from ppocma.utils.fileio import atomic_path

PROVENANCE = "PROVENANCE.md"

AGREEMENT = "agreement.json"
"""The record of a shipped folder's runs re-made and compared (``scripts/remake_run.py --record``), kept in
that folder (``book/results/mujoco/agreement.json``); its ``PROVENANCE.md`` quotes it, and only it (a
folder whose runs none has re-made says so, rather than quoting another folder's)."""


SHIPPED_FILES = ("progress.csv", "run.json")

CHECKPOINT = "checkpoint.pt"


class ShipError(ValueError):
    """A sweep folder that cannot be shipped as asked (a dirty run, an unknown checkpoint name...)."""


_CLEAN = re.compile(r"[0-9a-f]{40}")
"""A clean commit as ``ppocma train`` records it (:func:`ppocma.runs.provenance.commit`): 40 hex digits."""


def _commits(run: dict[str, Any]) -> list[Any]:
    """The commits that made and resumed a run (as recorded: not every one need be a string)."""
    return [run.get("commit")] + [r.get("commit") for r in run.get("resumes") or []]


def read_run_json(path: Path) -> dict[str, Any]:
    """A run's ``run.json`` for shipping, checked: a JSON object whose ``resumes`` (if any) is a list of
    objects; raises :class:`ShipError` naming the file and what is wrong."""
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ShipError(f"{path}: not readable JSON ({exc}); expected the run.json `ppocma train` wrote") from None
    if not isinstance(info, dict):
        raise ShipError(f"{path}: a JSON {type(info).__name__}, not an object; expected the run.json `ppocma train` "
                        "wrote")
    resumes = info.get("resumes", [])
    if not isinstance(resumes, list) or not all(isinstance(r, dict) for r in resumes):
        raise ShipError(f"{path}: 'resumes' is {json.dumps(resumes)[:80]}; expected a list of objects (one per "
                        "--resume), as `ppocma train` writes")
    for key, kind, words in (("command", list, "a list of strings"), ("machine", dict, "an object")):
        for where in [info] + resumes:
            if where.get(key) is not None and not isinstance(where[key], kind):
                raise ShipError(f"{path}: {key!r} is {json.dumps(where[key])[:80]}; expected {words}, as "
                                "`ppocma train` writes")
    return info


def _dir_name(name: Any, sweep_dir: Path) -> str:
    """A results row's ``run_dir``: a folder name directly under SWEEP_DIR, nothing that leads elsewhere."""
    from ppocma.sweep.results import RESULTS

    if not isinstance(name, str) or name in ("", ".", "..") or "/" in name or "\\" in name or "\0" in name:
        raise ShipError(f"{sweep_dir / RESULTS}: run_dir {name!r} is not a folder name in {sweep_dir}; a run's "
                        "run_dir names its folder directly under the sweep folder (no '/', no '..')")
    return name


def _inside(path: Path, root: Path, what: str) -> Path:
    """``path`` resolved (links followed), refused unless it lies inside ``root`` (resolved too)."""
    real, top = path.resolve(), root.resolve()
    if real != top and top not in real.parents:
        raise ShipError(f"{path}: {what} resolves to {real}, outside {root}; ppocma ship reads only inside the "
                        "sweep folder and writes only inside DEST (a link that leads out is refused)")
    return real


def _expected(specs: Sequence[str | Path], max_runs: int = MAX_RUNS) -> list[str]:
    from ppocma.sweep.spec import load_spec

    names: dict[str, None] = {}  # insertion-ordered, one lookup per run: specs plan up to --max-runs runs
    for s in specs:
        for run in load_spec(s, max_runs=max_runs).runs():
            names.setdefault(run.name, None)
    return list(names)


def plan(sweep_dir: str | Path, specs: Sequence[str | Path], checkpoints: Sequence[str] = (),
         max_runs: int = MAX_RUNS) -> dict[str, Any]:
    """What :func:`ship` would ship: ``{"rows", "finished", "missing", "checkpoints"}``; raises
    :class:`ShipError` for a dirty run, a checkpoint name that is not a finished run, no table, a
    malformed run.json, or a run folder or file that lies outside ``sweep_dir``."""
    from ppocma.sweep.results import RESULTS, read_results, row_dir

    sweep_dir = Path(sweep_dir)
    if not (sweep_dir / RESULTS).is_file():
        raise ShipError(f"{sweep_dir}: no {RESULTS}; ship a folder that `ppocma sweep --out` wrote")
    names = _expected(specs, max_runs)
    table = {r["name"]: r for r in read_results(_inside(sweep_dir / RESULTS, sweep_dir, "the results table"))}
    rows = [table[n] for n in names if n in table]
    finished = [r["name"] for r in rows if r["status"] == "finished"]
    dirs = {r["name"]: row_dir(r) for r in rows}  # a run made once for two names: one dir
    for name in finished:
        d = _dir_name(dirs[name], sweep_dir)
        _inside(sweep_dir / d, sweep_dir, "the run folder")
        for f in SHIPPED_FILES + ((CHECKPOINT,) if name in checkpoints else ()):
            _inside(sweep_dir / d / f, sweep_dir, f"the run's {f}")
        run_json = sweep_dir / d / "run.json"
        if not run_json.is_file() or not (sweep_dir / d / "progress.csv").is_file():
            raise ShipError(f"{sweep_dir / d}: marked finished in {RESULTS} but has no run.json/progress.csv")
        made = _commits(read_run_json(run_json))
        dirty = [c for c in made if not (isinstance(c, str) and _CLEAN.fullmatch(c))]
        if dirty:
            what = dirty[0] if isinstance(dirty[0], str) else json.dumps(dirty[0])
            raise ShipError(f"{sweep_dir / d}: made or resumed by {what}, not a clean commit (40 hex digits); re-run "
                            "it from a clean checkout (a shipped result must be reproducible)")
    bad = [c for c in checkpoints if c not in finished]
    if bad:
        raise ShipError(f"--checkpoint {bad[0]!r} is not a finished run of these specs; finished: "
                        f"{', '.join(finished) or 'none'}")
    return {"rows": rows, "expected": names, "finished": finished, "dirs": {n: dirs[n] for n in finished},
            "missing": [n for n in names if n not in finished], "checkpoints": list(checkpoints)}


def spec_commits(dest: str | Path, rows: Sequence[dict[str, Any]], specs: Sequence[str | Path]) -> dict[str, dict[str, Any]]:
    """Per spec (by file name), its shipped runs in ``dest`` and the commits that made or resumed them,
    read from their ``run.json``: ``{"spec.toml": {"runs": n, "commits": sorted full hashes}}``."""
    from ppocma.sweep.results import row_dir
    from ppocma.sweep.spec import load_spec

    dest = Path(dest)
    by_name = {r["name"]: r for r in rows if r.get("status", "finished") == "finished"}
    out = {}
    for s in specs:
        runs = [by_name[r.name] for r in load_spec(s).runs() if r.name in by_name]
        runs = [r for r in runs if (dest / row_dir(r) / "run.json").is_file()]
        commits = {str(c) for r in runs for c in _commits(read_run_json(dest / row_dir(r) / "run.json"))}
        out[Path(s).name] = {"runs": len(runs), "commits": sorted(commits)}
    return out


def _agreement_words(records: Sequence[dict[str, Any]]) -> list[str]:
    lines = []
    for rec in records:
        its = []
        for d in rec["iterations"]:
            its.append(f"iteration {d['iteration']} " + ("bit for bit" if d["equal"] else
                                                         f"to a relative {d['max_rel']:.1e} ({d['column']})"))
        same = rec.get("remade_numerics") == rec.get("shipped_numerics")
        lines.append(f"- `{rec['run']}` (made by {rec['shipped_commit'][:12]}), re-made by "
                     f"{rec['remade_commit'][:12]} on {rec['date'][:10]} on a machine whose floating-point kernels "
                     + ("are the run's" if same else f"differ from the run's (numerics {rec.get('remade_numerics')} "
                        f"against {rec.get('shipped_numerics')})")
                     + ": the log agrees at " + ", ".join(its) + f" (`{rec['command']}`).")
    seen: dict[tuple, list[str]] = {}
    for rec in records:
        if rec.get("log_sha256"):
            seen.setdefault((rec["run"], rec.get("remade_numerics"), rec["log_sha256"]), []).append(rec["remade_commit"][:12])
    for (run, _, _), commits in seen.items():
        if len(set(commits)) > 1:
            lines.append(f"- The re-makes of `{run}` by {' and '.join(sorted(set(commits)))}, on the same machine, "
                         "wrote the same log bit for bit (the same SHA-256 of its numbers): on it those commits agree exactly.")
    return lines


def _check_dest(sweep_dir: Path, dest: Path, names: Sequence[str]) -> None:
    """Refuse a DEST that is the sweep folder or inside it, and one whose results.csv lists runs that
    are not of these specs (rewriting it with these specs' rows alone would leave theirs unlisted)."""
    from ppocma.sweep.results import RESULTS, read_results

    src, real = sweep_dir.resolve(), dest.resolve()
    if real == src or src in real.parents:
        raise ShipError(f"DEST {dest} is {'the sweep folder' if real == src else 'inside the sweep folder'} "
                        f"{sweep_dir}; ship to a folder of its own (e.g. book/results/NAME)")
    table = dest / RESULTS
    if table.exists() or table.is_symlink():
        _inside(table, dest, "its results table")
        try:
            theirs = [r["name"] for r in read_results(table)]
        except ValueError as exc:
            raise ShipError(f"{table}: {exc}; ship into a new DEST, or move it away") from None
        wanted = set(names)
        other = [n for n in theirs if n not in wanted]
        if other:
            raise ShipError(f"{table} lists {len(other)} run(s) of other specs (e.g. {other[0]}); shipping these "
                            "specs alone would rewrite it without them. Ship every spec of DEST in one command "
                            "(add their --spec), or ship into a new DEST")


def provenance_markdown(dest: str | Path, rows: Sequence[dict[str, Any]], specs: Sequence[str | Path],
                        sweep_dir: str | Path, checkpoints: Sequence[str] = (),
                        expected: Sequence[str] | None = None,
                        agreement: Sequence[dict[str, Any]] | None = None) -> str:
    """``PROVENANCE.md`` of a shipped folder: the commands, for each table (spec) how many commits made
    its runs and what was checked about their agreement (``agreement``: the records of
    :data:`AGREEMENT`), a command that re-makes any one run from its commit, then one section per
    shipped run.

    ``expected`` names every run of the specs (default: those in ``rows``); a run the sweep has not
    listed yet (its spec not started) is counted and listed as "not started"."""
    from ppocma.sweep.results import row_dir as folder

    dest = Path(dest)
    spec_args = " ".join(f"--spec {s}" for s in specs)
    ck_args = "".join(f" --checkpoint {c}" for c in checkpoints)
    shipped = [r for r in rows if r.get("status", "finished") == "finished" and (dest / folder(r) / "run.json").is_file()]
    commits = sorted({str(c) for r in shipped for c in _commits(read_run_json(dest / folder(r) / "run.json"))})
    lines = [f"# Provenance of {dest.name}", "",
             "Made by the project's own `ppocma sweep` and shipped by `ppocma ship` (`ppocma.sweep.ship`):", "",
             "```text"]
    lines += [f"ppocma sweep {s} --out {sweep_dir}" for s in specs]
    lines += [f"ppocma ship {sweep_dir} {dest} {spec_args}{ck_args}", "```", "",
              f"One directory per finished run with its `progress.csv` (one row per iteration) and `run.json` "
              f"(command, full config, commit, date, machine, resumes); `results.csv` has a row per run of "
              f"the specs, finished or not.  Every run was made from a clean commit: {', '.join(c[:12] for c in commits) or 'none'}.",
              ""]
    if checkpoints:
        lines += [f"Slim checkpoints (`ppocma.runs.slim_copy`, no history buffer): {', '.join(checkpoints)}.", ""]
    by_name = {r["name"]: r for r in rows}
    expected = list(expected) if expected is not None else list(by_name)
    missing = [n for n in expected if by_name.get(n, {}).get("status") != "finished"]
    lines += [f"{len(shipped)} of {len(expected)} runs are finished and shipped."]
    if missing:
        lines += ["Not finished yet (the same `ppocma sweep` commands complete them; finished runs are kept):", ""]
        lines += [f"- {n}: {by_name[n]['status']}, {int(by_name[n].get('steps') or 0)} steps" if n in by_name
                  else f"- {n}: not started" for n in missing]
    lines += ["", "## The commits behind each table and their agreement", "",
              "| table (spec) | shipped runs | commits that made or resumed them |", "| --- | ---: | --- |"]
    for name, c in spec_commits(dest, rows, specs).items():
        lines.append(f"| `{name}` | {c['runs']} | {len(c['commits'])}: {', '.join(x[:12] for x in c['commits']) or '-'} |")
    lines += ["", "What was checked about their agreement: every run was made and resumed from a clean commit "
              "(`ppocma ship` refuses any other)" + (", and the runs below were re-made and their logs compared with "
              "the shipped ones." if agreement else "; none of these runs has been re-made yet "
              f"(`scripts/remake_run.py --record {Path(dest).as_posix()}/{AGREEMENT}`)."), ""]
    lines += _agreement_words(agreement or [])
    lines += ["",
              "A run of different floating-point kernels (another CPU: its `run.json` records the machine's "
              "numerics fingerprint) starts from the same numbers, but the last bits of its sums differ and an RL "
              "run amplifies them over the iterations, so its agreement is a tolerance that grows with the "
              "iterations.", "",
              f"To re-make any one run from its commit: `python scripts/remake_run.py {dest}/RUN` (its folder "
              "below; `--iterations K` for its first K iterations only). It exports the commit that `run.json` "
              "names with `git archive`, runs the run's command there with the pins of `environment.lock` "
              "(`make setup`), and prints how far each iteration's logged numbers agree with the shipped "
              "`progress.csv`.", ""]
    for r in shipped:
        run = read_run_json(dest / folder(r) / "run.json")
        m = run.get("machine") or {}
        lines += [f"## {r['name']}", ""]
        if folder(r) != r["name"]:
            lines.append(f"- the same run as `{folder(r)}`, in that folder: every setting is equal (env, method, seed, "
                         "steps, workers, threads and the full config; `ppocma.sweep.same_runs`), so it was trained once")
        lines.append(f"- command: `{' '.join(map(str, run.get('command') or []))}`")
        for res in run.get("resumes") or []:
            there = res.get("machine") or {}
            elsewhere = ("" if not there or _same_kernels(there, m) else
                         f"; on another machine, whose floating-point kernels differ: {_machine_words(there)}")
            lines.append(f"- resumed at iteration {res.get('from_iteration')} ({res.get('date')}, commit "
                         f"{res.get('commit')}{elsewhere}): `{' '.join(map(str, res.get('command') or []))}`")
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
         log=print, max_runs: int = MAX_RUNS) -> dict[str, Any]:
    """Copy the finished runs of ``specs`` from ``sweep_dir`` to ``dest`` (see the module docstring)."""
    from ppocma.runs.checkpoint import slim_copy
    from ppocma.sweep.results import RESULTS, write_results

    sweep_dir, dest = Path(sweep_dir), Path(dest)
    p = plan(sweep_dir, specs, checkpoints, max_runs)
    _check_dest(sweep_dir, dest, p["expected"])
    for name in p["finished"]:  # every path written, checked before anything is
        for f in ("",) + SHIPPED_FILES + ((CHECKPOINT,) if name in checkpoints else ()):
            _inside(dest / p["dirs"][name] / f, dest, "the shipped run's " + (f or "folder"))
    for f in (RESULTS, PROVENANCE):
        _inside(dest / f, dest, f)
    dest.mkdir(parents=True, exist_ok=True)
    for name in p["finished"]:
        d = p["dirs"][name]
        (dest / d).mkdir(exist_ok=True)
        _inside(dest / d, dest, "the shipped run's folder")  # made just now: not a link planted meanwhile
        for f in SHIPPED_FILES:
            with atomic_path(dest / d / f) as tmp:
                _copy_inside(sweep_dir / d / f, sweep_dir, tmp)
        if name in checkpoints:
            with tempfile.TemporaryDirectory() as t:
                slim = slim_copy(_inside(sweep_dir / d, sweep_dir, "the run folder"), Path(t) / "slim")
                with atomic_path(dest / d / CHECKPOINT) as tmp:
                    shutil.copyfile(slim / CHECKPOINT, tmp)
    write_results(dest / RESULTS, p["rows"])
    text = provenance_markdown(dest, p["rows"], [str(s) for s in specs], sweep_dir, checkpoints, p["expected"],
                               agreement=read_agreement(dest))
    with atomic_path(dest / PROVENANCE) as tmp:
        Path(tmp).write_text(text)
    log(f"ppocma ship: {len(p['finished'])} of {len(p['expected'])} runs shipped to {dest}"
        + (f"; not finished: {len(p['missing'])}" if p["missing"] else ""))
    return p


def read_agreement(dest: str | Path) -> list[dict[str, Any]]:
    """The records of :data:`AGREEMENT` in a shipped folder ``dest``, or none."""
    path = Path(dest) / AGREEMENT
    return json.loads(path.read_text()) if path.is_file() else []


def refresh_provenance(dest: str | Path, specs: Sequence[str | Path], sweep_dir: str | Path,
                       checkpoints: Sequence[str] = ()) -> str:
    """Write a shipped folder's ``PROVENANCE.md`` again from what it holds (its ``results.csv`` and
    ``run.json`` files) and :data:`AGREEMENT`, as :func:`ship` from ``sweep_dir`` wrote it; returns the text."""
    from ppocma.sweep.results import RESULTS, read_results

    dest = Path(dest)
    text = provenance_markdown(dest, read_results(dest / RESULTS), [str(s) for s in specs], sweep_dir, checkpoints,
                               _expected(specs), agreement=read_agreement(dest))
    with atomic_path(dest / PROVENANCE) as tmp:
        Path(tmp).write_text(text)
    return text


def _copy_inside(src: Path, root: Path, tmp: Path) -> None:
    """Copy ``src`` to ``tmp`` without following a link in its last component (checked by :func:`plan`,
    and a link put there since is refused here rather than read)."""
    _inside(src, root, "the run's " + src.name)
    try:
        fd = os.open(src, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as exc:
        raise ShipError(f"{src}: cannot read it without following a link ({exc.strerror}); nothing of it was "
                        "shipped") from None
    with open(fd, "rb") as fh, open(tmp, "wb") as out:
        shutil.copyfileobj(fh, out)


def shipped_runs(folder: str | Path, specs: Sequence[str | Path], max_runs: int = MAX_RUNS) -> dict[str, dict[str, Any]]:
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
        spec = load_spec(s, max_runs=max_runs)
        names = [r.name for r in spec.runs()]
        done = [n for n in coverage(spec, rows)["finished"] if (folder / dirs[n] / "progress.csv").is_file()]
        out[Path(s).stem] = {"finished": [folder / dirs[n] for n in done],
                             "missing": [n for n in names if n not in done], "expected": len(names)}
    return out


__all__ = ["AGREEMENT", "PROVENANCE", "ShipError", "plan", "provenance_markdown", "read_agreement", "refresh_provenance",
           "ship", "shipped_runs", "spec_commits"]
