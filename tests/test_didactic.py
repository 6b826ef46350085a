"""The paper's didactic claims (Fig. 1 and 2), each over 10 seeds, asserting on medians."""

import functools

import numpy as np
import pytest

from ppocma import Trace, run_didactic
from ppocma.didactic import didactic_agent
from ppocma.records import PHASE_MEAN, PHASE_VARIANCE

SEEDS = range(10)
START = np.array([-1.0, -1.0])
START_STD = 0.25

pytestmark = pytest.mark.xdist_group("didactic")


@functools.lru_cache(maxsize=None)
def trace(method: str, seed: int, iterations: int = 20) -> Trace:
    return run_didactic(method, seed=seed, iterations=iterations)


def final_mean(t: Trace) -> np.ndarray:
    return t[-1]["step_mean"][-1, 0]


def stds(t: Trace) -> np.ndarray:
    """Mean std over dimensions at the end of each iteration, shape (iterations,)."""
    return np.array([np.sqrt(np.diag(e["step_cov"][-1, 0])).mean() for e in t])


def dists(t: Trace) -> np.ndarray:
    return np.array([np.linalg.norm(e["step_mean"][-1, 0]) for e in t])


# --- Fig. 1: the teaser -----------------------------------------------------------------------

def test_ppo_cma_m_ends_much_closer_to_optimum_than_ppo():
    ppo = np.median([np.linalg.norm(final_mean(trace("ppo", s))) for s in SEEDS])
    cma = np.median([np.linalg.norm(final_mean(trace("ppo-cma-m", s))) for s in SEEDS])
    assert cma * 5 < ppo, (cma, ppo)


def test_ppo_variance_collapses_far_from_optimum():
    # the first iteration where PPO's std is below its start, and the distance of its mean then
    first = []
    for s in SEEDS:
        sd, d = stds(trace("ppo", s)), dists(trace("ppo", s))
        k = int(np.argmax(sd < START_STD))
        assert sd[k] < START_STD
        first.append(d[k])
    assert np.median(first) > 0.5 * np.linalg.norm(START), first
    # and at the end it is much smaller than at the start while still away from the optimum
    end_std = np.median([stds(trace("ppo", s))[-1] for s in SEEDS])
    end_dist = np.median([dists(trace("ppo", s))[-1] for s in SEEDS])
    assert end_std < 0.5 * START_STD and end_dist > 4 * end_std


@pytest.mark.parametrize("method", ["ppo-cma", "ppo-cma-m"])
def test_ppo_cma_variance_grows_first_and_shrinks_near_optimum(method):
    grow, shrink_dist = [], []
    for s in SEEDS:
        sd, d = stds(trace(method, s)), dists(trace(method, s))
        grow.append(sd[:5].max())
        # once the std is back below its start, the mean is already near the optimum
        later = np.flatnonzero((np.arange(sd.size) > int(np.argmax(sd))) & (sd < START_STD))
        shrink_dist.append(d[later[0]] if later.size else np.inf)
    assert np.median(grow) > 1.3 * START_STD, grow
    assert np.median(shrink_dist) < 0.25, shrink_dist


# --- Fig. 2: one iteration from the same start --------------------------------------------------

def first_iteration(method: str, seed: int) -> dict:
    return trace(method, seed, iterations=1)[0]


def test_pg_diverges_within_one_iteration():
    ratios = []
    for s in SEEDS:
        e = first_iteration("pg", s)
        m0, mk = e["step_mean"][0, 0], e["step_mean"][-1, 0]
        farthest = np.max(np.linalg.norm(e["actions"] - m0, axis=1))
        ratios.append(np.linalg.norm(mk - m0) / farthest)
    assert np.median(ratios) > 1.0, ratios


def test_ppo_moves_less_than_pg():
    pg = [np.linalg.norm(np.diff(first_iteration("pg", s)["step_mean"][[0, -1], 0], axis=0)) for s in SEEDS]
    ppo = [np.linalg.norm(np.diff(first_iteration("ppo", s)["step_mean"][[0, -1], 0], axis=0)) for s in SEEDS]
    assert np.median(ppo) < 0.5 * np.median(pg)


def test_ppo_cma_stretches_variance_along_the_progress_direction():
    """Started at (-1, 0), the optimum lies along the x axis, so a diagonal covariance can show the
    stretch: in iteration 1's variance phase the std along x (the progress direction) grows while
    the perpendicular one does not.  (From (-1, -1), growing along both axes would look the same.)"""
    along, across = [], []
    for s in SEEDS:
        a = didactic_agent("ppo-cma-m", seed=s, record=True, initial_mean=(-1.0, 0.0))
        a.iterate()
        e = a.trace[0]
        after = int(np.sum(e["step_phase"] == PHASE_VARIANCE))
        ratio = np.sqrt(np.diag(e["step_cov"][after, 0]) / np.diag(e["step_cov"][0, 0]))
        along.append(ratio[0])
        across.append(ratio[1])
    along, across = np.array(along), np.array(across)
    assert np.median(along) > 1.2 and np.sum(along > 1.05) >= 9, along
    assert np.median(across) < 1.0 and np.all(across < along), (along, across)


