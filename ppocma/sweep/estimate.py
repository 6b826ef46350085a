"""Core-hours of every sweep spec: a cost model measured on this machine, beside the shipped runs' wall times.

    python -m ppocma.sweep.estimate > book/results/specs/ESTIMATE.md     # (book/results/reproduce.sh does)
    python -m ppocma.sweep.estimate --specs DIR                          # the specs of another folder

**The model** (``costs.json`` beside the specs, written by ``python benchmarks/run_cost.py --json
book/results/specs/costs.json``): a run costs ``steps x per_step[task, family] + iterations x
per_iteration[task, family] x ratio[family, minibatch] x K / 100`` CPU seconds, where the iterations are
``steps / N``.  The per-iteration part (K minibatch steps of every network, and the checkpoint) does not
shrink with N, so at a small N it is most of a run: at N = 500 a run does 16 times the updates of one at
N = 8000.  Families: PPO, and PPO-CMA for PPO-CMA-m and every ablation (the no-rank-mu one has one
network, not two, and is charged as two).  The outside baseline (``sb3-ppo``) is not modelled; it costs
the mean seconds per step of its shipped runs.

**Beside it**, for each spec with shipped runs, their wall times against the model's CPU time for the
same runs: wall time is what a run took beside whatever else the machine ran (the shipped runs were
trained two at a time on the 2 cores, mostly beside other work at nice 19), so the ratio is how far
that inflated them.  ``--wall-rates`` gives the old estimate instead: each run at the mean wall seconds
per step of the shipped runs of its task and family, whatever its N.

The specs are those of a folder (default: the book's ``book/results/specs``, :func:`default_specs`), and the
shipped runs those under its parent folder (``book/results``).  The book's sensitivity chapter prices the paper's
full scale with :func:`model_seconds`.
"""


from __future__ import annotations

import csv
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np



def default_specs() -> Path:
    """The book's specs, ``book/results/specs`` of the source tree this module is in (an editable install
    or a checkout), else of the working directory."""
    here = Path(__file__).resolve().parents[2] / "book" / "results" / "specs"
    return here if here.is_dir() else Path.cwd() / "book" / "results" / "specs"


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


_IDENTITY: dict[tuple, dict] = {}


def identity(run) -> dict | None:
    """``ppocma.sweep.planned_identity(run)``, computed once per method and settings (the config does not
    depend on the task or the seed; the paper-full specs have 24,500 runs and 700 cells)."""
    from ppocma.sweep.spec import planned_identity

    key = (run.method, run.settings, run.steps)
    if key not in _IDENTITY:
        _IDENTITY[key] = planned_identity(run)
    base = _IDENTITY[key]
    return None if base is None else {**base, "env_id": run.env, "seed": run.seed}


def run_key(run) -> str:
    """What makes two runs one experiment (``ppocma.sweep.planned_identity``; an outside baseline's name)."""
    ident = identity(run)
    return run.name if ident is None else json.dumps(ident, sort_keys=True)


def load_costs(path: Path | None = None) -> dict | None:
    """The measured cost model (``benchmarks/run_cost.py --json``; default: ``costs.json`` beside the book's
    specs), or None where it is not written yet."""
    path = default_specs() / "costs.json" if path is None else Path(path)
    return json.loads(path.read_text()) if path.is_file() else None


def model_seconds(run, costs: dict) -> float | None:
    """CPU seconds of ``run`` under the cost model; None for a run the model does not cover (an outside
    baseline, or a task or minibatch size the benchmark did not measure)."""
    ident = identity(run)
    if ident is None:
        return None
    fam, config = family(run.method), ident["config"]
    try:
        per_step = costs["per_step"][run.env][fam]
        per_iteration = costs["per_iteration"][run.env][fam]
        ratio = costs["minibatch_ratio"][fam][str(config["minibatch_size"])]
    except KeyError:
        return None
    iterations = run.steps / config["iteration_budget"]
    return run.steps * per_step + iterations * per_iteration * ratio * config["minibatch_steps"] / 100


