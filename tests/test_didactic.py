"""The paper's didactic claims (Fig. 1 and 2), each over 10 seeds, asserting on medians.

The claims about whole runs read the shipped ten-seed ``methods`` and ``stretch`` studies
(``book/results/didactic``, :mod:`ppocma.analysis.study`) instead of computing them again;
:func:`test_the_shipped_study_is_what_run_didactic_computes` recomputes one of its seeds and checks
it against the shipped run, which ties those files to today's code."""

import functools
from pathlib import Path

import numpy as np
import pytest

from machine_fixtures import check_any
from ppocma import Trace, run_didactic
from ppocma.didactic import didactic_agent
from ppocma.records import PHASE_MEAN, PHASE_VARIANCE
from ppocma.analysis.study import load_run, load_study

SEEDS = range(10)
START = np.array([-1.0, -1.0])
START_STD = 0.25
RESULTS = Path(__file__).resolve().parents[1] / "book" / "results" / "didactic"
RECOMPUTED = Path(__file__).parent / "data" / "recomputed"

pytestmark = pytest.mark.xdist_group("didactic")


@functools.lru_cache(maxsize=None)
def trace(method: str, seed: int, iterations: int = 20) -> Trace:
    return run_didactic(method, seed=seed, iterations=iterations)


@functools.lru_cache(maxsize=None)
def study(name: str):
    """A shipped study, with seeds 0-9 of every variant (the claims stand on those ten)."""
    st = load_study(name, RESULTS)
    for v, seeds in st.seeds.items():
        assert seeds[:len(SEEDS)] == list(SEEDS), (name, v, seeds)
    return load_study(name, RESULTS, seeds=list(SEEDS))


def stds(method: str) -> np.ndarray:
    """(seeds, iterations) mean std over dimensions at the end of each iteration 1..T."""
    return study("methods").std(method)[:, 1:]


def dists(method: str) -> np.ndarray:
    """(seeds, iterations) distance of the mean to the optimum at the end of each iteration 1..T."""
    return study("methods").distance(method)[:, 1:]


def test_the_shipped_study_is_what_run_didactic_computes():
    """Seed 0 of PPO-CMA-m, recomputed with ``run_didactic``: the mean and std after every iteration
    (what the claims below read from the shipped study) equal the shipped run bit for bit on a
    machine with the floating-point kernels that made it, and this kind of machine's recorded
    recomputation on another (tests/data/recomputed, tests/machine_fixtures.py).  And the mean phase
    leaves the covariance as the variance phase set it, so that the study's end-of-iteration std
    is the variance phase's (read by test_ppo_cma_stretches_variance_along_the_progress_direction)."""
    t = trace("ppo-cma-m", 0)
    mean = np.stack([t[0]["step_mean"][0, 0]] + [e["step_mean"][-1, 0] for e in t])
    std = np.stack([np.sqrt(np.diag(e["step_cov"][-1, 0])) for e in t])
    for e in t:
        after = int(np.sum(e["step_phase"] == PHASE_VARIANCE))
        assert 0 < after < len(e["step_phase"]) and np.all(e["step_cov"][after:] == e["step_cov"][after])
    shipped = RESULTS / "ppo-cma-m" / "quadratic-T20" / "seed-0.npz"

    def differences(path: Path) -> list[str]:
        old = load_run(path)[1]
        assert old["mean"].shape == mean.shape and old["std"][1:].shape == std.shape
        return [k for k, new, was in (("mean", mean, old["mean"]), ("std", std, old["std"][1:]))
                if not np.array_equal(new, was)]

    check_any(shipped, differences, "copying a fresh `ppocma study methods --variant ppo-cma-m --seeds 0` run "
              "to tests/data/recomputed/ppo-cma-m/quadratic-T20/seed-0.<numerics>.npz",
              where=RECOMPUTED / "ppo-cma-m" / "quadratic-T20")


# --- Fig. 1: the teaser -----------------------------------------------------------------------

def test_ppo_cma_m_ends_much_closer_to_optimum_than_ppo():
    ppo = np.median(dists("ppo")[:, -1])
    cma = np.median(dists("ppo-cma-m")[:, -1])
    assert cma * 5 < ppo, (cma, ppo)


