"""The seed studies the book loads: the shipped runs are what the code computes, and the didactic
claims hold over their seeds.  Only a small subset is recomputed (the studies take minutes)."""

from pathlib import Path

import numpy as np
import pytest

import ppocma
from machine_fixtures import check_any
from ppocma.cli import main
from ppocma.analysis.study import STUDIES, SeedStudy, load_run, load_study, run_named, run_path

RESULTS = Path(__file__).resolve().parents[1] / "book" / "results" / "didactic"
START_STD = 0.25


RECOMPUTED = Path(__file__).parent / "data" / "recomputed"


@pytest.mark.parametrize("name, variant", [("stretch", "PPO-CMA-m from (-1, 0)"), ("methods", "ppo")])
def test_a_shipped_run_equals_its_recomputation(tmp_path, name, variant):
    """Seed 0 of PPO in the ``methods`` study and of the stretch study, recomputed, bit for bit:
    equal to the shipped run on a machine with the kernels that made it, and to this kind of
    machine's recomputation (tests/data/recomputed, tests/machine_fixtures.py) on another."""
    run_named(name, seeds=[0], variants=[variant], folder=tmp_path)
    (fresh,) = tmp_path.rglob("seed-0.npz")
    rel = fresh.relative_to(tmp_path)
    new = load_run(fresh)[1]

    def differences(path: Path) -> list[str]:
        old = load_run(path)[1]
        assert sorted(old) == sorted(new)
        return [k for k in new if not np.array_equal(new[k], old[k], equal_nan=True)]

    check_any(RESULTS / rel, differences, f"copying a fresh `ppocma study {name} --seeds 0` run of "
              f"{variant!r} to tests/data/recomputed/{rel.parent}/seed-0.<numerics>.npz",
              where=RECOMPUTED / rel.parent)


def test_every_shipped_run_names_what_was_run():
    files = sorted(RESULTS.rglob("seed-*.npz"))
    assert files, f"no study runs under {RESULTS}"
    for f in files:
        header, run = load_run(f)
        assert f == run_path(RESULTS, header["spec"], header["problem"], header["iterations"], header["seed"])
        assert run["distance"].shape == (header["iterations"] + 1,)


@pytest.fixture(scope="module")
def methods():
    return load_study("methods", RESULTS)


MIN_SEEDS = 10
"""The seeds every claim about the methods stands on (issue 10: at least 10; seeds 0-9 are shipped)."""


def test_ppo_variance_collapses_before_the_optimum_over_seeds(methods):
    """Over the shipped seeds: PPO's std falls below half its start while its mean is still more
    than 0.1 from the optimum in at least 80% of the runs; and its median final distance is
    several times PPO-CMA-m's."""
    sd, dist = methods.std("ppo"), methods.distance("ppo")
    assert sd.shape[0] >= MIN_SEEDS and len(methods.seeds["ppo-cma-m"]) >= MIN_SEEDS
    collapsed = [np.any((sd[i] < 0.5 * sd[i, 0]) & (dist[i] > 0.1)) for i in range(sd.shape[0])]
    assert sum(collapsed) >= 0.8 * len(collapsed), collapsed
    assert np.array_equal(methods.collapsed("ppo"), collapsed)
    ppo_end = np.median(methods.final("ppo"))
    cma_end = np.median(methods.final("ppo-cma-m"))
    assert ppo_end > 4 * cma_end, (ppo_end, cma_end)


def test_ppo_rarely_jumps_over_seeds_0_to_9(methods):
    """At most 3 in 10 of PPO's runs over seeds 0-9 have an iteration whose mean moves > 5 std
    (PG, whose mean walks off, has them: the counter can count)."""
    seeds = methods.seeds["ppo"]
    jumps = methods.jumps("ppo")[[i for i, s in enumerate(seeds) if s < 10]]
    assert len(jumps) >= MIN_SEEDS and np.sum(jumps > 0) <= 0.3 * len(jumps), jumps
    assert np.all(methods.jumps("pg") > 0)


