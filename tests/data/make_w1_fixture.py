"""Write ``w1_fixture.npz``: records and logs of the code at commit 1985b37 (before ``--workers``
and the lean history), which ``tests/test_workers.py`` requires the W = 1 agent to reproduce bit
for bit.  Run it with PYTHONPATH pointing at a checkout of that commit:

    git worktree add /tmp/old1985 1985b37
    PYTHONPATH=/tmp/old1985 OMP_NUM_THREADS=1 python tests/data/make_w1_fixture.py tests/data/w1_fixture.npz

It holds, per run, every array of every recorded iteration (``Agent(record=True)``) and the
progress log of a ``ppocma train`` run without its wall-time column, and a SHA-256 of its final
policy weights.
"""

from __future__ import annotations

import hashlib
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from ppocma import Agent, run_didactic
from ppocma.cli import main
try:  # the layout of 1985b37, which this generator is run with (see above)
    from ppocma.train import read_progress, training_config
except ImportError:  # today's layout (ppocma.runs), to run it against today's code
    from ppocma.runs import read_progress, training_config

QUADRATIC = ("pg", "pg-pos", "ppo", "ppo-cma", "ppo-cma-m")
QUADRATIC_ITERATIONS = 7  # H = 5: the history wraps
PENDULUM = dict(iteration_budget=500, minibatch_size=128, minibatch_steps=20)
PENDULUM_RUNS = {"ppo-cma-m": dict(history_len=3), "ppo": {}}  # name -> overrides of the paper's settings
PENDULUM_ITERATIONS = 5
TRAIN_ARGS = ["--env", "InvertedPendulum-v5", "--N", "500", "--minibatch", "128", "--K", "20", "--H", "3",
              "--steps", "3000", "--seed", "3", "--quiet"]
LOG_COLUMNS = ("iteration", "total_steps", "mean_return", "median_return", "policy_std", "critic_loss")


def entries(trace) -> dict[str, np.ndarray]:
    out = {}
    for k, e in enumerate(trace):
        for name, value in e.items():
            if name == "step_cov":  # diagonal by construction: keep the diagonal only
                name, value = "step_cov_diag", np.diagonal(value, axis1=-2, axis2=-1)
            out[f"{k}/{name}"] = np.asarray(value)
    return out


def policy_digest(state: dict) -> bytes:
    """SHA-256 over the policy's tensors in key order (the final weights of the train run)."""
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(state[k].numpy().tobytes())
    return h.digest()


def build() -> dict[str, np.ndarray]:
    torch.set_num_threads(1)
    arrays: dict[str, np.ndarray] = {}
    for method in QUADRATIC:
        for key, value in entries(run_didactic(method, seed=0, iterations=QUADRATIC_ITERATIONS)).items():
            arrays[f"quadratic/{method}/{key}"] = value
    for method, extra in PENDULUM_RUNS.items():
        agent = Agent("InvertedPendulum-v5", training_config(method, **PENDULUM, **extra), seed=3, record=True)
        for _ in range(PENDULUM_ITERATIONS):
            agent.iterate()
        for key, value in entries(agent.trace).items():
            arrays[f"pendulum/{method}/{key}"] = value
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        assert main(["train", *TRAIN_ARGS, "--out", str(out)]) == 0
        rows = read_progress(out / "progress.csv", strict=True)
        arrays["train/log"] = np.array([[r[c] for c in LOG_COLUMNS] for r in rows], dtype=np.float64)
        ck = torch.load(out / "checkpoint.pt", weights_only=True)
        arrays["train/policy_sha256"] = np.frombuffer(policy_digest(ck["agent"]["policy"]), dtype=np.uint8)
    return arrays


if __name__ == "__main__":
    np.savez_compressed(sys.argv[1], **build())
