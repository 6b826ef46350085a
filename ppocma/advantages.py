"""Advantages (paper Alg. 2 lines 7-8): GAE, the critic's targets, and the weights the losses give samples.

* :func:`returns_to_go`: discounted returns within each episode, the critic's targets (line 6,
  the authors' code).
* :func:`gae`: Generalized Advantage Estimation (Schulman et al. 2015), line 7.
* :func:`advantage_weights`: line 8, normalised by the std (not mean-centred, as the authors do),
  then clipped at 0 (PPO-CMA; the authors normalise the clipped advantages again), kept positive for
  mirroring (Sec. 5.2, whose negative half :func:`~ppocma.losses.mirror` turns into mirrored
  samples), or kept signed (PG, PPO).
"""

from __future__ import annotations

import numpy as np

from .rollouts import Batch

__all__ = ["advantage_weights", "gae", "returns_to_go"]


def returns_to_go(batch: Batch, gamma: float) -> np.ndarray:
    """Discounted returns within each episode (the authors' critic targets)."""
    out = np.zeros(len(batch))
    running = 0.0
    for t in range(len(batch) - 1, -1, -1):
        if batch.episode_end[t]:
            running = 0.0
        running = batch.rewards[t] + gamma * running
        out[t] = running
    return out


def gae(batch: Batch, v: np.ndarray, v_next: np.ndarray, gamma: float, lam: float) -> np.ndarray:
    """Generalized Advantage Estimation (Schulman et al. 2015); no bootstrap past a terminal.

    delta_t = r_t + gamma V(s_t+1) - V(s_t),  A_t = sum_l (gamma lambda)^l delta_t+l within the episode."""
    delta = batch.rewards + gamma * v_next * (~batch.terminated) - v
    adv = np.zeros(len(batch))
    running = 0.0
    for t in range(len(batch) - 1, -1, -1):
        if batch.episode_end[t]:
            running = 0.0
        running = delta[t] + gamma * lam * running
        adv[t] = running
    return adv


def advantage_weights(adv: np.ndarray, mode: str, normalize: bool = True,
                      center: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Alg. 2 line 8: ``(signed, weights)`` from GAE's advantages ``adv``.

    ``signed`` is A / std(A) (after subtracting the mean if ``center``); ``weights`` is what the
    policy loss weighs each sample by (``Config.advantages``):

    * ``"clip"``: max(A, 0) / std(max(A, 0)), negatives clipped to 0 and the clipped advantages
      normalised by their own std (the authors' code);
    * ``"mirror"``: max(signed, 0); the negative ones are mirrored (Sec. 5.2);
    * ``"none"``: ``signed`` itself (PG, Eq. 3, and PPO).
    """
    if center:
        adv = adv - np.mean(adv)
    signed = adv / (np.std(adv) + 1e-10) if normalize else adv
    if mode == "clip":
        pos = np.maximum(adv, 0.0)
        return signed, (pos / (np.std(pos) + 1e-10) if normalize else pos)
    if mode == "mirror":
        return signed, np.maximum(signed, 0.0)
    return signed, signed
