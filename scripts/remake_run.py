"""Re-make a shipped run from the commit that made it, and say how far the re-made log agrees.

    python scripts/remake_run.py book/results/mujoco/Hopper-v5-ppo-cma-m-H=9-N=2000-0               # all of it
    python scripts/remake_run.py book/results/mujoco/Hopper-v5-ppo-cma-m-H=9-N=2000-0 --iterations 3
    python scripts/remake_run.py RUN_DIR --iterations 3 --here      # with this checkout's code instead
    python scripts/remake_run.py RUN_DIR --iterations 3 --record book/results/mujoco/agreement.json

The run's ``run.json`` names its command and its commit.  The script exports that commit's tree
(``git archive``, no worktree is added) into a temporary folder, runs the command there with this
environment's Python (the pins of ``environment.lock``, ``make setup``) and the exported code first on
the path, for the whole budget or only ``--iterations`` iterations (their steps: the budget is cut to
the steps the shipped log had reached by then, which changes nothing before it), and compares each
iteration's logged numbers with the shipped ``progress.csv``: equal bit for bit, or their largest
relative difference.  ``--record`` writes that to a JSON file that ``ppocma ship`` quotes in
``PROVENANCE.md`` (:data:`ppocma.sweep.ship.AGREEMENT`, which is read in the shipped folder itself:
record into ``book/results/FOLDER/agreement.json`` for a run of ``book/results/FOLDER``).

A run resumed from a checkpoint re-makes as one uninterrupted run: a resume continues the same
trajectory (``tests/test_train.py``).  On a machine whose floating-point kernels differ from the run's
(:func:`ppocma.utils.numerics.fingerprint`, recorded in ``run.json``) the last bits of the first
sums differ, and an RL run amplifies them over the iterations, so agreement is then a tolerance.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIP = ("wall_time", "cpu_time")  # clocks, not results


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def differences(shipped: list[dict[str, str]], remade: list[dict[str, str]]) -> list[dict[str, object]]:
    """Per iteration of both logs: ``{"iteration", "equal": every column bit for bit, "max_rel": the
    largest relative difference over the columns, "column": where}`` (clocks left out)."""
    out = []
    for a, b in zip(shipped, remade):
        worst, where = 0.0, None
        for k in a:
            if k in SKIP or k not in b:
                continue
            x, y = float(a[k]), float(b[k])
            rel = 0.0 if a[k] == b[k] else abs(x - y) / max(abs(x), abs(y), 1e-300)
            if rel > worst:
                worst, where = rel, k
        out.append({"iteration": int(a["iteration"]), "equal": worst == 0.0, "max_rel": worst, "column": where})
    return out


def digest(rows: list[dict[str, str]]) -> str:
    """A SHA-256 of a log's numbers (its clocks left out), so that two re-makes can be told equal bit for bit."""
    import hashlib

    text = "\n".join(",".join(f"{k}={v}" for k, v in r.items() if k not in SKIP) for r in rows)
    return hashlib.sha256(text.encode()).hexdigest()


def export_commit(commit: str, where: Path) -> Path:
    """The tree of ``commit`` of this repository, exported into ``where``."""
    data = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", commit], check=True,
                          capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as t:
        t.extractall(where, filter="data")
    return where


def remake(run_dir: Path, iterations: int | None, here: bool, scratch: Path) -> tuple[Path, str]:
    run = json.loads((run_dir / "run.json").read_text())
    argv = list(run["command"])
    if argv[:2] != ["ppocma", "train"]:
        raise SystemExit(f"{run_dir}: run.json's command is not `ppocma train ...`: {argv[:2]}")
    args = argv[2:]
    if "--out" in args:
        i = args.index("--out")
        del args[i:i + 2]
    if iterations is not None:
        rows = read_rows(run_dir / "progress.csv")
        if not 1 <= iterations <= len(rows):
            raise SystemExit(f"--iterations must be 1..{len(rows)} for {run_dir}, got {iterations}")
        steps = rows[iterations - 1]["total_steps"]
        i = args.index("--steps")
        args[i + 1] = steps
    code = ROOT if here else export_commit(run["commit"], scratch / "code")
    out = scratch / run_dir.name
    env = dict(os.environ, PYTHONPATH=str(code), OMP_NUM_THREADS="1")
    check = ("import os, sys, ppocma; from ppocma.cli import main\n"
             "assert ppocma.__file__.startswith(os.environ['PYTHONPATH']), ppocma.__file__\nsys.exit(main())")
    subprocess.run([sys.executable, "-c", check, "train",
                    *args, "--out", str(out), "--quiet"], check=True, env=env, cwd=code)
    if here:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
        commit += "-dirty" if dirty else ""
    else:
        commit = run["commit"]
    return out, commit


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path, help="a shipped run's folder (with run.json and progress.csv)")
    ap.add_argument("--iterations", type=int, default=None, help="re-make only this many iterations")
    ap.add_argument("--here", action="store_true", help="with this checkout's code, not the run's commit")
    ap.add_argument("--record", type=Path, default=None, help="write what was measured to this JSON file")
    ap.add_argument("--keep", type=Path, default=None, help="copy the re-made run's progress.csv to this file")
    args = ap.parse_args(argv)
    from ppocma.utils.numerics import fingerprint

    run = json.loads((args.run_dir / "run.json").read_text())
    with tempfile.TemporaryDirectory(prefix="ppocma-remake-") as t:
        out, commit = remake(args.run_dir, args.iterations, args.here, Path(t))
        remade = read_rows(out / "progress.csv")
        diffs = differences(read_rows(args.run_dir / "progress.csv"), remade)
        log = digest(remade)
        if args.keep:
            args.keep.write_bytes((out / "progress.csv").read_bytes())
    for d in diffs:
        print(f"iteration {d['iteration']}: " + ("equal bit for bit" if d["equal"] else
                                                 f"largest relative difference {d['max_rel']:.1e} ({d['column']})"))
    if args.record:
        rel = args.run_dir.resolve().relative_to(ROOT / "book" / "results") if (ROOT / "book" / "results") in \
            args.run_dir.resolve().parents else args.run_dir
        record = {"run": str(rel), "shipped_commit": run["commit"], "remade_commit": commit,
                  "shipped_numerics": run.get("machine", {}).get("numerics"), "remade_numerics": fingerprint(),
                  "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                  "command": "python scripts/remake_run.py " + " ".join(
                      [f"book/results/{rel}"] + ([f"--iterations {args.iterations}"] if args.iterations else [])
                      + (["--here"] if args.here else [])),
                  "iterations": diffs, "log_sha256": log}
        old = json.loads(args.record.read_text()) if args.record.is_file() else []
        old = [r for r in old if not (r["run"] == record["run"] and r["remade_commit"] == record["remade_commit"])]
        args.record.write_text(json.dumps(old + [record], indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