def test_quadratic_condition_and_rotation():
    env = ppocma.QuadraticEnv(condition=100.0, rotation=45.0)
    floor, wall = np.array([1.0, 1.0]) / np.sqrt(2), np.array([1.0, -1.0]) / np.sqrt(2)
    np.testing.assert_allclose(env.objective(np.stack([floor, wall])), [-1.0, -100.0])
    np.testing.assert_allclose(np.linalg.eigvalsh(env.hessian), [1.0, 100.0])
    e3 = ppocma.QuadraticEnv(dim=3, condition=100.0)
    np.testing.assert_allclose(np.diag(e3.hessian), [1.0, 10.0, 100.0])
    plain = ppocma.QuadraticEnv(rotation=30.0)  # condition 1: a rotation changes nothing
    a = np.random.default_rng(0).normal(size=(5, 2))
    np.testing.assert_array_equal(plain.objective(a), -np.sum(a ** 2, axis=1))
    import gymnasium as gym

    made = gym.make(ppocma.QUADRATIC_ENV_ID, condition=10.0, rotation=90.0)
    np.testing.assert_allclose(made.unwrapped.hessian, np.diag([10.0, 1.0]), atol=1e-12)


@pytest.mark.parametrize("kwargs,match", [
    (dict(optimum=[3.0, 0.0]), r"outside the action box \[\[-2.0, -2.0\], \[2.0, 2.0\]\].*coordinate 1 is 3"),
    (dict(optimum=[0.0, -2.5], low=-2, high=[2, 1]), r"coordinate 2 is -2.5, allowed -2 to 1"),
    (dict(condition=0.5), "condition must be a finite number >= 1"),
    (dict(dim=1, rotation=10.0), "rotation needs dim >= 2"),
])
def test_quadratic_refuses_bad_shapes_with_a_clear_message(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ppocma.QuadraticEnv(**kwargs)


def test_cli_names_the_box_for_an_unreachable_optimum(capsys):
    assert main(["quadratic", "--optimum", "2.5,0", "--iterations", "1"]) == 2
    assert "outside the action box" in capsys.readouterr().err


def test_unknown_study_and_variant_are_named():
    with pytest.raises(ValueError, match="unknown study 'nope'.*methods"):
        run_named("nope")
    with pytest.raises(ValueError, match="has no variant 'x'"):
        run_named("methods", variants=["x"])
    assert set(STUDIES) >= {"methods", "table1", "history", "eps", "rotated", "stretch"}


def test_a_diagonal_covariance_follows_an_axis_aligned_valley_but_not_a_rotated_one():
    """Chapter 6's claim over 10 seeds: in the valley of condition number 100 along the axes,
    PPO-CMA's ellipse stretches first down the wall (in iterations 1-5 the std ratio, floor over
    wall, falls to a median below 0.5), then along the floor (its peak has a median above 5), and the
    mean gets close (median final f below 0.01); turned by 45 degrees the ratio
    stays near 1, as it must by symmetry, and the median final f is over ten times as large."""
    ill, rot = load_study("ill", RESULTS), load_study("rotated", RESULTS)
    for study in (ill, rot):
        assert len(study.seeds["ppo-cma"]) >= MIN_SEEDS
    peak = {name: np.median(st.aspect("ppo-cma").max(axis=1)) for name, st in (("ill", ill), ("rot", rot))}
    assert peak["ill"] > 5 and peak["rot"] < 2, peak
    assert np.median(ill.early_aspect("ppo-cma")) < 0.5
    for study in (ill, rot):   # and PPO's jumps, rare on the round quadratic, come back in both valleys
        assert np.sum(study.jumps("ppo") > 0) >= 0.8 * len(study.seeds["ppo"])
    f_ill, f_rot = np.median(ill.final("ppo-cma", "f")), np.median(rot.final("ppo-cma", "f"))
    assert f_ill < 0.01 and f_rot > 10 * f_ill, (f_ill, f_rot)


def test_mirroring_zigzags_across_the_rotated_valley():
    """Chapter 6's account of why mirroring hurts in the rotated valley, over its 10 seeds: without
    mirroring the mean's median step across the valley is under half its step along the floor, with
    mirroring it is larger than the step along, and the mean sits over twice as far from the floor."""
    rot = load_study("rotated", RESULTS)
    zigzag = {v: np.median(rot.zigzag(v, (1, 1))) for v in ("ppo-cma", "ppo-cma-m")}
    offset = {v: np.median(rot.offset(v, (1, 1))) for v in ("ppo-cma", "ppo-cma-m")}
    assert zigzag["ppo-cma"] < 0.5 and zigzag["ppo-cma-m"] > 1, zigzag
    assert offset["ppo-cma-m"] > 2 * offset["ppo-cma"], offset


def test_a_study_on_another_quadratic_keeps_its_runs_apart(tmp_path):
    """table1-far's runs (optimum (1.5, 1.5)) and table1-ill's (condition 100) are named by their
    problem, so they never load as, or overwrite, the 2-D bowl's runs of the same variants."""
    from ppocma.analysis.study import _named_spec, _problem

    paths = {}
    for name in ("table1", "table1-far", "table1-ill"):
        spec = _named_spec(name)
        paths[name] = run_path(tmp_path, spec["methods"]["full PPO-CMA-m"], _problem(spec), spec["iterations"], 0)
    assert len(set(paths.values())) == 3
    assert "optimum" in str(paths["table1-far"]) and "-c100" in str(paths["table1-ill"])
    with pytest.raises(ValueError, match="no runs of study 'table1-far'"):
        load_study("table1-far", tmp_path)


def test_band_title_counts_the_seeds_of_each_shown_variant():
    """The title counts seeds, not variants (it once said "over 2 seeds" for two 10-seed variants)."""
    from types import SimpleNamespace

    from ppocma_viz.bands import seeds_label
    from ppocma_viz.style import method_label

    study = SimpleNamespace(seeds={"pg": list(range(10)), "pg-pos": list(range(10)), "ppo-cma-m": list(range(20))})
    assert seeds_label(study, ["pg", "pg-pos"]) == "10 seeds"
    assert seeds_label(study, ["pg"]) == "10 seeds"
    assert seeds_label(study, ["pg", "ppo-cma-m"]) == f"10 ({method_label('pg')}) and 20 ({method_label('ppo-cma-m')}) seeds"


def test_valley_geometry_of_a_known_path():
    """``zigzag``, ``offset`` and ``early_aspect`` on paths drawn by hand: a mean that walks down the
    floor of the (1, 1) valley has zig-zag 0 and offset 0; one that hops from wall to wall by 0.1
    across while moving 0.05 along has zig-zag 2 and offset 0.05; the ratio of stds is read in
    iterations 1-5 only."""
    u, v = np.array([1.0, 1.0]) / np.sqrt(2), np.array([1.0, -1.0]) / np.sqrt(2)
    t = np.arange(7)[:, None]
    walk = (1 - 0.1 * t) * u                                   # (7, 2): straight down the floor
    hop = (1 - 0.05 * t) * u + 0.05 * np.where(t % 2, 1, -1) * v
    std = np.ones((2, 7, 2))
    std[1, 3] = [0.2, 1.0]   # seed 1 stretches across in iteration 3 ...
    std[1, 6] = [0.01, 1.0]  # ... and further in iteration 6, outside the first five
    st = SeedStudy({"a": {}}, {"a": [0, 1]}, 6, {}, {"a": {"mean": np.stack([walk, hop]), "std": std}})
    z, o = st.zigzag("a", (1, 1)), st.offset("a", (2, 2))
    assert z.shape == o.shape == (2, 6)
    assert np.allclose(z[0], 0) and np.allclose(o[0], 0)
    assert np.allclose(z[1], 2) and np.allclose(o[1], 0.05)
    assert np.allclose(st.early_aspect("a"), [1.0, 0.2])
    with pytest.raises(ValueError, match="floor must be a non-zero 2-D direction"):
        st.zigzag("a", (0, 0))
