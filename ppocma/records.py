"""Plain-data records of what an optimiser did, saved to and loaded from ``.npz``.

A :class:`Trace` is a kind (``"policy"`` for the agent, ``"es"`` for CMA-ES/EMNA), a JSON-able
``meta`` dict (config, env id, seed, ...) and a list of *entries*, one per iteration or generation,
each a dict of NumPy arrays.  Nothing here knows how to draw: ``ppocma_viz`` reads these arrays.

Fields of a ``"policy"`` entry (one iteration of the agent), with n samples, D action dims,
P probe states, S recorded minibatch steps:

======================  ===============  ======================================================
``iteration``           ()               1-based iteration index
``obs``                 (n, obs_dim)     raw observations the actions were taken in
``actions``             (n, D)           sampled actions, clipped to the action limits
``rewards``             (n,)             rewards (summed over action repeats)
``advantages_raw``      (n,)             GAE advantages after normalisation, signed
``advantages``          (n,)             the weights the loss gives the samples: clipped at 0 for
                                         ``clip`` and ``mirror``, signed for ``none``
``mirrored_index``      (m,)             indices of the negative-advantage samples that were mirrored
``mirrored_actions``    (m, D)           ``2 mu(s) - a`` for those samples (paper Sec. 5.2)
``mirrored_weights``    (m,)             ``-A * psi(a, s)``
``probe_states``        (P, obs_dim)     raw states at which the policy is probed
``step_phase``          (S,)             0 = variance phase, 1 = mean phase, 2 = joint update
``step_mean``           (S+1, P, D)      policy mean at the probes, before step 1 and after each
``step_cov``            (S+1, P, D, D)   policy covariance (diagonal) at the probes, likewise
``step_loss``           (S,)             the policy loss of each minibatch step
``critic_loss``         ()               mean critic loss over the critic's K steps
``episode_returns``     (e,)             undiscounted returns of the episodes completed
======================  ===============  ======================================================

An ``"es"`` entry (one generation) holds ``samples`` (lambda, D), ``fitness`` (lambda,),
``weights`` (lambda,), ``old_mean`` (D,), ``new_mean`` (D,), ``old_cov``/``new_cov`` (D, D)
(including sigma^2) and ``sigma`` ().
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ppocma.utils.fileio import atomic_path

PHASE_VARIANCE, PHASE_MEAN, PHASE_JOINT = 0, 1, 2
PHASE_NAMES = {PHASE_VARIANCE: "variance", PHASE_MEAN: "mean", PHASE_JOINT: "joint"}

_FORMAT_VERSION = 1


@dataclass
class Trace:
    """A list of per-iteration (or per-generation) dicts of arrays, with a kind and metadata."""

    kind: str
    meta: dict[str, Any] = field(default_factory=dict)
    entries: list[dict[str, np.ndarray]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        return self.entries[i]

    def __iter__(self):
        return iter(self.entries)

    def stack(self, key: str) -> np.ndarray:
        """Stack one field over all entries (they must have equal shapes)."""
        return np.stack([e[key] for e in self.entries])

    def save(self, path: str | os.PathLike) -> Path:
        """Write the trace to ``path`` (``.npz``), atomically: a temporary file, then a rename."""
        path = Path(path)
        arrays: dict[str, np.ndarray] = {
            "__kind__": np.array(self.kind),
            "__meta__": np.array(json.dumps(self.meta, default=_json_default)),
            "__count__": np.array(len(self.entries)),
            "__version__": np.array(_FORMAT_VERSION),
        }
        for i, entry in enumerate(self.entries):
            for key, value in entry.items():
                arrays[f"{i:06d}/{key}"] = np.asarray(value)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Trace":
        """Read a trace written by :meth:`save`; a file of another shape raises ``ValueError``."""
        path = Path(path)
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not a readable .npz trace ({exc})") from exc
        with data:
            if "__kind__" not in data.files or "__count__" not in data.files:
                raise ValueError(f"{path}: not a ppocma trace (no __kind__/__count__ arrays)")
            kind = str(data["__kind__"])
            meta = json.loads(str(data["__meta__"]))
            count = int(data["__count__"])
            entries: list[dict[str, np.ndarray]] = [{} for _ in range(count)]
            for name in data.files:
                if name.startswith("__"):
                    continue
                idx, key = name.split("/", 1)
                entries[int(idx)][key] = data[name]
        return cls(kind=kind, meta=meta, entries=entries)


def policy_meta(env, config, seed: int, low: np.ndarray, high: np.ndarray, initial_mean: np.ndarray,
                initial_std: np.ndarray) -> dict[str, Any]:
    """The ``meta`` of an agent's ``"policy"`` trace: config, seed, env id, action limits, initial
    distribution, and the quadratic's optimum and shape when the env has them."""
    spec = getattr(env, "spec", None)
    unwrapped = env.unwrapped
    meta = {
        "config": config.to_dict(), "seed": seed,
        "env_id": spec.id if spec is not None else type(unwrapped).__name__,
        "action_low": low.tolist(), "action_high": high.tolist(),
        "initial_mean": initial_mean.tolist(), "initial_std": initial_std.tolist(),
    }
    if hasattr(unwrapped, "optimum"):
        meta["optimum"] = np.asarray(unwrapped.optimum).tolist()
    for key in ("condition", "rotation"):  # the quadratic's shape, when it has one
        if hasattr(unwrapped, key):
            meta[key] = float(getattr(unwrapped, key))
    return meta


