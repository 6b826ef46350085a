"""The core-hour estimate of the sweep specs (ppocma.sweep.estimate) and its cost model."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ppocma.sweep import Run, planned_identity
from ppocma.sweep import estimate as estimate_module

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "book" / "results" / "specs"


@pytest.fixture(scope="module")
def estimate():
    return estimate_module


COSTS = {"per_step": {"Hopper-v5": {"ppo": 2e-4, "ppo-cma": 3e-4}},
         "per_iteration": {"Hopper-v5": {"ppo": 0.2, "ppo-cma": 1.0}},
         "minibatch_ratio": {"ppo": {"128": 1.0, "512": 2.5}, "ppo-cma": {"128": 0.4, "512": 1.0}}}


def test_a_run_costs_its_steps_and_its_iterations(estimate):
    """steps x per_step + steps / N x per_iteration x the minibatch's ratio x K / 100."""
    run = Run("Hopper-v5", "ppo-cma-m", 0, 1_000_000, (("N", 8000),))
    assert estimate.model_seconds(run, COSTS) == pytest.approx(1e6 * 3e-4 + 125 * 1.0)
    small = Run("Hopper-v5", "ppo-cma-m", 0, 1_000_000, (("N", 500), ("minibatch", 128)))
    assert estimate.model_seconds(small, COSTS) == pytest.approx(1e6 * 3e-4 + 2000 * 1.0 * 0.4)
    # the paper's PPO: N 2000, minibatch 128 unless set; K scales the updates
    ppo = Run("Hopper-v5", "ppo", 0, 1_000_000, (("K", 50), ("minibatch", 512)))
    assert estimate.model_seconds(ppo, COSTS) == pytest.approx(1e6 * 2e-4 + 500 * 0.2 * 2.5 * 0.5)
    # at a small N the updates are most of the run: more seconds per step than at a large N
    per_step = [estimate.model_seconds(Run("Hopper-v5", "ppo-cma-m", 0, 10**6, (("N", n),)), COSTS) for n in (500, 32000)]
    assert per_step[0] > 4 * per_step[1]


def test_what_the_model_does_not_cover_is_none(estimate):
    assert estimate.model_seconds(Run("Ant-v5", "ppo-cma-m", 0, 10**6), COSTS) is None           # task not measured
    assert estimate.model_seconds(Run("Hopper-v5", "ppo", 0, 10**6, (("minibatch", 256),)), COSTS) is None
    assert estimate.model_seconds(Run("Hopper-v5", "sb3-ppo", 0, 10**6), COSTS) is None           # outside baseline


def test_the_cached_identity_is_planned_identity(estimate):
    """run_key caches the config per method and settings; it must equal ppocma.sweep.planned_identity."""
    runs = [Run(env, method, seed, 10**6, settings) for env in ("Hopper-v5", "Walker2d-v5") for seed in (0, 3)
            for method, settings in (("ppo", (("N", 4000), ("eps", 0.02))), ("ppo-cma-m", (("H", 5),)),
                                     ("ablation-no-mirror-no-history", ()))]
    for run in runs:
        assert estimate.run_key(run) == json.dumps(planned_identity(run), sort_keys=True)
    assert estimate.run_key(Run("Hopper-v5", "sb3-ppo", 1, 10**6)) == "Hopper-v5-sb3-ppo-1"


@pytest.mark.slow  # several seconds: out of make test-fast's two minutes
def test_the_shipped_estimate_is_what_the_module_prints(estimate, capsys):
    """ESTIMATE.md is regenerated whenever the specs, the shipped runs or costs.json change; the book's
    specs are the default folder, and ``--specs`` names it."""
    assert (SPECS / "costs.json").is_file(), "costs.json: python benchmarks/run_cost.py --json book/results/specs/costs.json"
    assert estimate.default_specs() == SPECS
    assert estimate.main([]) == 0
    printed = capsys.readouterr().out
    assert printed == (SPECS / "ESTIMATE.md").read_text(), (
        "book/results/specs/ESTIMATE.md is stale: python -m ppocma.sweep.estimate > book/results/specs/ESTIMATE.md")
    assert estimate.main(["--specs", str(SPECS)]) == 0
    assert capsys.readouterr().out == printed


def test_the_old_script_path_is_only_a_shim():
    """book/results/specs/estimate.py (named by ESTIMATE.md and the legacy reproduce.sh) holds no copy of
    the model: it calls ppocma.sweep.estimate."""
    shim = (SPECS / "estimate.py").read_text().splitlines()
    assert len(shim) <= 3 and "from ppocma.sweep.estimate import main" in shim


@pytest.mark.slow  # trains three quadratic runs
def test_shipped_cpu_reads_only_runs_that_log_it_and_cpu_check_says_so(estimate, tmp_path):
    """A finished run that logs cpu_time is measured; one from before the column (NaN) and an
    unfinished one are not; cpu_check words the logged CPU seconds against the model's."""
    from ppocma.cli import main

    for name, steps in (("new", 600), ("short", 600)):
        assert main(["train", "--env", "ppocma/Quadratic-v0", "--method", "ppo", "--N", "100", "--K", "2",
                     "--steps", str(steps), "--seed", "0", "--out", str(tmp_path / name), "--quiet"]) == 0
    old = tmp_path / "old"
    assert main(["train", "--env", "ppocma/Quadratic-v0", "--method", "ppo", "--N", "100", "--K", "2",
                 "--steps", "600", "--seed", "1", "--out", str(old), "--quiet"]) == 0
    log = old / "progress.csv"
    log.write_text("".join(",".join(line.split(",")[:-1]) + "\n" for line in log.read_text().splitlines()))
    run = json.loads((tmp_path / "short" / "run.json").read_text())
    run["steps"] = 10**6  # asked for more than it has done
    (tmp_path / "short" / "run.json").write_text(json.dumps(run))
    cpu, wall = estimate.shipped_cpu(tmp_path), estimate.shipped_wall(tmp_path)
    assert len(cpu) == 1 and len(wall) == 2  # "old" has a wall time but no CPU time
    (key, seconds), = cpu.items()
    assert json.loads(key)["seed"] == 0 and 0 < seconds
    assert estimate.cpu_check({}).startswith("No shipped run logs its CPU time yet")
    words = estimate.cpu_check({"a": (3.0, 2.0), "b": (1.0, 2.0)})
    assert "2 shipped runs log their CPU seconds" in words and "1.00 in total, median 1.00, from 0.50 to 1.50" in words
