"""Collecting experience: N simulator steps per iteration, episodes run to completion (Sec. 3.1).

One :class:`Collector` serves every environment, the one-step quadratic and MuJoCo alike.  It
repeats each action ``action_repeat`` times (rewards summed), clips sampled actions to the action
limits and stores the clipped action, records each decision's time within its episode (the critic's
extra input), and refuses non-finite observations at once, naming the step.  Non-finite rewards are
counted over the whole iteration and reported by the agent before it changes anything.

The engine is one environment in this process, chosen by measuring (``benchmarks/throughput.py``,
Humanoid-v5, on this project's 2-core machine shared with other work).  Raw steps/s with random
actions, in four runs: one env 2070-2574; gymnasium's sync vector env of 2 1907-3260, within the
run-to-run noise of one env (it steps its envs one after the other in this process, so the only
possible gain is batching the policy's forward pass over 2 observations, a few percent of a
decision's cost); the async vector env of 2 (a worker process per env) 1170-1928, slower every time.
What does help is a cheap policy call: :class:`NumpyPolicy` is a NumPy copy of the policy networks,
made once per iteration (the policy does not change while it collects), whose forward pass for one
observation costs a fraction of PyTorch's per-call overhead.  With it, training runs at 0.8 of the
raw single-env rate (the same benchmark's ratio).  Whole-process parallelism does help when cores are
free: ``Agent(..., workers=W)`` runs W of these collectors in worker processes that exchange one
message per iteration, not per step (:mod:`ppocma.workers`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import gymnasium as gym
import numpy as np
from torch import nn


class NonFiniteError(ValueError):
    """An observation, reward or loss was NaN or infinite."""


@dataclass
class Batch:
    """One iteration of experience, one row per policy decision."""

    obs: np.ndarray            # (n, obs_dim) raw observations
    actions: np.ndarray        # (n, D) actions as executed (clipped)
    rewards: np.ndarray        # (n,) summed over the action repeats
    next_obs: np.ndarray       # (n, obs_dim)
    terminated: np.ndarray     # (n,) True where the episode reached a terminal state
    episode_end: np.ndarray    # (n,) True on the last decision of an episode (terminal or truncated)
    time: np.ndarray           # (n,) decision index within the episode
    episode_returns: np.ndarray  # (e,) undiscounted return of each episode
    episode_lengths: np.ndarray  # (e,) simulator steps of each episode
    sim_steps: int             # simulator steps taken (>= N)

    def __len__(self) -> int:
        return self.actions.shape[0]


def check_env(env: gym.Env) -> None:
    """Raise ``ValueError`` unless ``env`` has a bounded Box action and a flat Box observation."""
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        raise ValueError(
            f"the agent needs a continuous gymnasium.spaces.Box action space; this env has "
            f"{type(space).__name__} ({space}), which PG/PPO/PPO-CMA's Gaussian policy cannot act in"
        )
    if len(space.shape) != 1:
        raise ValueError(f"the action space must be one-dimensional (shape (D,)), got shape {space.shape}")
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise ValueError(
            "the action space must have finite limits: the policy's mean and variance are soft-clipped "
            f"to them (paper appendix); got low={space.low}, high={space.high}"
        )
    obs_space = env.observation_space
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(f"the observation space must be a flat Box of shape (obs_dim,), got {obs_space}")


class Collector:
    """Runs whole episodes in one environment until at least N simulator steps are collected."""

    def __init__(self, env: gym.Env, action_repeat: int = 1, seed: int | None = None):
        check_env(env)
        self.env = env
        self.action_repeat = int(action_repeat)
        self.low = env.action_space.low.astype(np.float64)
        self.high = env.action_space.high.astype(np.float64)
        self._seed = seed
        self.iteration = 0
        self.total_steps = 0

    def resume(self, iteration: int, total_steps: int) -> None:
        """Continue counting from a checkpoint's counts; the env is not seeded again (its RNG state is restored)."""
        self.iteration, self.total_steps, self._seed = int(iteration), int(total_steps), None

    def reset(self) -> np.ndarray:
        seed, self._seed = self._seed, None  # seed only the very first reset
        obs, _ = self.env.reset(seed=seed)
        return np.asarray(obs, dtype=np.float64)

    def collect(self, sample: Callable[[np.ndarray], np.ndarray], n_steps: int) -> Batch:
        """Collect episodes with ``sample(obs (1, obs_dim)) -> actions (1, D)`` until >= n_steps.

        Raises :class:`NonFiniteError` on the first non-finite observation, naming the step.
        """
        self.iteration += 1
        obs_l, act_l, rew_l, next_l, term_l, end_l, time_l = [], [], [], [], [], [], []
        returns, lengths = [], []
        steps = 0
        while steps < n_steps:
            obs = self.reset()
            self._check_obs(obs, steps, 0)
            t, ep_return, ep_len, done = 0, 0.0, 0, False
            while not done:
                action = np.clip(np.asarray(sample(obs[None]), dtype=np.float64)[0], self.low, self.high)
                reward, terminated, truncated = 0.0, False, False
                for _ in range(self.action_repeat):
                    next_obs, r, terminated, truncated, _ = self.env.step(action)
                    reward += float(r)
                    ep_len += 1
                    steps += 1
                    if terminated or truncated:
                        break
                next_obs = np.asarray(next_obs, dtype=np.float64)
                self._check_obs(next_obs, steps, ep_len)
                done = bool(terminated or truncated)
                obs_l.append(obs); act_l.append(action); rew_l.append(reward); next_l.append(next_obs)
                term_l.append(bool(terminated)); end_l.append(done); time_l.append(t)
                ep_return += reward
                obs = next_obs
                t += 1
            returns.append(ep_return)
            lengths.append(ep_len)
        self.total_steps += steps
        return Batch(
            obs=np.asarray(obs_l), actions=np.asarray(act_l), rewards=np.asarray(rew_l),
            next_obs=np.asarray(next_l), terminated=np.asarray(term_l), episode_end=np.asarray(end_l),
            time=np.asarray(time_l, dtype=np.float64), episode_returns=np.asarray(returns),
            episode_lengths=np.asarray(lengths), sim_steps=steps,
        )

    def _check_obs(self, obs: np.ndarray, steps: int, ep_step: int) -> None:
        if not np.all(np.isfinite(obs)):
            bad = np.flatnonzero(~np.isfinite(obs))
            raise NonFiniteError(
                f"iteration {self.iteration}: the environment returned a non-finite observation at "
                f"simulator step {self.total_steps + steps} (step {ep_step} of its episode); "
                f"{bad.size} of {obs.size} values are NaN or infinite (indices {bad[:5].tolist()}). "
                "Observations must be finite; nothing was updated."
            )


