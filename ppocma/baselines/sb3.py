"""Stable-Baselines3's PPO as method ``sb3-ppo``: an outside, well-tuned baseline in our run directories.

    ppocma train --method sb3-ppo --env Humanoid-v5 --steps 5e6 --seed 0 --out runs/h-sb3-0
    ppocma train --out runs/h-sb3-0 --resume
    ppocma evaluate runs/h-sb3-0 --episodes 10

Imported only when the method is ``sb3-ppo`` (``ppocma train`` hands the whole command over here),
so ``import ppocma`` and every other command never import Stable-Baselines3, an optional extra
(``pip install ppocma[baselines]``).

**Settings.**  rl-zoo3's tuned PPO hyperparameters for the task (:data:`ZOO_PPO`, transcribed from
its ``ppo.yml``; its MuJoCo entries are for the v4 ids (v2 for the pendulums and Reacher) and apply
here to the same task's v5 id), otherwise SB3's PPO constructor defaults with VecNormalize (the
``&mujoco-defaults`` anchor of the same file, which is what its Ant-v4 entry is).  ``run.json``
records which (``hyperparameters``: source, entry, file and version).  As in rl-zoo3's
``ExpManager``: ``normalize: true`` wraps the training envs in ``VecNormalize`` (observations and
rewards, with the algorithm's gamma for the reward's running return), ``policy: MlpPolicy``, envs
from ``make_vec_env(env_id, n_envs, seed)`` (a ``Monitor`` on each, in a ``DummyVecEnv``).

**What is logged.**  ``progress.csv`` has our columns.  ``iteration`` is SB3's iteration (one rollout
of ``n_steps * n_envs`` simulator steps and its ``n_epochs`` of minibatch updates), ``total_steps``
SB3's ``num_timesteps`` (one per ``env.step``, as our simulator steps), ``mean_return`` and
``median_return`` those of the training episodes that ended in the window (the Monitor's
undiscounted returns of the raw rewards, before VecNormalize), ``policy_std`` the mean of
``exp(log_std)`` after the update, ``critic_loss`` SB3's ``train/value_loss`` (MSE on the normalised
returns, not our L1 on raw ones: do not compare the two).  A window is the rollouts since the last
row up to the first in which an episode ended; a rollout in which none ended (Humanoid's 512-step
rollouts against 1000-step episodes) adds its steps to the next row, so every row has a return
and ``row_at(rows, 1e6)`` means what it means for our methods.  As our iterations run their
episodes to completion, a run goes on past ``--steps`` until the window that reached it has an
episode (at most one episode's steps more), so ``row_at(rows, steps)`` is its last row.

**Checkpoints** are our format, ``{"agent", "env_id", "meta"}`` in ``checkpoint.pt``, loading with
``torch.load(..., weights_only=True)``; SB3's own ``.zip`` and VecNormalize's ``.pkl`` are pickles
that cannot.  ``agent`` holds the policy's and optimiser's state dicts, VecNormalize's running
statistics, the rollout position (last observation, episode starts, step and update counters),
the global RNG states SB3 draws from (torch, NumPy, Python) and, per env, the Monitor's episode
lists, the TimeLimit's step count, the env's RNG and, for MuJoCo envs, every fixed-size array of
``MjData`` (the episode in progress).  ``--resume`` therefore continues exactly: the resumed log
repeats the uninterrupted run's rows (tested on InvertedPendulum-v5).  For a non-MuJoCo env the
episodes in progress cannot be saved; a resume then resets the envs and run.json says so.
As for our methods, a resume continues only the checkpoint's own log and ``run.json``: each
checkpoint records the SHA-256 of the log rows it was written after (``meta["log"]``,
:func:`ppocma.runs.progress.check_log_digest`) and the run id that ``run.json`` holds, and a
``run.json`` whose env, seed or settings are not the checkpoint's is refused, naming each.
A checkpoint is written after a row at most every ``checkpoint_seconds`` (5 s) and at the end;
rows logged after the last checkpoint are dropped by ``--resume`` and logged again identically.
"""

from __future__ import annotations

import json
import math
import random
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from ppocma.baselines import OPTIONS, SB3_PPO
from ppocma.runs.checkpoint import (
    RUN_FORMAT,
    env_rng_state,
    payload_sha256,
    read_checkpoint,
    set_env_rng_state,
    write_failure,
)
from ppocma.runs.evaluation import episode_returns, evaluation_doc, run_episodes
from ppocma.runs.options import command_line, train_options
from ppocma.runs.progress import ProgressLog, RunClock, check_log_digest, read_progress
from ppocma.runs.provenance import commit, machine, now
from ppocma.runs.rundir import (
    CHECKPOINT,
    PROGRESS,
    RUN_JSON,
    CheckpointError,
    existing_run,
    new_run_id,
    refuse_existing,
)
from ppocma.runs.train import RunWriteError, raise_swallowed_interrupt
from ppocma.utils.fileio import atomic_path, atomic_write, describe_os_error

