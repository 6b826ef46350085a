"""``ppocma sweep``'s spec, run names, method options and scores, without Ray (see test_sweep_ray.py)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from ppocma import sweep as S
from ppocma.sweep import driver as D
from ppocma.sweep.results import result_row
from ppocma.sweep.rundirs import LOCKS, run_lock
from ppocma.config import PRESETS
from ppocma.analysis.scores import cell_scores, iqm, normalized_returns, stratified_bootstrap_iqm
from ppocma.runs import method_options, train_options
from waiting import finish, run as run_process

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "book" / "results" / "specs"


def _spec(tmp_path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = """
envs = ["ppocma/Quadratic-v0"]
methods = ["ppo", "ppo-cma-m"]
seeds = 2
steps = 200
[grid]
N = [16, 32]
H = [1, 5]
minibatch = 64
[grid.ppo]
eps = [0.2, 0.05]
"""


def test_grid_options_come_from_train_parser():
    opts = train_options()
    assert {"N", "H", "eps", "minibatch", "lr", "entropy", "K", "center_advantages"} <= set(opts)
    assert not {"env", "method", "seed", "steps", "out", "resume"} & set(opts)


def test_method_options_say_which_method_takes_what():
    assert "H" in method_options("ppo-cma-m") and "eps" not in method_options("ppo-cma-m")
    assert "eps" in method_options("ppo") and "H" not in method_options("ppo")
    assert "H" not in method_options("ablation-no-mirror-no-history")  # H = 1 is what it ablates
    assert "H" in method_options("ablation-no-mirror")
    for m in PRESETS:
        assert {"N", "minibatch", "lr", "entropy"} <= method_options(m) <= set(train_options())
    with pytest.raises(ValueError, match="unknown preset"):
        method_options("sb3-ppo-typo")
    assert method_options("sb3-ppo") == {"N", "minibatch", "eps", "lr", "entropy", "gamma", "gae_lambda"}


def test_string_options_and_baselines_in_a_spec(tmp_path):
    spec = S.load_spec(_spec(tmp_path, "envs = ['Hopper-v5']\nmethods = ['ppo-cma-m', 'sb3-ppo']\nseeds = 1\n"
                                       "steps = 100\n[grid]\nnetwork = ['plain', 'authors']\nN = [64]\n"))
    names = sorted(r.name for r in spec.runs())
    assert names == ["Hopper-v5-ppo-cma-m-N=64-network=authors-0", "Hopper-v5-ppo-cma-m-N=64-network=plain-0",
                     "Hopper-v5-sb3-ppo-N=64-0"]  # sb3-ppo takes no --network
    with pytest.raises(S.SpecError, match="grid.network: 'fancy' is not allowed; allowed: authors, plain"):
        S.load_spec(_spec(tmp_path, "envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\nsteps = 100\n"
                                    "[grid]\nnetwork = ['fancy']\n", "b.toml"))


def test_spec_expands_without_crossing_keys_a_method_does_not_take(tmp_path):
    spec = S.load_spec(_spec(tmp_path, GOOD))
    runs = spec.runs()
    ppo = [r for r in runs if r.method == "ppo"]
    cma = [r for r in runs if r.method == "ppo-cma-m"]
    assert len(ppo) == 2 * 2 * 2 and len(cma) == 2 * 2 * 2  # N x eps x seeds; N x H x seeds
    assert all("H" not in dict(r.settings) for r in ppo)
    assert all("eps" not in dict(r.settings) for r in cma)
    names = {r.name for r in runs}
    assert "ppocma_Quadratic-v0-ppo-N=16-eps=0.2-minibatch=64-1" in names
    assert "ppocma_Quadratic-v0-ppo-cma-m-H=5-N=32-minibatch=64-0" in names
    assert len(names) == len(runs)


def test_run_names_follow_the_fixed_convention():
    assert S.run_name("Hopper-v5", "ppo-cma-m", {}, 0) == "Hopper-v5-ppo-cma-m-0"
    assert (S.run_name("Humanoid-v5", "ppo-cma-m", {"N": 32000, "minibatch": 512, "H": 9}, 0)
            == "Humanoid-v5-ppo-cma-m-H=9-N=32000-minibatch=512-0")
    assert S.run_name("ppocma/Quadratic-v0", "ppo", {"eps": 0.2, "N": 16}, 1) == "ppocma_Quadratic-v0-ppo-N=16-eps=0.2-1"
    assert S.run_name("X-v0", "ppo", {"lr": 3e-4, "eps": 1.0, "center_advantages": False}, 2) == \
        "X-v0-ppo-center_advantages=false-eps=1-lr=0.0003-2"


def test_run_argv_is_a_train_command_line(tmp_path):
    from ppocma.cli import build_parser

    run = S.Run("ppocma/Quadratic-v0", "ppo", 3, 200, (("N", 16), ("center_advantages", False), ("eps", 0.05)))
    args = build_parser().parse_args(run.argv(tmp_path / "r", resume=True))
    assert (args.env, args.method, args.seed, args.steps, args.N, args.eps) == ("ppocma/Quadratic-v0", "ppo", 3,
                                                                                200, 16, 0.05)
    assert args.center_advantages is False and args.resume and args.quiet


BAD = [
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\n", "missing key 'steps'"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\nsteps = 100\ncolour = 1\n", "unknown key 'colour'"),
    ("envs = ['Nope-v9']\nmethods = ['ppo']\nseeds = 1\nsteps = 100\n", "envs: unknown env 'Nope-v9'"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo-cmaa']\nseeds = 1\nsteps = 100\n", "methods: unknown method 'ppo-cmaa'"),
    ("envs = []\nmethods = ['ppo']\nseeds = 1\nsteps = 100\n", "envs: the list is empty"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = []\nsteps = 100\n", "seeds: the list is empty"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 'two'\nsteps = 100\n", "seeds: expected a count"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\nsteps = 'lots'\n", "steps: expected a number"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\nsteps = 100\n[grid]\nNN = [1]\n",
     "grid.NN: unknown ppocma train option 'NN'; allowed: H, K, N,"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\nsteps = 100\n[grid]\nN = []\n", "grid.N: the list is empty"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\nsteps = 100\n[grid]\nN = ['big']\n",
     "grid.N: expected a number"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\nsteps = 100\n[grid]\nN = [0]\n",
     "grid.N: expected an integer 1.."),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\nsteps = 100\n[grid]\nH = [5]\n",
     "grid.H: none of the methods (ppo) takes H"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo', 'ppo-cma']\nseeds = 1\nsteps = 100\n[grid.ppo]\nH = [5]\n",
     "grid.ppo.H: method ppo does not take H"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\nsteps = 100\n[grid.pg]\nN = [5]\n",
     "grid.pg: 'pg' is not one of this spec's methods"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\nsteps = 100\n[grid]\neps = [1.5]\n",
     "method ppo with eps=1.5: Config.clip_eps = 1.5 is invalid"),
    ("envs = ['Hopper-v5']\nmethods = ['ppo']\nseeds = 1\nsteps = 100\n[grid]\ncenter_advantages = [1]\n",
     "grid.center_advantages: expected true or false"),
    ("envs = ['Hopper-v5'\n", "not valid TOML"),
]


@pytest.mark.parametrize("text,message", BAD, ids=[m.split(":")[0][:30] for _, m in BAD])
def test_bad_spec_is_refused_naming_file_and_key(tmp_path, text, message):
    path = _spec(tmp_path, text)
    with pytest.raises(S.SpecError) as info:
        S.load_spec(path)
    assert str(path) in str(info.value)
    assert message in str(info.value)


@pytest.mark.slow  # two fresh `python -m ppocma` processes
def test_bad_spec_on_the_command_line_runs_nothing(tmp_path):
    path = _spec(tmp_path, BAD[3][0])
    out = tmp_path / "out"
    proc = run_process([sys.executable, "-m", "ppocma", "sweep", str(path), "--out", str(out)], cpu=120, cwd=ROOT)
    assert proc.returncode == 2
    assert "unknown method 'ppo-cmaa'" in proc.stderr and str(path) in proc.stderr
    assert not out.exists()
    missing = run_process([sys.executable, "-m", "ppocma", "sweep", str(tmp_path / "none.toml"), "--out", str(out)],
                          cpu=120, cwd=ROOT)
    assert missing.returncode == 2 and "cannot read the spec" in missing.stderr and not out.exists()


@pytest.mark.parametrize("spec_file", sorted(SPECS.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_specs_parse(spec_file):
    spec = S.load_spec(spec_file)
    runs = spec.runs()
    assert runs and len({r.name for r in runs}) == len(runs)


def test_shipped_spec_sizes():
    counts = {p.name: len(S.load_spec(p).runs()) for p in SPECS.glob("*.toml")}
    assert counts["fig4-reduced.toml"] == 3 * (9 + 9) * 2 == 108
    assert counts["table1.toml"] == 7 * 4 * 2
    assert counts["suite.toml"] == 7 * 2 * 2
    assert counts["humanoid-ppo-cma-m.toml"] == 3 and counts["humanoid-ppo.toml"] == 2
    assert sum(counts[f"paper-full-{s}.toml"] for s in ("ppo-minibatch", "ppo-entropy", "ppo-cma")) == 700 * 7 * 5


def test_iqm_is_scipy_trim_mean():
    scipy_stats = pytest.importorskip("scipy.stats")
    x = np.random.default_rng(0).normal(size=23)
    assert iqm(x) == pytest.approx(scipy_stats.trim_mean(x, 0.25))


def test_stratified_bootstrap_resamples_within_tasks():
    point, lo, hi = stratified_bootstrap_iqm([[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]], reps=200)
    assert (point, lo, hi) == (0.5, 0.5, 0.5)  # each task keeps its count: no resample is all zeros
    point, lo, hi = stratified_bootstrap_iqm([[0.0, 0.2, 0.9, 1.0], [0.1, 0.5, 0.6, 0.7]], reps=500)
    assert lo < point < hi


def test_comparisons_in_words_need_two_seeds_and_say_whether_the_bands_overlap():
    from ppocma.analysis.scores import compare_seeds, milestone_verdict, per_task_verdict, prose_number

    assert compare_seeds([10, 12], [1, 3]) == "ahead by 9 (the bands of one std do not overlap)"
    assert compare_seeds([-4.2, -4.4], [-4.0, -4.1]) == "behind by 0.25 (the bands of one std do not overlap)"
    assert compare_seeds([10, 20], [12, 14]) == "within the bands of one std, the means 2 apart"   # no lead
    assert compare_seeds([10], [1, 3]) is None and compare_seeds([10, 12], []) is None
    assert prose_number(4190.4) == "4190" and prose_number(0.444) == "0.44" and prose_number(-5.96) == "-6"
    words = milestone_verdict({1e6: [10, 12], 2e6: [20, 22], 5e6: [30, 31]},
                              {1e6: [1, 3], 2e6: [1, 3], 5e6: [9]}, "A", "B")
    assert words == ("at 1M ahead by 9 (the bands of one std do not overlap); at 2M ahead by 19 (the bands of one "
                     "std do not overlap); at 5M not compared yet: A has 2 seed(s) and B 1, and a band needs two "
                     "of each")
    assert per_task_verdict({"Hopper": ([10, 12], [1, 3]), "Ant": ([5], [4, 6])}) == (
        "Hopper ahead by 9 (the bands of one std do not overlap); Ant not compared yet (fewer than two seeds of each)")
    assert per_task_verdict({}) == "no task has both yet"


def test_some_of_says_all_when_every_one_is_there():
    from ppocma.analysis.scores import some_of

    assert some_of(2, 3, "tasks") == "2 of the 3 tasks"
    assert some_of(3, 3, "tasks") == "all 3 tasks"
    assert some_of(1, 1, "tasks") == "the one task"
    assert some_of(0, 7, "tasks", whose="the spec's") == "0 of the spec's 7 tasks"


def test_cell_scores_follow_the_appendix():
    rows = [dict(env="a", method="p", N=1, score=0.0), dict(env="a", method="p", N=2, score=10.0),
            dict(env="a", method="q", N=1, score=5.0), dict(env="b", method="p", N=1, score=-3.0),
            dict(env="b", method="p", N=2, score=-1.0), dict(env="b", method="q", N=1, score=-2.0),
            dict(env="b", method="q", N=1, score=math.nan, status="failed")]
    assert normalized_returns(rows[:3]) == [0.0, 1.0, 0.5]
    cells = cell_scores(rows, ("method", "N"), reps=100)
    assert set(cells) == {("p", 1), ("p", 2), ("q", 1)}
    assert cells[("p", 2)]["mean"] == 1.0 and cells[("p", 2)]["score"] == 1.0  # best cell is 1
    assert cells[("q", 1)]["mean"] == pytest.approx(0.5) and cells[("q", 1)]["score"] == pytest.approx(0.5)
    assert cells[("p", 1)]["runs"] == 2 and cells[("p", 1)]["tasks"] == 2 and cells[("q", 1)]["runs"] == 2


def test_a_shipped_log_is_a_finished_run_and_a_longer_one_is_refused_and_kept(tmp_path, monkeypatch):
    """A shipped copy (progress.csv and run.json, no checkpoint) of a finished run is finished: a
    sweep of its spec into that folder keeps it as it is (table1's sweep beside the suite's shipped
    runs, which share its PPO-CMA-m runs).  Asked for more steps it cannot be resumed: refused, and kept."""
    import dataclasses
    import shutil

    from ppocma.runs import CheckpointError

    runs = {r.name: r for r in S.load_spec(SPECS / "suite.toml").runs()}
    src = next(d for d in sorted((ROOT / "book" / "results" / "mujoco").iterdir()) if d.name in runs)  # shipped logs,
    run = runs[src.name]                                                                              # no checkpoint
    d = tmp_path / src.name
    shutil.copytree(src, d)
    state = S.run_state(d, run.steps)
    assert state["state"] == "finished" and state["log_only"] and state["total_steps"] >= run.steps
    assert D._train(run, d) is False  # nothing to do
    assert sorted(p.name for p in d.iterdir()) == ["progress.csv", "run.json"]
    monkeypatch.setattr(D, "run_task", lambda *a, **k: pytest.fail("a finished run was trained again"))
    one = S.parse_spec({"envs": [run.env], "methods": [run.method], "seeds": [run.seed], "steps": run.steps}, "<one>")
    assert [r.name for r in one.runs()] == [run.name]
    (row,) = S.sweep(one, tmp_path, serial=True, progress=False, log=lambda s: None)
    assert row["status"] == "finished" and row["steps"] >= run.steps and row["run_dir"] == run.name
    longer = dataclasses.replace(run, steps=run.steps * 2)
    assert S.run_state(d, longer.steps)["state"] == "stale"
    with pytest.raises(CheckpointError, match="no checkpoint.pt, so it cannot be resumed"):
        D._train(longer, d)
    assert (d / "progress.csv").read_bytes() == (src / "progress.csv").read_bytes()
    (d / "run.json").unlink()  # a log alone is no run
    assert S.run_state(d, run.steps)["state"] == "stale"


def test_the_task_body_trains_ships_and_resumes(tmp_path, monkeypatch):
    """What a Ray task runs (``run_task``), called here directly: on a cluster it trains in scratch
    and returns a slim copy's files; a later call resumes the scratch run to more steps."""
    import dataclasses

    from ppocma.runs import read_checkpoint

    monkeypatch.setenv("PPOCMA_SWEEP_SCRATCH", str(tmp_path / "scratch"))
    spec = S.parse_spec({"envs": ["ppocma/Quadratic-v0"], "methods": ["ppo-cma-m"], "seeds": 1, "steps": 48,
                         "grid": {"N": 16, "K": 5}}, "<t>")
    (run,) = spec.runs()
    result = D.run_task(run, str(tmp_path / "out"), True, "key")
    assert not (tmp_path / "out").exists()  # the worker never writes DIR on a cluster
    assert sorted(result["files"]) == ["checkpoint.pt", "progress.csv", "run.json"]
    D._write_shipped(tmp_path / "out" / run.name, result["files"])
    assert S.run_state(tmp_path / "out" / run.name, 48)["state"] == "finished"
    assert read_checkpoint(tmp_path / "out" / run.name)["meta"]["slim"] is True
    longer = D.run_task(dataclasses.replace(run, steps=96), str(tmp_path / "out"), True, "key")
    rows = longer["files"]["progress.csv"].decode().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == list(range(1, len(rows) + 1)) and longer["summary"]["steps"] >= 96