def _shipped_last(results: Path, column: str) -> dict[str, float]:
    """``{run_key: the last row's column}`` of the finished runs shipped under ``results`` (where it is
    a number), by the identity their ``run.json`` records, so that a run shipped under another spec's
    name counts too."""
    from ppocma.sweep.rundirs import recorded_identity
    from ppocma.runs import read_progress

    out = {}
    for d in sorted(p.parent for p in results.rglob("run.json")):
        ident = recorded_identity(d)
        if ident is None or not (d / "progress.csv").is_file():
            continue
        rows = read_progress(d / "progress.csv")
        if rows and float(rows[-1]["total_steps"]) >= ident["steps"] and math.isfinite(rows[-1][column]):
            out[json.dumps(ident, sort_keys=True)] = float(rows[-1][column])
    return out


def shipped_wall(results: Path) -> dict[str, float]:
    """``{run_key: wall seconds}`` of the shipped runs (``progress.csv``'s last ``wall_time``)."""
    return _shipped_last(results, "wall_time")


def shipped_cpu(results: Path) -> dict[str, float]:
    """``{run_key: CPU seconds}`` of the shipped runs that log ``cpu_time`` (those begun since it was
    logged): what the cost model predicts, measured."""
    return _shipped_last(results, "cpu_time")


def cpu_check(pairs: dict[str, tuple[float, float]]) -> str:
    """The model against the CPU seconds that shipped runs logged (``pairs``: run key to (logged, model))."""
    if not pairs:
        return ("No shipped run logs its CPU time yet (`progress.csv`'s `cpu_time`, logged by runs begun since "
                "it was added), so the model is not yet checked against measured CPU time.")
    r = np.array([a / b for a, b in pairs.values()])
    return (f"The model against measured CPU time: {len(r)} shipped runs log their CPU seconds (`cpu_time`); "
            f"theirs over the model's is {np.sum([a for a, _ in pairs.values()]) / np.sum([b for _, b in pairs.values()]):.2f} "
            f"in total, median {np.median(r):.2f}, from {r.min():.2f} to {r.max():.2f} per run.")


def load_specs(folder: Path | None = None):
    """Every spec of ``folder`` (default :func:`default_specs`) by path, each one's run keys
    (:func:`run_key`) in its order, and their sets."""
    from ppocma.sweep.spec import load_spec

    folder = default_specs() if folder is None else Path(folder)
    specs = {path: load_spec(path) for path in sorted(folder.glob("*.toml"))}
    run_keys = {path: [run_key(r) for r in spec.runs()] for path, spec in specs.items()}
    return specs, run_keys, {path: set(k) for path, k in run_keys.items()}


