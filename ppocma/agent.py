"""The agent: one class and one loop for PG, PPO and PPO-CMA (paper Alg. 2 and appendix).

Start reading at :meth:`Agent._update`: it is Algorithm 2's lines 6-10, one method per phase, in
the order the paper gives them.  :meth:`Agent.iterate` collects the iteration's N simulator steps
(lines 2-5, :mod:`ppocma.rollouts`, or W collection workers, :mod:`ppocma.workers`) and calls it:

* line 6, :meth:`Agent._train_critic`: the critic, K minibatches of L1 loss on this iteration's
  discounted returns-to-go;
* lines 7-8, :meth:`Agent._advantages`: GAE with the critic just trained, normalised by the std,
  then clipped at 0 or mirrored (:mod:`ppocma.advantages`, ``Config.advantages``);
* with separate networks (PPO-CMA's rank-mu, Sec. 5): line 9, :meth:`Agent._train_variance`, K
  minibatches of Eq. 3 on the last H iterations (:mod:`ppocma.history`) with the mean held fixed;
  then line 10, :meth:`Agent._train_mean`, K minibatches of Eq. 3 on this iteration with the
  variance held fixed, plus the mirrored samples (Sec. 5.2);
* with one joint network (PG, PPO): :meth:`Agent._train_joint`, K minibatches of Eq. 3 or of PPO's
  clipped surrogate (Schulman et al. 2017, Eq. 7).

The losses are in :mod:`ppocma.losses`, the networks and their pretraining in :mod:`ppocma.policy`,
the Adam steps in :mod:`ppocma.optim`, the agent's state in :mod:`ppocma.agent_state`.  With
``record=True`` each iteration appends a plain-array entry to :attr:`Agent.trace` (fields in
:mod:`ppocma.records`): the samples, their advantages, the mirrored samples with their weights, and
the policy's mean and covariance at the probe states after every minibatch step.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from . import problems  # noqa: F401  (problems registers the quadratic's env id)
from .advantages import advantage_weights, gae, returns_to_go
from .agent_state import agent_state, load_agent_state, restore, snapshot
from .config import Config
from .history import History, HistoryItem, HistoryView
from .losses import entropy, mirror, pg_loss, ppo_clip_loss
from .optim import AdamSteps, adam
from .policy import GaussianPolicy, SkipMLP, chunk_bounds, forward_in_chunks, gaussian_log_prob, make_network, \
    pretrain_initial
from .records import PHASE_JOINT, PHASE_MEAN, PHASE_VARIANCE, MinibatchSteps, Trace, policy_meta
from .rollouts import Batch, Collector, NonFiniteError, NumpyPolicy, check_env
from .scaling import ObsScaler
from .workers import Pool, WorkerError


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


def _set_threads(threads: int | None) -> None:
    if threads is not None and (not isinstance(threads, (int, np.integer)) or isinstance(threads, bool)
                                or threads < 1):
        raise ValueError(f"threads must be a whole number >= 1 or None, got {threads!r}")
    if threads is not None:
        torch.set_num_threads(int(threads))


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
    pretrain:
        Pretrain the policy to the initial distribution (appendix; cached on disk, see
        :func:`ppocma.policy.pretrained`).  ``False`` leaves the freshly initialised weights, for a
        caller that replaces them next (:func:`ppocma.runs.checkpoint.load_agent` loads a checkpoint).
    threads:
        Torch's intra-op threads, set when the agent is built: 1 by default, since these small
        networks run fastest on one, and more threads spin-wait on a busy machine (ten times the
        CPU).  ``torch.set_num_threads`` is process-wide, so this sets it for the whole process;
        ``None`` leaves it as it is.  Not a :class:`~ppocma.config.Config` field: it changes the
        last bits of the sums, not the method (``ppocma train --threads`` records it per run).
    """

    def __init__(
        self,
        env: str | gym.Env,
        config: Config,
        seed: int = 0,
        record: bool = False,
        probe_states: np.ndarray | None = None,
        workers: int = 1,
        pretrain: bool = True,
        threads: int | None = 1,
    ):
        _set_threads(threads)  # process-wide (see the docstring)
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
        self.noise_rng = np.random.default_rng([self.seed, 1])
        self.batch_rng = np.random.default_rng([self.seed, 2])
        self.collector = Collector(self.env, c.action_repeat, seed=self.seed)
        self.env.action_space.seed(self.seed)
        self.workers = int(workers)
        self._pool = None
        self.worker_states: list[dict[str, str]] | None = None  # None: the workers' seeds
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
        self.critic_initialized = not isinstance(self.critic, SkipMLP)
        self.pretrain_steps_taken = (pretrain_initial(self.policy, c, self.seed, self.init_mean, self.init_std,
                                                      self.batch_rng) if pretrain else 0)
        self._optimizers: dict[str, torch.optim.Adam] | None = None  # built on first use: see optimizers
        self._optimizer_states: dict[str, dict] | None = None  # loaded before the optimisers existed
        self.adam = AdamSteps()
        self.history = History(c.history_len)

        self.iteration = 0
        self.total_steps = 0
        self.record = bool(record)
        if probe_states is None:
            probe_states = np.asarray(self.env.reset(seed=self.seed)[0], dtype=np.float64)[None]
        self.probe_states = np.atleast_2d(np.asarray(probe_states, dtype=np.float64))
        if self.probe_states.shape[1] != self.obs_dim:
            raise ValueError(f"probe_states must have {self.obs_dim} columns, got {self.probe_states.shape[1]}")
        self.trace = Trace("policy", meta=policy_meta(self.env, c, self.seed, self.low, self.high, self.init_mean,
                                                      self.init_std)) if self.record else None

    @property
    def optimizers(self) -> dict[str, torch.optim.Adam]:
        """The Adam optimiser of each network by role ("critic", and "mean" and "var" or "joint").

        Built on first use, because building the first one imports ``torch._dynamo`` (about 1.7 CPU s),
        which an agent loaded only to act (``ppocma evaluate``, the viewers) never needs; a state that
        :meth:`load_optimizers` received before then is loaded into them as they are built."""
        if self._optimizers is None:
            c, p = self.config, self.policy
            groups = ({"mean": p.mean_parameters(), "var": p.var_parameters()} if c.separate_networks
                      else {"joint": p.parameters()})
            self._optimizers = {"critic": adam(self.critic.parameters(), c.learning_rate),
                                **{k: adam(v, c.learning_rate) for k, v in groups.items()}}
            if self._optimizer_states is not None:
                self.load_optimizers(self._optimizer_states)
        return self._optimizers

    def load_optimizers(self, states: dict[str, dict]) -> None:
        """Load each optimiser's ``state_dict`` (by role), now or, if none is built yet, when it is.

        The agent takes copies: ``Adam.load_state_dict`` keeps the given moment tensors and updates
        them in place, so two agents loaded from one state would otherwise train each other's."""
        states = copy.deepcopy({k: states[k] for k in states})
        if self._optimizers is None:
            self._optimizer_states = states
            return
        for k, o in self._optimizers.items():
            o.load_state_dict(states[k])
        self._optimizer_states = None
        self.adam.forget()  # the optimisers' state tensors were replaced

    def _optimizer(self, role: str) -> torch.optim.Adam:
        if role not in self.optimizers:
            raise AttributeError(f"this agent has no {role!r} optimiser (it has {sorted(self.optimizers)})")
        return self.optimizers[role]

    opt_critic = property(lambda self: self._optimizer("critic"), doc="The critic's Adam.")
    opt_mean = property(lambda self: self._optimizer("mean"), doc="The mean network's Adam (separate networks).")
    opt_var = property(lambda self: self._optimizer("var"), doc="The variance network's Adam (separate networks).")
    opt_joint = property(lambda self: self._optimizer("joint"), doc="The joint network's Adam (one network).")

    @property
    def _critic_initialized(self) -> bool:  # the name of earlier versions
        return self.critic_initialized

    # -- the policy and its inputs --------------------------------------------------------------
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
        a = mu if deterministic else mu + std * self.noise_rng.standard_normal(mu.shape)
        a = np.clip(a, self.low, self.high)
        return a[0] if obs.ndim == 1 else a

    def _sample(self, obs: np.ndarray) -> np.ndarray:
        if self.iteration == 0:
            # The authors' code samples the first iteration from the initial Gaussian itself: the
            # observation scaler has seen no data yet, and every method starts from the same samples.
            return self.init_mean + self.init_std * self.noise_rng.standard_normal((obs.shape[0], self.act_dim))
        mu, std = self._collect_policy.mean_std(obs)  # NumPy copy of the networks (rollouts.py)
        return mu + std * self.noise_rng.standard_normal(mu.shape)

    # -- Algorithm 2 ----------------------------------------------------------------------------
    def iterate(self) -> dict[str, Any]:
        """One iteration of Algorithm 2; returns its statistics (and records it if recording)."""
        c = self.config
        self._collect_policy = NumpyPolicy(self.policy, self.scaler)  # fixed while collecting
        worker_states = None
        if self._pool is None:  # lines 2-5: episodes to completion until N simulator steps
            batch = self.collector.collect(self._sample, c.iteration_budget)
        else:
            policy = None if self.iteration == 0 else self._collect_policy
            batch, worker_states = self._pool.collect(policy, c.iteration_budget, self.iteration,
                                                      self.worker_states)
            self.collector.iteration += 1
            self.collector.total_steps += batch.sim_steps
        _check_rewards(batch, self.iteration)
        snap = snapshot(self)
        try:
            stats = self._update(batch)
        except NonFiniteError:
            restore(self, snap)
            raise
        if worker_states is not None:
            self.worker_states = worker_states
        self.iteration += 1
        self.total_steps += batch.sim_steps
        stats.update(iteration=self.iteration, total_steps=self.total_steps)
        if self.record:
            self.trace.entries[-1]["iteration"] = np.array(self.iteration)
        return stats

    def _update(self, batch: Batch) -> dict[str, Any]:
        """Algorithm 2, lines 6-10, on the iteration's samples ``batch``."""
        c = self.config
        if self.scaler is not None:
            self.scaler.update(batch.obs)  # the appendix's observation scaling, before any network sees them
        obs_t = self._scaled(batch.obs)
        act_t = torch.as_tensor(batch.actions, dtype=torch.float32)
        critic_in, critic_loss = self._train_critic(batch)               # line 6
        signed, weights = self._advantages(batch, critic_in)             # lines 7-8
        adv_t = torch.as_tensor(weights, dtype=torch.float32)
        steps = MinibatchSteps(self.policy, self._scaled(self.probe_states) if self.record else None,
                               c.separate_networks)
        mirrored = (np.zeros(0, dtype=np.int64), np.zeros((0, self.act_dim)), np.zeros(0))
        if c.separate_networks:  # PPO-CMA's rank-mu (Sec. 5): the variance first, then the mean
            self.history.add(batch.obs, batch.actions, weights, keep_all=c.entropy_weight > 0)
            mu_old = forward_in_chunks(self.policy.mean, len(batch), lambda a, b: obs_t[a:b])
            logvar_new = self._train_variance(obs_t, steps)              # line 9
            if c.advantages == "mirror":                                 # Sec. 5.2
                mirrored = mirror(batch.actions, mu_old.double().numpy(), torch.exp(logvar_new).double().numpy(),
                                  signed)
            self._train_mean(obs_t, act_t, adv_t, logvar_new, mirrored, steps)  # line 10
        else:  # PG (Eq. 3) or PPO (Schulman et al. 2017, Eq. 7): mean and variance in one step
            self._train_joint(obs_t, act_t, adv_t, steps)
        _check_losses(np.asarray(steps.losses), self.iteration)
        if self.record:
            self.trace.entries.append(steps.entry(batch, signed, weights, mirrored, self.probe_states, critic_loss))
        return _iteration_stats(batch, self.mean_std(batch.obs)[1], critic_loss)

    def _train_critic(self, batch: Batch) -> tuple[torch.Tensor, float]:
        """Alg. 2 line 6: K minibatches of L1 loss on discounted returns-to-go (the authors' critic,
        whose inputs are the scaled state and the scaled time in the episode).  Returns the critic's
        inputs and its mean loss."""
        inputs = self._critic_input(batch.obs, batch.time)
        targets = torch.as_tensor(self._returns_to_go(batch), dtype=torch.float32)
        total = 0.0
        for x, target in self._minibatches(inputs.shape[0], lambda i: (inputs[i], targets[i])):
            if not self.critic_initialized:
                self.critic.data_init(x)
                self.critic_initialized = True
            loss = torch.mean(torch.abs(self.critic(x)[:, 0] - target))
            total += self._step(self.opt_critic, loss)
        return inputs, total / self.config.minibatch_steps

    def _advantages(self, batch: Batch, critic_in: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """Alg. 2 lines 7-8: GAE with the critic just trained, then :func:`~ppocma.advantages.
        advantage_weights` (normalised by the std; clipped at 0 and normalised again, mirrored, or
        signed).  Returns (signed, weights)."""
        n, c = len(batch), self.config
        # forward_in_chunks: whole-batch results without the whole batch's activations
        v = forward_in_chunks(self.critic, n, lambda a, b: critic_in[a:b])[:, 0].double().numpy()
        v_next = forward_in_chunks(self.critic, n, lambda a, b: self._critic_input(
            batch.next_obs[a:b], batch.time[a:b] + 1))[:, 0].double().numpy()
        return advantage_weights(self._gae(batch, v, v_next), c.advantages, c.normalize_advantages,
                                 c.center_advantages)

    def _train_variance(self, obs_t: torch.Tensor, steps: MinibatchSteps) -> torch.Tensor:
        """Alg. 2 line 9: K minibatches of Eq. 3 on the last H iterations, the mean held fixed (rank-mu,
        Sec. 5; the history approximates the evolution path, Sec. 5.1).  Returns the new log-variance
        at this iteration's states."""
        view, mu = self._history_tensors()
        m = min(self.config.minibatch_size, view.total)
        draws = [view.draw(self.batch_rng, m) for _ in range(self.config.minibatch_steps)]
        for obs, act, adv, mu_i in _gathered(draws, lambda i: (*view.rows(i), mu[torch.from_numpy(i)])):
            steps.add(PHASE_VARIANCE, self._variance_step(obs, act, adv, mu_i))
        return forward_in_chunks(self.policy.logvar, obs_t.shape[0], lambda a, b: obs_t[a:b])

    def _history_tensors(self) -> tuple[HistoryView, torch.Tensor]:
        """The last H iterations (states scaled with the current k) and the current mean at every
        one of their rows, held fixed through the variance phase."""
        view = self.history.view(None if self.scaler is None else self.scaler.scale, self.obs_dim, self.act_dim)
        return view, forward_in_chunks(self.policy.mean, view.total, view.range)

    def _variance_step(self, obs: torch.Tensor, act: torch.Tensor, adv: torch.Tensor, mu: torch.Tensor) -> float:
        """One variance minibatch from the history (the authors' draws, :meth:`HistoryView.draw`):
        Eq. 3 with the mean held fixed, minus the entropy bonus if any.  A draw of a dropped row
        reads weight 0, as its row had."""
        c = self.config
        logvar = self.policy.logvar(obs)
        loss = pg_loss(act, mu, logvar, adv)
        if c.entropy_weight > 0:
            loss = loss - c.entropy_weight * entropy(logvar)
        return self._step(self.opt_var, loss)

    def _train_mean(self, obs_t: torch.Tensor, act_t: torch.Tensor, adv_t: torch.Tensor, logvar: torch.Tensor,
                    mirrored: tuple, steps: MinibatchSteps) -> None:
        """Alg. 2 line 10: K minibatches of Eq. 3 on this iteration, the variance held fixed at its new
        value; with mirroring (Sec. 5.2) each minibatch adds the loss of its samples' mirror images
        ``2 mu - a`` with weights ``-A psi`` (zero weight for samples with A >= 0)."""
        m_act, m_w = torch.zeros_like(act_t), torch.zeros(obs_t.shape[0])
        if self.config.advantages == "mirror":
            idx = torch.as_tensor(mirrored[0])
            m_act[idx] = torch.as_tensor(mirrored[1], dtype=torch.float32)
            m_w[idx] = torch.as_tensor(mirrored[2], dtype=torch.float32)
        rows = (obs_t, act_t, adv_t, logvar, m_act, m_w)
        for obs, act, adv, lv, m_a, m_adv in self._minibatches(obs_t.shape[0], lambda i: [x[i] for x in rows]):
            mu = self.policy.mean(obs)
            loss = pg_loss(act, mu, lv, adv)
            if self.config.advantages == "mirror":
                loss = loss + pg_loss(m_a, mu, lv, m_adv)
            steps.add(PHASE_MEAN, self._step(self.opt_mean, loss))

    def _train_joint(self, obs_t: torch.Tensor, act_t: torch.Tensor, adv_t: torch.Tensor,
                     steps: MinibatchSteps) -> None:
        """One joint network (PG, PPO, and the no-rank-mu ablation): K minibatches of PPO's clipped
        surrogate (Schulman et al. 2017, Eq. 7) against the policy before the update, or of the
        policy gradient Eq. 3; minus the entropy bonus if any."""
        c = self.config
        mu0, logvar0 = forward_in_chunks(self.policy, obs_t.shape[0], lambda a, b: obs_t[a:b])
        logp_old = gaussian_log_prob(act_t, mu0, logvar0)
        rows = (obs_t, act_t, adv_t, logp_old)
        for obs, act, adv, lp_old in self._minibatches(obs_t.shape[0], lambda i: [x[i] for x in rows]):
            mu, logvar = self.policy(obs)
            if c.ppo_clip:
                loss = ppo_clip_loss(act, mu, logvar, adv, lp_old, c.clip_eps)
            else:
                loss = pg_loss(act, mu, logvar, adv)
            if c.entropy_weight > 0:
                loss = loss - c.entropy_weight * entropy(logvar)
            steps.add(PHASE_JOINT, self._step(self.opt_joint, loss))

    # -- pieces of the update -----------------------------------------------------------------
    def _minibatch(self, n: int) -> np.ndarray:
        """M indices drawn with replacement (at most n, as in the authors' code)."""
        return self.batch_rng.integers(0, n, size=min(self.config.minibatch_size, n))

    def _minibatches(self, n: int, gather):
        """The K minibatches of a phase: ``gather(index)`` of each one's :meth:`_minibatch` draw,
        every draw made first (the same draws in the same order: nothing else draws in between)."""
        return _gathered([self._minibatch(n) for _ in range(self.config.minibatch_steps)], gather)

    def _step(self, opt: torch.optim.Optimizer, loss: torch.Tensor) -> float:
        """One Adam step of ``opt`` on ``loss`` (:class:`~ppocma.optim.AdamSteps`); the loss."""
        return self.adam(opt, loss)

    def _returns_to_go(self, batch: Batch) -> np.ndarray:
        return returns_to_go(batch, self.config.gamma)

    def _gae(self, batch: Batch, v: np.ndarray, v_next: np.ndarray) -> np.ndarray:
        return gae(batch, v, v_next, self.config.gamma, self.config.gae_lambda)

    # -- workers and checkpoints ----------------------------------------------------------------
    def close(self) -> None:
        """Stop the collection workers (if W > 1); a later :meth:`iterate` starts them again."""
        if self._pool is not None:
            self._pool.close()

    @property
    def worker_pids(self) -> list[int]:
        """Process ids of the collection workers, in worker order (empty if W = 1 or not started)."""
        return [] if self._pool is None else self._pool.pids

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume (:func:`ppocma.agent_state.agent_state`); only tensors, numbers,
        strings, lists and dicts, so ``torch.load(weights_only=True)`` reads it."""
        return agent_state(self)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output; a mismatching config or shape raises ``ValueError``."""
        load_agent_state(self, state)


GATHER_ROWS = 8192
"""At most this many rows of a phase's minibatches are gathered in one indexing operation."""


def _gathered(draws: list[np.ndarray], gather):
    """``gather(draw)`` for each draw in turn, the rows of a block of draws gathered at once
    (:data:`GATHER_ROWS`) and handed out as consecutive row blocks of it: the same numbers, with one
    indexing operation per tensor and block instead of per tensor and step.  Each block of a step
    starts on a 64-byte boundary, as a tensor of its own does (so the matrix kernels see what they
    would see); a shape whose blocks would not is gathered a step at a time."""
    first = gather(draws[0])
    yield first
    m = draws[0].size
    aligned = all(t.numel() * t.element_size() % 64 == 0 for t in first)
    per = max(1, GATHER_ROWS // m) if aligned else 1
    for s in range(1, len(draws), per):
        block = draws[s:s + per]
        if len(block) == 1:
            yield gather(block[0])
        else:
            yield from zip(*(t.split(m) for t in gather(np.concatenate(block))))


def _check_rewards(batch: Batch, iteration: int) -> None:
    bad = ~np.isfinite(batch.rewards)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise NonFiniteError(
            f"iteration {iteration + 1}: {int(bad.sum())} of {bad.size} rewards are NaN or infinite "
            f"(first at decision {first}). Rewards must be finite; the agent was not updated."
        )


def _check_losses(step_loss: np.ndarray, iteration: int) -> None:
    if not np.all(np.isfinite(step_loss)):
        bad = int(np.sum(~np.isfinite(step_loss)))
        raise NonFiniteError(f"iteration {iteration + 1}: {bad} of {step_loss.size} minibatch losses "
                             "were NaN or infinite; the agent was restored to its state before the update")


def _iteration_stats(batch: Batch, std_after: np.ndarray, critic_loss: float) -> dict[str, Any]:
    return {
        "sim_steps": batch.sim_steps,
        "episodes": int(batch.episode_returns.size),
        "mean_return": float(np.mean(batch.episode_returns)),
        "median_return": float(np.median(batch.episode_returns)),
        "mean_reward": float(np.mean(batch.rewards)),
        "policy_std": float(np.mean(std_after)),
        "critic_loss": critic_loss,
    }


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