def test_results_of_two_specs_in_one_folder_are_both_kept(tmp_path, monkeypatch):
    from ppocma.sweep import Run
    from ppocma.sweep.results import result_row

    out = tmp_path / "out"
    out.mkdir()
    a = Run("ppocma/Quadratic-v0", "ppo", 0, 10, (("N", 16),))
    S.write_results(out / S.RESULTS, [result_row(a, out, "finished")])
    spec = S.parse_spec({"envs": ["ppocma/Quadratic-v0"], "methods": ["ppo"], "seeds": 1, "steps": 10,
                         "grid": {"N": 32}}, "<t>")
    b = spec.runs()[0]
    (out / b.name).mkdir()
    (out / b.name / "checkpoint.pt").write_bytes(b"x")  # damaged: its task would fail; no Ray needed here
    rows = {r["name"]: r for r in S.read_results(out / S.RESULTS)}
    assert list(rows) == [a.name]
    # the table a sweep writes before it starts Ray keeps the other spec's row

    class Stop(Exception):
        pass

    def no_ray(*args, **kwargs):
        raise Stop

    monkeypatch.setattr(D, "quiet_ray_env", no_ray)
    with pytest.raises(Stop):
        S.sweep(spec, out, progress=False, log=lambda s: None)
    names = [r["name"] for r in S.read_results(out / S.RESULTS)]
    assert names == [a.name, b.name]


