"""The paper's didactic runs (Sec. 4, Fig. 1 and 2) on the stateless quadratic, in one call.

The authors' demo: D = 2, action limits [-2, 2], start mean (-1, -1) with std 0.25, N = 64
actions per iteration, K = 100 minibatch steps of 64 samples, Adam lr 5e-4, epsilon = 0.2, H = 5,
20 iterations, and the same seed for every method (so iteration 1's samples are identical).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .agent import Agent
from .config import Config, preset
from .problems import QuadraticEnv
from .records import Trace

DIDACTIC: dict[str, Any] = dict(
    iteration_budget=64, minibatch_steps=100, minibatch_size=64, learning_rate=5e-4, clip_eps=0.2,
)
"""Settings of the authors' didactic example (``../shared/reference/facts.md``)."""

DIDACTIC_START_MEAN = -1.0
DIDACTIC_START_STD = 0.25


def didactic_config(method: str = "ppo-cma-m", dim: int = 2, **overrides: Any) -> Config:
    """The preset ``method`` with the didactic settings; keyword arguments override fields."""
    fields = dict(DIDACTIC, initial_mean=(DIDACTIC_START_MEAN,) * dim, initial_std=DIDACTIC_START_STD)
    fields.update(overrides)
    return preset(method, **fields)


def didactic_agent(method: str = "ppo-cma-m", seed: int = 0, dim: int = 2,
                   optimum: Sequence[float] | None = None, record: bool = True, condition: float = 1.0,
                   rotation: float = 0.0, **overrides: Any) -> Agent:
    """An :class:`~ppocma.agent.Agent` on the quadratic with the didactic settings (``condition``
    and ``rotation`` shape the quadratic, see :class:`~ppocma.problems.QuadraticEnv`)."""
    env = QuadraticEnv(dim=dim, optimum=optimum, condition=condition, rotation=rotation)
    return Agent(env, didactic_config(method, dim=dim, **overrides), seed=seed, record=record)


def run_didactic(method: str = "ppo-cma-m", seed: int = 0, iterations: int = 20, dim: int = 2,
                 optimum: Sequence[float] | None = None, condition: float = 1.0, rotation: float = 0.0,
                 **overrides: Any) -> Trace:
    """Run ``iterations`` iterations of ``method`` on the quadratic and return the recorded trace.

    >>> trace = run_didactic("ppo", seed=0, iterations=2)
    >>> trace[0]["step_mean"].shape   # K + 1 probes of one state in 2-D
    (101, 1, 2)
    """
    if int(iterations) != iterations or iterations < 1:
        raise ValueError(f"iterations must be a positive integer, got {iterations!r}")
    agent = didactic_agent(method, seed=seed, dim=dim, optimum=optimum, record=True, condition=condition,
                           rotation=rotation, **overrides)
    for _ in range(int(iterations)):
        agent.iterate()
    return agent.trace


def summary(trace: Trace) -> list[dict[str, Any]]:
    """Per iteration: the policy mean and std after the update, and the mean reward of its samples."""
    out = []
    for e in trace:
        mean = e["step_mean"][-1, 0]
        std = np.sqrt(np.diag(e["step_cov"][-1, 0]))
        out.append({"iteration": int(e["iteration"]), "mean": mean.tolist(), "std": std.tolist(),
                    "objective": float(np.mean(e["rewards"]))})
    return out


def seed_study(methods, seeds, iterations: int = 20, **overrides: Any):
    """The didactic runs over many seeds: see :func:`ppocma.study.seed_study`."""
    from .study import seed_study as _seed_study

    return _seed_study(methods, seeds, iterations=iterations, **overrides)
