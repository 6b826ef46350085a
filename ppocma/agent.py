"""The agent: one class and one loop for PG, PPO and PPO-CMA (paper Alg. 2 and appendix).

All the real work is in :meth:`Agent.iterate`, which is Algorithm 2 line by line:

1. collect N simulator steps, episodes run to completion;
2. train the critic for K minibatches on this iteration (L1 loss);
3. estimate advantages with GAE and normalise them by their std;
4. clip negative advantages to 0, or mirror them (``Config.advantages``);
5. with separate networks (rank-mu): train the variance for K minibatches on the last H
   iterations, mean held fixed; then the mean for K minibatches on this iteration, variance
   held fixed.  With one joint network (PG, PPO): K minibatches of Eq. 3 or PPO's surrogate.

With ``record=True`` each iteration appends a plain-array entry to :attr:`Agent.trace` (fields in
:mod:`ppocma.records`): the samples, their advantages, the mirrored samples with their weights, and
the policy's mean and covariance at the probe states after every minibatch step.
"""

from __future__ import annotations

import copy
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from . import problems  # noqa: F401  (registers the quadratic's env id)
from .config import Config
from .losses import entropy, mirror, pg_loss, ppo_clip_loss
from .policy import (GaussianPolicy, SkipMLP, chunk_bounds, forward_in_chunks, gaussian_log_prob, make_network,
                     pretrain, pretrained)
from .records import PHASE_JOINT, PHASE_MEAN, PHASE_VARIANCE, Trace
from .rollouts import Batch, Collector, NonFiniteError, NumpyPolicy, check_env
from .scaling import ObsScaler
from .workers import Pool, WorkerError

CHECKPOINT_FORMAT = 2
"""2: the lean history (:class:`HistoryItem`) and the collection workers' RNG states.  Format 1
(every history row, no workers) still loads: its rows are converted exactly."""
READABLE_FORMATS = (1, 2)


def make_env(env: str | gym.Env, **kwargs: Any) -> gym.Env:
    """An env from an id (suggesting close ids when unknown) or an env passed through."""
    if isinstance(env, gym.Env):
        return env
    if env not in gym.registry:
        import difflib

        close = difflib.get_close_matches(env, list(gym.registry), n=4, cutoff=0.6)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ValueError(f"unknown environment id {env!r}{hint}")
    try:
        return gym.make(env, **kwargs)
    except (gym.error.DependencyNotInstalled, ImportError) as exc:
        raise ValueError(_unbuildable(env, exc)) from None


def _unbuildable(env: str, exc: BaseException) -> str:
    """Why a registered env cannot be built, naming the package it misses."""
    if isinstance(exc, ModuleNotFoundError) and exc.name:
        why = f"it needs the Python package {exc.name!r}, which is not installed"
    else:
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        why = f"a package it needs is missing ({first})"
    base, _, version = env.rpartition("-v")
    newer = sorted((int(v), k) for k in gym.registry for b, _, v in [k.rpartition("-v")]
                   if b == base and v.isdigit() and version.isdigit() and int(v) > int(version))
    hint = f"; a newer version, {newer[-1][1]}, is registered" if newer else ""
    return f"environment {env!r} is registered but cannot be built here: {why}{hint}"