def test_a_sweep_keeps_rows_that_another_sweep_of_the_same_folder_wrote_while_it_ran(tmp_path):
    """Two specs' sweeps share DIR at the same time (as the Humanoid lanes did): the row another sweep
    finishes between two of this sweep's saves survives them.  Each save once wrote back the table
    this sweep had read at its start, which put a finished run of another spec back to pending."""
    from ppocma.sweep import Run
    from ppocma.sweep.results import result_row

    spec = S.parse_spec(dict(TINY, methods=["ppo-cma-m"], steps=32), "<tiny>")
    other = Run("ppocma/Quadratic-v0", "ppo", 5, 32, (("N", 16),))
    S.save_results(tmp_path, [result_row(other, tmp_path, "pending")])
    seen = []

    def log(line):   # after this sweep's first finished run, the other sweep finishes its run
        seen.append(line)
        if len(seen) == 1:
            S.save_results(tmp_path, [dict(result_row(other, tmp_path, "pending"), status="finished", score=7.0)])

    S.sweep(spec, tmp_path, serial=True, progress=False, log=log)
    status = {r["name"]: r["status"] for r in S.read_results(tmp_path)}
    assert status == {other.name: "finished", **{r.name: "finished" for r in spec.runs()}}, status


def _save_many(out, name, n):
    for i in range(n):
        S.save_results(out, [{"name": name, "env": "e", "method": "ppo", "seed": 0, "status": "pending",
                              "score": float(i)}])


