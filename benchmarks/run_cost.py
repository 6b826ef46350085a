"""Benchmark: the CPU cost of a training run, split into a part per simulator step and a part per iteration.

``ppocma.sweep.estimate`` turns a spec into core-hours.  A run's cost is not proportional to
its steps alone: every iteration does K = 100 minibatch steps of each network (and ``ppocma train``
writes a checkpoint), whatever N is, so a run at N = 500 does 16 times the updates of one at N = 8000
for the same 1M steps.  This measures both parts for each task and method family (PPO; PPO-CMA, which
the ablations share), as CPU seconds of this process (one torch thread), so that load from other
processes on a shared machine does not enter the figures:

* an agent at the paper's settings (``ppocma.runs.training_config``) iterates once (the first
  iteration samples the initial Gaussian, not the policy), then ``--reps`` iterations plus a
  checkpoint each are timed at N = ``--n-small`` and at N = ``--n-large``; a straight line through
  the two gives **seconds per step** (collection, the observation scaler, GAE and the whole-batch
  forward passes) and **seconds per iteration** (the K minibatch steps of every network, and the
  checkpoint);
* on one task (``--minibatch-env``), the per-iteration part at each minibatch size of the paper's
  grids, as a ratio to the paper's minibatch of that family.

The per-step part is measured with young policies (their second and third iterations): their episodes
are shorter than a trained policy's, so resets weigh more here than late in a run.

    python benchmarks/run_cost.py                                       # about 6 minutes
    python benchmarks/run_cost.py --json book/results/specs/costs.json  # what ppocma.sweep.estimate reads
    python benchmarks/run_cost.py --envs Hopper-v5 --minibatches 512    # a quick look
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("OMP_NUM_THREADS", "1")

SUITE = ["InvertedPendulum-v5", "InvertedDoublePendulum-v5", "Reacher-v5", "Hopper-v5", "Walker2d-v5",
         "HalfCheetah-v5", "Ant-v5", "Humanoid-v5"]
FAMILIES = {"ppo": "ppo", "ppo-cma": "ppo-cma-m"}  # family -> the preset that stands for it
MINIBATCHES = [128, 256, 512, 1024, 2048]        # the paper's minibatch grid


def iteration_cpu(env: str, method: str, n: int, reps: int, seed: int = 0, **overrides) -> float:
    """CPU seconds of one iteration (``Agent.iterate`` and ``save_checkpoint``) at N = ``n``, the mean
    of ``reps`` after one untimed iteration."""
    from ppocma import Agent
    from ppocma.runs import save_checkpoint, training_config

    agent = Agent(env, training_config(method, iteration_budget=n, **overrides), seed=seed)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            agent.iterate()
            start = time.process_time()
            for _ in range(reps):
                agent.iterate()
                save_checkpoint(agent, tmp, {"run_id": "benchmark"})
            return (time.process_time() - start) / reps
    finally:
        agent.close()


def split(t_small: float, t_large: float, n_small: int, n_large: int) -> tuple[float, float]:
    """(seconds per step, seconds per iteration) of the line through (n_small, t_small), (n_large, t_large)."""
    per_step = (t_large - t_small) / (n_large - n_small)
    return per_step, t_small - per_step * n_small


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", nargs="+", default=SUITE)
    p.add_argument("--families", nargs="+", default=list(FAMILIES), choices=list(FAMILIES))
    p.add_argument("--n-small", type=int, default=2000, help="the smaller N of the two-point line")
    p.add_argument("--n-large", type=int, default=16000, help="the larger N of the two-point line")
    p.add_argument("--reps", type=int, default=2, help="timed iterations at each N")
    p.add_argument("--minibatch-env", default="InvertedDoublePendulum-v5")
    p.add_argument("--minibatches", type=int, nargs="+", default=MINIBATCHES)
    p.add_argument("--json", type=Path, help="also write the figures to this JSON file (ppocma.sweep.estimate reads it)")
    args = p.parse_args(argv)
    if args.n_large <= args.n_small:
        p.error(f"--n-large ({args.n_large}) must be above --n-small ({args.n_small})")

    import torch

    from ppocma.runs import commit, machine, paper_settings

    torch.set_num_threads(1)
    made_by = commit()  # before the long measurement, so that edits meanwhile do not mark it dirty
    t0 = time.perf_counter()
    load = os.getloadavg()
    print(f"load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} ({os.cpu_count()} cores); CPU seconds "
          f"of this process, one torch thread; N {args.n_small} and {args.n_large}, {args.reps} timed iterations each")
    per_step: dict[str, dict[str, float]] = {}
    per_iteration: dict[str, dict[str, float]] = {}
    print(f"{'task':28s} {'family':8s} {'us per step':>12s} {'s per iteration':>16s}")
    for env in args.envs:
        for fam in args.families:
            method = FAMILIES[fam]
            small = iteration_cpu(env, method, args.n_small, args.reps)
            large = iteration_cpu(env, method, args.n_large, args.reps)
            s, u = split(small, large, args.n_small, args.n_large)
            per_step.setdefault(env, {})[fam] = s
            per_iteration.setdefault(env, {})[fam] = u
            print(f"{env:28s} {fam:8s} {s * 1e6:12.1f} {u:16.3f}")
    ratios: dict[str, dict[str, float]] = {}
    print(f"per-iteration cost by minibatch size on {args.minibatch_env}, N {args.n_small} and {args.n_large}, "
          "as a ratio to the family's paper minibatch:")
    for fam in args.families:
        method = FAMILIES[fam]
        base_mb = paper_settings(method)["minibatch_size"]
        u_of = {}
        for mb in sorted(set(args.minibatches) | {base_mb}):
            small = iteration_cpu(args.minibatch_env, method, args.n_small, args.reps, minibatch_size=mb)
            large = iteration_cpu(args.minibatch_env, method, args.n_large, args.reps, minibatch_size=mb)
            u_of[mb] = split(small, large, args.n_small, args.n_large)[1]
        ratios[fam] = {str(mb): u / u_of[base_mb] for mb, u in u_of.items()}
        print(f"  {fam:8s} (paper minibatch {base_mb}): "
              + ", ".join(f"{mb}: {u_of[mb]:.3f} s ({ratios[fam][str(mb)]:.2f})" for mb in sorted(u_of)))
    load = os.getloadavg()
    elapsed = time.perf_counter() - t0
    print(f"load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; {elapsed:.0f} s in all")
    if args.json:
        out = {"what": "CPU seconds of ppocma training on one torch thread: per simulator step and per iteration "
                       "(benchmarks/run_cost.py)",
               "command": "python benchmarks/run_cost.py " + " ".join(argv if argv is not None else sys.argv[1:]),
               "commit": made_by, "date": time.strftime("%Y-%m-%d", time.gmtime()), "machine": machine(),
               "n": [args.n_small, args.n_large], "reps": args.reps,
               "per_step": per_step, "per_iteration": per_iteration,
               "minibatch_env": args.minibatch_env, "minibatch_ratio": ratios,
               "paper_minibatch": {fam: paper_settings(FAMILIES[fam])["minibatch_size"] for fam in args.families}}
        args.json.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
