"""Core-hours of every spec here, from the measured wall times of the shipped runs in book/results.

    python book/results/specs/estimate.py        # prints a Markdown section (reproduce.sh appends it to PROVENANCE.md)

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
    for d in sorted(results.iterdir()):
        if not (d / "run.json").is_file() or "uncentred" in d.name or "lr5e-4" in d.name:
            continue
        info = json.loads((d / "run.json").read_text())
        with open(d / "progress.csv") as fh:
            last = list(csv.DictReader(fh))[-1]
        per[(info["env_id"], family(info["method"]))].append(float(last["wall_time"]) / float(last["total_steps"]))
    return {k: sum(v) / len(v) for k, v in per.items()}


def family(method: str) -> str:
    return "ppo" if method == "ppo" else "ppo-cma"


def main() -> int:
    from ppocma.sweep import load_spec

    rate = measured(HERE.parent)
    lines = ["## Core-hours of the sweep specs", "",
             "Estimated by `book/results/specs/estimate.py` from the wall times above: each run costs the mean",
             "seconds per step of the shipped runs of its task and method family (PPO; PPO-CMA for PPO-CMA-m and",
             "the ablations) times its steps. N and the minibatch size change the cost per step too; that is not",
             "measured, so these are a scale, not a quote.", "",
             "| spec | runs | core-hours | days on 2 cores |", "| --- | ---: | ---: | ---: |"]
    total_full = 0.0
    for path in sorted(HERE.glob("*.toml")):
        spec = load_spec(path)
        runs = spec.runs()
        seconds = sum(rate[(r.env, family(r.method))] * r.steps for r in runs)
        if path.name.startswith("paper-full"):
            total_full += seconds
        lines.append(f"| `{path.name}` | {len(runs)} | {seconds / 3600:.1f} | {seconds / 3600 / 2 / 24:.1f} |")
    lines += ["", f"The paper's full scale (the three `paper-full-*` specs, 24,500 runs): about {total_full / 3600:.0f} "
              f"core-hours, {total_full / 3600 / 24 / 365:.2f} core-years (the paper: 31,500 runs, \"roughly two CPU "
              "years\").", ""]
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
