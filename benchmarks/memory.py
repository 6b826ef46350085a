"""Benchmark: peak RSS and checkpoint size of a Humanoid-v5 PPO-CMA-m run at N = 32000, H = 9.

Goals (issue 14): a peak of at most 1.1 GiB (1.73 before the lean history) and a checkpoint of at
most 120 MB (218 before), once the history is full, i.e. after H + 1 iterations.  It runs
``ppocma train`` under ``/usr/bin/time -v`` (the kernel's peak RSS of the training process, its
largest child if ``--workers`` > 1 counts separately) and prints both figures.  ``--pythonpath``
points it at another checkout, e.g. the code before the change (a worktree of commit 1985b37).
Measured on 2 cores at a load average of 9-17: 1.58 GiB at commit 5b8259c (the lean history,
the mean evaluated over the whole history at once), 0.75 GiB at 32175d8 (the history read in
place, the forwards 4096 rows at a time); 119 MB checkpoints for both.

    nice -n 10 python benchmarks/memory.py                          # about 10-15 minutes
    nice -n 10 python benchmarks/memory.py --pythonpath /tmp/old1985  # the old code, same settings
    python benchmarks/memory.py --N 4000 --iterations 3             # a quick look
    python benchmarks/memory.py --check   # the forwards in pieces give the whole batch's bits, in ~1 minute
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def check_pieces(rows: int = 9 * 32000, obs_dim: int = 348, act_dim: int = 17, seed: int = 0) -> bool:
    """Whether the update's forwards a piece at a time (``ppocma.policy.forward_in_chunks``) give
    the whole batch's bits at Humanoid-v5's shapes (the fixtures' batches fit in one piece): the
    mean over the history's rows (a dropped row is a zero state), the log-variance, and the critic
    (one output, the case whose kernels depend most on the row count) over one iteration's rows
    plus an odd remainder."""
    import numpy as np
    import torch

    from ppocma.policy import GaussianPolicy, forward_in_chunks, make_network

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    low, high = -0.4 * np.ones(act_dim), 0.4 * np.ones(act_dim)
    policy = GaussianPolicy(obs_dim, act_dim, low, high, separate=True)
    critic = make_network("authors", obs_dim + 1, 1, 128, 2, "lrelu")
    gen = torch.Generator().manual_seed(seed)
    ok = True
    for name, fn, n, d in (("mean over the history", policy.mean, rows, obs_dim),
                           ("log-variance, one iteration", policy.logvar, 32000 + 3, obs_dim),
                           ("critic, one iteration", critic, 32000 + 3, obs_dim + 1)):
        x = torch.randn(n, d, generator=gen) * 3
        x[::2] = 0  # dropped history rows
        with torch.no_grad():
            whole = fn(x)
        pieces = forward_in_chunks(fn, n, lambda a, b: x[a:b].clone())  # fresh tensors, as the agent builds
        same = torch.equal(whole, pieces)
        ok &= same
        print(f"{name}: {n} rows, whole batch vs pieces {'bit-identical' if same else 'DIFFER'}")
        del x, whole, pieces
    return ok


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="Humanoid-v5")
    parser.add_argument("--N", type=int, default=32000)
    parser.add_argument("--H", type=int, default=9)
    parser.add_argument("--iterations", type=int, default=None, help="default H + 1: the history is full")
    parser.add_argument("--workers", type=int, default=None, help="pass --workers W (new code only)")
    parser.add_argument("--pythonpath", default=str(ROOT), help="the checkout to measure (default this one)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--check", action="store_true",
                        help="only check that the update's forwards in pieces are bit-identical at these shapes")
    args = parser.parse_args(argv)
    if args.check:
        sys.path.insert(0, args.pythonpath)
        return 0 if check_pieces() else 1
    iterations = args.iterations or args.H + 1
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "ppocma", "train", "--env", args.env, "--method",
               "ppo-cma-m", "--N", str(args.N), "--minibatch", "512", "--H", str(args.H), "--steps",
               str(args.N * iterations - 1), "--seed", str(args.seed), "--quiet", "--out", str(out)]
        if args.workers is not None:
            cmd[cmd.index("--quiet"):cmd.index("--quiet")] = ["--workers", str(args.workers)]
        env = {**os.environ, "PYTHONPATH": args.pythonpath, "OMP_NUM_THREADS": "1"}
        print(f"# {args.env} ppo-cma-m N {args.N} H {args.H}, {iterations} iterations, code {args.pythonpath}"
              f"{'' if args.workers is None else f', workers {args.workers}'}; load average "
              f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
        start = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - start
        if proc.returncode != 0:
            print(proc.stderr[-3000:], file=sys.stderr)
            return proc.returncode
        rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr).group(1))
        ck_mb = (out / "checkpoint.pt").stat().st_size / 1e6
        iters = (out / "progress.csv").read_text().count("\n") - 1
    print(f"iterations {iters}, wall {wall:.0f} s, load average now {os.getloadavg()[0]:.1f}")
    print(f"PEAK RSS {rss_kb / 2**20:.2f} GiB  (goal <= 1.1)")
    print(f"CHECKPOINT {ck_mb:.0f} MB  (goal <= 120)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