METHOD = SB3_PPO

# --- hyperparameters ------------------------------------------------------------------------------

ZOO_VERSION = "2.9.2"
ZOO_FILE = "rl_zoo3/hyperparams/ppo.yml"

_RELU_256 = {"log_std_init": -2, "ortho_init": False, "activation_fn": "ReLU",
             "net_arch": {"pi": [256, 256], "vf": [256, 256]}}

# Transcribed from rl-zoo3 2.9.2, rl_zoo3/hyperparams/ppo.yml, section "=== Mujoco Envs ===" (the
# entries not commented out there; n_timesteps and policy: 'MlpPolicy' left out, since --steps sets the
# first and every entry has the second).  task -> (the file's entry, its settings).
ZOO_PPO: dict[str, tuple[str, dict[str, Any]]] = {
    # "Ant-v4: &mujoco-defaults": SB3's defaults with VecNormalize (its tuned Ant entry is commented out)
    "Ant": ("Ant-v4", {"normalize": True}),
    "Swimmer": ("Swimmer-v4", {"normalize": True, "gamma": 0.9999, "n_envs": 4, "n_steps": 1024,
                               "batch_size": 256, "learning_rate": 6e-4, "gae_lambda": 0.98}),
    "HalfCheetah": ("HalfCheetah-v4", {
        "normalize": True, "n_envs": 1, "batch_size": 64, "n_steps": 512, "gamma": 0.98,
        "learning_rate": 2.0633e-05, "ent_coef": 0.000401762, "clip_range": 0.1, "n_epochs": 20,
        "gae_lambda": 0.92, "max_grad_norm": 0.8, "vf_coef": 0.58096, "policy_kwargs": _RELU_256}),
    "Hopper": ("Hopper-v4", {
        "normalize": True, "n_envs": 1, "batch_size": 32, "n_steps": 512, "gamma": 0.999,
        "learning_rate": 9.80828e-05, "ent_coef": 0.00229519, "clip_range": 0.2, "n_epochs": 5,
        "gae_lambda": 0.99, "max_grad_norm": 0.7, "vf_coef": 0.835671, "policy_kwargs": _RELU_256}),
    "Humanoid": ("Humanoid-v4", {
        "normalize": True, "n_envs": 1, "batch_size": 256, "n_steps": 512, "gamma": 0.95,
        "learning_rate": 3.56987e-05, "ent_coef": 0.00238306, "clip_range": 0.3, "n_epochs": 5,
        "gae_lambda": 0.9, "max_grad_norm": 2, "vf_coef": 0.431892, "policy_kwargs": _RELU_256}),
    "InvertedDoublePendulum": ("InvertedDoublePendulum-v2", {
        "normalize": True, "n_envs": 1, "batch_size": 512, "n_steps": 128, "gamma": 0.98,
        "learning_rate": 0.000155454, "ent_coef": 1.05057e-06, "clip_range": 0.4, "n_epochs": 10,
        "gae_lambda": 0.8, "max_grad_norm": 0.5, "vf_coef": 0.695929}),
    "InvertedPendulum": ("InvertedPendulum-v2", {
        "normalize": True, "n_envs": 1, "batch_size": 64, "n_steps": 32, "gamma": 0.999,
        "learning_rate": 0.000222425, "ent_coef": 1.37976e-07, "clip_range": 0.4, "n_epochs": 5,
        "gae_lambda": 0.9, "max_grad_norm": 0.3, "vf_coef": 0.19816}),
    "Reacher": ("Reacher-v2", {
        "normalize": True, "n_envs": 1, "batch_size": 32, "n_steps": 512, "gamma": 0.9,
        "learning_rate": 0.000104019, "ent_coef": 7.52585e-08, "clip_range": 0.3, "n_epochs": 5,
        "gae_lambda": 1.0, "max_grad_norm": 0.9, "vf_coef": 0.950368}),
    "Walker2d": ("Walker2d-v4", {
        "normalize": True, "n_envs": 1, "batch_size": 32, "n_steps": 512, "gamma": 0.99,
        "learning_rate": 5.05041e-05, "ent_coef": 0.000585045, "clip_range": 0.1, "n_epochs": 20,
        "gae_lambda": 0.95, "max_grad_norm": 1, "vf_coef": 0.871923}),
}

# SB3 2.9.2's PPO constructor defaults (stable_baselines3/ppo/ppo.py), which follow the PPO paper's
# MuJoCo settings, and MlpPolicy's (net_arch 64-64, tanh, orthogonal init, log_std_init 0).
SB3_DEFAULTS: dict[str, Any] = {
    "n_envs": 1, "learning_rate": 3e-4, "n_steps": 2048, "batch_size": 64, "n_epochs": 10, "gamma": 0.99,
    "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5,
    "normalize": False, "policy_kwargs": {},
}
FALLBACK = {"normalize": True}
"""For a task without an entry: the file's ``&mujoco-defaults`` anchor (SB3's defaults, VecNormalize)."""

