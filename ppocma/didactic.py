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
"""Settings of the authors' didactic example (``DidacticExample.py`` in their ``ppocma/ppocma`` repository)."""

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


def minibatch_diagnostics(method: str = "ppo", seed: int = 0, iteration: int = 1, **overrides: Any) -> dict[str, np.ndarray]:
    """Per policy minibatch step of iteration ``iteration``: what the gradient and Adam did.

    Runs ``method`` to the start of that iteration, then records for each of its K policy steps
    the norm of the minibatch gradient, the norm of the parameter change Adam made, and how far
    the mean moved.  For PPO it also gives ``active``, the fraction of the N samples whose clipped
    surrogate still has a gradient (A > 0 and r < 1 + epsilon, or A < 0 and r > 1 - epsilon),
    from the recorded policy before each step.  This is what tells whether Adam keeps taking
    full-size steps after the ratios clip and the gradient vanishes.  See
    :func:`iteration_diagnostics` for every iteration of a run at once.
    """
    if int(iteration) != iteration or iteration < 1:
        raise ValueError(f"iteration must be a positive integer, got {iteration!r}")
    return iteration_diagnostics(method, seed, int(iteration), first=int(iteration), **overrides)[-1]


def iteration_diagnostics(method: str = "ppo", seed: int = 0, iterations: int = 20, first: int = 1,
                          **overrides: Any) -> list[dict[str, np.ndarray]]:
    """:func:`minibatch_diagnostics` of iterations ``first``..``iterations`` of one run, in order,
    each with ``start_mean`` and ``end_mean`` (the policy's mean before and after the iteration).

    The run is the one :func:`didactic_agent` makes for ``seed``, so on a machine with the
    floating-point kernels that wrote a shipped study (:mod:`ppocma.utils.numerics`) it is that study's
    run bit for bit; on another CPU its path parts from the shipped one within a few iterations.
    """
    import torch

    for name, v in (("iterations", iterations), ("first", first)):
        if int(v) != v or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    if first > iterations:
        raise ValueError(f"first ({first}) must be at most iterations ({iterations})")
    agent = didactic_agent(method, seed=seed, record=True, **overrides)
    for _ in range(int(first) - 1):
        agent.iterate()
    grad: list[float] = []
    update: list[float] = []

    def step(opt: torch.optim.Optimizer, loss: torch.Tensor) -> float:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        params = [p for g in opt.param_groups for p in g["params"]]
        before = [p.detach().clone() for p in params]
        opt.step()
        if opt is not agent.opt_critic:
            grad.append(float(torch.sqrt(sum(torch.sum(p.grad ** 2) for p in params if p.grad is not None))))
            update.append(float(torch.sqrt(sum(torch.sum((p.detach() - b) ** 2) for p, b in zip(params, before)))))
        return loss.detach().item()

    agent._step = step  # an instance attribute shadows the static method for this agent only
    cfg = agent.config
    results = []
    for _ in range(int(first), int(iterations) + 1):
        grad.clear()
        update.clear()
        agent.iterate()
        e = agent.trace[-1]
        mean, cov = e["step_mean"][:, 0], e["step_cov"][:, 0]
        var = np.diagonal(cov, axis1=1, axis2=2)
        out = {"grad_norm": np.array(grad), "update_norm": np.array(update),
               "mean_step": np.linalg.norm(np.diff(mean, axis=0), axis=1),
               "std": np.sqrt(var[:-1]).mean(axis=1), "phase": e["step_phase"]}
        if cfg.ppo_clip:
            a, adv = e["actions"], e["advantages"]
            logp = [-0.5 * np.sum((a - mean[k]) ** 2 / var[k] + np.log(var[k]), axis=1) for k in range(len(grad))]
            r = np.exp(np.array([lp - logp[0] for lp in logp]))
            eps = cfg.clip_eps
            active = ((adv > 0) & (r < 1 + eps)) | ((adv < 0) & (r > 1 - eps))
            out["active"] = active.mean(axis=1)
        out["start_std"] = np.array(float(np.sqrt(var[0]).mean()))
        out["move"] = np.array(float(np.linalg.norm(mean[-1] - mean[0])))
        out["start_mean"], out["end_mean"] = mean[0].copy(), mean[-1].copy()
        results.append(out)
        agent.trace.entries[-1] = {}  # keep memory flat: the numbers above are all that is kept
    return results