@pytest.mark.slow  # four spawned processes, each importing the library
def test_concurrent_saves_lose_no_row(tmp_path):
    """Four processes each saving their own row twenty times: every row is in the table at the end
    (the lock serialises each read-merge-write)."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_save_many, args=(tmp_path, f"run-{k}", 20)) for k in range(4)]
    for p in procs:
        p.start()
    finish(*procs, cpu=300)  # on their progress, not the wall clock (tests/waiting.py)
    assert [p.exitcode for p in procs] == [0] * 4
    rows = S.read_results(tmp_path)
    assert sorted(r["name"] for r in rows) == [f"run-{k}" for k in range(4)]
    assert all(r["score"] == 19.0 for r in rows)


def test_a_run_killed_before_its_first_checkpoint_is_cleared_with_its_lock_file(tmp_path):
    """A SIGKILLed `ppocma train` leaves run.json and its (no longer held) train.lock: the sweep
    clears both and starts the run again instead of failing it (found by the killed-driver test)."""
    from ppocma.runs import rundir
    from ppocma.sweep.rundirs import clear_stale

    run = tmp_path / "ppocma_Quadratic-v0-ppo-0"
    run.mkdir()
    (run / "run.json").write_text("{}")
    (run / rundir.LOCK).write_text("12345\n")
    (run / "checkpoint.pt.k2x9.tmp").write_bytes(b"half")  # what a kill during a write leaves
    clear_stale(run)
    assert list(run.iterdir()) == []
    (run / "notes.txt").write_text("mine")
    with pytest.raises(Exception, match="holds notes.txt but no checkpoint.pt"):
        clear_stale(run)
    assert (run / "notes.txt").exists()


TINY = {"envs": ["ppocma/Quadratic-v0"], "methods": ["ppo", "ppo-cma-m"], "seeds": 1, "steps": 48,
        "grid": {"N": 16, "K": 3, "network": "plain", "H": [1, 3]}}


def test_a_serial_sweep_trains_what_is_missing_retries_and_records_a_failure(tmp_path, monkeypatch):
    """``sweep(serial=True)`` (``--serial``): no Ray, the same directories, retries and table."""
    spec = S.parse_spec(dict(TINY, methods=["ppo-cma-m"], steps=32), "<tiny>")
    names = [r.name for r in spec.runs()]
    bad = "ppocma_Quadratic-v0-ppo-cma-m-H=3-K=3-N=16-network=plain-0"
    real, calls = D.run_task, []

    def task(run, *args, **kwargs):
        calls.append(run.name)
        if run.name == bad:
            raise RuntimeError("no such optimum")
        return real(run, *args, **kwargs)

    monkeypatch.setattr(D, "run_task", task)
    lines = []
    rows = S.sweep(spec, tmp_path, serial=True, retries=1, progress=False, log=lines.append)
    assert [r["name"] for r in rows] == names and calls.count(bad) == 2  # tried, retried once
    status = {r["name"]: r["status"] for r in S.read_results(tmp_path / S.RESULTS)}
    assert status == {n: "failed" if n == bad else "finished" for n in names}
    failed = next(r for r in rows if r["name"] == bad)
    assert failed["error"] == "RuntimeError: no such optimum" and failed["attempts"] == 2
    assert all(math.isfinite(r["score"]) for r in rows if r["name"] != bad)
    bad = None  # the fault is gone: the same call trains only the failed run
    calls.clear()
    again = S.sweep(spec, tmp_path, serial=True, progress=False, log=lines.append)
    assert [r["status"] for r in again] == ["finished"] * len(names)
    assert calls == [failed["name"]]
    with pytest.raises(ValueError, match="cannot join a cluster"):
        S.sweep(S.parse_spec(dict(TINY, seeds=[7]), "<tiny>"), tmp_path, serial=True, address="127.0.0.1:1")


def test_coverage_says_which_runs_of_a_spec_a_shared_table_holds():
    spec = S.parse_spec(TINY, "<tiny>")
    a, b, c = (r.name for r in spec.runs())
    rows = [{"name": a, "status": "finished", "score": 1.0}, {"name": b, "status": "pending", "score": 0.5},
            {"name": "Hopper-v5-ppo-0", "status": "finished", "score": 3.0}]  # another spec's run
    cov = S.coverage(spec, rows)
    assert (cov["runs"], cov["finished"], cov["pending"], cov["missing"], cov["failed"]) == (3, [a], [b], [c], [])
    assert cov["rows"] == rows[:1] and cov["complete"] is False and cov["envs"] == [] and cov["envs_rows"] == []
    rows[1]["status"] = "failed"
    rows.append({"name": c, "status": "finished", "env": "ppocma/Quadratic-v0"})
    rows[0]["env"] = "ppocma/Quadratic-v0"
    cov = S.coverage(spec, rows)
    assert cov["failed"] == [b] and cov["finished"] == [a, c] and not cov["complete"] and cov["envs"] == []
    rows[1].update(status="finished", env="ppocma/Quadratic-v0")
    cov = S.coverage(spec, rows)
    assert cov["complete"] is True and cov["envs"] == ["ppocma/Quadratic-v0"] and len(cov["envs_rows"]) == 3
    two = S.parse_spec(dict(TINY, seeds=2, methods=["ppo"], grid={"N": 16}), "<tiny>")   # one cell, two seeds
    first = two.runs()[0]
    cov = S.coverage(two, [{"name": first.name, "status": "finished", "env": first.env}])
    assert cov["envs"] == [first.env] and not cov["complete"]           # one finished seed of each cell is enough


def test_a_run_that_another_spec_made_under_another_name_is_not_trained_again(tmp_path, monkeypatch):
    """Two specs in one DIR name the same run differently (B sets lr to the default that A leaves
    unset): B's sweep trains only its other run, its row points at A's directory, and the ship of B
    takes that directory once.  The planned identity is exactly what each trained run.json records."""
    import json

    from ppocma.sweep.ship import ship, shipped_runs

    base = {"envs": ["ppocma/Quadratic-v0"], "methods": ["ppo"], "seeds": 1, "steps": 32}
    a = S.parse_spec(dict(base, grid={"N": 16, "K": 3, "network": "plain"}), "<a>")
    b = S.parse_spec(dict(base, grid={"N": 16, "K": 3, "network": "plain", "lr": [3e-4, 1e-3]}), "<b>")
    (ra,), (twin, other) = a.runs(), b.runs()
    assert twin.name != ra.name and S.planned_identity(twin) == S.planned_identity(ra)
    out = tmp_path / "out"
    monkeypatch.setattr("ppocma.runs.train.commit", lambda: "0123456789abcdef0123456789abcdef01234567")  # shippable
    real, calls, lines = D.run_task, [], []
    monkeypatch.setattr(D, "run_task", lambda run, *a_, **k: calls.append(run.name) or real(run, *a_, **k))
    (row_a,) = S.sweep(a, out, serial=True, progress=False, log=lines.append)
    rows = {r["name"]: r for r in S.sweep(b, out, serial=True, progress=False, log=lines.append)}
    assert calls == [ra.name, other.name] and not (out / twin.name).exists()
    assert rows[twin.name]["status"] == "finished" and rows[twin.name]["run_dir"] == ra.name
    assert rows[twin.name]["score"] == row_a["score"] and rows[twin.name]["lr"] == 3e-4
    assert rows[other.name]["run_dir"] == other.name
    assert any(f"{twin.name}: the same run as {ra.name}" in line for line in lines)
    assert f"2 runs in <b>: 0 finished in {out}, 1 the same as finished runs there under other names, 0 to " \
        "resume, 1 to start" in lines[-2]  # then the score line of the one it trained
    for run in (ra, other):  # what the sweep plans is what train writes
        assert S.recorded_identity(out / run.name) == S.planned_identity(run)
    table = {r["name"]: r for r in S.read_results(out / S.RESULTS)}
    assert table[twin.name]["run_dir"] == ra.name and table[ra.name]["status"] == "finished"

    dest = tmp_path / "ship"
    ship(out, dest, [_spec(tmp_path, "\n".join([
        'envs = ["ppocma/Quadratic-v0"]', 'methods = ["ppo"]', "seeds = 1", "steps = 32",
        "[grid]", "N = 16", "K = 3", 'network = "plain"', "lr = [3e-4, 1e-3]"]), "b.toml")], log=lambda s: None)
    assert sorted(p.name for p in dest.iterdir() if p.is_dir()) == sorted([ra.name, other.name])
    assert f"the same run as `{ra.name}`" in (dest / "PROVENANCE.md").read_text()
    assert shipped_runs(dest, [tmp_path / "b.toml"])["b"]["finished"] == [dest / ra.name, dest / other.name]

    calls.clear()  # again: nothing to train, the twin found again
    assert [r["status"] for r in S.sweep(b, out, serial=True, progress=False, log=lines.append)] == ["finished"] * 2
    assert calls == []
    info = json.loads((out / ra.name / "run.json").read_text())
    del info["workers"], info["threads"]  # a run.json from before they were recorded: W = 1, its machine's threads
    (out / ra.name / "run.json").write_text(json.dumps(info))
    assert S.same_runs(out, [twin]) == {twin.name: ra.name}
    info["resumes"] = [{"steps": 64}]  # resumed to another budget: its numbers may differ from a 32-step run's
    (out / ra.name / "run.json").write_text(json.dumps(info))
    assert S.same_runs(out, [twin]) == {}
    seed1 = S.parse_spec(dict(base, seeds=[1], grid={"N": 16, "K": 3, "network": "plain", "lr": 3e-4}), "<c>")
    assert S.same_runs(out, seed1.runs()) == {}  # another seed is another run


def _cooperating_driver(out, spec_doc, barrier, trained_log, lines_log):
    """One of two serial drivers of one spec into one DIR (a spawned process): records each run it
    really trains (not one the other finished), and holds each run 1 s so the two overlap."""
    import os
    import time

    from ppocma import sweep as S2

    real = D._train

    def slow_train(run, run_dir):
        if S2.run_state(run_dir, run.steps)["state"] != "finished":
            with open(trained_log, "a") as fh:
                fh.write(f"{run.name} {os.getpid()}\n")
        real(run, run_dir)
        time.sleep(1.0)

    D._train = slow_train
    spec = S2.parse_spec(spec_doc, "<shared>")
    barrier.wait()  # no timeout: the parent's finish() tells a hang from a slow start
    rows = S2.sweep(spec, out, serial=True, progress=False, busy_poll=0.2,
                    log=lambda s: open(lines_log, "a").write(s + "\n"))
    assert [r["status"] for r in rows] == ["finished"] * len(rows), rows


@pytest.mark.slow  # two spawned drivers that train
def test_two_serial_drivers_of_one_spec_share_its_runs(tmp_path):
    """``ppocma sweep --serial`` started twice on one spec and DIR (two shells, two cores): each run
    is trained once, by whichever driver claimed it first; each driver passes over the run the other
    holds and records it when it is done; the table ends with every run finished.  Before, the
    second driver waited 300 s on the first's lock, then failed the run (and wrote its row)."""
    import multiprocessing as mp

    doc = dict(TINY, methods=["ppo-cma-m"], steps=32, seeds=2)
    spec = S.parse_spec(doc, "<shared>")
    names = sorted(r.name for r in spec.runs())
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(2)
    trained, lines = tmp_path / "trained.txt", tmp_path / "lines.txt"
    procs = [ctx.Process(target=_cooperating_driver, args=(tmp_path / "out", doc, barrier, trained, lines))
             for _ in range(2)]
    for p in procs:
        p.start()
    finish(*procs, cpu=600)
    assert [p.exitcode for p in procs] == [0, 0]
    who = [line.split() for line in trained.read_text().splitlines()]
    assert sorted(n for n, _ in who) == names  # each run trained once
    assert len({pid for _, pid in who}) == 2  # and both drivers trained
    import re

    assert re.search(r": another process trains it \(\S+\.locks/\S+\.lock is held by pid \d+ on \S+\); this sweep "
                     "takes the next run", lines.read_text()), lines.read_text()
    table = S.read_results(tmp_path / "out")
    assert sorted(r["name"] for r in table) == names and {r["status"] for r in table} == {"finished"}


