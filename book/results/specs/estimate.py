"""Core-hours of every spec here, from the measured wall times of the shipped runs in book/results.

    python book/results/specs/estimate.py > book/results/specs/ESTIMATE.md     # (book/results/reproduce.sh does)

A run's cost is the mean wall time (``progress.csv``'s last ``wall_time``: training time, one torch
thread) of the shipped runs of its task and method family (PPO; PPO-CMA for PPO-CMA-m and every
ablation), scaled by its steps over theirs.  What this ignores: the time per step also depends on N
and the minibatch size (more iterations at a small N), and the no-rank-mu ablation is one network
rather than two.  Neither was measured, so take the figures as a scale, not a quote.
"""

from __future__ import annotations

import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))


def measured(results: Path) -> dict[tuple[str, str], float]:
    """``{(env, family): seconds per simulator step}`` from the shipped run directories."""
    per = defaultdict(list)
    for d in sorted(p.parent for p in results.rglob("run.json")):
        if not (d / "progress.csv").is_file() or "uncentred" in d.name or "center_advantages" in d.name \
                or "lr5e-4" in d.name:
            continue
        info = json.loads((d / "run.json").read_text())
        with open(d / "progress.csv") as fh:
            last = list(csv.DictReader(fh))[-1]
        per[(info["env_id"], family(info["method"]))].append(float(last["wall_time"]) / float(last["total_steps"]))
    return {k: sum(v) / len(v) for k, v in per.items()}


LEGACY_RATES = {  # seconds per simulator step of the plain-network suite runs shipped at commit 791f9ab (one torch
    # thread, this 2-core machine); used where no run of today's networks is shipped yet
    ("Ant-v5", "ppo"): 0.0005532, ("Ant-v5", "ppo-cma"): 0.0003664,
    ("HalfCheetah-v5", "ppo"): 0.0002301, ("HalfCheetah-v5", "ppo-cma"): 0.0001657,
    ("Hopper-v5", "ppo"): 0.0003117, ("Hopper-v5", "ppo-cma"): 0.0003169,
    ("Humanoid-v5", "ppo"): 0.0005074, ("Humanoid-v5", "ppo-cma"): 0.0006228,
    ("InvertedDoublePendulum-v5", "ppo"): 0.0002566, ("InvertedDoublePendulum-v5", "ppo-cma"): 0.0002609,
    ("InvertedPendulum-v5", "ppo"): 0.0001733, ("InvertedPendulum-v5", "ppo-cma"): 0.0001478,
    ("Reacher-v5", "ppo"): 0.000225, ("Reacher-v5", "ppo-cma"): 0.0001422,
    ("Walker2d-v5", "ppo"): 0.0003174, ("Walker2d-v5", "ppo-cma"): 0.0002384,
}


def family(method: str) -> str:
    return method if method in ("ppo", "sb3-ppo") else "ppo-cma"


def full(path: Path) -> bool:
    """Whether a spec is one of the paper's full scale (they share a DIR with each other, not with the book's)."""
    return path.name.startswith("paper-full")


def run_key(run) -> str:
    """What makes two runs one experiment (``ppocma.sweep.planned_identity``; an outside baseline's name)."""
    from ppocma.sweep import planned_identity

    ident = planned_identity(run)
    return run.name if ident is None else json.dumps(ident, sort_keys=True)


def main() -> int:
    from ppocma.sweep import load_spec

    rate = {**LEGACY_RATES, **measured(HERE.parent)}
    specs = {path: load_spec(path) for path in sorted(HERE.glob("*.toml"))}
    run_keys = {path: [run_key(r) for r in spec.runs()] for path, spec in specs.items()}
    keys = {path: set(k) for path, k in run_keys.items()}
    lines = ["## Core-hours of the sweep specs", "",
             "Estimated by `book/results/specs/estimate.py` from the wall times of the runs shipped under book/results",
             "(their PROVENANCE.md files): each run costs the mean",
             "seconds per step of the shipped runs of its task and method family (PPO; PPO-CMA for PPO-CMA-m and",
             "the ablations) times its steps. N and the minibatch size change the cost per step too; that is not",
             "measured, so these are a scale, not a quote. Where no run of today's networks is shipped yet, the rate",
             "is that of the plain-network suite runs shipped at commit 791f9ab (`LEGACY_RATES`). Runs trained in the",
             "background beside other work (nice 19) have longer wall times than on a free core, so this overstates.",
             "A run with every setting equal to another spec's (column \"shared\"; the book's specs and the paper-full",
             "ones are counted apart) is trained once when both specs sweep into one DIR, as `reproduce.sh` does",
             "(`ppocma.sweep.same_runs`); the core-hours count every run.", "",
             "| spec | runs | shared | core-hours | days on 2 cores |", "| --- | ---: | ---: | ---: | ---: |"]
    total_full = 0.0
    for path, spec in specs.items():
        runs = spec.runs()
        others = set().union(*(k for p, k in keys.items() if p != path and full(p) == full(path)))
        shared = sum(k in others for k in run_keys[path])
        unmeasured = sorted({f"{r.env} {family(r.method)}" for r in runs if (r.env, family(r.method)) not in rate})
        if unmeasured:
            lines.append(f"| `{path.name}` | {len(runs)} | {shared} | not measured yet: no shipped run of "
                         f"{', '.join(unmeasured)} | |")
            continue
        seconds = sum(rate[(r.env, family(r.method))] * r.steps for r in runs)
        if path.name.startswith("paper-full"):
            total_full += seconds
        lines.append(f"| `{path.name}` | {len(runs)} | {shared} | {seconds / 3600:.1f} | {seconds / 3600 / 2 / 24:.1f} |")
    lines += ["", f"The paper's full scale (the three `paper-full-*` specs, 24,500 runs): about {total_full / 3600:.0f} "
              f"core-hours, {total_full / 3600 / 24 / 365:.2f} core-years (the paper: 31,500 runs, \"roughly two CPU "
              "years\").", ""]
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