OPTION_MAP = OPTIONS[SB3_PPO]
"""ppocma train option -> SB3 PPO argument, for the options with an equivalent."""
# ppocma train's other options are our agent's, with none in SB3: H, K (SB3 runs n_epochs over the
# rollout instead), action repeat (SB3 repeats nothing), centring (SB3 always centres and scales its
# advantages), network and obs scaler (the zoo's policy_kwargs and VecNormalize stand for them)
REFUSED = tuple(o for o in train_options() if o not in OPTION_MAP)  # --H, --workers, ...


def _task(env_id: str) -> str | None:
    """``Humanoid`` for ``Humanoid-v5`` or ``Humanoid-v4``: the v5 tasks are the zoo's v4 (and v2) ones."""
    name, _, version = env_id.rpartition("-v")
    return name if name in ZOO_PPO and version in ("4", "5") else None


def hyperparameters(env_id: str, overrides: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(settings, source)`` for ``env_id``: rl-zoo3's entry for the task, or the defaults, with ``overrides``.

    ``settings`` are SB3 PPO arguments plus ``n_envs`` and ``normalize``; ``source`` says where they
    come from (recorded in run.json).  ``overrides`` are SB3 argument names (see :data:`OPTION_MAP`).
    """
    task = _task(env_id)
    if task is not None:
        entry, values = ZOO_PPO[task]
        source = {"source": "rl-zoo3", "entry": entry, "file": ZOO_FILE, "version": f"rl-zoo3 {ZOO_VERSION}",
                  "note": f"rl-zoo3's {entry} settings applied to {env_id}"
                          + (" (the file's &mujoco-defaults anchor: SB3's defaults with VecNormalize)"
                             if task == "Ant" else " (tuned)")}
    else:
        values = FALLBACK
        source = {"source": "sb3-defaults", "entry": None, "file": "stable_baselines3/ppo/ppo.py",
                  "version": f"stable-baselines3 {stable_baselines3.__version__}",
                  "note": f"no rl-zoo3 entry for {env_id}: SB3's PPO defaults with VecNormalize, as the "
                          f"&mujoco-defaults anchor of {ZOO_FILE} (rl-zoo3 {ZOO_VERSION})"}
    settings = {**SB3_DEFAULTS, **json.loads(json.dumps(values))}
    overrides = dict(overrides or {})
    if "n_steps" in overrides:  # --N is simulator steps per iteration, over all n_envs envs
        n_envs, total = settings["n_envs"], int(overrides["n_steps"])
        if total % n_envs:
            raise ValueError(f"--N {total}: sb3-ppo on {env_id} runs {n_envs} envs, so --N (steps per "
                             f"iteration, n_steps * n_envs) must be a multiple of {n_envs}")
        overrides["n_steps"] = total // n_envs
    if overrides:
        settings.update(overrides)
        source["overrides"] = overrides
    if settings["n_steps"] * settings["n_envs"] < 2:
        raise ValueError("sb3-ppo needs at least 2 steps per iteration (SB3 normalises the advantages)")
    return settings, source


def options_from_args(args) -> dict[str, Any]:
    """SB3 arguments from ``ppocma train``'s options; refuses those without an SB3 equivalent."""
    refused = [o for o in REFUSED if getattr(args, o, None) is not None]
    if refused:
        names = ", ".join("--" + o.replace("_", "-") for o in refused)
        raise ValueError(f"{names}: no such setting in SB3's PPO, so --method {METHOD} refuses it. Allowed: "
                         + ", ".join(f"--{o.replace('_', '-')} (SB3's {a}" + (", steps over all envs" if o == "N" else "")
                                     + ")" for o, a in OPTION_MAP.items()))
    return {a: getattr(args, o) for o, a in OPTION_MAP.items() if getattr(args, o, None) is not None}


# --- building a model -----------------------------------------------------------------------------

def _policy_kwargs(settings: dict[str, Any]) -> dict[str, Any]:
    kw = dict(settings.get("policy_kwargs") or {})
    if "activation_fn" in kw:
        kw["activation_fn"] = getattr(torch.nn, kw["activation_fn"])
    return kw


def build(env_id: str, settings: dict[str, Any], seed: int) -> PPO:
    """The model and envs rl-zoo3 would build (``make_vec_env``, VecNormalize, ``PPO("MlpPolicy")``)."""
    import gymnasium as gym

    from ppocma.agent import make_env

    probe = make_env(env_id)  # a clear error for an unknown id
    space = probe.action_space
    probe.close()
    if not isinstance(space, gym.spaces.Box):
        raise ValueError(f"env {env_id!r} has a {type(space).__name__} action space; {METHOD}, like ppocma's "
                         "methods, needs a Box (continuous) one")
    venv = make_vec_env(env_id, n_envs=int(settings["n_envs"]), seed=seed, vec_env_cls=DummyVecEnv)
    if settings["normalize"]:
        venv = VecNormalize(venv, gamma=settings["gamma"])  # rl-zoo3 passes the algorithm's gamma
    ppo_args = {k: v for k, v in settings.items() if k not in ("n_envs", "normalize", "policy_kwargs")}
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, policy_kwargs=_policy_kwargs(settings),
                **ppo_args)
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's records are read, not printed
    return model


