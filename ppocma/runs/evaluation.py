"""Deterministic evaluation of a policy: episodes with the mean action, their returns, lengths
and distances, as ``ppocma evaluate`` prints them.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np


def run_episodes(env_id: str, act: Callable[[np.ndarray], np.ndarray], episodes: int = 10, seed: int = 1000,
                 action_repeat: int = 1) -> dict[str, np.ndarray]:
    """``episodes`` episodes of ``act(obs) -> action`` in a fresh env of ``env_id``, per episode:
    ``{"returns": undiscounted return, "lengths": simulator steps, "distance": metres the body moved
    forward}``.

    ``distance`` is the env's ``info["x_position"]`` at the episode's end less at its reset (the
    MuJoCo locomotion tasks report it: Hopper, Walker2d, HalfCheetah, Ant, Humanoid...); NaN for an
    env that does not (the pendulums, Reacher).  It tells a hopper that hops from one that stands:
    both can return about 1000 on Hopper-v5.  Episode k starts from ``reset(seed=seed + k)``; each
    action is repeated ``action_repeat`` times (as in training).  The one evaluation loop of our
    agents and of the outside baselines.
    """
    from ppocma.agent import make_env

    if int(episodes) < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    env = make_env(env_id)
    returns, lengths, distance = [], [], []
    try:
        for k in range(int(episodes)):
            obs, info = env.reset(seed=int(seed) + k)
            start = info.get("x_position")
            total, steps, done = 0.0, 0, False
            while not done:
                action = act(obs)
                for _ in range(int(action_repeat)):
                    obs, r, terminated, truncated, info = env.step(action)
                    total += float(r)
                    steps += 1
                    done = bool(terminated or truncated)
                    if done:
                        break
            returns.append(total)
            lengths.append(steps)
            end = info.get("x_position")
            distance.append(float(end) - float(start) if start is not None and end is not None else math.nan)
    finally:
        env.close()
    return {"returns": np.asarray(returns), "lengths": np.asarray(lengths), "distance": np.asarray(distance)}


def episode_returns(env_id: str, act: Callable[[np.ndarray], np.ndarray], episodes: int = 10, seed: int = 1000,
                    action_repeat: int = 1) -> np.ndarray:
    """Undiscounted returns of ``episodes`` episodes of ``act(obs) -> action`` (:func:`run_episodes`)."""
    return run_episodes(env_id, act, episodes, seed, action_repeat)["returns"]


def evaluation_doc(run_dir, env_id: str, method: str, iteration: int, total_steps: int,
                   stats: dict[str, np.ndarray]) -> dict[str, Any]:
    """What ``ppocma evaluate`` prints (``--json``): the run, and per episode its return, length and
    distance (None where the env reports no x position)."""
    returns = stats["returns"]
    return {"run_dir": str(run_dir), "env_id": env_id, "method": method, "iteration": int(iteration),
            "total_steps": int(total_steps), "episodes": int(returns.size), "returns": returns.tolist(),
            "lengths": [int(n) for n in stats["lengths"]],
            "distances": [None if math.isnan(d) else float(d) for d in stats["distance"]],
            "mean": float(returns.mean()), "std": float(returns.std())}


def evaluate(agent, episodes: int = 10, seed: int = 1000) -> np.ndarray:
    """Undiscounted returns of ``episodes`` deterministic episodes (the policy mean, clipped).

    A fresh env of the agent's id (the agent's own env and its RNG are untouched); episode k starts
    from ``reset(seed=seed + k)``; actions repeat ``config.action_repeat`` times as in training.
    """
    return episode_returns(agent.env.spec.id, deterministic_act(agent), episodes, seed, agent.config.action_repeat)


def deterministic_act(agent) -> Callable[[np.ndarray], np.ndarray]:
    """``obs -> action`` of the policy mean (clipped), for :func:`run_episodes`: what ``ppocma evaluate`` plays."""
    return lambda obs: agent.act(np.asarray(obs, dtype=np.float64), deterministic=True)