def test_ppo_variance_collapses_far_from_optimum():
    # the first iteration where PPO's std is below its start, and the distance of its mean then
    first = []
    for sd, d in zip(stds("ppo"), dists("ppo")):
        k = int(np.argmax(sd < START_STD))
        assert sd[k] < START_STD
        first.append(d[k])
    assert np.median(first) > 0.5 * np.linalg.norm(START), first
    # and at the end it is much smaller than at the start while still away from the optimum
    end_std = np.median(stds("ppo")[:, -1])
    end_dist = np.median(dists("ppo")[:, -1])
    assert end_std < 0.5 * START_STD and end_dist > 4 * end_std


@pytest.mark.parametrize("method", ["ppo-cma", "ppo-cma-m"])
def test_ppo_cma_variance_grows_first_and_shrinks_near_optimum(method):
    grow, shrink_dist = [], []
    for sd, d in zip(stds(method), dists(method)):
        grow.append(sd[:5].max())
        # once the std is back below its start, the mean is already near the optimum
        later = np.flatnonzero((np.arange(sd.size) > int(np.argmax(sd))) & (sd < START_STD))
        shrink_dist.append(d[later[0]] if later.size else np.inf)
    assert np.median(grow) > 1.3 * START_STD, grow
    assert np.median(shrink_dist) < 0.25, shrink_dist


# --- Fig. 2: one iteration from the same start --------------------------------------------------

def first_iteration(method: str, seed: int) -> dict:
    return trace(method, seed, iterations=1)[0]


@pytest.mark.slow  # ten pretrainings: the study keeps no samples
def test_pg_diverges_within_one_iteration():
    ratios = []
    for s in SEEDS:
        e = first_iteration("pg", s)
        m0, mk = e["step_mean"][0, 0], e["step_mean"][-1, 0]
        farthest = np.max(np.linalg.norm(e["actions"] - m0, axis=1))
        ratios.append(np.linalg.norm(mk - m0) / farthest)
    assert np.median(ratios) > 1.0, ratios


def test_ppo_moves_less_than_pg():
    """How far the mean moves in iteration 1 (the shipped study's mean after it, less its start)."""
    pg, ppo = (np.linalg.norm(np.diff(study("methods").data[m]["mean"][:, :2], axis=1)[:, 0], axis=1)
               for m in ("pg", "ppo"))
    assert np.median(ppo) < 0.5 * np.median(pg), (ppo, pg)


def test_ppo_cma_stretches_variance_along_the_progress_direction():
    """Started at (-1, 0), the optimum lies along the x axis, so a diagonal covariance can show the
    stretch: in iteration 1's variance phase the std along x (the progress direction) grows while
    the perpendicular one does not.  (From (-1, -1), growing along both axes would look the same.)
    Read from the shipped ``stretch`` study: its std after iteration 1 is the variance phase's (the
    mean phase leaves it: test_the_shipped_study_is_what_run_didactic_computes)."""
    sd = study("stretch").data["PPO-CMA-m from (-1, 0)"]["std"]  # (seeds, iterations 0..3, axes)
    along, across = (sd[:, 1] / sd[:, 0]).T
    assert np.median(along) > 1.2 and np.sum(along > 1.05) >= 9, along
    assert np.median(across) < 1.0 and np.all(across < along), (along, across)


@pytest.mark.slow  # pretrains seed 3 for three methods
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


@pytest.mark.slow  # pretrains seeds 5 and 6 and runs three times per method
@pytest.mark.parametrize("method", ["ppo", "ppo-cma-m"])
def test_same_seed_bitwise_identical(method):
    a = run_didactic(method, seed=5, iterations=3, minibatch_steps=20)
    b = run_didactic(method, seed=5, iterations=3, minibatch_steps=20)
    c = run_didactic(method, seed=6, iterations=3, minibatch_steps=20)
    for ea, eb in zip(a, b):
        for key in ea:
            assert np.array_equal(ea[key], eb[key]), key
    assert not np.array_equal(a[-1]["step_mean"], c[-1]["step_mean"])


@pytest.mark.slow  # didactic runs in other dimensions: pretraining no other test shares
def test_optimum_and_dimension_can_be_set():
    t = run_didactic("ppo-cma-m", seed=0, iterations=12, dim=3, optimum=[0.5, -0.5, 0.0])
    assert t[0]["actions"].shape[1] == 3
    assert np.linalg.norm(t[-1]["step_mean"][-1, 0] - [0.5, -0.5, 0.0]) < 0.3


@pytest.mark.slow  # several seconds: out of make test-fast's two minutes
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