def _monitors(model: PPO) -> list[Monitor]:
    return [e for e in model.get_env().envs]  # make_vec_env puts a Monitor outermost on each env


def _inner(env, cls):
    while env is not None:
        if isinstance(env, cls):
            return env
        env = getattr(env, "env", None)
    return None


_MJ_SKIP = ("efc_", "iefc_", "map_efc", "map_iefc")  # sized by this step's constraints; recomputed by mj_step


def _mjdata(env) -> Any:
    data = getattr(env.unwrapped, "data", None)
    return data if data is not None and type(data).__name__ == "MjData" else None


# --- state, as tensors and plain data (weights_only-safe) -----------------------------------------

def _np_state() -> dict[str, Any]:
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
            "has_gauss": int(has_gauss), "cached": float(cached)}


def _set_np_state(s: dict[str, Any]) -> None:
    np.random.set_state((s["name"], s["keys"].numpy().astype(np.uint32), s["pos"], s["has_gauss"], s["cached"]))


def _tensor(a) -> torch.Tensor:
    return torch.from_numpy(np.array(a, copy=True))


def _env_state(env) -> dict[str, Any]:
    import gymnasium as gym

    monitor = env
    limit = _inner(env, gym.wrappers.TimeLimit)
    state: dict[str, Any] = {
        "monitor": {"rewards": [float(r) for r in monitor.rewards], "needs_reset": bool(monitor.needs_reset),
                    "episode_returns": [float(r) for r in monitor.episode_returns],
                    "episode_lengths": [int(n) for n in monitor.episode_lengths],
                    "episode_times": [float(t) for t in monitor.episode_times],
                    "total_steps": int(monitor.total_steps)},
        "elapsed_steps": None if limit is None else int(limit._elapsed_steps),
        "rng": env_rng_state(env),
        "mjdata": None,
    }
    data = _mjdata(env)
    if data is not None:
        arrays = {"time": torch.tensor(float(data.time), dtype=torch.float64)}
        for name in dir(data):
            if name.startswith("_") or name.startswith(_MJ_SKIP):
                continue
            value = getattr(data, name, None)
            if isinstance(value, np.ndarray):
                arrays[name] = _tensor(value)
        state["mjdata"] = arrays
    return state


def _set_env_state(env, state: dict[str, Any]) -> bool:
    """Restore :func:`_env_state`; False when the episode in progress could not be (not MuJoCo)."""
    import gymnasium as gym

    m = state["monitor"]
    env.episode_returns, env.episode_lengths = list(m["episode_returns"]), list(m["episode_lengths"])
    env.episode_times, env.total_steps = list(m["episode_times"]), m["total_steps"]
    set_env_rng_state(env, state["rng"])
    data = _mjdata(env)
    if data is None or state["mjdata"] is None:
        return False
    env.rewards, env.needs_reset = list(m["rewards"]), m["needs_reset"]
    limit = _inner(env, gym.wrappers.TimeLimit)
    if limit is not None and state["elapsed_steps"] is not None:
        limit._elapsed_steps = state["elapsed_steps"]
    for name, value in state["mjdata"].items():
        if name == "time":
            data.time = float(value)
            continue
        target = getattr(data, name)
        if target.shape != tuple(value.shape):
            raise ValueError(f"MjData.{name} has shape {target.shape}, the checkpoint's {tuple(value.shape)}")
        target[...] = value.numpy()
    return True


def state_dict(model: PPO, iteration: int, window_start: list[int]) -> dict[str, Any]:
    """Everything :func:`load_state_dict` needs to continue ``model`` exactly (tensors and plain data)."""
    vn = model.get_vec_normalize_env()
    state: dict[str, Any] = {
        "policy": model.policy.state_dict(), "optimizer": model.policy.optimizer.state_dict(),
        "num_timesteps": int(model.num_timesteps), "n_updates": int(model._n_updates),
        "progress_remaining": float(model._current_progress_remaining), "iteration": int(iteration),
        "window_start": [int(n) for n in window_start],
        "last_obs": _tensor(model._last_obs), "last_episode_starts": _tensor(model._last_episode_starts),
        "last_original_obs": None if model._last_original_obs is None else _tensor(model._last_original_obs),
        "rng": {"torch": torch.get_rng_state(), "numpy": _np_state(), "python": random.getstate()},
        "envs": [_env_state(e) for e in _monitors(model)],
        "vec_normalize": None,
    }
    if vn is not None:
        state["vec_normalize"] = {
            "obs_mean": _tensor(vn.obs_rms.mean), "obs_var": _tensor(vn.obs_rms.var),
            "obs_count": float(vn.obs_rms.count), "ret_mean": _tensor(vn.ret_rms.mean),
            "ret_var": _tensor(vn.ret_rms.var), "ret_count": float(vn.ret_rms.count),
            "returns": _tensor(vn.returns), "old_obs": _tensor(vn.old_obs), "old_reward": _tensor(vn.old_reward)}
    return state


