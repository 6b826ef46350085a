"""ppocma.analysis.exercises: the checks of the "implement it" exercises accept the library's own
answers and catch the mistakes a student is likely to make."""

from __future__ import annotations

import numpy as np
import pytest

from ppocma.analysis.exercises import ExerciseMismatch, check_clipped_surrogate, check_mirror, check_rank_mu
from ppocma.es import positive_rank_weights


def surrogate(ratio, adv, eps):
    return -np.mean(np.minimum(ratio * adv, np.clip(ratio, 1 - eps, 1 + eps) * adv))


def rank_mu(x, f, m, around_new=False):
    w = np.empty(len(f))
    w[np.argsort(f, kind="stable")] = positive_rank_weights(len(f))
    new = w @ x
    d = x - (new if around_new else m)
    return w, new, (w * d.T) @ d


def mirrored(a, mu, var, adv, product=False):
    i = np.flatnonzero(adv < 0)
    k = np.exp(-0.5 * (a[i] - mu[i]) ** 2 / var[i])
    psi = np.prod(k, axis=-1) if product else np.mean(k, axis=-1)
    return i, 2 * mu[i] - a[i], -adv[i] * psi


def test_the_right_answers_pass():
    assert "matches ppocma.losses.ppo_clip_loss" in check_clipped_surrogate(surrogate)
    assert "matches ppocma.es.rank_mu_vs_emna" in check_rank_mu(rank_mu)
    assert "matches ppocma.losses.mirror" in check_mirror(mirrored)


def test_the_usual_mistakes_are_caught_and_named():
    with pytest.raises(ExerciseMismatch, match="clipped surrogate"):   # max instead of min: no pessimistic bound
        check_clipped_surrogate(lambda r, a, e: -np.mean(np.maximum(r * a, np.clip(r, 1 - e, 1 + e) * a)))
    with pytest.raises(ExerciseMismatch, match="clipped surrogate"):   # not negated: a loss to maximise
        check_clipped_surrogate(lambda r, a, e: -surrogate(r, a, e))
    with pytest.raises(ExerciseMismatch, match="rank-mu covariance"):  # EMNA's estimate, around the new mean
        check_rank_mu(lambda x, f, m: rank_mu(x, f, m, around_new=True))
    with pytest.raises(ExerciseMismatch, match="mirrored weights"):    # a product kernel, not the authors' mean
        check_mirror(lambda a, mu, v, adv: mirrored(a, mu, v, adv, product=True))
    with pytest.raises(ExerciseMismatch, match="shape"):
        check_mirror(lambda a, mu, v, adv: (np.arange(2), a, adv))