class NumpyPolicy:
    """A frozen NumPy (float64) copy of a :class:`~ppocma.policy.GaussianPolicy` and the observation
    scaler, for sampling actions during collection.

    It computes exactly the soft-clipped mean and log-variance of the appendix,

        mu = a_min + (a_max - a_min) sigmoid(x_mu),   v = v_min + (v_max - v_min) sigmoid(x_v),

    on the scaled observation k * s, with the same networks' weights (float32, as in PyTorch); only
    the arithmetic is NumPy's.  For one Humanoid-v5 observation a call took about 30-40 microseconds
    here, against about 100-130 for the PyTorch policy.
    """

    def __init__(self, policy, scaler=None):
        self.separate = bool(policy.separate)
        self.act_dim = int(policy.act_dim)
        self.scale = None if scaler is None else np.array(scaler.scale, dtype=np.float64)
        self.a_min = policy.a_min.double().numpy().copy()
        self.a_range = policy.a_range.double().numpy().copy()
        self.v_min = policy.v_min.double().numpy().copy()
        self.v_range = policy.v_range.double().numpy().copy()
        if self.separate:
            self.nets = [_numpy_layers(policy.mean_net), _numpy_layers(policy.logvar_net)]
        else:
            self.nets = [_numpy_layers(policy.joint_net)]

    def mean_std(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and std (B, D) at raw observations (B, obs_dim)."""
        x = np.asarray(obs, dtype=np.float64)
        if self.scale is not None:
            x = x * self.scale
        x = x.astype(_DTYPE)
        if self.separate:
            x_mu, x_v = _forward(self.nets[0], x), _forward(self.nets[1], x)
        else:
            out = _forward(self.nets[0], x)
            x_mu, x_v = out[:, : self.act_dim], out[:, self.act_dim :]
        mu = self.a_min + self.a_range * _sigmoid(x_mu.astype(np.float64))
        logvar = self.v_min + self.v_range * _sigmoid(x_v.astype(np.float64))
        return mu, np.exp(0.5 * logvar)


_DTYPE = np.float32  # the networks' own precision


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # = 1 / (1 + exp(-x)), without overflow warnings


def _numpy_activation(m: nn.Module) -> tuple:
    if isinstance(m, nn.LeakyReLU):
        return ("lrelu", float(m.negative_slope))
    if isinstance(m, nn.ReLU):
        return ("lrelu", 0.0)
    if isinstance(m, nn.Tanh):
        return ("tanh",)
    if isinstance(m, nn.ELU):
        return ("elu", float(m.alpha))
    raise ValueError(f"NumpyPolicy cannot copy a {type(m).__name__} layer; "
                     "allowed: Linear, LeakyReLU, ReLU, Tanh, ELU")


def _numpy_linear(m: nn.Linear) -> tuple:
    return ("linear", m.weight.detach().numpy().T.astype(_DTYPE), m.bias.detach().numpy().astype(_DTYPE))


def _numpy_layers(net: nn.Module) -> list[tuple]:
    """The layers of a plain ``nn.Sequential`` MLP or of the authors' :class:`~ppocma.policy.SkipMLP`
    (a hidden layer ``("skip", linear, activation)`` outputs ``concat([x, act(linear(x))])``)."""
    from .policy import SkipMLP

    if isinstance(net, SkipMLP):
        act = _numpy_activation(net.act)
        return [("skip", _numpy_linear(lin), act) for lin in net.hidden] + [_numpy_linear(net.out)]
    return [_numpy_linear(m) if isinstance(m, nn.Linear) else _numpy_activation(m) for m in net]


def _apply(layer: tuple, x: np.ndarray) -> np.ndarray:
    kind = layer[0]
    if kind == "linear":
        return x @ layer[1] + layer[2]
    if kind == "skip":
        return np.concatenate([x, _apply(layer[2], _apply(layer[1], x))], axis=1)
    if kind == "lrelu":
        return np.maximum(x, layer[1] * x) if layer[1] <= 1.0 else np.minimum(x, layer[1] * x)
    if kind == "tanh":
        return np.tanh(x)
    return np.where(x > 0, x, layer[1] * np.expm1(np.minimum(x, 0.0)))


def _forward(layers: list[tuple], x: np.ndarray) -> np.ndarray:
    for layer in layers:
        x = _apply(layer, x)
    return x