def load_state_dict(model: PPO, state: dict[str, Any]) -> bool:
    """Restore :func:`state_dict` into a model from :func:`build`; False if the envs had to be reset."""
    model.policy.load_state_dict(state["policy"])
    model.policy.optimizer.load_state_dict(state["optimizer"])
    model.num_timesteps, model._n_updates = state["num_timesteps"], state["n_updates"]
    model._current_progress_remaining = state["progress_remaining"]
    venv = model.get_env()
    obs = venv.reset()  # the Monitors and TimeLimits need a reset before their state is overwritten
    vn = model.get_vec_normalize_env()
    raw = vn.get_original_obs() if vn is not None else obs
    if vn is not None:
        v = state["vec_normalize"]
        vn.obs_rms.mean, vn.obs_rms.var, vn.obs_rms.count = v["obs_mean"].numpy(), v["obs_var"].numpy(), v["obs_count"]
        vn.ret_rms.mean, vn.ret_rms.var, vn.ret_rms.count = v["ret_mean"].numpy(), v["ret_var"].numpy(), v["ret_count"]
        vn.returns, vn.old_obs, vn.old_reward = v["returns"].numpy(), v["old_obs"].numpy(), v["old_reward"].numpy()
    exact = all([_set_env_state(e, s) for e, s in zip(_monitors(model), state["envs"])])
    if exact:
        model._last_obs = state["last_obs"].numpy()
        model._last_episode_starts = state["last_episode_starts"].numpy()
        model._last_original_obs = (None if state["last_original_obs"] is None
                                    else state["last_original_obs"].numpy())
    else:  # start fresh episodes from the reset above, normalised with the restored statistics
        if vn is not None:
            vn.old_obs, vn.returns = raw, np.zeros(venv.num_envs)
        model._last_obs = vn.normalize_obs(raw) if vn is not None else obs
        model._last_episode_starts = np.ones(venv.num_envs, dtype=bool)
        model._last_original_obs = raw if vn is not None else None
    torch.set_rng_state(state["rng"]["torch"])
    _set_np_state(state["rng"]["numpy"])
    random.setstate(_to_tuple(state["rng"]["python"]))
    return exact


def _to_tuple(x):
    return tuple(_to_tuple(v) for v in x) if isinstance(x, (list, tuple)) else x


# --- run directories ------------------------------------------------------------------------------

def _run_info(out: Path) -> dict[str, Any]:
    try:
        return json.loads((out / RUN_JSON).read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{out / RUN_JSON}: not readable ({exc}); an {METHOD} run directory "
                                     "holds the run.json written by `ppocma train`") from exc


def load_model(run_dir) -> tuple[PPO, dict[str, Any], bool]:
    """``(model, checkpoint, exact)``: the model of an ``sb3-ppo`` run directory at its checkpoint.

    ``exact`` is False when the envs' episodes in progress could not be restored (non-MuJoCo env).
    Raises :class:`~ppocma.runs.CheckpointError` naming the path for a bad directory; never writes.
    """
    run_dir = Path(run_dir)
    ck = read_checkpoint(run_dir)
    path = run_dir / CHECKPOINT
    if ck["meta"].get("method") != METHOD:
        raise CheckpointError(f"{path}: a {ck['meta'].get('method')!r} checkpoint, not an {METHOD} one")
    try:
        settings, seed = ck["meta"]["settings"], int(ck["meta"]["seed"])
        model = build(str(ck["env_id"]), settings, seed)
        exact = load_state_dict(model, ck["agent"])
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
        raise CheckpointError(f"{path}: incompatible {METHOD} checkpoint ({type(exc).__name__}: {exc}); "
                                     "expected one written by this version of `ppocma train`") from exc
    return model, ck, exact


def _save(model: PPO, out: Path, env_id: str, iteration: int, window_start: list[int], meta: dict[str, Any]) -> None:
    payload = {"agent": state_dict(model, iteration, window_start), "env_id": env_id,
               "meta": {**meta, "format": RUN_FORMAT, "method": METHOD, "iteration": int(iteration),
                        "total_steps": int(model.num_timesteps)}}
    payload["sha256"] = payload_sha256(payload)
    with atomic_path(out / CHECKPOINT, durable=True) as tmp:
        try:
            torch.save(payload, tmp)
        except RuntimeError as exc:  # torch's zip writer on a full disk (ppocma.runs.checkpoint.write_failure)
            raise write_failure(out / CHECKPOINT, exc) from exc