class MinibatchSteps:
    """The policy's minibatch steps of one iteration: each step's phase and loss, and, when
    recording (``probe`` given: the scaled probe states), the policy's mean and log-variance at the
    probes before the first step and after every one (``step_mean``, ``step_cov`` of an entry).

    With separate networks a phase's step changes only one of them, so the other's output is the
    previous probe's (the same numbers), and only the changed network is evaluated.
    """

    def __init__(self, policy, probe: "torch.Tensor | None", separate: bool):
        self.policy, self.probe, self.separate = policy, probe, separate
        self.phases: list[int] = []
        self.losses: list[float] = []
        self.means: list = []
        self.logvars: list = []
        self._record_policy(PHASE_JOINT)

    def add(self, phase: int, loss: float) -> None:
        """One minibatch step of ``phase`` with loss ``loss`` was taken."""
        self.losses.append(loss)
        self.phases.append(phase)
        self._record_policy(phase)

    def _record_policy(self, phase: int) -> None:
        if self.probe is None:
            return
        import torch

        with torch.no_grad():
            if phase == PHASE_JOINT or not self.separate:
                mu, logvar = self.policy(self.probe)
            elif phase == PHASE_VARIANCE:
                mu, logvar = self.means[-1], self.policy.logvar(self.probe)
            else:
                mu, logvar = self.policy.mean(self.probe), self.logvars[-1]
        self.means.append(mu)
        self.logvars.append(logvar)

    def entry(self, batch, signed: np.ndarray, weights: np.ndarray, mirrored: tuple, probe_states: np.ndarray,
              critic_loss: float) -> dict[str, np.ndarray]:
        """This iteration's ``"policy"`` entry (fields in the module docstring; ``iteration`` is
        added by the agent once the update has succeeded)."""
        import torch

        return {
            "obs": batch.obs, "actions": batch.actions, "rewards": batch.rewards,
            "advantages_raw": signed, "advantages": weights,
            "mirrored_index": mirrored[0], "mirrored_actions": mirrored[1], "mirrored_weights": mirrored[2],
            "probe_states": probe_states, "step_phase": np.asarray(self.phases, dtype=np.int8),
            "step_mean": torch.stack(self.means).double().numpy(),
            "step_cov": torch.diag_embed(torch.exp(torch.stack(self.logvars))).double().numpy(),
            "step_loss": np.asarray(self.losses),
            "critic_loss": np.array(critic_loss), "episode_returns": batch.episode_returns,
        }


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot store {type(obj).__name__} in trace metadata")


def require_kind(trace: Trace, kind: str, what: str) -> None:
    """Raise ``ValueError`` if ``trace`` is not of ``kind``; ``what`` names the caller."""
    if not isinstance(trace, Trace):
        raise ValueError(f"{what} needs a ppocma.records.Trace of kind {kind!r}, got {type(trace).__name__}")
    if trace.kind != kind:
        raise ValueError(f"{what} needs a trace of kind {kind!r}, got a {trace.kind!r} trace")
    if len(trace) == 0:
        raise ValueError(f"{what} needs a non-empty {kind!r} trace")