def test_a_run_another_driver_finished_after_the_plan_is_not_reported_as_trained(tmp_path, monkeypatch):
    """A driver plans a run, another driver finishes it, then the first gets its lock: it trains
    nothing (``_train`` finds it finished) and says so, instead of a score line as if it had trained
    it (seen with two lanes on short runs: each run's score line twice, in both lanes' logs)."""
    spec = S.parse_spec(dict(TINY, methods=["ppo-cma-m"], steps=32, seeds=[0], grid=dict(TINY["grid"], H=1)),
                        "<one>")
    real = D.run_task

    def other_driver_first(run, out, ship, key, *args, **kwargs):
        assert real(run, out, ship, key)["trained"] is True  # the other driver trains and finishes it
        return real(run, out, ship, key, *args, **kwargs)  # then this one gets the lock

    monkeypatch.setattr(D, "run_task", other_driver_first)
    lines = []
    (row,) = S.sweep(spec, tmp_path, serial=True, progress=False, log=lines.append)
    assert row["status"] == "finished"
    assert any("finished by another process since this sweep began" in line and line.endswith("not trained again")
               for line in lines), lines
    assert not any(": score " in line for line in lines), lines
    assert len((tmp_path / row["name"] / "progress.csv").read_text().splitlines()) == 1 + row["iterations"]