def test_all_methods_share_the_first_samples():
    a = [first_iteration(m, 3)["actions"] for m in ("pg", "ppo", "ppo-cma-m")]
    assert np.array_equal(a[0], a[1]) and np.array_equal(a[0], a[2])


# --- Records ----------------------------------------------------------------------------------------

def test_record_fields_and_shapes():
    e = run_didactic("ppo-cma-m", seed=0, iterations=2, minibatch_steps=10)[1]
    n, k = 64, 10
    assert e["actions"].shape == (n, 2) and e["rewards"].shape == (n,)
    assert e["step_phase"].tolist() == [PHASE_VARIANCE] * k + [PHASE_MEAN] * k
    assert e["step_mean"].shape == (2 * k + 1, 1, 2) and e["step_cov"].shape == (2 * k + 1, 1, 2, 2)
    neg = np.flatnonzero(e["advantages_raw"] < 0)
    assert np.array_equal(e["mirrored_index"], neg)
    assert np.all(e["advantages"] >= 0) and np.all(e["mirrored_weights"] > 0)
    np.testing.assert_allclose(e["rewards"], -np.sum(e["actions"] ** 2, axis=1))
    # the mirrored actions are 2 mu - a about the mean the iteration started from
    mu = e["step_mean"][0, 0]
    np.testing.assert_allclose(e["mirrored_actions"], 2 * mu - e["actions"][neg], atol=1e-5)


def test_clip_records_zero_negative_weights():
    e = run_didactic("ppo-cma", seed=1, iterations=1, minibatch_steps=5)[0]
    neg = e["advantages_raw"] < 0
    assert neg.any() and np.all(e["advantages"][neg] == 0) and e["mirrored_index"].size == 0


def test_records_round_trip_npz(tmp_path):
    t = run_didactic("ppo", seed=2, iterations=2, minibatch_steps=5)
    path = t.save(tmp_path / "ppo.npz")
    back = Trace.load(path)
    assert back.kind == "policy" and back.meta == t.meta and len(back) == 2
    for a, b in zip(t, back):
        assert a.keys() == b.keys()
        for key in a:
            assert np.array_equal(a[key], b[key]), key


def test_corrupt_trace_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not an npz")
    with pytest.raises(ValueError, match="bad.npz"):
        Trace.load(bad)


@pytest.mark.parametrize("method", ["ppo", "ppo-cma-m"])
def test_same_seed_bitwise_identical(method):
    a = run_didactic(method, seed=5, iterations=3, minibatch_steps=20)
    b = run_didactic(method, seed=5, iterations=3, minibatch_steps=20)
    c = run_didactic(method, seed=6, iterations=3, minibatch_steps=20)
    for ea, eb in zip(a, b):
        for key in ea:
            assert np.array_equal(ea[key], eb[key]), key
    assert not np.array_equal(a[-1]["step_mean"], c[-1]["step_mean"])


def test_optimum_and_dimension_can_be_set():
    t = run_didactic("ppo-cma-m", seed=0, iterations=12, dim=3, optimum=[0.5, -0.5, 0.0])
    assert t[0]["actions"].shape[1] == 3
    assert np.linalg.norm(t[-1]["step_mean"][-1, 0] - [0.5, -0.5, 0.0]) < 0.3


def test_iteration_diagnostics_are_minibatch_diagnostics_of_every_iteration():
    """Every iteration's record of a re-run is what ``minibatch_diagnostics`` gives for that
    iteration alone: K policy steps each, the mean's path joined from one iteration to the next,
    and (PPO) the fraction of samples with a gradient, which is all of them before the first step."""
    from ppocma.didactic import iteration_diagnostics, minibatch_diagnostics

    runs = iteration_diagnostics("ppo", seed=1, iterations=3, minibatch_steps=8)
    one = minibatch_diagnostics("ppo", seed=1, iteration=3, minibatch_steps=8)
    assert len(runs) == 3 and all(len(r["grad_norm"]) == len(r["update_norm"]) == 8 for r in runs)
    for key, value in one.items():
        assert np.array_equal(runs[-1][key], value), key
    assert np.array_equal(runs[0]["end_mean"], runs[1]["start_mean"])
    assert all(r["active"][0] == 1.0 for r in runs) and np.all(runs[0]["grad_norm"] > 0)
    plain = didactic_agent("ppo", seed=1, minibatch_steps=8, record=True)
    for _ in range(3):
        plain.iterate()
    assert np.array_equal(plain.trace[-1]["step_mean"][-1, 0], runs[-1]["end_mean"])  # recording changes nothing
    with pytest.raises(ValueError, match="first .* must be at most iterations"):
        iteration_diagnostics("ppo", iterations=2, first=3)
    with pytest.raises(ValueError, match="iteration must be a positive integer"):
        minibatch_diagnostics("ppo", iteration=0)
