"""Write ``format1_agent.pt``: an agent checkpoint of format 1 (commit 1985b37, every history row),
with what that code did next, for ``tests/test_workers.py`` to check that the lean history
converts it exactly.  Run it with PYTHONPATH pointing at a checkout of that commit:

    PYTHONPATH=/tmp/old1985 OMP_NUM_THREADS=1 python tests/data/make_format1_checkpoint.py tests/data/format1_agent.pt

A small network (width 16) on InvertedPendulum-v5, H = 3: ``state`` is ``Agent.state_dict()`` after
3 iterations (the history holds all three), ``env_rng`` the env's RNG state then, and ``next`` the statistics of iteration 4 and the
policy's weights after it, as that code computed them after loading the checkpoint into a new agent.
"""

from __future__ import annotations

import copy
import sys

import torch

from ppocma import Agent
try:  # the layout of 1985b37, which this generator is run with
    from ppocma.train import env_rng_state, set_env_rng_state, training_config
except ImportError:  # today's layout
    from ppocma.runs import training_config
    from ppocma.runs.checkpoint import env_rng_state, set_env_rng_state

CONFIG = dict(iteration_budget=300, minibatch_size=64, minibatch_steps=10, history_len=3, hidden_width=16,
              pretrain_steps=200)


def build() -> dict:
    torch.set_num_threads(1)
    config = training_config("ppo-cma-m", **CONFIG)
    agent = Agent("InvertedPendulum-v5", config, seed=5)
    for _ in range(3):
        agent.iterate()
    # a deep copy: state_dict() shares the optimisers' live tensors, which the next step changes in place
    state, env_rng = copy.deepcopy(agent.state_dict()), env_rng_state(agent.env)
    resumed = Agent("InvertedPendulum-v5", config, seed=5)  # what that code's load_agent did with it
    resumed.load_state_dict(copy.deepcopy(state))
    set_env_rng_state(resumed.env, env_rng)
    stats = resumed.iterate()
    nxt = {k: float(stats[k]) for k in ("mean_return", "policy_std", "critic_loss")}
    return {"state": state, "env_rng": env_rng, "next": nxt, "next_policy": resumed.policy.state_dict()}


if __name__ == "__main__":
    torch.save(build(), sys.argv[1])
