"""Carry unfinished sweep runs from one machine to the next through the repository.

A long run (Humanoid to 5M steps with the outside baseline takes longer than a working session)
can outlive the machine it started on, when each session gets a fresh machine and only what is
committed survives.  ``save`` copies every unfinished run of the given sweep folders (its
``run.json``, ``progress.csv`` and full checkpoint, nothing else), and every finished run that is not
shipped yet under ``book/results/<sweep>/``, into ``runs-unfinished/`` with a
README listing them; ``restore`` copies them back into a sweep folder, where the same
``ppocma sweep SPEC --out DIR`` resumes each from its checkpoint.  These are not results: nothing in
the book reads them, and ``ppocma ship`` ships a run only once it has finished.

    python scripts/carry_runs.py save /work/runs/humanoid /work/runs/mujoco
    python scripts/carry_runs.py restore /work/runs          # -> /work/runs/humanoid/..., /work/runs/mujoco/...
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CARRY = ROOT / "runs-unfinished"
FILES = ("run.json", "progress.csv", "checkpoint.pt")
SHIPPED = ROOT / "book" / "results"  # ppocma ship's destinations: book/results/<sweep folder's name>


def _iterations(run: Path) -> int:
    p = run / "progress.csv"
    return max(0, len(p.read_text().splitlines()) - 1) if p.is_file() else 0


def save(sweeps: list[Path], dest: Path = CARRY, shipped: Path = SHIPPED) -> list[Path]:
    """Carry each sweep's runs that are not finished, and its finished runs that are not shipped yet
    (no ``shipped/<sweep>/<run>`` directory): both would be lost with the machine."""
    from ppocma.sweep import RESULTS, read_results, row_dir, write_results

    saved, lines = [], []
    for sweep in sweeps:
        rows = read_results(sweep / RESULTS) if (sweep / RESULTS).is_file() else []
        unfinished = [r for r in rows if (r["status"] != "finished" or not (shipped / sweep.name / r["name"]).is_dir())
                      and row_dir(r) == r["name"]  # a twin's run is carried under its own name
                      and (sweep / r["name"] / "checkpoint.pt").is_file()]
        out = dest / sweep.name
        if out.exists():  # what an earlier save carried of this sweep has finished since, or is saved anew
            shutil.rmtree(out)
        if not unfinished:
            continue
        for r in unfinished:
            (out / r["name"]).mkdir(parents=True)
            for f in FILES:
                shutil.copyfile(sweep / r["name"] / f, out / r["name"] / f)
            run = json.loads((sweep / r["name"] / "run.json").read_text())
            last = (sweep / r["name"] / "progress.csv").read_text().splitlines()[-1].split(",")
            lines.append(f"| {sweep.name}/{r['name']} | {_iterations(sweep / r['name'])} | {int(float(last[1])):,} | "
                         f"{run.get('commit', '?')[:12]} | {run.get('date', '?')} |")
            saved.append(out / r["name"])
        write_results(out / RESULTS, unfinished)
    others = sorted(p.name for p in dest.iterdir() if p.is_dir()) if dest.is_dir() else []
    if not saved and not others and (dest / "README.md").is_file():
        (dest / "README.md").unlink()  # nothing is carried any more
    if saved:
        (dest / "README.md").write_text(
            "# Unfinished runs, carried to the next machine\n\n"
            "Full checkpoints of sweep runs that had not finished when their machine was given up, written by\n"
            "`python scripts/carry_runs.py save` (its docstring says why). They are not results and nothing\n"
            "reads them. `python scripts/carry_runs.py restore RUNS` puts them back under `RUNS/<sweep>/`; the\n"
            "same `ppocma sweep SPEC --out RUNS/<sweep>` then resumes each one from its checkpoint. Resume them\n"
            "with the commit that started them, so that a shipped run names one clean commit.\n\n"
            "| run | iterations | steps | commit | started |\n| --- | ---: | ---: | --- | --- |\n"
            + "\n".join(lines) + "\n")
    return saved


def restore(runs: Path, src: Path = CARRY) -> list[Path]:
    from ppocma.sweep import RESULTS, read_results, save_results

    restored = []
    for sweep in sorted(p for p in src.iterdir() if (p / RESULTS).is_file()):
        rows = read_results(sweep / RESULTS)
        target = runs / sweep.name
        keep = []
        for r in rows:
            there = target / r["name"]
            if there.exists() and _iterations(there) >= _iterations(sweep / r["name"]):
                continue  # the sweep folder is ahead of the carried copy: keep it
            if there.exists():
                shutil.rmtree(there)
            shutil.copytree(sweep / r["name"], there)
            keep.append(r)
            restored.append(there)
        if keep:
            save_results(target, keep)
    return restored


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("save", help="copy the unfinished runs of these sweep folders into runs-unfinished/")
    s.add_argument("sweeps", nargs="+", type=Path)
    r = sub.add_parser("restore", help="copy runs-unfinished/<sweep>/ back into RUNS/<sweep>/")
    r.add_argument("runs", type=Path)
    args = ap.parse_args(argv)
    done = save(args.sweeps) if args.cmd == "save" else restore(args.runs)
    print(f"{args.cmd}: {len(done)} run(s)" + "".join(f"\n  {p}" for p in done))
    return 0


if __name__ == "__main__":
    sys.exit(main())