def _vector(value, dim: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(dim, float(arr))
    if arr.shape != (dim,):
        raise ValueError(f"Config.{name} has {arr.shape[0]} values but the action space has {dim} dimensions")
    return arr


class HistoryItem:
    """One stored iteration of the variance network's history (Sec. 5.1), lean.

    Only the rows with positive weight are kept (float32, the networks' precision): the others
    add exactly zero to the variance loss of Eq. 3 and to its gradient.  ``size`` is the
    iteration's full number of rows and ``kept`` a mask over them, so that the minibatch draws
    (a random stored iteration, then a random row of its full size: the authors' sampling) are the
    same draws as with every row stored; a draw that lands on a dropped row reads a zero-weight row.
    With an entropy bonus (``Config.entropy_weight > 0``) every row is kept, since the bonus sees
    the log-variance of every drawn row whatever its weight.
    """

    __slots__ = ("obs", "actions", "weights", "kept")

    def __init__(self, obs: np.ndarray, actions: np.ndarray, weights: np.ndarray, kept: np.ndarray):
        self.obs, self.actions, self.weights = obs, actions, weights  # raw states, actions, A > 0
        self.kept = kept  # (size,) bool

    @classmethod
    def from_iteration(cls, obs: np.ndarray, actions: np.ndarray, weights: np.ndarray,
                       keep_all: bool = False) -> "HistoryItem":
        w = np.maximum(weights, 0.0).astype(np.float32)
        kept = np.ones(w.shape[0], dtype=bool) if keep_all else w > 0
        return cls(obs[kept].astype(np.float32), actions[kept].astype(np.float32), w[kept], kept)

    @property
    def size(self) -> int:
        return int(self.kept.shape[0])

    def __len__(self) -> int:
        return int(self.weights.shape[0])


class HistoryView:
    """The last H iterations as the variance phase reads them, straight from the lean items.

    Rows are numbered as in the concatenation of the H iterations' full rows, oldest first (the
    layout the minibatch draws index), with each dropped row (zero weight) a zero state, action
    and weight.  :meth:`rows` builds only the rows asked for, scaled with today's k in float64 and
    then rounded to float32 (what ``Agent._scaled`` computes), so the variance phase holds no copy
    of the history: the mean held fixed is evaluated once over every row, a piece at a time
    (:func:`~ppocma.policy.forward_in_chunks`), and each minibatch gathers its 512 rows.  Where an
    earlier version kept the scaled history as persistent tensors (474 MiB at Humanoid's N 32000,
    H 9) and evaluated the mean over all of it at once (1.3 GiB of activations), this holds the
    mean's (rows, D) output only.
    """

    def __init__(self, items: list[HistoryItem], scale: np.ndarray | None, obs_dim: int, act_dim: int):
        self.items, self.scale = items, scale
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.sizes = np.array([x.size for x in items], dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)[:-1]]).astype(np.int64)
        self.total = int(self.sizes.sum())
        # per item: its full row -> its kept row, or -1 for a dropped row
        self._pos = [np.where(x.kept, np.cumsum(x.kept) - 1, -1) for x in items]

    def rows(self, index: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Scaled states, actions and weights (float32 tensors) of the full rows ``index``."""
        index = np.asarray(index, dtype=np.int64)
        obs = np.zeros((index.size, self.obs_dim), dtype=np.float32)
        act = np.zeros((index.size, self.act_dim), dtype=np.float32)
        adv = np.zeros(index.size, dtype=np.float32)
        which = np.searchsorted(self.offsets, index, side="right") - 1
        for j, x in enumerate(self.items):
            sel = np.flatnonzero(which == j)
            if sel.size == 0:
                continue
            pos = self._pos[j][index[sel] - self.offsets[j]]
            sel, pos = sel[pos >= 0], pos[pos >= 0]
            o = x.obs[pos].astype(np.float64)
            if self.scale is not None:
                o = o * self.scale
            obs[sel] = o.astype(np.float32)
            act[sel] = x.actions[pos]
            adv[sel] = x.weights[pos]
        return torch.from_numpy(obs), torch.from_numpy(act), torch.from_numpy(adv)

    def range(self, a: int, b: int) -> torch.Tensor:
        """The scaled states of the full rows ``[a, b)``."""
        return self.rows(np.arange(a, b))[0]


class Agent:
    """PG, PPO or PPO-CMA, as configured by a :class:`~ppocma.config.Config`.

    Parameters
    ----------
    env:
        A gymnasium env or id with a bounded Box action space.
    config:
        The method and its hyperparameters.
    seed:
        Seeds network initialisation, action noise, minibatch sampling and the env.
    record:
        Keep a per-minibatch-step :class:`~ppocma.records.Trace` in :attr:`trace`.
    probe_states:
        Raw states (P, obs_dim) at which the recorded policy is evaluated; the env's first
        observation by default (for the quadratic, its one dummy state).
    workers:
        W, the processes that collect episodes (:mod:`ppocma.workers`).  1 (the default) collects
        in this process.  W > 1 needs an env id (or an env made by ``gym.make``); results are
        deterministic for a given (seed, W) but differ between values of W, since each worker has
        its own env and noise stream.  Not a :class:`~ppocma.config.Config` field: it is not part
        of the method, and runs that differ only in W are the same experiment.  Call :meth:`close`
        (or drop the agent) to stop the workers.
    """

    def __init__(
        self,
        env: str | gym.Env,
        config: Config,
        seed: int = 0,
        record: bool = False,
        probe_states: np.ndarray | None = None,
        workers: int = 1,
    ):
        if not isinstance(workers, (int, np.integer)) or isinstance(workers, bool) or workers < 1:
            raise ValueError(f"workers must be a whole number >= 1 (collection processes), got {workers!r}")
        if not isinstance(config, Config):
            raise ValueError(f"config must be a ppocma.Config, got {type(config).__name__}")
        self.env = make_env(env)
        check_env(self.env)
        self.config = c = config
        self.seed = int(seed)
        self.obs_dim = int(self.env.observation_space.shape[0])
        self.act_dim = int(self.env.action_space.shape[0])
        self.low = self.env.action_space.low.astype(np.float64)
        self.high = self.env.action_space.high.astype(np.float64)

        self.init_mean = (0.5 * (self.low + self.high) if c.initial_mean is None
                          else _vector(c.initial_mean, self.act_dim, "initial_mean"))
        self.init_std = (0.5 * (self.high - self.low) if c.initial_std is None
                         else _vector(c.initial_std, self.act_dim, "initial_std"))
        if np.any(self.init_mean <= self.low) or np.any(self.init_mean >= self.high):
            raise ValueError(f"Config.initial_mean {self.init_mean} must lie strictly inside the action limits "
                             f"[{self.low}, {self.high}]")
        if np.any(self.init_std >= self.high - self.low):
            raise ValueError(f"Config.initial_std {self.init_std} must be below the action range "
                             f"{self.high - self.low} (the upper limit of the variance soft clip)")

        # Separate streams, so that every method draws the same first-iteration samples.
        self._noise_rng = np.random.default_rng([self.seed, 1])
        self._batch_rng = np.random.default_rng([self.seed, 2])
        self.collector = Collector(self.env, c.action_repeat, seed=self.seed)
        self.env.action_space.seed(self.seed)
        self.workers = int(workers)
        self._pool = None
        self._worker_states: list[dict[str, str]] | None = None  # None: the workers' seeds
        if self.workers > 1:
            self._pool = Pool(getattr(self.env, "spec", None), self.workers, c.action_repeat, self.seed,
                              self.init_mean, self.init_std)
        self.scaler = ObsScaler(self.obs_dim, mode=c.obs_scaler) if c.obs_scaling else None

        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self.policy = GaussianPolicy(
                self.obs_dim, self.act_dim, self.low, self.high, separate=c.separate_networks,
                width=c.hidden_width, depth=c.hidden_layers, activation=c.activation, std_min=c.std_min,
                network=c.network,
            )
            self.critic = make_network(c.network, self.obs_dim + 1, 1, c.hidden_width, c.hidden_layers,
                                       c.activation)
        # The authors' critic sets its biases from its first training minibatch (critic.py).
        self._critic_initialized = not isinstance(self.critic, SkipMLP)
        if c.network == "authors":
            # All of the authors' 2000 pretraining batches, from a stream of its own, so that the
            # result depends only on the seed and can be shared between agents (policy.pretrained).
            key = (self.seed, self.obs_dim, self.act_dim, tuple(self.low), tuple(self.high), c.separate_networks,
                   c.hidden_width, c.hidden_layers, c.activation, c.std_min, c.network)
            self.pretrain_steps_taken = pretrained(
                self.policy, key, self.init_mean, self.init_std, c.pretrain_steps, c.pretrain_batch,
                c.learning_rate, rng_seed=(self.seed + 1) * 1_000_003 + 3,
            )
        else:
            self.policy.init_output_bias(self.init_mean, self.init_std)
            self.pretrain_steps_taken = pretrain(
                self.policy, self.init_mean, self.init_std, c.pretrain_steps, c.pretrain_batch,
                c.learning_rate, self._batch_rng,
            )
        adam = dict(lr=c.learning_rate, fused=True)  # fused: a third of the per-step cost on CPU
        if c.separate_networks:
            self.opt_mean = torch.optim.Adam(self.policy.mean_parameters(), **adam)
            self.opt_var = torch.optim.Adam(self.policy.var_parameters(), **adam)
        else:
            self.opt_joint = torch.optim.Adam(self.policy.parameters(), **adam)
        self.opt_critic = torch.optim.Adam(self.critic.parameters(), **adam)
        self._fused: dict[int, tuple | None] = {}  # id(optimiser) -> what _step passes the fused kernel
        self.history: deque[HistoryItem] = deque(maxlen=c.history_len)

        self.iteration = 0
        self.total_steps = 0
        self.record = bool(record)
        if probe_states is None:
            probe_states = np.asarray(self.env.reset(seed=self.seed)[0], dtype=np.float64)[None]
        self.probe_states = np.atleast_2d(np.asarray(probe_states, dtype=np.float64))
        if self.probe_states.shape[1] != self.obs_dim:
            raise ValueError(f"probe_states must have {self.obs_dim} columns, got {self.probe_states.shape[1]}")
        self.trace = Trace("policy", meta=self._meta()) if self.record else None

    # ------------------------------------------------------------------------------------------
    def _meta(self) -> dict[str, Any]:
        spec = getattr(self.env, "spec", None)
        unwrapped = self.env.unwrapped
        meta = {
            "config": self.config.to_dict(), "seed": self.seed,
            "env_id": spec.id if spec is not None else type(unwrapped).__name__,
            "action_low": self.low.tolist(), "action_high": self.high.tolist(),
            "initial_mean": self.init_mean.tolist(), "initial_std": self.init_std.tolist(),
        }
        if hasattr(unwrapped, "optimum"):
            meta["optimum"] = np.asarray(unwrapped.optimum).tolist()
        for key in ("condition", "rotation"):  # the quadratic's shape, when it has one
            if hasattr(unwrapped, key):
                meta[key] = float(getattr(unwrapped, key))
        return meta

    def _scaled(self, obs: np.ndarray, extra: int = 0) -> torch.Tensor:
        """float32(k * s) of raw states (B, obs_dim), computed in float64 a piece of rows at a time
        (elementwise, so the same numbers as at once, without a float64 copy of every row); with
        ``extra`` columns left for the caller to fill."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2:
            x = self.scaler(obs) if self.scaler is not None else obs
            return torch.as_tensor(x, dtype=torch.float32)
        out = torch.empty((obs.shape[0], obs.shape[1] + extra), dtype=torch.float32)
        for a, b in chunk_bounds(obs.shape[0]):
            out[a:b, :obs.shape[1]] = torch.from_numpy(self.scaler(obs[a:b]) if self.scaler is not None else obs[a:b])
        return out

    def _critic_input(self, obs: np.ndarray, time: np.ndarray) -> torch.Tensor:
        t = torch.as_tensor(time * self.config.critic_time_scale, dtype=torch.float32)
        out = self._scaled(obs, extra=1)  # [k * s, t]: the state and the scaled time in the episode
        out[:, -1] = t
        return out

    @torch.no_grad()
    def mean_std(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The policy's mean and std at raw states (B, obs_dim), as NumPy arrays."""
        obs = np.atleast_2d(obs)
        mu, logvar = forward_in_chunks(self.policy, obs.shape[0], lambda a, b: self._scaled(obs[a:b]))
        return mu.double().numpy(), torch.exp(0.5 * logvar).double().numpy()

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """An action for one raw observation (or a batch), clipped to the limits."""
        obs = np.asarray(obs, dtype=np.float64)
        mu, std = self.mean_std(obs)
        a = mu if deterministic else mu + std * self._noise_rng.standard_normal(mu.shape)
        a = np.clip(a, self.low, self.high)
        return a[0] if obs.ndim == 1 else a

    def _sample(self, obs: np.ndarray) -> np.ndarray:
        if self.iteration == 0:
            # The authors' code samples the first iteration from the initial Gaussian itself: the
            # observation scaler has seen no data yet, and every method starts from the same samples.
            return self.init_mean + self.init_std * self._noise_rng.standard_normal((obs.shape[0], self.act_dim))
        mu, std = self._collect_policy.mean_std(obs)  # NumPy copy of the networks (rollouts.py)
        return mu + std * self._noise_rng.standard_normal(mu.shape)

    # ------------------------------------------------------------------------------------------
    def iterate(self) -> dict[str, Any]:
        """One iteration of Algorithm 2; returns its statistics (and records it if recording)."""
        c = self.config
        self._collect_policy = NumpyPolicy(self.policy, self.scaler)  # fixed while collecting
        worker_states = None
        if self._pool is None:
            batch = self.collector.collect(self._sample, c.iteration_budget)
        else:
            policy = None if self.iteration == 0 else self._collect_policy
            batch, worker_states = self._pool.collect(policy, c.iteration_budget, self.iteration,
                                                      self._worker_states)
            self.collector.iteration += 1
            self.collector.total_steps += batch.sim_steps
        self._check_rewards(batch)
        snapshot = self._snapshot()
        try:
            stats = self._update(batch)
        except NonFiniteError:
            self._restore(snapshot)
            raise
        if worker_states is not None:
            self._worker_states = worker_states
        self.iteration += 1
        self.total_steps += batch.sim_steps
        stats.update(iteration=self.iteration, total_steps=self.total_steps)
        if self.record:
            self.trace.entries[-1]["iteration"] = np.array(self.iteration)
        return stats

    def _check_rewards(self, batch: Batch) -> None:
        bad = ~np.isfinite(batch.rewards)
        if bad.any():
            first = int(np.flatnonzero(bad)[0])
            raise NonFiniteError(
                f"iteration {self.iteration + 1}: {int(bad.sum())} of {bad.size} rewards are NaN or infinite "
                f"(first at decision {first}). Rewards must be finite; the agent was not updated."
            )

    def _update(self, batch: Batch) -> dict[str, Any]:
        c = self.config
        n = len(batch)
        if self.scaler is not None:
            self.scaler.update(batch.obs)
        obs_t = self._scaled(batch.obs)
        act_t = torch.as_tensor(batch.actions, dtype=torch.float32)

        # Alg. 2 line 6: the critic, K minibatches of L1 loss on discounted returns-to-go.
        returns = self._returns_to_go(batch)
        critic_in = self._critic_input(batch.obs, batch.time)
        critic_loss = self._train_critic(critic_in, torch.as_tensor(returns, dtype=torch.float32))

        # Alg. 2 line 7: GAE with the critic just trained.
        # (forward_in_chunks: whole-batch results without the whole batch's activations)
        v = forward_in_chunks(self.critic, n, lambda a, b: critic_in[a:b])[:, 0].double().numpy()
        v_next = forward_in_chunks(self.critic, n, lambda a, b: self._critic_input(
            batch.next_obs[a:b], batch.time[a:b] + 1))[:, 0].double().numpy()
        adv_gae = self._gae(batch, v, v_next)

        # Alg. 2 line 8: normalise by the std (mean-centred only if asked), clip or keep the sign.
        if c.center_advantages:
            adv_gae = adv_gae - np.mean(adv_gae)
        signed = adv_gae / (np.std(adv_gae) + 1e-10) if c.normalize_advantages else adv_gae
        if c.advantages == "clip":
            pos = np.maximum(adv_gae, 0.0)
            weights = pos / (np.std(pos) + 1e-10) if c.normalize_advantages else pos
        elif c.advantages == "mirror":
            weights = np.maximum(signed, 0.0)
        else:
            weights = signed
        adv_t = torch.as_tensor(weights, dtype=torch.float32)

        probe_t = self._scaled(self.probe_states)
        rec_mean, rec_logvar, phases, losses = [], [], [], []

        def probe(changed: str = "both") -> None:
            """Record the policy at the probe states; with separate networks a phase's step changes
            only one of them, and the other's output is the previous probe's (the same numbers)."""
            if not self.record:
                return
            with torch.no_grad():
                if changed == "both" or not c.separate_networks:
                    mu, logvar = self.policy(probe_t)
                elif changed == "var":
                    mu, logvar = rec_mean[-1], self.policy.logvar(probe_t)
                else:
                    mu, logvar = self.policy.mean(probe_t), rec_logvar[-1]
            rec_mean.append(mu)
            rec_logvar.append(logvar)

        probe()
        mirrored = (np.zeros(0, dtype=np.int64), np.zeros((0, self.act_dim)), np.zeros(0))
        if c.separate_networks:
            self.history.append(HistoryItem.from_iteration(batch.obs, batch.actions, weights,
                                                           keep_all=c.entropy_weight > 0))
            mu_old = forward_in_chunks(self.policy.mean, n, lambda a, b: obs_t[a:b])
            # Alg. 2 line 9: the variance on the last H iterations, mean held fixed (rank-mu).
            hist = self._history_tensors()
            for _ in range(c.minibatch_steps):
                losses.append(self._variance_step(*hist))
                phases.append(PHASE_VARIANCE)
                probe("var")
            logvar_new = forward_in_chunks(self.policy.logvar, n, lambda a, b: obs_t[a:b])
            m_act = torch.zeros_like(act_t)
            m_w = torch.zeros(n)
            if c.advantages == "mirror":
                mirrored = mirror(batch.actions, mu_old.double().numpy(), torch.exp(logvar_new).double().numpy(), signed)
                idx = torch.as_tensor(mirrored[0])
                m_act[idx] = torch.as_tensor(mirrored[1], dtype=torch.float32)
                m_w[idx] = torch.as_tensor(mirrored[2], dtype=torch.float32)
            # Alg. 2 line 10: the mean on this iteration, variance held fixed.
            for _ in range(c.minibatch_steps):
                i = self._minibatch(n)
                mu = self.policy.mean(obs_t[i])
                loss = pg_loss(act_t[i], mu, logvar_new[i], adv_t[i])
                if c.advantages == "mirror":
                    loss = loss + pg_loss(m_act[i], mu, logvar_new[i], m_w[i])
                losses.append(self._step(self.opt_mean, loss))
                phases.append(PHASE_MEAN)
                probe("mean")
        else:
            mu0, logvar0 = forward_in_chunks(self.policy, n, lambda a, b: obs_t[a:b])
            logp_old = gaussian_log_prob(act_t, mu0, logvar0)
            for _ in range(c.minibatch_steps):
                i = self._minibatch(n)
                mu, logvar = self.policy(obs_t[i])
                if c.ppo_clip:
                    loss = ppo_clip_loss(act_t[i], mu, logvar, adv_t[i], logp_old[i], c.clip_eps)
                else:
                    loss = pg_loss(act_t[i], mu, logvar, adv_t[i])
                if c.entropy_weight > 0:
                    loss = loss - c.entropy_weight * entropy(logvar)
                losses.append(self._step(self.opt_joint, loss))
                phases.append(PHASE_JOINT)
                probe()

        step_loss = np.asarray(losses)
        if not np.all(np.isfinite(step_loss)):
            bad = int(np.sum(~np.isfinite(step_loss)))
            raise NonFiniteError(f"iteration {self.iteration + 1}: {bad} of {step_loss.size} minibatch losses "
                                 "were NaN or infinite; the agent was restored to its state before the update")
        _, std_after = self.mean_std(batch.obs)
        stats = {
            "sim_steps": batch.sim_steps,
            "episodes": int(batch.episode_returns.size),
            "mean_return": float(np.mean(batch.episode_returns)),
            "median_return": float(np.median(batch.episode_returns)),
            "mean_reward": float(np.mean(batch.rewards)),
            "policy_std": float(np.mean(std_after)),
            "critic_loss": critic_loss,
        }
        if self.record:
            self.trace.entries.append({
                "obs": batch.obs, "actions": batch.actions, "rewards": batch.rewards,
                "advantages_raw": signed, "advantages": weights,
                "mirrored_index": mirrored[0], "mirrored_actions": mirrored[1], "mirrored_weights": mirrored[2],
                "probe_states": self.probe_states, "step_phase": np.asarray(phases, dtype=np.int8),
                "step_mean": torch.stack(rec_mean).double().numpy(),
                "step_cov": torch.diag_embed(torch.exp(torch.stack(rec_logvar))).double().numpy(),
                "step_loss": step_loss,
                "critic_loss": np.array(critic_loss), "episode_returns": batch.episode_returns,
            })
        return stats

    # -- pieces of the update -----------------------------------------------------------------
    def _minibatch(self, n: int) -> np.ndarray:
        """M indices drawn with replacement (at most n, as in the authors' code)."""
        return self._batch_rng.integers(0, n, size=min(self.config.minibatch_size, n))

    def _step(self, opt: torch.optim.Optimizer, loss: torch.Tensor) -> float:
        """One Adam step on ``loss``.  After an optimiser's first step (``opt.step()``, which creates
        its state) this calls the fused kernel directly, with the arguments ``Adam.step`` would
        pass it (bit-identical, without the per-call bookkeeping around it)."""
        for p in opt.param_groups[0]["params"]:
            p.grad = None
        loss.backward()
        fast = self._fused.get(id(opt))
        if fast is None or any(p.grad is None for p in fast[0]):
            opt.step()
            self._fused[id(opt)] = self._fused_state(opt)
        else:
            params, exp_avgs, exp_avg_sqs, steps, hyper = fast
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(params, [p.grad for p in params], exp_avgs, exp_avg_sqs, [], steps, amsgrad=False,
                               grad_scale=None, found_inf=None, **hyper)
        return loss.detach().item()

    @staticmethod
    def _fused_state(opt: torch.optim.Optimizer):
        """The tensors and hyperparameters ``Adam.step`` hands to ``torch._fused_adam_``, or None
        when this optimiser is not one the direct call reproduces (then ``opt.step()`` is used)."""
        if len(opt.param_groups) != 1 or not isinstance(opt, torch.optim.Adam):
            return None
        g = opt.param_groups[0]
        if (not g["fused"] or g["amsgrad"] or g["maximize"] or g["differentiable"] or g["capturable"]
                or g.get("decoupled_weight_decay", False) or isinstance(g["lr"], torch.Tensor)
                or getattr(opt, "grad_scale", None) is not None or getattr(opt, "found_inf", None) is not None):
            return None
        params = list(g["params"])
        if any(p.grad is None or p not in opt.state for p in params):
            return None
        st = [opt.state[p] for p in params]
        hyper = dict(lr=g["lr"], beta1=float(g["betas"][0]), beta2=float(g["betas"][1]),
                     weight_decay=g["weight_decay"], eps=g["eps"], maximize=False)
        return (params, [s["exp_avg"] for s in st], [s["exp_avg_sq"] for s in st], [s["step"] for s in st], hyper)

    def _history_tensors(self) -> tuple["HistoryView", torch.Tensor]:
        """The last H iterations (:class:`HistoryView`, states scaled with the current scaler's k,
        whatever k was when they were collected) and the current mean at every one of their rows,
        held fixed through the variance phase."""
        view = HistoryView(list(self.history), None if self.scaler is None else self.scaler.scale,
                           self.obs_dim, self.act_dim)
        mu = forward_in_chunks(self.policy.mean, view.total, view.range)
        return view, mu

    def _variance_step(self, view: "HistoryView", mu: torch.Tensor) -> float:
        """One variance minibatch from the history: a random stored iteration, then a random sample
        in it (the authors' sampling), with the mean network held fixed; Eq. 3 loss.  A draw of a
        dropped row reads weight 0, as the row it stands for had."""
        c = self.config
        sizes, offsets = view.sizes, view.offsets
        m = min(c.minibatch_size, view.total)
        which = self._batch_rng.integers(0, sizes.size, size=m)
        i = offsets[which] + (self._batch_rng.random(m) * sizes[which]).astype(np.int64)
        obs, act, adv = view.rows(i)
        logvar = self.policy.logvar(obs)
        loss = pg_loss(act, mu[torch.from_numpy(i)], logvar, adv)
        if c.entropy_weight > 0:
            loss = loss - c.entropy_weight * entropy(logvar)
        return self._step(self.opt_var, loss)

    def _train_critic(self, inputs: torch.Tensor, targets: torch.Tensor) -> float:
        total = 0.0
        for _ in range(self.config.minibatch_steps):
            i = self._minibatch(inputs.shape[0])
            if not self._critic_initialized:
                self.critic.data_init(inputs[i])
                self._critic_initialized = True
            loss = torch.mean(torch.abs(self.critic(inputs[i])[:, 0] - targets[i]))
            total += self._step(self.opt_critic, loss)
        return total / self.config.minibatch_steps

    def _returns_to_go(self, batch: Batch) -> np.ndarray:
        """Discounted returns within each episode (the authors' critic targets)."""
        g = self.config.gamma
        out = np.zeros(len(batch))
        running = 0.0
        for t in range(len(batch) - 1, -1, -1):
            if batch.episode_end[t]:
                running = 0.0
            running = batch.rewards[t] + g * running
            out[t] = running
        return out

    def _gae(self, batch: Batch, v: np.ndarray, v_next: np.ndarray) -> np.ndarray:
        """Generalized Advantage Estimation (Schulman et al. 2015); no bootstrap past a terminal."""
        g, lam = self.config.gamma, self.config.gae_lambda
        delta = batch.rewards + g * v_next * (~batch.terminated) - v
        adv = np.zeros(len(batch))
        running = 0.0
        for t in range(len(batch) - 1, -1, -1):
            if batch.episode_end[t]:
                running = 0.0
            running = delta[t] + g * lam * running
            adv[t] = running
        return adv

    def close(self) -> None:
        """Stop the collection workers (if W > 1); a later :meth:`iterate` starts them again."""
        if self._pool is not None:
            self._pool.close()

    @property
    def worker_pids(self) -> list[int]:
        """Process ids of the collection workers, in worker order (empty if W = 1 or not started)."""
        return [] if self._pool is None else self._pool.pids

    # -- snapshots and checkpoints --------------------------------------------------------------
    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        opts = {"critic": self.opt_critic}
        if self.config.separate_networks:
            opts.update(mean=self.opt_mean, var=self.opt_var)
        else:
            opts["joint"] = self.opt_joint
        return opts

    def _snapshot(self) -> dict[str, Any]:
        snap = copy.deepcopy({
            "policy": self.policy.state_dict(), "critic": self.critic.state_dict(),
            "opt": {k: o.state_dict() for k, o in self._optimizers().items()},
            "scaler": self.scaler.state_dict() if self.scaler is not None else None,
        })
        snap["history"] = list(self.history)  # its items are never modified in place
        snap["critic_initialized"] = self._critic_initialized
        return snap

    def _restore(self, snap: dict[str, Any]) -> None:
        self.policy.load_state_dict(snap["policy"])
        self.critic.load_state_dict(snap["critic"])
        for k, o in self._optimizers().items():
            o.load_state_dict(snap["opt"][k])
        if self.scaler is not None:
            self.scaler.load_state_dict(snap["scaler"])
        self.history.clear()
        self.history.extend(snap["history"])
        self._critic_initialized = snap["critic_initialized"]
        self._fused.clear()  # load_state_dict replaced the optimisers' state tensors

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: networks, optimisers, scaler, history, RNG states, config.

        Only tensors, numbers, strings, lists and dicts, so ``torch.load(weights_only=True)`` reads it.
        """
        t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64))  # noqa: E731
        return {
            "format": CHECKPOINT_FORMAT,
            "config": self.config.to_dict(),
            "seed": self.seed,
            "obs_dim": self.obs_dim, "act_dim": self.act_dim,
            "iteration": self.iteration, "total_steps": self.total_steps,
            "collector": {"iteration": self.collector.iteration, "total_steps": self.collector.total_steps},
            "policy": self.policy.state_dict(), "critic": self.critic.state_dict(),
            "opt": {k: o.state_dict() for k, o in self._optimizers().items()},
            "scaler": (None if self.scaler is None else
                       {"scale": t(self.scaler.scale), "sum_sq": t(self.scaler.sum_sq),
                        "count": self.scaler.count, "kappa": self.scaler.kappa, "mode": self.scaler.mode,
                        "sq_mean": t(self.scaler.sq_mean), "updates": self.scaler.updates}),
            "critic_initialized": self._critic_initialized,
            # each stored iteration once, lean (HistoryItem), the same for every W; views, not copies
            # (an item is never modified in place), which would add Humanoid's 200 MB of history to
            # the peak while a checkpoint is written
            "history": [{"obs": torch.from_numpy(x.obs), "actions": torch.from_numpy(x.actions),
                         "weights": torch.from_numpy(x.weights), "kept": torch.from_numpy(x.kept)}
                        for x in self.history],
            "rng": {"noise": _rng_state(self._noise_rng), "batch": _rng_state(self._batch_rng)},
            "workers": self.workers,
            "worker_rng": None if self._worker_states is None else [dict(s) for s in self._worker_states],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output; a mismatching config or shape raises ``ValueError``."""
        if not isinstance(state, dict) or state.get("format") not in READABLE_FORMATS:
            found = state.get("format") if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"not a ppocma agent checkpoint of a readable format {READABLE_FORMATS} "
                             f"(found {found!r})")
        workers = int(state.get("workers", 1))
        if workers != self.workers:
            raise ValueError(f"the checkpoint was written by an agent with workers={workers}, this agent has "
                             f"workers={self.workers}; a run continues exactly only with its own W (each "
                             "worker has its own env and noise stream), so load it with that W")
        if (state["obs_dim"], state["act_dim"]) != (self.obs_dim, self.act_dim):
            raise ValueError(
                f"checkpoint is for obs_dim={state['obs_dim']}, act_dim={state['act_dim']} but this env has "
                f"obs_dim={self.obs_dim}, act_dim={self.act_dim}"
            )
        if Config.from_dict(state["config"]) != self.config:
            raise ValueError("checkpoint was written with a different Config than this agent's")
        self.policy.load_state_dict(state["policy"])
        self.critic.load_state_dict(state["critic"])
        for k, o in self._optimizers().items():
            o.load_state_dict(state["opt"][k])
        if self.scaler is not None:
            s = state["scaler"]
            self.scaler.load_state_dict({k: (v.numpy() if isinstance(v, torch.Tensor) else v) for k, v in s.items()})
        # a checkpoint from before this flag existed has plain networks, which need no data init
        self._critic_initialized = bool(state.get("critic_initialized", True))
        self.history.clear()
        for item in state["history"]:
            if isinstance(item, dict):  # format 2: lean
                self.history.append(HistoryItem(item["obs"].numpy(), item["actions"].numpy(),
                                                item["weights"].numpy(), item["kept"].numpy().astype(bool)))
            else:  # format 1: every row of the iteration, converted exactly
                o, a, w = (x.numpy() for x in item)
                self.history.append(HistoryItem.from_iteration(o, a, w, keep_all=self.config.entropy_weight > 0))
        self._fused.clear()  # the optimisers' state tensors were replaced
        rng = state.get("worker_rng")
        self._worker_states = None if rng is None else [dict(s) for s in rng]
        self._noise_rng.bit_generator.state = _rng_restore(state["rng"]["noise"])
        self._batch_rng.bit_generator.state = _rng_restore(state["rng"]["batch"])
        self.iteration = int(state["iteration"])
        self.total_steps = int(state["total_steps"])
        self.collector.iteration = int(state["collector"]["iteration"])
        self.collector.total_steps = int(state["collector"]["total_steps"])
        self.collector._seed = None


def _rng_state(rng: np.random.Generator) -> dict[str, Any]:
    s = rng.bit_generator.state
    return {"bit_generator": s["bit_generator"], "state": str(s["state"]["state"]),
            "inc": str(s["state"]["inc"]), "has_uint32": s["has_uint32"], "uinteger": s["uinteger"]}


def _rng_restore(d: dict[str, Any]) -> dict[str, Any]:
    return {"bit_generator": d["bit_generator"], "state": {"state": int(d["state"]), "inc": int(d["inc"])},
            "has_uint32": d["has_uint32"], "uinteger": d["uinteger"]}


def run_iterations(agent: Agent, iterations: int | None = None, total_steps: int | None = None,
          callback=None) -> list[dict[str, Any]]:
    """Run ``agent.iterate()`` until ``iterations`` more iterations or ``total_steps`` steps in all."""
    if iterations is None and total_steps is None:
        raise ValueError("give iterations or total_steps")
    stats = []
    start = agent.iteration
    while True:
        if iterations is not None and agent.iteration - start >= iterations:
            break
        if total_steps is not None and agent.total_steps >= total_steps:
            break
        s = agent.iterate()
        stats.append(s)
        if callback is not None:
            callback(agent, s)
    return stats


__all__ = ["Agent", "HistoryItem", "make_env", "run_iterations", "NonFiniteError", "WorkerError"]
