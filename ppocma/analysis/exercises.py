"""Checks for the book's "implement it" exercises: a reader's function against the library's.

Each ``check_*`` calls the reader's function on a few random problems, compares what it returns
with :mod:`ppocma.losses` or :mod:`ppocma.es`, and returns a sentence saying how closely they
agree; when they do not, it raises :class:`ExerciseMismatch` naming the first disagreement, so that
the student sees what to look at.  The chapters' folded solutions pass these checks.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from ppocma.es import rank_mu_vs_emna
from ppocma.losses import mirror, ppo_clip_loss
from ppocma.policy import gaussian_log_prob

TOLERANCE = 1e-8
"""Largest absolute difference the checks accept (the library works in float64 here)."""


class ExerciseMismatch(AssertionError):
    """The reader's function disagrees with the library's on a random problem."""


def _close(name: str, got, want, trial: int, where: str) -> float:
    got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
    if got.shape != want.shape:
        raise ExerciseMismatch(f"{name}: problem {trial}: your result has shape {got.shape}, {where} gives "
                               f"{want.shape}")
    err = float(np.max(np.abs(got - want))) if got.size else 0.0
    if not np.isfinite(err) or err > TOLERANCE:
        raise ExerciseMismatch(f"{name}: problem {trial}: yours gives {np.round(got, 6).tolist()} where {where} "
                               f"gives {np.round(want, 6).tolist()}")
    return err


def check_clipped_surrogate(fn: Callable[[np.ndarray, np.ndarray, float], float], trials: int = 5,
                            seed: int = 0) -> str:
    """``fn(ratio, adv, eps)``, the clipped surrogate loss to *minimise* (the negated mean of
    ``min(ratio * adv, clip(ratio, 1 - eps, 1 + eps) * adv)``), against
    :func:`ppocma.losses.ppo_clip_loss` on ``trials`` random minibatches whose ratios lie on both
    sides of the clip range, with signed advantages."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for trial in range(1, trials + 1):
        m, d, eps = 64, 2, float(rng.choice([0.02, 0.2]))
        actions = torch.tensor(rng.normal(size=(m, d)), dtype=torch.float64)
        mu_old = torch.tensor(rng.normal(size=d), dtype=torch.float64).expand(m, d)
        logvar_old = torch.zeros(m, d, dtype=torch.float64)
        mu = mu_old + torch.tensor(rng.normal(scale=0.3, size=d), dtype=torch.float64)
        logvar = logvar_old + float(rng.normal(scale=0.2))
        adv = torch.tensor(rng.normal(size=m), dtype=torch.float64)
        logp_old = gaussian_log_prob(actions, mu_old, logvar_old)
        want = float(ppo_clip_loss(actions, mu, logvar, adv, logp_old, eps))
        ratio = torch.exp(gaussian_log_prob(actions, mu, logvar) - logp_old).numpy()
        got = float(fn(ratio.copy(), adv.numpy().copy(), eps))
        worst = max(worst, _close("clipped surrogate", got, want, trial, "ppocma.losses.ppo_clip_loss"))
    return (f"your clipped surrogate matches ppocma.losses.ppo_clip_loss on {trials} random minibatches "
            f"(largest difference {worst:.1e})")


def check_rank_mu(fn: Callable[[np.ndarray, np.ndarray, np.ndarray], tuple], trials: int = 5, seed: int = 0) -> str:
    """``fn(samples, fitness, old_mean)`` returning ``(weights, new_mean, cov)``: CMA-ES's positive
    rank weights in the samples' order (zero for the worse half, fitness minimised), the weighted
    mean, and the rank-mu covariance estimate around the *old* mean with learning rate one, against
    :func:`ppocma.es.rank_mu_vs_emna`."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for trial in range(1, trials + 1):
        lam, n = int(rng.integers(6, 20)), int(rng.integers(2, 5))
        old_mean = rng.normal(size=n)
        samples = old_mean + rng.normal(size=(lam, n))
        fitness = np.sum((samples - 3.0) ** 2, axis=1)
        want = rank_mu_vs_emna(samples, fitness, old_mean)
        weights, new_mean, cov = fn(samples.copy(), fitness.copy(), old_mean.copy())
        where = "ppocma.es.rank_mu_vs_emna"
        worst = max(worst, _close("rank-mu weights", weights, want["weights"], trial, where),
                    _close("rank-mu new mean", new_mean, want["new_mean"], trial, where),
                    _close("rank-mu covariance", cov, want["rankmu_cov"], trial, where))
    return (f"your rank-mu update matches ppocma.es.rank_mu_vs_emna on {trials} random generations "
            f"(largest difference {worst:.1e})")


def check_mirror(fn: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple], trials: int = 5,
                 seed: int = 0) -> str:
    """``fn(actions, mu_old, var, adv)`` returning ``(index, mirrored_actions, weights)`` for the
    samples with a negative advantage: their indices, their actions reflected about the old mean,
    and their new positive advantages ``-A * psi`` with the Gaussian kernel ``psi`` averaged over
    the action dimensions, against :func:`ppocma.losses.mirror`."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for trial in range(1, trials + 1):
        m, d = int(rng.integers(8, 40)), int(rng.integers(1, 4))
        mu_old = np.repeat(rng.normal(size=(1, d)), m, axis=0)
        var = np.repeat(rng.uniform(0.05, 1.0, size=(1, d)), m, axis=0)
        actions = mu_old + np.sqrt(var) * rng.normal(size=(m, d))
        adv = rng.normal(size=m)
        want = mirror(actions, mu_old, var, adv)
        got = fn(actions.copy(), mu_old.copy(), var.copy(), adv.copy())
        where = "ppocma.losses.mirror"
        worst = max(_close("mirrored indices", got[0], want[0], trial, where),
                    _close("mirrored actions", got[1], want[1], trial, where),
                    _close("mirrored weights", got[2], want[2], trial, where), worst)
    return f"your mirroring matches ppocma.losses.mirror on {trials} random minibatches (largest difference {worst:.1e})"