def test_a_pending_row_gives_way_to_a_run_another_driver_finished(tmp_path):
    """A driver's saves write its own rows; a run it still has as pending that another driver of the
    same spec has finished meanwhile keeps its finished row (checked against the run directory)."""
    spec = S.parse_spec(dict(TINY, methods=["ppo-cma-m"], steps=32, seeds=[0], grid=dict(TINY["grid"], H=1)),
                        "<one>")
    (run,) = spec.runs()
    (done,) = S.sweep(spec, tmp_path, serial=True, progress=False, log=lambda s: None)
    pending = result_row(run, tmp_path, "pending")
    pending.update(status="pending", score=math.nan)
    saved = S.save_results(tmp_path, [pending], steps={run.name: run.steps})
    assert saved[0]["status"] == "finished" and saved[0]["score"] == pytest.approx(done["score"])
    assert S.read_results(tmp_path)[0]["status"] == "finished"
    longer = {run.name: run.steps * 10}  # not finished at this budget: the pending row is the truth
    assert S.save_results(tmp_path, [pending], steps=longer)[0]["status"] == "pending"
    assert S.read_results(tmp_path)[0]["status"] == "pending"


def test_skip_busy_leaves_a_held_run_to_its_process_and_finishes_the_rest(tmp_path, capsys):
    """``--serial --skip-busy``: a run whose lock another process holds is left to it, not waited for
    (a chain of sweeps moves on); its row stays pending, the rest train; the command says so and
    exits 0, as nothing failed.  Without --serial it is refused before anything runs."""
    from ppocma.cli import main

    doc = dict(TINY, methods=["ppo-cma-m"], steps=32, seeds=[0], grid=dict(TINY["grid"], H=[1, 3]))
    spec = S.parse_spec(doc, "<two>")
    held, free = spec.runs()
    lines = []
    with run_lock(tmp_path / LOCKS, held.name):
        rows = {r["name"]: r for r in S.sweep(spec, tmp_path, serial=True, skip_busy=True, progress=False,
                                                log=lines.append)}
    assert rows[held.name]["status"] == "pending" and rows[free.name]["status"] == "finished"
    assert not (tmp_path / held.name).exists()
    assert any(line.startswith(f"{held.name}: another process trains it") and line.endswith("left to it (--skip-busy)")
               for line in lines), lines
    with pytest.raises(ValueError, match="--skip-busy is for --serial"):
        S.sweep(spec, tmp_path / "ray", skip_busy=True)
    assert not (tmp_path / "ray").exists()
    spec_file = _spec(tmp_path, "\n".join(["envs = [\"ppocma/Quadratic-v0\"]", "methods = [\"ppo-cma-m\"]",
                                           "seeds = [0]", "steps = 32", "[grid]", "N = 16", "K = 3",
                                           "network = \"plain\"", "H = [1, 3]"]), "two.toml")
    with run_lock(tmp_path / "cli" / LOCKS, held.name):
        code = main(["sweep", str(spec_file), "--out", str(tmp_path / "cli"), "--serial", "--skip-busy", "--quiet"])
    err = capsys.readouterr().err
    assert code == 0 and "1 of 2 runs finished" in err and "1 left to the processes that train them" in err, err


