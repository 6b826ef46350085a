"""The observation scaler (appendix): scales only ever shrink.

Observation variable j is multiplied by k_j, updated once per iteration.  Two forms
(``Config.obs_scaler``):

* ``"authors"`` (the default, the authors' ``utils.Scaler``, which the paper's results came from):
  k_j starts at 1 and ``k_j <- min(k_j, 1 / (2 rho_j + 0.001))``, with rho_j^2 the average over
  iterations of each iteration's mean of s_j^2 (no offset).  So k_j <= 1: large observations are
  scaled down, small ones are never scaled up.
* ``"paper"`` (the appendix's formula, the project's earlier default): ``k_j <- min(k_j,
  1 / (rho_j + kappa))`` with kappa = 0.001 and rho_j the RMS of s_j over all samples so far; the
  first update sets k_j = 1 / (rho_j + kappa), which may be far above 1 (on Humanoid-v5, 41 of 348
  inputs got a scale above 10, up to 201, from near-constant variables).

Either way the scaling stops adapting once it has settled, so the policy's input does not drift.
"""

from __future__ import annotations

import numpy as np

SCALERS = ("authors", "paper")


class ObsScaler:
    """Running RMS and the shrink-only scale k.  Identity until the first update."""

    def __init__(self, dim: int, kappa: float = 0.001, mode: str = "authors"):
        if mode not in SCALERS:
            raise ValueError(f"unknown observation scaler {mode!r}; allowed: {', '.join(SCALERS)}")
        self.mode = mode
        self.kappa = float(kappa)
        self.scale = np.ones(dim)
        self.sum_sq = np.zeros(dim)      # "paper": sum of s^2 over all samples
        self.count = 0                   # samples seen
        self.sq_mean = np.zeros(dim)     # "authors": average over updates of each update's mean s^2
        self.updates = 0

    @property
    def initialized(self) -> bool:
        return self.count > 0

    def update(self, obs: np.ndarray) -> None:
        """Fold this iteration's observations (n, dim) into rho and shrink k (appendix)."""
        obs = np.asarray(obs, dtype=np.float64)
        sq = obs * obs
        self.sum_sq += np.sum(sq, axis=0)
        self.count += obs.shape[0]
        self.updates += 1
        self.sq_mean += (np.mean(sq, axis=0) - self.sq_mean) / self.updates
        if self.mode == "authors":
            self.scale = np.minimum(self.scale, 1.0 / (2.0 * np.sqrt(self.sq_mean) + self.kappa))
            return
        rho = np.sqrt(self.sum_sq / self.count)
        target = 1.0 / (rho + self.kappa)
        self.scale = target if self.count == obs.shape[0] else np.minimum(self.scale, target)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs, dtype=np.float64) * self.scale

    def state_dict(self) -> dict:
        return {"scale": self.scale.copy(), "sum_sq": self.sum_sq.copy(), "count": self.count, "kappa": self.kappa,
                "mode": self.mode, "sq_mean": self.sq_mean.copy(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`; a state saved before the ``authors`` form existed is a ``paper`` one."""
        mode = state.get("mode", "paper")
        if mode != self.mode:
            raise ValueError(f"the saved observation scaler is {mode!r} but this one is {self.mode!r}")
        self.scale = np.asarray(state["scale"], dtype=np.float64).copy()
        self.sum_sq = np.asarray(state["sum_sq"], dtype=np.float64).copy()
        self.count = int(state["count"])
        self.kappa = float(state["kappa"])
        self.sq_mean = np.asarray(state.get("sq_mean", np.zeros_like(self.scale)), dtype=np.float64).copy()
        self.updates = int(state.get("updates", 0))