def train_run(out, env_id: str | None = None, seed: int | None = None, steps: int | None = None,
              overrides: dict[str, Any] | None = None, resume: bool = False, progress: bool = True,
              command: Sequence[str] | None = None, checkpoint_seconds: float = 5.0,
              callback: Callable[[PPO, dict[str, Any]], None] | None = None) -> PPO:
    """Train SB3's PPO to ``steps`` simulator steps, logging a row per window (see the module docstring).

    The same contract as :func:`ppocma.runs.train_run`: a new run needs ``env_id`` and ``steps`` and
    an empty ``out``; ``resume=True`` continues the run in ``out`` (``steps`` may raise its budget;
    ``env_id``/``seed``/``overrides`` must be None or equal the run's).  Bad input raises
    ``ValueError`` before anything is written.  ``callback(model, row)`` runs after each row.  The
    process holds the run directory's lock (:class:`ppocma.runs.rundir.RunLock`) throughout, as our
    methods' runs do, so a second writer fails at once naming this one's PID.
    """
    from ppocma.runs import rundir

    out = Path(out)
    if resume and not out.is_dir():
        raise CheckpointError(f"{out}: no run to resume (no such directory); start one without --resume")
    if resume:
        rundir.refuse_if_busy(out)
    else:
        refuse_existing(out)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        with rundir.RunLock(out):
            return _train_run_locked(out, env_id, seed, steps, overrides, resume, progress, command,
                                     checkpoint_seconds, callback)
    finally:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()


def _check_provenance(out: Path, info: dict[str, Any], ck: dict[str, Any]) -> None:
    """Refuse a run.json that does not describe the checkpoint's run (its run id, env, method, seed or
    settings differ), as :func:`ppocma.runs.train_run` does: a resume would continue under a false
    provenance, which the sweep and ship read.  Runs from before the run id have none on either side."""
    meta, differ = ck["meta"], []
    if meta.get("run_id") != info.get("run_id"):
        differ.append(f"run id {info.get('run_id')!r} (the checkpoint's: {meta.get('run_id')!r})")
    if info.get("env_id") != ck["env_id"]:
        differ.append(f"env {info.get('env_id')!r} (the checkpoint's: {ck['env_id']!r})")
    if info.get("method") != METHOD:
        differ.append(f"method {info.get('method')!r} (the checkpoint's: {METHOD!r})")
    if info.get("seed") != meta.get("seed"):
        differ.append(f"seed {info.get('seed')!r} (the checkpoint's: {meta.get('seed')!r})")
    mine = info.get("config") if isinstance(info.get("config"), dict) else {}
    theirs = json.loads(json.dumps(meta.get("settings", {})))
    differ += [f"{k} {mine.get(k)!r} (the checkpoint's: {theirs.get(k)!r})" for k in sorted(set(mine) | set(theirs))
               if mine.get(k) != theirs.get(k)]
    if differ:
        raise CheckpointError(f"{out / RUN_JSON}: does not describe the checkpoint's run; its " + ", its ".join(differ)
                              + ". Nothing was changed; put the run's own run.json back, or start a new run")


