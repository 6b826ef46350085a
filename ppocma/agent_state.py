"""An :class:`~ppocma.agent.Agent`'s whole state as plain data, to resume a run exactly or to undo a
failed update.  (The functions take the agent untyped: importing its class here would make a cycle.)

:func:`agent_state` is what ``Agent.state_dict`` returns and :func:`load_agent_state` what
``Agent.load_state_dict`` does: networks, optimisers, observation scaler, the H-iteration history,
the RNG states and the config, as tensors, numbers, strings, lists and dicts only, so that
``torch.load(..., weights_only=True)`` reads them.  :func:`snapshot` and :func:`restore` keep an
in-memory copy around one update (``Agent.iterate`` restores it when an update goes non-finite).

This is the algorithm's side of a checkpoint; writing one to a run directory and reading it back
(with the env's RNG, provenance and checksums) is :mod:`ppocma.runs.checkpoint`'s.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch

from .config import Config

__all__ = ["CHECKPOINT_FORMAT", "READABLE_FORMATS", "agent_state", "load_agent_state", "restore", "rng_restore",
           "rng_state", "snapshot"]

CHECKPOINT_FORMAT = 2
"""2: the lean history (:class:`~ppocma.history.HistoryItem`) and the collection workers' RNG
states.  Format 1 (every history row, no workers) still loads: its rows are converted exactly."""
READABLE_FORMATS = (1, 2)


def rng_state(rng: np.random.Generator) -> dict[str, Any]:
    """A NumPy generator's state with its 128-bit integers as strings (``weights_only`` reads it)."""
    s = rng.bit_generator.state
    return {"bit_generator": s["bit_generator"], "state": str(s["state"]["state"]),
            "inc": str(s["state"]["inc"]), "has_uint32": s["has_uint32"], "uinteger": s["uinteger"]}


def rng_restore(d: dict[str, Any]) -> dict[str, Any]:
    """The ``bit_generator.state`` that :func:`rng_state` wrote."""
    return {"bit_generator": d["bit_generator"], "state": {"state": int(d["state"]), "inc": int(d["inc"])},
            "has_uint32": d["has_uint32"], "uinteger": d["uinteger"]}


def agent_state(agent: Any) -> dict[str, Any]:
    """Everything needed to resume: networks, optimisers, scaler, history, RNG states, config."""
    t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64))  # noqa: E731
    s = agent.scaler
    return {
        "format": CHECKPOINT_FORMAT,
        "config": agent.config.to_dict(),
        "seed": agent.seed,
        "obs_dim": agent.obs_dim, "act_dim": agent.act_dim,
        "iteration": agent.iteration, "total_steps": agent.total_steps,
        "collector": {"iteration": agent.collector.iteration, "total_steps": agent.collector.total_steps},
        "policy": agent.policy.state_dict(), "critic": agent.critic.state_dict(),
        "opt": {k: o.state_dict() for k, o in agent.optimizers.items()},
        "scaler": (None if s is None else
                   {"scale": t(s.scale), "sum_sq": t(s.sum_sq), "count": s.count, "kappa": s.kappa, "mode": s.mode,
                    "sq_mean": t(s.sq_mean), "updates": s.updates}),
        "critic_initialized": agent.critic_initialized,
        "history": agent.history.state(),  # each stored iteration once, lean, the same for every W
        "rng": {"noise": rng_state(agent.noise_rng), "batch": rng_state(agent.batch_rng)},
        "workers": agent.workers,
        "worker_rng": None if agent.worker_states is None else [dict(w) for w in agent.worker_states],
    }


def check_compatible(agent: Any, state: dict[str, Any]) -> None:
    """Raise ``ValueError`` unless ``state`` is a readable checkpoint of this agent's W, shapes and config."""
    if not isinstance(state, dict) or state.get("format") not in READABLE_FORMATS:
        found = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"not a ppocma agent checkpoint of a readable format {READABLE_FORMATS} "
                         f"(found {found!r})")
    workers = int(state.get("workers", 1))
    if workers != agent.workers:
        raise ValueError(f"the checkpoint was written by an agent with workers={workers}, this agent has "
                         f"workers={agent.workers}; a run continues exactly only with its own W (each "
                         "worker has its own env and noise stream), so load it with that W")
    if (state["obs_dim"], state["act_dim"]) != (agent.obs_dim, agent.act_dim):
        raise ValueError(
            f"checkpoint is for obs_dim={state['obs_dim']}, act_dim={state['act_dim']} but this env has "
            f"obs_dim={agent.obs_dim}, act_dim={agent.act_dim}"
        )
    if Config.from_dict(state["config"]) != agent.config:
        raise ValueError("checkpoint was written with a different Config than this agent's")


def load_agent_state(agent: Any, state: dict[str, Any]) -> None:
    """Restore :func:`agent_state` output (format 2, or format 1); a mismatch raises ``ValueError``."""
    check_compatible(agent, state)
    agent.policy.load_state_dict(state["policy"])
    agent.critic.load_state_dict(state["critic"])
    agent.load_optimizers(state["opt"])  # into the optimisers once they are built (Agent.optimizers)
    if agent.scaler is not None:
        s = state["scaler"]
        agent.scaler.load_state_dict({k: (v.numpy() if isinstance(v, torch.Tensor) else v) for k, v in s.items()})
    # a checkpoint from before this flag existed has plain networks, which need no data init
    agent.critic_initialized = bool(state.get("critic_initialized", True))
    agent.history.load(state["history"], keep_all=agent.config.entropy_weight > 0)
    rng = state.get("worker_rng")
    agent.worker_states = None if rng is None else [dict(w) for w in rng]
    agent.noise_rng.bit_generator.state = rng_restore(state["rng"]["noise"])
    agent.batch_rng.bit_generator.state = rng_restore(state["rng"]["batch"])
    agent.iteration = int(state["iteration"])
    agent.total_steps = int(state["total_steps"])
    agent.collector.resume(int(state["collector"]["iteration"]), int(state["collector"]["total_steps"]))


def snapshot(agent: Any) -> dict[str, Any]:
    """An in-memory copy of what an update changes (networks, optimisers, scaler, history)."""
    snap = copy.deepcopy({
        "policy": agent.policy.state_dict(), "critic": agent.critic.state_dict(),
        "opt": {k: o.state_dict() for k, o in agent.optimizers.items()},
        "scaler": agent.scaler.state_dict() if agent.scaler is not None else None,
    })
    snap["history"] = list(agent.history)  # its items are never modified in place
    snap["critic_initialized"] = agent.critic_initialized
    return snap


def restore(agent: Any, snap: dict[str, Any]) -> None:
    """Put back a :func:`snapshot`."""
    agent.policy.load_state_dict(snap["policy"])
    agent.critic.load_state_dict(snap["critic"])
    agent.load_optimizers(snap["opt"])
    if agent.scaler is not None:
        agent.scaler.load_state_dict(snap["scaler"])
    agent.history.clear()
    agent.history.extend(snap["history"])
    agent.critic_initialized = snap["critic_initialized"]
