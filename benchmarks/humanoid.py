"""Benchmark: PPO-CMA-m against PPO on Humanoid-v5, from the same code, at the paper's Humanoid settings.

Goals (issue 6):

* PPO-CMA-m ahead of CleanRL's published 716 at 1M steps (CleanRL PPO, Humanoid-v4);
* PPO-CMA-m at least 4000 at 5M steps (the paper's PPO-CMA reached about 4000 by 4M steps on
  Humanoid-v2, Fig. 5);
* PPO-CMA-m clearly ahead of PPO.

Settings (paper Sec. 6.2): PPO-CMA with mirroring, N = 32000, minibatch 512, H = 9; PPO N = 32000,
minibatch 128, epsilon = 0.0025, advantages mean-centred (``Config.center_advantages``); both
K = 100, action repeat 2, Adam lr 3e-4, the paper's observation scaler and L1 critic with episode
time as an extra input.  Each run is a ``ppocma
train`` run directory under ``--out`` (so a killed benchmark resumes where it stopped: run it
again with the same arguments) and is plotted with ``ppocma-viz plot OUT/*``.

The "mean return at 1M" is the mean undiscounted return of the episodes of the iteration in
which the run reached 1M simulator steps (its step count is printed beside it), averaged over
seeds.  ``--methods ppo-cma-m-8k`` adds PPO-CMA-m at N = 8000, the paper's setting for the 1M-step
suite: four times as many iterations by 1M steps, so it is ahead early and behind late (the paper,
Sec. 6.1: "a large N means less iterations and possibly less progress within some total simulation
budget"; its Fig. 5 has N = 8000 at 2000-2500 where N = 32000 passes 4000).  On this 2-core machine a 5M-step run takes hours (CleanRL's PPO: about 600 steps/s here);
run it in the background:

    python benchmarks/humanoid.py --steps 5e6 --seeds 1 --out runs/humanoid-bench
    python benchmarks/humanoid.py --steps 1e6 --methods ppo-cma-m-8k --out runs/humanoid-bench
    python benchmarks/humanoid.py --steps 64000 --out /tmp/hb     # two iterations each: a smoke test
    python benchmarks/humanoid.py --steps 600 --N 300 --pretrain-steps 50 --out /tmp/hb   # seconds: the test's
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout, uninstalled
from ppocma.runs import CHECKPOINT, read_progress, row_at, train_run, training_config  # noqa: E402

ENV = "Humanoid-v5"
SETTINGS = {  # run label -> (preset, settings over the paper's)
    "ppo-cma-m": ("ppo-cma-m", dict(iteration_budget=32000, minibatch_size=512, history_len=9)),
    "ppo": ("ppo", dict(iteration_budget=32000, minibatch_size=128, clip_eps=0.0025)),
    # not run by default: the paper's suite setting, N = 8000, for the early-versus-late trade-off in N
    "ppo-cma-m-8k": ("ppo-cma-m", dict(iteration_budget=8000, minibatch_size=512, history_len=9)),
}
CLEANRL_1M = 716.0
PAPER_5M = 4000.0


def at(rows: list[dict], milestone: float) -> tuple[float, int] | None:
    """(mean return, total steps) of the iteration in which the run reached ``milestone`` steps
    (:func:`ppocma.runs.row_at`); None if the run has not reached it."""
    row = row_at(rows, milestone)
    return (row["mean_return"], row["total_steps"]) if row else None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=float, default=5e6, help="simulator steps per run (default 5e6)")
    parser.add_argument("--seeds", type=int, default=1, help="seeds 0..S-1 per method (default 1)")
    parser.add_argument("--methods", default="ppo-cma-m,ppo",
                        help=f"comma-separated, of {', '.join(SETTINGS)} (default ppo-cma-m,ppo)")
    parser.add_argument("--N", type=int, default=None, help="override N for both methods (smoke tests)")
    parser.add_argument("--pretrain-steps", type=int, default=None,
                        help="override the pretraining steps of the initial networks (smoke tests; default the "
                             "authors' 2000, 13 CPU s per Humanoid network)")
    parser.add_argument("--milestones", default="1e6,5e6")
    parser.add_argument("--out", default="runs/humanoid-bench", help="directory of the run directories")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for m in methods:
        if m not in SETTINGS:
            parser.error(f"unknown method {m!r}; allowed: {', '.join(SETTINGS)}")
    milestones = [float(x) for x in args.milestones.split(",")]
    out = Path(args.out)

    results: dict[str, list] = {m: [] for m in methods}
    for seed in range(args.seeds):
        for method in methods:
            preset_name, settings = SETTINGS[method][0], dict(SETTINGS[method][1])
            if args.N is not None:
                settings["iteration_budget"] = args.N
            if args.pretrain_steps is not None:
                settings["pretrain_steps"] = args.pretrain_steps
            run_dir = out / f"{ENV}-{method}-{seed}"
            resume = (run_dir / CHECKPOINT).exists()
            start = time.perf_counter()
            train_run(run_dir, env_id=None if resume else ENV,
                      config=None if resume else training_config(preset_name, **settings), seed=seed,
                      steps=int(args.steps), resume=resume, progress=not args.quiet,
                      command=["python", "benchmarks/humanoid.py", *(argv if argv is not None else sys.argv[1:])])
            rows = read_progress(run_dir / "progress.csv")
            print(f"{method} seed {seed}: {rows[-1]['total_steps']} steps, last mean return "
                  f"{rows[-1]['mean_return']:.1f}, wall time {rows[-1]['wall_time'] / 3600:.2f} h "
                  f"({rows[-1]['total_steps'] / rows[-1]['wall_time']:.0f} steps/s; this call "
                  f"{time.perf_counter() - start:.0f} s)", flush=True)
            results[method].append(rows)

    print()
    print(f"{'method':>12} " + " ".join(f"{'at ' + f'{m:.3g}':>28}" for m in milestones) + f" {'wall time':>10}")
    means: dict[str, dict[float, float]] = {}
    for method, runs in results.items():
        cells = []
        means[method] = {}
        for m in milestones:
            vals = [at(rows, m) for rows in runs]
            if any(v is None for v in vals):
                cells.append(f"{'not reached':>28}")
                continue
            r = np.array([v[0] for v in vals])
            means[method][m] = float(r.mean())
            cells.append(f"{r.mean():9.1f} +- {r.std():6.1f} ({int(np.mean([v[1] for v in vals])):>8})")
        wall = np.mean([rows[-1]["wall_time"] for rows in runs]) / 3600
        print(f"{method:>12} " + " ".join(cells) + f" {wall:9.2f}h")

    cma = means.get("ppo-cma-m", {})
    ppo = means.get("ppo", {})
    print()
    if 1e6 in cma:
        print(f"goal: PPO-CMA-m at 1M > CleanRL's {CLEANRL_1M:.0f}: {cma[1e6]:.1f} -> "
              f"{'met' if cma[1e6] > CLEANRL_1M else 'NOT met'}")
    if 5e6 in cma:
        print(f"goal: PPO-CMA-m at 5M >= {PAPER_5M:.0f}: {cma[5e6]:.1f} -> {'met' if cma[5e6] >= PAPER_5M else 'NOT met'}")
    if 1e6 in means.get("ppo-cma-m-8k", {}):
        v = means["ppo-cma-m-8k"][1e6]
        print(f"      PPO-CMA-m at N = 8000, at 1M > CleanRL's {CLEANRL_1M:.0f}: {v:.1f} -> "
              f"{'met' if v > CLEANRL_1M else 'NOT met'}")
    shared = sorted(set(cma) & set(ppo))
    for m in shared:
        print(f"goal: PPO-CMA-m ahead of PPO at {m:.3g}: {cma[m]:.1f} vs {ppo[m]:.1f} -> "
              f"{'met' if cma[m] > ppo[m] else 'NOT met'}")
    if not any(means.values()):
        print("no milestone reached: run with a larger --steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