def _train_run_locked(out: Path, env_id, seed, steps, overrides, resume, progress, command, checkpoint_seconds,
                      callback) -> PPO:
    from tqdm.auto import tqdm

    command = list(command) if command is not None else None
    if resume:
        info = _run_info(out)  # a clear error for a missing run.json before the model is built
        if not isinstance(info, dict):
            raise CheckpointError(f"{out / RUN_JSON}: expected a JSON object written by `ppocma train`")
        model, ck, exact = load_model(out)
        _check_provenance(out, info, ck)
        meta = dict(ck["meta"])
        settings = meta["settings"]
        mismatch = []
        if env_id is not None and env_id != ck["env_id"]:
            mismatch.append(f"env {env_id!r} (the run's is {ck['env_id']!r})")
        if seed is not None and int(seed) != int(meta["seed"]):
            mismatch.append(f"seed {seed} (the run's is {meta['seed']})")
        if overrides:
            asked, _ = hyperparameters(str(ck["env_id"]), overrides)
            mismatch += [f"{k}={asked[k]!r} (the run's: {settings[k]!r})" for k in overrides if asked[k] != settings[k]]
        if mismatch:
            raise ValueError(f"{out}: --resume continues the run as it was started; these differ: "
                             + "; ".join(mismatch) + ". Leave them out, or start a new run with another --out")
        env_id, seed = str(ck["env_id"]), int(meta["seed"])
        if steps is None:
            steps = int(meta.get("steps", model.num_timesteps))
        iteration = int(ck["agent"]["iteration"])
        window_start = list(ck["agent"]["window_start"])
        rows = read_progress(out / PROGRESS)
        keep = [r for r in rows if r["iteration"] <= iteration]
        its = [r["iteration"] for r in keep]
        if its != sorted(set(its)) or (keep and keep[-1]["total_steps"] > model.num_timesteps):
            raise CheckpointError(f"{out / PROGRESS}: its rows do not match the checkpoint at "
                                         f"iteration {iteration} ({model.num_timesteps} steps)")
        check_log_digest(out / PROGRESS, keep, iteration, meta.get("log"))  # a checkpoint from before it: no digest
        log = ProgressLog(out / PROGRESS, keep=keep)
        wall0 = float(meta.get("wall_time", 0.0))
        cpu0 = float(meta.get("cpu_time", math.nan))  # none: begun before cpu_time was logged
        resume_note = {"command": command, "date": now(), "from_iteration": iteration, "steps": int(steps),
                       "commit": commit(), "machine": machine(), "exact": exact}
        if not exact:
            resume_note["note"] = ("not a MuJoCo env: the episodes in progress at the checkpoint were dropped "
                                   "and the envs reset")
    else:
        if existing_run(out):  # made between the check before the lock and the lock
            raise ValueError(f"--out {out} already holds a run; pass --resume to continue it")
        if env_id is None or steps is None:
            raise ValueError("a new run needs env_id and steps")
        if int(steps) < 1:
            raise ValueError(f"steps must be a positive number of simulator steps, got {steps!r}")
        seed = 0 if seed is None else int(seed)
        settings, source = hyperparameters(env_id, overrides)
        model = build(env_id, settings, seed)
        created = not out.exists()
        out.mkdir(parents=True, exist_ok=True)
        run_id = new_run_id()
        info = {"format": RUN_FORMAT, "run_id": run_id, "command": command, "env_id": env_id, "method": METHOD,
                "seed": seed,
                "steps": int(steps), "config": settings, "hyperparameters": source,
                "stable_baselines3": stable_baselines3.__version__, "commit": commit(),
                "date": now(), "machine": machine(), "resumes": []}
        atomic_write(out / RUN_JSON, (json.dumps(info, indent=2) + "\n").encode())
        log = ProgressLog(out / PROGRESS, fresh=True)
        meta = {"settings": settings, "seed": seed, "run_id": run_id}
        wall0, cpu0, iteration, window_start, resume_note = 0.0, 0.0, 0, [0] * len(_monitors(model)), None

        def discard() -> None:
            (out / RUN_JSON).unlink(missing_ok=True)
            if created and not any(out.iterdir()):
                out.rmdir()
    steps = int(steps)
    if steps < 1:
        raise ValueError(f"steps must be a positive number of simulator steps, got {steps!r}")
    meta["steps"] = steps

    # SB3's learn() without its logging: _setup_learn, then collect_rollouts and train per iteration
    _, sb3_callback = model._setup_learn(steps - model.num_timesteps, None, reset_num_timesteps=False,
                                         tb_log_name="PPO")
    sb3_callback.on_training_start(locals(), globals())
    monitors = _monitors(model)
    label = f"{env_id} {METHOD} seed {seed}"
    bar = tqdm(total=steps, initial=min(model.num_timesteps, steps), unit="step", unit_scale=True,
               disable=not progress, desc=label, dynamic_ncols=True, file=sys.stderr)
    start = time.perf_counter()
    clock = RunClock(wall0, cpu0)  # one process: SB3's envs here are a DummyVecEnv
    last_ckpt = start
    saved_at = iteration
    rows_done = 0
    last_row = int(log.keep[-1]["total_steps"]) if log.keep else 0
    # Past the budget until the window that reached it has an episode, as our iterations run their
    # episodes to completion: then row_at(rows, steps) is the last row.  At most one episode more.
    limit = getattr(getattr(model.get_env().envs[0], "spec", None), "max_episode_steps", None)
    overshoot = 0 if limit is None else int(limit) * model.n_envs + model.n_steps * model.n_envs
    try:
        while model.num_timesteps < steps or (last_row < steps and model.num_timesteps < steps + overshoot):
            model.collect_rollouts(model.get_env(), sb3_callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
            iteration += 1
            model._update_current_progress_remaining(model.num_timesteps, steps)
            model.train()
            value_loss = float(model.logger.name_to_value.get("train/value_loss", math.nan))
            model.logger.dump(model.num_timesteps)
            returns = [r for m, n in zip(monitors, window_start) for r in m.episode_returns[n:]]
            wall, cpu = clock.read()
            if returns:
                row = {"iteration": iteration, "total_steps": int(model.num_timesteps),
                       "mean_return": float(np.mean(returns)), "median_return": float(np.median(returns)),
                       "policy_std": float(torch.exp(model.policy.log_std.detach()).mean()), "critic_loss": value_loss,
                       "wall_time": wall, "cpu_time": cpu}
                log.append(row)  # first the row, then the checkpoint (as ppocma.runs.train)
                last_row = row["total_steps"]
                rows_done += 1
                window_start = [len(m.episode_returns) for m in monitors]
                if callback is not None:
                    callback(model, row)
                bar.set_postfix_str(f"return {row['mean_return']:.1f}")
            due = saved_at == 0 or time.perf_counter() - last_ckpt >= checkpoint_seconds
            if (returns and due) or model.num_timesteps >= steps:
                meta["wall_time"], meta["cpu_time"] = wall, cpu
                meta["log"] = {"iteration": iteration, "sha256": log.digest()}  # check_log_digest's, at a resume
                _save(model, out, env_id, iteration, window_start, meta)
                last_ckpt, saved_at = time.perf_counter(), iteration
                if resume_note is not None:
                    doc = _run_info(out)
                    doc.setdefault("resumes", []).append(resume_note)
                    atomic_write(out / RUN_JSON, (json.dumps(doc, indent=2) + "\n").encode())
                    resume_note = None
            bar.update(min(model.num_timesteps, steps) - bar.n)
            raise_swallowed_interrupt()  # a Ctrl-C that a finalizer dropped (ppocma.runs.train)
    except BaseException as exc:
        if not resume and saved_at == 0:
            (out / PROGRESS).unlink(missing_ok=True)
            discard()
        if isinstance(exc, OSError):  # a write of the log, the checkpoint or run.json (a full disk)
            kept = (f"the run is kept at its last checkpoint; free space and `ppocma train --out {out} --resume` "
                    "continues it" if resume or saved_at else
                    "nothing was kept: the new run had not written its first checkpoint")
            raise RunWriteError(f"{describe_os_error(exc)}; {kept}") from exc
        raise
    finally:
        bar.close()
    sb3_callback.on_training_end()
    return model


def evaluate(model: PPO, env_id: str, episodes: int = 10, seed: int = 1000) -> np.ndarray:
    """Undiscounted returns of ``episodes`` deterministic episodes (``predict(deterministic=True)``).

    As :func:`ppocma.runs.evaluate`: a fresh env, episode k from ``reset(seed=seed + k)``; the
    observations are normalised with the run's VecNormalize statistics, which are not updated.
    """
    return episode_returns(env_id, policy_act(model), episodes, seed)


def policy_act(model: PPO) -> Callable[[np.ndarray], np.ndarray]:
    """``act(obs) -> action``: the deterministic policy on raw observations, normalised with the run's
    VecNormalize statistics (not updated)."""
    vn = model.get_vec_normalize_env()

    def act(obs):
        return model.predict(vn.normalize_obs(obs) if vn is not None else obs, deterministic=True)[0]

    return act


# --- the command line (handed over by ppocma.runs.launch) ----------------------------------------

def cmd_train(args) -> int:
    """``ppocma train --method sb3-ppo ...`` (and ``--resume`` of such a run)."""
    overrides = options_from_args(args)
    out = Path(args.out)
    if args.resume:
        train_run(out, env_id=args.env, seed=args.seed, steps=args.steps, overrides=overrides, resume=True,
                  progress=not args.quiet, command=command_line(args))
    else:
        refuse_existing(out)
        if args.env is None:
            raise ValueError("a new run needs --env (a gymnasium id with a Box action space, e.g. Humanoid-v5)")
        train_run(out, env_id=args.env, seed=0 if args.seed is None else args.seed, steps=args.steps or 1_000_000,
                  overrides=overrides, progress=not args.quiet, command=command_line(args))
    rows = read_progress(out / PROGRESS)
    if rows and not args.quiet:
        last = rows[-1]
        print(f"{out}: iteration {last['iteration']}, {last['total_steps']} steps, mean return "
              f"{last['mean_return']:.2f}, wall time {last['wall_time']:.1f} s", file=sys.stderr)
    return 0


def evaluate_doc(run_dir, episodes: int, seed: int) -> dict[str, Any]:
    """What ``ppocma evaluate`` prints for an ``sb3-ppo`` run directory."""
    model, ck, _ = load_model(run_dir)
    stats = run_episodes(str(ck["env_id"]), policy_act(model), episodes, seed)
    return evaluation_doc(run_dir, str(ck["env_id"]), METHOD, ck["meta"]["iteration"],
                                 ck["meta"]["total_steps"], stats)


__all__ = ["FALLBACK", "METHOD", "OPTION_MAP", "REFUSED", "SB3_DEFAULTS", "ZOO_PPO", "build", "cmd_train",
           "evaluate", "evaluate_doc", "hyperparameters", "load_model", "load_state_dict", "options_from_args", "policy_act",
           "state_dict", "train_run"]