def test_a_table_from_before_cpu_time_reads_and_rewrites_with_it_nan(tmp_path):
    """The shipped MuJoCo table as it was before results.csv had cpu_time (the column taken out): its
    rows read with cpu_time NaN, and written again (as a sweep into that DIR does) they keep every
    other value."""
    import csv
    import math
    from pathlib import Path

    shipped = Path(__file__).resolve().parents[1] / "book" / "results" / "mujoco" / S.RESULTS
    with open(shipped, newline="") as fh:
        table = list(csv.DictReader(fh))
    old = tmp_path / "old.csv"
    with open(old, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[k for k in table[0] if k != "cpu_time"], extrasaction="ignore")
        w.writeheader()
        w.writerows(table)
    rows = S.read_results(old)
    assert rows and all(math.isnan(r["cpu_time"]) for r in rows)
    S.write_results(tmp_path / S.RESULTS, rows)
    assert "cpu_time" in (tmp_path / S.RESULTS).read_text().splitlines()[0].split(",")
    again = S.read_results(tmp_path / S.RESULTS)

    def same(r):
        return {k: v for k, v in r.items() if k != "cpu_time" and not (isinstance(v, float) and math.isnan(v))}

    assert [same(r) for r in again] == [same(r) for r in rows]
    assert all(math.isnan(r["cpu_time"]) for r in again)


