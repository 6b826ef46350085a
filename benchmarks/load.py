"""Benchmark: the CPU cost of loading a shipped policy in a fresh process, by its causes.

``ppocma evaluate``, the viewers' playback and ``--resume`` all start with
:func:`ppocma.runs.load_agent`.  Issue 29's goal: loading the shipped Humanoid checkpoint costs well
under a second of CPU beyond reading the file.  Each checkpoint is loaded in a fresh Python (one
torch thread), which prints the CPU seconds of

* ``import``: importing torch and ``ppocma.runs``;
* ``read``: :func:`ppocma.runs.read_checkpoint`, reading the file and verifying its checksum;
* ``load``: :func:`ppocma.runs.load_agent` itself, which reads the file again (``load - read`` is
  the rest: building the env and the networks, without pretraining, and loading their weights);
* ``act``: the first deterministic action of the loaded policy;
* ``optimisers``: building the Adam optimisers with the checkpoint's state, which only training needs
  (the first one imports ``torch._dynamo``), so loading leaves it for later.

    python benchmarks/load.py                 # the shipped Humanoid PPO-CMA-m policy
    python benchmarks/load.py RUN_DIR ...     # any run directories of ppocma's own methods
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNS = [ROOT / "book/results/humanoid/Humanoid-v5-ppo-cma-m-H=9-N=32000-minibatch=512-0"]

CHILD = r"""
import json, sys, time
cpu = time.process_time
t0 = cpu()
import torch
torch.set_num_threads(1)
import numpy as np
from ppocma.runs import load_agent, read_checkpoint
t1 = cpu()
read_checkpoint(sys.argv[1])
t2 = cpu()
agent = load_agent(sys.argv[1])
t3 = cpu()
obs = np.asarray(agent.env.reset(seed=0)[0], dtype=np.float64)
agent.act(obs[None], deterministic=True)
t4 = cpu()
agent.optimizers
t5 = cpu()
print(json.dumps({"import": t1 - t0, "read": t2 - t1, "load": t3 - t2, "act": t4 - t3, "optimisers": t5 - t4,
                  "size_mb": __import__("os").path.getsize(sys.argv[1] + "/checkpoint.pt") / 2**20}))
"""


def main(argv: list[str]) -> None:
    runs = [Path(a) for a in argv] or RUNS
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    print(f"{'run':62s} {'MB':>5s} {'import':>7s} {'read':>6s} {'load':>6s} {'beyond read':>11s} "
          f"{'act':>6s} {'optimisers':>10s}   (CPU s, fresh process, 1 thread)")
    for run in runs:
        out = subprocess.run([sys.executable, "-c", CHILD, str(run)], capture_output=True, text=True, env=env, cwd=ROOT)
        if out.returncode != 0:
            print(f"{run.name}: failed\n{out.stderr.strip()}")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{run.name:62s} {r['size_mb']:5.1f} {r['import']:7.2f} {r['read']:6.2f} {r['load']:6.2f} "
              f"{r['load'] - r['read']:11.2f} {r['act']:6.2f} {r['optimisers']:10.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
