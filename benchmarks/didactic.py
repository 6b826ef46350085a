"""Wall time of one 20-iteration didactic run per method, against a bare Adam loop.

For each method this times ``ppocma.run_didactic`` (recording on, as the figures use it) and a
bare loop that builds the same networks and does the same number of Adam steps -- pretraining,
critic, variance and mean phases -- on the same minibatch sizes with the same losses (L1 for the
critic, Eq. 3 for the policy) on fixed data, and no bookkeeping (no rollouts, advantages,
history, minibatch sampling, records).  The ratio is what the agent's
bookkeeping costs on top of the optimiser steps it cannot avoid.  Goals: ratio <= 1.3 and
under 1 s per method.

    python benchmarks/didactic.py [--repeats 3] [--iterations 20] [--clock cpu]

``--clock cpu`` times CPU seconds of this process (``time.process_time``) instead of wall time, which
a loaded shared machine distorts less.  Against an older commit, time it from a worktree of it:

    git worktree add /tmp/old1985 1985b37
    PYTHONPATH=/tmp/old1985 python benchmarks/didactic.py --clock cpu    # the old code
    PYTHONPATH=. python benchmarks/didactic.py --clock cpu               # this checkout
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from ppocma import METHODS, run_didactic
from ppocma.didactic import didactic_agent, didactic_config
from ppocma.losses import pg_loss
from ppocma.policy import GaussianPolicy, make_network


CLOCK = time.perf_counter


def bare_loop(method: str, iterations: int, pretrain_steps: int) -> float:
    """Same networks, same number and size of Adam steps, nothing else.  Returns seconds."""
    c = didactic_config(method)
    low, high = np.full(2, -2.0), np.full(2, 2.0)
    t0 = CLOCK()
    policy = GaussianPolicy(1, 2, low, high, c.separate_networks, c.hidden_width, c.hidden_layers, c.activation,
                            network=c.network)
    critic = make_network(c.network, 2, 1, c.hidden_width, c.hidden_layers, c.activation)
    pre = torch.optim.Adam(policy.parameters(), lr=c.learning_rate, fused=True)
    x = torch.zeros(c.pretrain_batch, 1)
    for _ in range(pretrain_steps):
        mu, logvar = policy(x)
        loss = mu.square().mean() + logvar.square().mean()
        pre.zero_grad(); loss.backward(); pre.step()
    opts = [torch.optim.Adam(critic.parameters(), lr=c.learning_rate, fused=True)]
    if c.separate_networks:
        opts += [torch.optim.Adam(policy.var_parameters(), lr=c.learning_rate, fused=True),
                 torch.optim.Adam(policy.mean_parameters(), lr=c.learning_rate, fused=True)]
    else:
        opts += [torch.optim.Adam(policy.parameters(), lr=c.learning_rate, fused=True)]
    xb = torch.zeros(c.minibatch_size, 1)
    xc = torch.zeros(c.minibatch_size, 2)
    actions = torch.randn(c.minibatch_size, 2)
    adv = torch.rand(c.minibatch_size)
    target = torch.randn(c.minibatch_size)
    for _ in range(iterations):
        for k, opt in enumerate(opts):
            for _ in range(c.minibatch_steps):
                if k == 0:
                    loss = (critic(xc)[:, 0] - target).abs().mean()  # the critic's L1 loss
                else:
                    mu, logvar = policy(xb)
                    loss = pg_loss(actions, mu, logvar, adv)  # the same Eq. 3 loss, fixed data
                opt.zero_grad(); loss.backward(); opt.step()
    return CLOCK() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="wall: time.perf_counter (default); cpu: time.process_time")
    args = parser.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    torch.set_num_threads(1)
    run_didactic("ppo", iterations=1)  # warm up imports and allocators

    print(f"{'method':>10} | {'agent s':>8} {'bare s':>8} {'ratio':>6} | pretrain steps | samples/iteration")
    for method in METHODS:
        pre_steps = didactic_agent(method, record=False).pretrain_steps_taken
        agent_t, bare_t = [], []
        for r in range(args.repeats):
            t0 = CLOCK()
            trace = run_didactic(method, seed=r, iterations=args.iterations)
            agent_t.append(CLOCK() - t0)
            bare_t.append(bare_loop(method, args.iterations, pre_steps))
        a, b = statistics.median(agent_t), statistics.median(bare_t)
        print(f"{method:>10} | {a:8.3f} {b:8.3f} {a / b:6.2f} | {pre_steps:14d} | {trace[0]['actions'].shape[0]}")
    print(f"(median of {args.repeats} runs of {args.iterations} iterations, torch threads 1, {args.clock} clock)")


if __name__ == "__main__":
    main()