@pytest.mark.slow  # trains five quadratic runs
def test_status_says_where_each_run_stands_and_writes_nothing(tmp_path, capsys):
    """--status on a DIR with a finished run, one finished under another name, a partial one, one a
    live process holds, a finished one of other settings, and runs not started: each gets its state,
    the table counts them by env and method, and DIR is byte for byte as it was."""
    import dataclasses
    import hashlib
    import json
    import os

    from ppocma.runs import rundir
    from ppocma.cli import main

    spec = S.parse_spec({"envs": ["ppocma/Quadratic-v0"], "methods": ["ppo", "ppo-cma-m"], "seeds": 3, "steps": 64,
                         "grid": {"N": 16, "K": 2, "H": 1}}, "<t>")
    runs = {r.name: r for r in spec.runs()}
    ppo = [r for r in spec.runs() if r.method == "ppo"]
    cma = [r for r in spec.runs() if r.method == "ppo-cma-m"]
    out = tmp_path / "out"
    D._train(ppo[0], out / ppo[0].name)                                     # finished
    D._train(ppo[1], out / "elsewhere")                                     # ppo[1], under another name
    D._train(dataclasses.replace(cma[0], steps=32), out / cma[0].name)      # partial: 32 of 64 steps
    D._train(dataclasses.replace(cma[1], steps=32), out / cma[1].name)      # held by a live writer below
    D._train(dataclasses.replace(ppo[2], seed=7), out / ppo[2].name)        # finished, but seed 7

    def digest():
        return {str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted(out.rglob("*")) if p.is_file()}

    with rundir.RunLock(out / cma[1].name):
        before = digest()
        rows = S.status(spec, out)
        assert digest() == before and not (out / S.RESULTS).exists() and not (out / LOCKS).exists()
        state = {r["name"]: r["state"] for r in rows}
        assert state == {ppo[0].name: "finished", ppo[1].name: "same", ppo[2].name: "mismatch",
                         cma[0].name: "partial", cma[1].name: "training", cma[2].name: "new"}
        held = next(r for r in rows if r["name"] == cma[1].name)
        assert held["pid"] == os.getpid() and 0 < held["steps_done"] < held["steps"] == 64
        assert main(["sweep", str(tmp_path / "spec.toml"), "--out", str(out), "--status"]) == 2  # no such spec
        capsys.readouterr()
        (tmp_path / "spec.toml").write_text(
            'envs = ["ppocma/Quadratic-v0"]\nmethods = ["ppo", "ppo-cma-m"]\nseeds = 3\nsteps = 64\n'
            '[grid]\nN = 16\nK = 2\nH = 1\n')
        assert main(["sweep", str(tmp_path / "spec.toml"), "--out", str(out), "--status"]) == 0
        text = capsys.readouterr().out
        assert main(["sweep", str(tmp_path / "spec.toml"), "--out", str(out), "--status", "--json"]) == 0
        assert [r["state"] for r in json.loads(capsys.readouterr().out)] == [state[n] for n in runs]
        assert digest() == before
    assert ("6 runs in " in text and ": 2 finished (1 of them under other names), 1 training now, 1 to resume, "
            "1 not started, 1 mismatch; " in text)
    assert "| ppocma/Quadratic-v0 | ppo | 3 | 2 | 0 | 0 | 0 | " in text
    assert "| ppocma/Quadratic-v0 | ppo-cma-m | 3 | 0 | 1 | 1 | 1 | " in text
    assert f"{ppo[2].name}: mismatch" in text
    empty = S.status(spec, tmp_path / "nothing")
    assert {r["state"] for r in empty} == {"new"} and not (tmp_path / "nothing").exists()