def main(argv=None) -> int:
    """Print ESTIMATE.md: the core-hours of every spec of ``--specs`` (default :func:`default_specs`)."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m ppocma.sweep.estimate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--wall-rates", action="store_true",
                    help="each run at the mean wall seconds per step of the shipped runs, not the cost model")
    ap.add_argument("--specs", type=Path, default=None, help="the folder of the specs and costs.json "
                    "(default: book/results/specs); the shipped runs are those under its parent")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    folder = default_specs() if args.specs is None else args.specs
    costs = None if args.wall_rates else load_costs(folder / "costs.json")
    if costs is None:
        return main_wall_rates(folder)
    rate = {**LEGACY_RATES, **measured(folder.parent)}
    shipped = shipped_wall(folder.parent)
    cpu = shipped_cpu(folder.parent)
    specs, run_keys, keys = load_specs(folder)
    m = costs["machine"]
    lines = ["## Core-hours of the sweep specs", "",
             "Estimated by `book/results/specs/estimate.py` from a cost model measured on one machine",
             f"(`costs.json`: `{costs['command']}`, commit {costs['commit']}, {costs['date']}, {m.get('cpu', '?')}, "
             f"{m.get('cores', '?')} cores). A run costs",
             "its steps times a task's and family's CPU seconds per simulator step, plus its iterations (steps / N)",
             "times the seconds per iteration of K minibatch steps of every network at its minibatch size: at a",
             "small N the updates are most of a run. Both parts were measured with young policies, whose short",
             "episodes make resets weigh more than late in a run. `sb3-ppo` is not modelled: its runs cost the",
             "mean wall seconds per step of its shipped runs. These are CPU hours on a free core; a shared one",
             "takes longer, as the last columns show for the runs already shipped (trained two at a time, mostly",
             "beside other work at nice 19): their wall time over the model's CPU time for the same runs.",
             "A run with every setting equal to another spec's (column \"shared\"; the book's specs and the",
             "paper-full ones are counted apart) is trained once when both specs sweep into one DIR, as",
             "`reproduce.sh` does (`ppocma.sweep.same_runs`); the core-hours count every run.", "",
             "| spec | runs | shared | core-hours | days on 2 cores | shipped runs | their wall / model |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    total_full, book_once, measured_cpu = 0.0, {}, {}
    for path, spec in specs.items():
        runs = spec.runs()
        others = set().union(*(k for p, k in keys.items() if p != path and full(p) == full(path)))
        shared = sum(k in others for k in run_keys[path])
        seconds, missing, wall, model_of_shipped, n_shipped = 0.0, set(), 0.0, 0.0, 0
        cost_of = {}
        for run, key in zip(runs, run_keys[path]):
            s = model_seconds(run, costs)
            if s is None and run.method == "sb3-ppo" and (run.env, "sb3-ppo") in rate:
                s = rate[(run.env, "sb3-ppo")] * run.steps
            elif s is not None and key in shipped:
                wall, model_of_shipped, n_shipped = wall + shipped[key], model_of_shipped + s, n_shipped + 1
            if s is None:
                missing.add(f"{run.env} {run.method}")
            else:
                seconds += s
                cost_of[key] = s
        if not full(path):
            book_once.update(cost_of)
            measured_cpu.update({k: (cpu[k], cost_of[k]) for k in cost_of if k in cpu})
        if missing:
            lines.append(f"| `{path.name}` | {len(runs)} | {shared} | not measured: {', '.join(sorted(missing))} "
                         "| | | |")
            continue
        if full(path):
            total_full += seconds
        ratio = f"{wall / model_of_shipped:.1f}" if n_shipped else ""
        lines.append(f"| `{path.name}` | {len(runs)} | {shared} | {seconds / 3600:.1f} | "
                     f"{seconds / 3600 / 2 / 24:.1f} | {n_shipped or ''} | {ratio} |")
    lines += ["", f"The paper's full scale (the three `paper-full-*` specs, 24,500 runs): about {total_full / 3600:.0f} "
              f"core-hours, {total_full / 3600 / 24 / 365:.2f} core-years (the paper: 31,500 runs, \"roughly two CPU "
              f"years\"). The book's own specs (all the others), each run counted once: about "
              f"{sum(book_once.values()) / 3600:.0f} core-hours on a free core.", "", cpu_check(measured_cpu), "",
              "The model's figures, CPU seconds (columns: PPO, PPO-CMA):", "",
              "| task | per step (us) | per iteration at the paper's minibatch (s) |", "| --- | ---: | ---: |"]
    for env in costs["per_step"]:
        ps, pi = costs["per_step"][env], costs["per_iteration"][env]
        lines.append(f"| {env} | {ps.get('ppo', float('nan')) * 1e6:.0f}, {ps.get('ppo-cma', float('nan')) * 1e6:.0f} "
                     f"| {pi.get('ppo', float('nan')):.2f}, {pi.get('ppo-cma', float('nan')):.2f} |")
    lines += ["", f"Per-iteration cost by minibatch size on {costs['minibatch_env']}, as a ratio to the paper's "
              "minibatch of the family: " + "; ".join(
                  f"{fam} ({costs['paper_minibatch'][fam]}): " + ", ".join(
                      f"{mb} {r:.2f}" for mb, r in sorted(ratios.items(), key=lambda kv: int(kv[0])))
                  for fam, ratios in costs["minibatch_ratio"].items()) + ".", ""]
    print("\n".join(lines))
    return 0


def main_wall_rates(folder: Path | None = None) -> int:
    """The estimate without the cost model: each run at its task's and family's mean wall seconds per step."""
    folder = default_specs() if folder is None else Path(folder)
    rate = {**LEGACY_RATES, **measured(folder.parent)}
    specs, run_keys, keys = load_specs(folder)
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
