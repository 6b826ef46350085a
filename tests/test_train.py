"""``ppocma train``/``evaluate``/``plot``: the CSV log, atomic checkpoints, resume after SIGKILL,
determinism of a resumed run, and a clear error (exit 2, run directory untouched) for bad input."""

import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from ppocma.cli import main
from ppocma.utils.numerics import fingerprint
from ppocma.runs import CSV_COLUMNS, CheckpointError, load_agent, payload_sha256, read_checkpoint, read_progress, train_run, training_config, without_times
from ppocma.runs.progress import LEGACY_CSV_COLUMNS
from waiting import communicate, tree, until

# A small, fast InvertedPendulum run: 500 steps an iteration, K = 20.
SMALL = ["--env", "InvertedPendulum-v5", "--N", "500", "--minibatch", "128", "--K", "20", "--quiet"]


class Toy(gym.Env):
    """A 3-observation, 1-action env with 10-step episodes; from a global step count on, its
    observations (or rewards) are NaN/inf.  The count is global so that a resumed run sees it too."""

    metadata: dict = {"render_modes": []}
    steps_taken = 0
    bad_after: float = np.inf
    bad_what = "obs"

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.t = 0

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.normal(size=3), {}

    def step(self, action):
        Toy.steps_taken += 1
        self.t += 1
        obs, reward = self.np_random.normal(size=3), -float(np.sum(np.square(action)))
        if Toy.steps_taken > Toy.bad_after:
            if Toy.bad_what == "obs":
                obs[1] = np.nan
            else:
                reward = np.inf
        return obs, reward, False, self.t >= 10, {}


gym.register(id="ppocmatest/Toy-v0", entry_point=Toy)


@pytest.fixture
def toy():
    Toy.steps_taken, Toy.bad_after, Toy.bad_what = 0, np.inf, "obs"
    yield Toy
    Toy.steps_taken, Toy.bad_after, Toy.bad_what = 0, np.inf, "obs"


def digest(run_dir: Path) -> dict[str, str]:
    """Every file of a directory with its SHA-256 (so a test can tell it was left untouched)."""
    return {str(p.relative_to(run_dir)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(run_dir.rglob("*")) if p.is_file()}


def log_rows(run_dir: Path) -> list[dict]:
    return read_progress(run_dir / "progress.csv", strict=True)




@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    """An uninterrupted 8-iteration run (about 4000 steps), the reference for resumed ones."""
    out = tmp_path_factory.mktemp("runs") / "reference"
    assert main(["train", *SMALL, "--steps", "4000", "--seed", "3", "--out", str(out)]) == 0
    return out


# --- a run directory ------------------------------------------------------------------------------

def test_train_writes_log_checkpoint_and_provenance(reference_run):
    rows = log_rows(reference_run)
    assert [r["iteration"] for r in rows] == list(range(1, len(rows) + 1))
    assert (reference_run / "progress.csv").read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    steps = [r["total_steps"] for r in rows]
    assert steps[-1] >= 4000 > steps[-2] and all(b - a >= 500 for a, b in zip(steps, steps[1:]))
    assert all(np.diff([r["wall_time"] for r in rows]) > 0)
    assert all(r["policy_std"] > 0 and np.isfinite(r["critic_loss"]) for r in rows)

    ck = torch.load(reference_run / "checkpoint.pt", weights_only=True)
    assert set(ck) == {"agent", "env_id", "meta", "sha256"} and ck["env_id"] == "InvertedPendulum-v5"
    assert ck["agent"]["iteration"] == len(rows) and ck["agent"]["total_steps"] == steps[-1]
    run = json.loads((reference_run / "run.json").read_text())
    assert len(run["run_id"]) == 32 and ck["meta"]["run_id"] == run["run_id"] and ck["meta"]["method"] == "ppo-cma-m"
    assert run["threads"] == ck["meta"]["threads"] == 1 and not (reference_run / "train.lock").exists()
    assert run["env_id"] == "InvertedPendulum-v5" and run["seed"] == 3 and run["method"] == "ppo-cma-m"
    assert run["command"][:2] == ["ppocma", "train"] and "--N" in run["command"]
    assert run["config"]["iteration_budget"] == 500 and run["config"]["action_repeat"] == 2
    assert run["commit"] and run["date"] and run["machine"]["cores"] >= 1 and run["machine"]["uname"]
    assert run["machine"]["cpu"] and run["machine"]["numerics"] == fingerprint()  # which float kernels ran it
    assert not list(reference_run.glob("*.tmp"))


def test_history_holds_H_iterations(reference_run):
    # the fixture's ``H`` is the paper's 9 and 8 iterations ran: 8 stored
    ck = torch.load(reference_run / "checkpoint.pt", weights_only=True)
    assert ck["agent"]["config"]["history_len"] == 9
    assert len(ck["agent"]["history"]) == ck["agent"]["iteration"]


def test_load_agent_restores_the_run(reference_run):
    before = digest(reference_run)
    agent = load_agent(reference_run)
    assert agent.iteration == len(log_rows(reference_run)) and agent.config.iteration_budget == 500
    assert agent.config == training_config("ppo-cma-m", iteration_budget=500, minibatch_size=128,
                                           minibatch_steps=20)
    assert digest(reference_run) == before


def test_evaluate_gives_deterministic_returns(reference_run, capsys):
    assert main(["evaluate", str(reference_run), "--episodes", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["episodes"] == 3 and len(doc["returns"]) == 3
    assert len(doc["lengths"]) == 3 and all(isinstance(n, int) and n >= 1 for n in doc["lengths"])
    assert doc["mean"] == pytest.approx(np.mean(doc["returns"])) and doc["std"] >= 0
    assert main(["evaluate", str(reference_run), "--episodes", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["returns"] == doc["returns"]  # same seed, same episodes


def test_train_centres_ppo_by_default_and_records_the_switch(tmp_path, capsys):
    for flag, expected in ((None, True), ("--no-center-advantages", False)):
        out = tmp_path / f"run-{expected}"
        assert main(["train", *SMALL, "--method", "ppo", "--steps", "400", "--out", str(out),
                     *([flag] if flag else [])]) == 0
        run = json.loads((out / "run.json").read_text())
        assert run["config"]["center_advantages"] is expected
        assert (flag in run["command"]) if flag else not any("center" in a for a in run["command"])
    # PPO-CMA's positive advantages cannot be centred: a clear error, and nothing written
    assert main(["train", *SMALL, "--method", "ppo-cma-m", "--center-advantages", "--out", str(tmp_path / "x")]) != 0
    assert "center_advantages = True is invalid: centring applies to signed advantages" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_row_at_is_the_iteration_that_reached_the_step_count(reference_run):
    from ppocma.runs import row_at

    rows = log_rows(reference_run)
    steps = [r["total_steps"] for r in rows]
    assert row_at(rows, 0) == rows[0]
    assert row_at(rows, steps[2]) == rows[2] and row_at(rows, steps[2] + 1) == rows[3]
    assert row_at(rows, steps[-1] + 1) is None


def test_mean_return_at_averages_the_rows_of_a_window_of_steps():
    from ppocma.runs import mean_return_at

    rows = [{"total_steps": s, "mean_return": r} for s, r in ((512, 1.0), (1024, 2.0), (1536, 4.0), (2048, 8.0))]
    assert mean_return_at(rows, 1500) == 4.0                      # the row that reached 1500 alone
    assert mean_return_at(rows, 1500, window=1024) == 3.0         # and those of the 1024 steps before it
    assert mean_return_at(rows, 1500, window=1025) == 7 / 3
    assert mean_return_at(rows, 1, window=1e9) == 1.0             # nothing before the first row
    assert mean_return_at(rows, 2049, window=1e9) is None         # not got there


def test_plot_draws_learning_curves(reference_run, tmp_path, capsys):
    from ppocma_viz.cli import main as viz_main

    out = tmp_path / "curves.png"
    assert viz_main(["plot", str(reference_run), str(reference_run), "--out", str(out)]) == 0
    assert out.stat().st_size > 5000 and out.read_bytes()[:4] == b"\x89PNG"
    from ppocma_viz.curves import curve_groups

    g = curve_groups([reference_run, reference_run])["InvertedPendulum-v5"]["ppo-cma-m"]
    rows = log_rows(reference_run)
    assert len(g["runs"]) == 2 and np.allclose(g["std"], 0.0)
    assert g["mean"][-1] == pytest.approx(rows[-1]["mean_return"])


def test_plot_keeps_runs_with_different_settings_apart(reference_run, tmp_path):
    """Runs of one method with different N are two curves named by N, not two 'seeds' of one."""
    import shutil

    from ppocma_viz.curves import curve_groups, learning_curves

    other = tmp_path / "other"
    shutil.copytree(reference_run, other)
    run = json.loads((other / "run.json").read_text())
    run["config"]["iteration_budget"] = 2 * run["config"]["iteration_budget"]
    (other / "run.json").write_text(json.dumps(run))
    csv = (other / "progress.csv").read_text().splitlines()
    header = csv[0].split(",")
    col = header.index("mean_return")
    rows = [r.split(",") for r in csv[1:]]
    for r in rows:
        r[col] = str(float(r[col]) + 100.0)
    (other / "progress.csv").write_text("\n".join([csv[0], *(",".join(r) for r in rows)]) + "\n")

    groups = curve_groups([reference_run, other])["InvertedPendulum-v5"]
    n = run["config"]["iteration_budget"]
    assert list(groups) == [f"ppo-cma-m (N {n // 2})", f"ppo-cma-m (N {n})"]
    assert all(len(g["runs"]) == 1 and g["method"] == "ppo-cma-m" for g in groups.values())
    assert groups[f"ppo-cma-m (N {n})"]["mean"][-1] == pytest.approx(
        groups[f"ppo-cma-m (N {n // 2})"]["mean"][-1] + 100.0)
    # a run logged before a config field existed ran with its default: it is a seed of the same curve
    old = tmp_path / "old"
    shutil.copytree(reference_run, old)
    run_old = json.loads((old / "run.json").read_text())
    del run_old["config"]["center_advantages"]
    (old / "run.json").write_text(json.dumps(run_old))
    assert [len(g["runs"]) for g in curve_groups([reference_run, old])["InvertedPendulum-v5"].values()] == [2]
    labels = [t.get_text() for t in learning_curves([reference_run, other]).axes[0].get_legend().get_texts()]
    from ppocma_viz.style import method_label

    name = method_label("ppo-cma-m")
    assert labels == [f"{name} (N {n // 2}, 1 run)", f"{name} (N {n}, 1 run)"]


# --- resume ---------------------------------------------------------------------------------------

def test_resumed_run_matches_the_uninterrupted_one(reference_run, tmp_path):
    out = tmp_path / "run"
    assert main(["train", *SMALL, "--steps", "1500", "--seed", "3", "--out", str(out)]) == 0
    assert len(log_rows(out)) == 3
    assert main(["train", "--out", str(out), "--resume", "--steps", "4000", "--quiet"]) == 0
    assert without_times(log_rows(out)) == without_times(log_rows(reference_run))
    run = json.loads((out / "run.json").read_text())
    assert [r["from_iteration"] for r in run["resumes"]] == [3]
    # resuming a finished run changes nothing
    before = digest(out)
    assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 0
    assert digest(out) == before


def test_resume_drops_a_logged_row_past_the_checkpoint_and_a_torn_line(reference_run, tmp_path):
    out = tmp_path / "run"
    assert main(["train", *SMALL, "--steps", "1500", "--seed", "3", "--out", str(out)]) == 0
    csv = out / "progress.csv"
    lines = csv.read_text().splitlines(keepends=True)
    # as if killed after logging iteration 4 but before its checkpoint, and while writing iteration 5
    fake = lines[-1].replace("3,", "4,", 1)
    csv.write_text("".join(lines) + fake + "5,2500,1.5")
    assert [r["iteration"] for r in read_progress(csv)] == [1, 2, 3, 4]
    assert main(["train", "--out", str(out), "--resume", "--steps", "4000", "--quiet"]) == 0
    assert without_times(log_rows(out)) == without_times(log_rows(reference_run))


def test_cpu_time_is_logged_and_continues_over_a_resume(reference_run, tmp_path):
    """cpu_time grows with every iteration, and a resume goes on from the checkpoint's."""
    rows = log_rows(reference_run)
    assert all(r["cpu_time"] > 0 for r in rows) and all(np.diff([r["cpu_time"] for r in rows]) > 0)
    out = tmp_path / "run"
    assert main(["train", *SMALL, "--steps", "1500", "--seed", "3", "--out", str(out)]) == 0
    first = log_rows(out)
    assert read_checkpoint(out)["meta"]["cpu_time"] == first[-1]["cpu_time"]
    assert main(["train", "--out", str(out), "--resume", "--steps", "4000", "--quiet"]) == 0
    rows = log_rows(out)
    assert rows[:3] == first and rows[3]["cpu_time"] > first[-1]["cpu_time"]
    assert all(np.diff([r["cpu_time"] for r in rows]) > 0)


def test_run_clock_counts_the_workers_cpu_and_keeps_an_exited_ones():
    """RunClock adds the CPU seconds of the processes it is given (the collection workers of W > 1),
    and a worker that has exited keeps its last reading; NaN from earlier segments stays NaN."""
    from ppocma.runs import RunClock

    import psutil

    burn = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.5: pass\ntime.sleep(60)"
    child = subprocess.Popen([sys.executable, "-c", burn])
    try:
        own = time.process_time()
        clock = RunClock(wall0=10.0, cpu0=2.0)
        assert until(lambda: sum(psutil.Process(child.pid).cpu_times()[:2]) >= 0.5, tree(child.pid), cpu=30)
        wall, cpu = clock.read([child.pid])
        own = time.process_time() - own
        assert wall > 10.0 and cpu - 2.0 - own >= 0.5 - 0.02  # the child's half second (ticks of 10 ms)
        assert clock.read()[1] >= cpu  # the child is still counted when not named again
    finally:
        child.kill()
        child.wait()
    assert clock.read([child.pid])[1] >= cpu  # gone: its last reading stays
    assert math.isnan(RunClock(cpu0=math.nan).read()[1])


def test_a_log_from_before_cpu_time_reads_and_resumes(reference_run, tmp_path):
    """A run begun before progress.csv had cpu_time: its log reads with cpu_time NaN, and a resume
    rewrites it with the full header, the trained columns unchanged and cpu_time NaN (the earlier
    segments' CPU time is unknown), rather than adding a column to some rows only."""
    out = tmp_path / "run"
    assert main(["train", *SMALL, "--steps", "1500", "--seed", "3", "--out", str(out)]) == 0
    csv = out / "progress.csv"
    legacy = [",".join(line.split(",")[:-1]) for line in csv.read_text().splitlines()]
    assert legacy[0] == ",".join(LEGACY_CSV_COLUMNS)
    csv.write_text("\n".join(legacy) + "\n")
    rows = read_progress(csv, strict=True)
    assert len(rows) == 3 and all(math.isnan(r["cpu_time"]) for r in rows)
    ck = out / "checkpoint.pt"
    state = torch.load(ck, weights_only=True)
    del state["meta"]["cpu_time"]  # as a checkpoint of that time, which recorded no digest of its log either
    del state["meta"]["log"]
    state["sha256"] = payload_sha256({k: v for k, v in state.items() if k != "sha256"})
    torch.save(state, ck)
    assert main(["train", "--out", str(out), "--resume", "--steps", "4000", "--quiet"]) == 0
    assert csv.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    rows = log_rows(out)
    assert without_times(rows) == without_times(log_rows(reference_run))
    assert all(math.isnan(r["cpu_time"]) for r in rows) and all(r["wall_time"] > 0 for r in rows)


def checkpoint_iteration(out: Path) -> int:
    """The iteration of ``out``'s checkpoint, 0 while there is none (it is replaced atomically)."""
    try:
        return read_checkpoint(out)["agent"]["iteration"]
    except (CheckpointError, FileNotFoundError):
        return 0


@pytest.mark.slow
def test_sigkill_mid_iteration_then_resume(reference_run, tmp_path):
    """A subprocess is killed with SIGKILL while it trains; --resume logs each iteration once,
    its checkpoint loads, and its log matches the uninterrupted run after the resume point."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "ppocma", "train", *SMALL, "--steps", "4000", "--seed", "3", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ})
    csv = out / "progress.csv"
    watch = tree(proc.pid)  # waits on its progress, not on the wall clock (tests/waiting.py)
    try:
        assert until(lambda: proc.poll() is not None or (csv.exists() and len(read_progress(csv)) >= 3), watch,
                     cpu=120, poll=0.005)
        assert proc.poll() is None, proc.stderr.read().decode()
        t3 = time.monotonic()
        assert until(lambda: proc.poll() is not None or len(read_progress(csv)) >= 4, watch, cpu=60, poll=0.005)
        per_iteration = time.monotonic() - t3
        # the log row comes before the checkpoint: wait for iteration 4's checkpoint itself (on a
        # loaded machine its write can outlast a fixed fraction of an iteration), then kill inside 5
        assert until(lambda: proc.poll() is not None or checkpoint_iteration(out) >= 4, watch, cpu=60, poll=0.02)
        time.sleep(0.3 * per_iteration)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    logged = read_progress(csv)
    ck = read_checkpoint(out)
    assert 4 <= ck["agent"]["iteration"] < 8 and len(logged) in (ck["agent"]["iteration"], ck["agent"]["iteration"] + 1)

    assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 0
    rows = log_rows(out)
    assert [r["iteration"] for r in rows] == list(range(1, len(rows) + 1))  # each exactly once
    assert without_times(rows) == without_times(log_rows(reference_run))
    agent = load_agent(out)
    assert agent.iteration == len(rows) and agent.total_steps == rows[-1]["total_steps"]


def test_checkpoint_write_is_atomic(reference_run, tmp_path, monkeypatch):
    """A failure while the checkpoint is written leaves the previous checkpoint in place."""
    out = tmp_path / "run"
    shutil.copytree(reference_run, out)
    before = (out / "checkpoint.pt").read_bytes()
    agent = load_agent(out)

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", boom)
    from ppocma.runs import save_checkpoint

    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(agent, out, {"wall_time": 1.0})
    assert (out / "checkpoint.pt").read_bytes() == before and not list(out.glob("*.tmp"))
    assert read_checkpoint(out)["agent"]["iteration"] == agent.iteration


# --- bad input: exit 2, a message naming the problem, the run directory untouched --------------------

def run_main(args, capsys):
    code = main(args)
    return code, capsys.readouterr().err


def test_out_pointing_to_an_existing_run_without_resume(reference_run, capsys):
    before = digest(reference_run)
    code, err = run_main(["train", *SMALL, "--steps", "1000", "--out", str(reference_run)], capsys)
    assert code == 2 and "already holds a run" in err and "--resume" in err
    assert digest(reference_run) == before


def test_unknown_env_id_suggests_close_ids(tmp_path, capsys):
    code, err = run_main(["train", "--env", "InvertedPendulm-v5", "--out", str(tmp_path / "new")], capsys)
    assert code == 2 and "unknown environment id 'InvertedPendulm-v5'" in err and "InvertedPendulum-v5" in err
    assert not (tmp_path / "new").exists()


def test_discrete_action_env_is_refused(tmp_path, capsys):
    code, err = run_main(["train", "--env", "CartPole-v1", "--out", str(tmp_path / "new")], capsys)
    assert code == 2 and "Box action space" in err and "Discrete" in err
    assert not (tmp_path / "new").exists()


def test_resume_with_different_settings_is_refused(reference_run, capsys):
    before = digest(reference_run)
    code, err = run_main(["train", "--out", str(reference_run), "--resume", "--env", "Hopper-v5"], capsys)
    assert code == 2 and "env 'Hopper-v5' (the run's is 'InvertedPendulum-v5')" in err
    code, err = run_main(["train", "--out", str(reference_run), "--resume", "--N", "800"], capsys)
    assert code == 2 and "iteration_budget=800 (the run's: 500)" in err
    code, err = run_main(["train", "--out", str(reference_run), "--resume", "--method", "ppo"], capsys)
    assert code == 2 and "--method ppo differs from the run's ppo-cma-m" in err
    assert digest(reference_run) == before


@pytest.mark.parametrize("damage", ["truncated", "garbage", "foreign", "wrong-shape", "missing"])
def test_corrupt_or_incompatible_checkpoint(reference_run, tmp_path, capsys, damage):
    out = tmp_path / "run"
    shutil.copytree(reference_run, out)
    ck = out / "checkpoint.pt"
    if damage == "truncated":
        ck.write_bytes(ck.read_bytes()[: ck.stat().st_size // 2])
    elif damage == "garbage":
        ck.write_bytes(b"not a checkpoint at all")
    elif damage == "foreign":
        torch.save({"model": torch.zeros(3)}, ck)
    elif damage == "wrong-shape":
        state = torch.load(ck, weights_only=True)
        state["agent"]["policy"] = {k: torch.zeros(1) for k in state["agent"]["policy"]}
        state["sha256"] = payload_sha256({k: v for k, v in state.items() if k != "sha256"})
        torch.save(state, ck)
    else:
        ck.unlink()
    before = digest(out)
    for args in (["train", "--out", str(out), "--resume", "--steps", "8000", "--quiet"],
                 ["evaluate", str(out), "--episodes", "1"]):
        code, err = run_main(args, capsys)
        assert code == 2 and str(ck) in err, err
        assert {"truncated": "not a readable checkpoint", "garbage": "not a readable checkpoint",
                "foreign": "expected a dict with 'agent', 'env_id' and 'meta'",
                "wrong-shape": "incompatible checkpoint", "missing": "missing"}[damage] in err
    assert digest(out) == before
    with pytest.raises(CheckpointError):
        load_agent(out)


def test_resume_without_a_run(tmp_path, capsys):
    code, err = run_main(["train", "--out", str(tmp_path / "nothing"), "--resume"], capsys)
    assert code == 2 and "no run to resume" in err
    assert not (tmp_path / "nothing").exists()


def test_nan_observation_names_the_step_and_keeps_the_run(toy, tmp_path, capsys):
    out = tmp_path / "run"
    toy.bad_after = 2 * 40 + 13  # iterations of 40 steps: iteration 3, step 13 of it
    code, err = run_main(["train", "--env", "ppocmatest/Toy-v0", "--N", "40", "--K", "5", "--steps", "400",
                          "--action-repeat", "1", "--out", str(out), "--quiet"], capsys)
    assert code == 2 and "non-finite observation at simulator step 94" in err and "iteration 3" in err
    assert "unchanged at iteration 2" in err
    assert [r["iteration"] for r in log_rows(out)] == [1, 2] and load_agent(out).iteration == 2
    before = digest(out)
    code, err = run_main(["train", "--out", str(out), "--resume", "--quiet"], capsys)  # still NaN
    assert code == 2 and "non-finite observation" in err
    assert digest(out) == before
    toy.bad_after = np.inf  # the env is fixed: the run goes on
    assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 0
    assert [r["iteration"] for r in log_rows(out)] == list(range(1, 11))


def test_nan_reward_names_the_iteration_and_keeps_the_run(toy, tmp_path, capsys):
    out = tmp_path / "run"
    toy.bad_after, toy.bad_what = 40 + 7, "reward"
    code, err = run_main(["train", "--env", "ppocmatest/Toy-v0", "--N", "40", "--K", "5", "--steps", "400",
                          "--action-repeat", "1", "--out", str(out), "--quiet"], capsys)
    assert code == 2 and "iteration 2: 33 of 40 rewards are NaN or infinite (first at decision 7)" in err
    assert [r["iteration"] for r in log_rows(out)] == [1]


def test_bad_numbers_are_refused_by_the_parser(tmp_path, capsys):
    for bad in (["--steps", "lots"], ["--steps", "-5"], ["--N", "0"], ["--eps", "nan"]):
        with pytest.raises(SystemExit) as exc:
            main(["train", "--env", "InvertedPendulum-v5", *bad, "--out", str(tmp_path / "x")])
        assert exc.value.code == 2
    assert "expected" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_bad_config_values_are_refused_before_anything_is_written(tmp_path, capsys):
    code, err = run_main(["train", "--env", "InvertedPendulum-v5", "--method", "ppo", "--H", "5",
                          "--out", str(tmp_path / "x")], capsys)
    assert code == 2 and "H > 1 needs separate_networks=True" in err
    code, err = run_main(["train", "--env", "InvertedPendulum-v5", "--method", "ppo-cmaa",
                          "--out", str(tmp_path / "x")], capsys)
    assert code == 2 and "did you mean 'ppo-cma'" in err
    assert not (tmp_path / "x").exists()


def test_plot_of_a_directory_without_a_log(tmp_path, capsys):
    from ppocma_viz.cli import main as viz_main

    (tmp_path / "empty").mkdir()
    code = viz_main(["plot", str(tmp_path / "empty"), "--out", str(tmp_path / "c.png")])
    assert code == 2 and "progress.csv" in capsys.readouterr().err
    assert not (tmp_path / "c.png").exists()


def test_ppocma_has_no_plot_command_and_never_imports_ppocma_viz(capsys):
    with pytest.raises(SystemExit):
        main(["plot", "x", "--out", "c.png"])
    assert "invalid choice: 'plot'" in capsys.readouterr().err


def test_train_run_python_api(toy, tmp_path):
    """The Python API behind the command: any Box-action id, a callback per iteration."""
    seen = []
    agent = train_run(tmp_path / "run", env_id="ppocmatest/Toy-v0",
                      config=training_config("ppo", iteration_budget=30, minibatch_steps=3, action_repeat=1),
                      seed=1, steps=90, progress=False, callback=lambda a, s: seen.append(s["iteration"]))
    assert seen == [1, 2, 3] and agent.total_steps == 90
    with pytest.raises(ValueError, match="already holds a run"):
        train_run(tmp_path / "run", env_id="ppocmatest/Toy-v0", config=agent.config, steps=90)


def test_slim_copy_loads_and_evaluates_but_refuses_resume(reference_run, tmp_path, capsys):
    from ppocma.runs import slim_copy

    before = digest(reference_run)
    slim = slim_copy(reference_run, tmp_path / "slim")
    assert digest(reference_run) == before
    assert (slim / "checkpoint.pt").stat().st_size < (reference_run / "checkpoint.pt").stat().st_size
    ck = read_checkpoint(slim)
    assert ck["agent"]["history"] == [] and ck["meta"]["slim"] and ck["meta"]["history_dropped"] == 8
    history = read_checkpoint(reference_run)["agent"]["history"]
    stored = sum(v.nbytes for item in history for v in item.values() if hasattr(v, "nbytes"))
    assert ck["meta"]["history_dropped_bytes"] == stored > 0
    shrunk = (reference_run / "checkpoint.pt").stat().st_size - (slim / "checkpoint.pt").stat().st_size
    assert 0.9 * stored < shrunk < 1.1 * stored + 100_000  # what the file lost is the history's tensors
    assert log_rows(slim) == log_rows(reference_run)
    again = slim_copy(slim, tmp_path / "again")  # ppocma ship of a sweep folder that holds shipped copies
    assert (again / "checkpoint.pt").read_bytes() == (slim / "checkpoint.pt").read_bytes()
    full, small = load_agent(reference_run), load_agent(slim)
    obs = np.zeros((1, full.obs_dim))
    assert np.array_equal(full.mean_std(obs)[0], small.mean_std(obs)[0]) and len(small.history) == 0
    assert main(["evaluate", str(slim), "--episodes", "2", "--json"]) == 0
    capsys.readouterr()
    code, err = run_main(["train", "--out", str(slim), "--resume", "--steps", "9000", "--quiet"], capsys)
    assert code == 2 and "cannot be resumed" in err


def _interrupted_mid_run(cmd: list[str], out: Path, iterations: int) -> subprocess.Popen:
    """Start ``cmd``, freeze it (SIGSTOP) once it has logged two iterations (so that its first checkpoint
    is in), and if it is still short of
    its last iteration send it Ctrl-C (SIGINT) and let it go on (SIGCONT); None when it had ended
    first (a loaded machine can starve this process for the whole run)."""
    # a shell starts background jobs with SIGINT ignored, and Python keeps an ignored SIGINT (so
    # Ctrl-C would never arrive): the child gets the default, as a terminal's foreground job has it
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))

    def two_logged():
        csv = out / "progress.csv"
        return proc.poll() is not None or csv.exists() and len(read_progress(csv)) >= 2

    assert until(two_logged, tree(proc.pid), cpu=120, poll=0.005)  # on its progress, not the wall clock
    if proc.poll() is None:
        proc.send_signal(signal.SIGSTOP)
    logged = len(read_progress(out / "progress.csv")) if (out / "progress.csv").exists() else 0
    if proc.poll() is not None or logged >= iterations:
        if proc.poll() is None:
            proc.send_signal(signal.SIGCONT)
        communicate(proc, cpu=120)
        return None
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGCONT)
    return proc


@pytest.mark.slow  # `ppocma train` processes interrupted and resumed
def test_ctrl_c_stops_cleanly_and_resumes(reference_run, tmp_path):
    iterations = len(log_rows(reference_run))
    missed = []
    for attempt in range(3):
        out = tmp_path / f"run{attempt}"
        cmd = [sys.executable, "-m", "ppocma", "train", *SMALL, "--steps", "4000", "--seed", "3", "--out", str(out)]
        proc = _interrupted_mid_run(cmd, out, iterations)
        if proc is None:
            continue
        _, err = communicate(proc, cpu=120)
        if proc.returncode == 0:
            # the Ctrl-C did not take (seen once in CI, before ppocma train re-raised a Ctrl-C that a
            # finalizer swallowed: test_a_ctrl_c_that_a_finalizer_swallowed_still_stops_the_run); should
            # it happen again it has another cause: try again, and say so if it never takes
            missed.append(err[-500:])
            continue
        break
    else:
        pytest.fail(f"the run was never interrupted in three tries; stderr of the runs that ignored Ctrl-C: {missed}")
    assert proc.returncode == 130 and "--resume` continues" in err, (proc.returncode, err[-500:])
    assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 0
    assert without_times(log_rows(out)) == without_times(log_rows(reference_run))


def test_an_interrupt_just_after_the_first_checkpoint_keeps_the_run(reference_run, tmp_path, monkeypatch, capsys):
    """Ctrl-C landing after the first checkpoint is written but before the loop counts it: the run is
    kept (it used to be removed, leaving a lone checkpoint.pt) and --resume continues it exactly."""
    import ppocma.runs.train as T

    real = T.save_checkpoint

    def save_then_interrupt(*args, **kwargs):
        real(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(T, "save_checkpoint", save_then_interrupt)
    out = tmp_path / "run"
    code, err = run_main(["train", *SMALL, "--steps", "4000", "--seed", "3", "--out", str(out)], capsys)
    assert code == 130 and "--resume` continues" in err
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.pt", "progress.csv", "run.json"]
    monkeypatch.setattr(T, "save_checkpoint", real)
    assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 0
    assert without_times(log_rows(out)) == without_times(log_rows(reference_run))


def test_a_ctrl_c_that_a_finalizer_swallowed_still_stops_the_run(reference_run, tmp_path, monkeypatch, capsys):
    """Python drops a KeyboardInterrupt raised inside a __del__ ("Exception ignored in ..."); with only
    its default handler, a Ctrl-C landing there let the run go on to its end with 0 (seen in CI).
    ``ppocma train`` remembers the Ctrl-C and stops at the end of the iteration, keeping the run."""
    import ppocma.runs.train as T

    class Finalizer:
        def __del__(self):
            signal.raise_signal(signal.SIGINT)  # the handler runs, and raises, inside this __del__

    real, calls = T.save_checkpoint, []

    def save_and_swallow(*args, **kwargs):
        real(*args, **kwargs)
        calls.append(1)
        if len(calls) == 2:
            Finalizer()  # dropped at once: its __del__ swallows the KeyboardInterrupt

    swallowed = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: swallowed.append(u.exc_type))  # where Python drops it
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal
    try:
        monkeypatch.setattr(T, "save_checkpoint", save_and_swallow)
        out = tmp_path / "run"
        code, err = run_main(["train", *SMALL, "--steps", "4000", "--seed", "3", "--out", str(out)], capsys)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert swallowed == [KeyboardInterrupt]  # it was swallowed where it landed
    assert code == 130 and "--resume` continues" in err, (code, err[-400:])
    assert len(calls) == 2 and len(log_rows(out)) == 2 < len(log_rows(reference_run))
    assert signal.getsignal(signal.SIGINT) is previous  # the handler is put back
    monkeypatch.setattr(T, "save_checkpoint", real)
    assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 0
    assert without_times(log_rows(out)) == without_times(log_rows(reference_run))


def test_an_interrupt_before_the_first_checkpoint_says_nothing_was_kept(tmp_path, monkeypatch, capsys):
    import ppocma.runs.train as T

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(T, "save_checkpoint", interrupt)
    out = tmp_path / "run"
    code, err = run_main(["train", *SMALL, "--steps", "4000", "--seed", "3", "--out", str(out)], capsys)
    assert code == 130 and "before the run's first checkpoint; nothing was kept" in err and "--resume" not in err
    assert not out.exists() or not any(out.iterdir())


def test_a_new_run_failing_in_its_first_iteration_leaves_nothing(toy, tmp_path, capsys):
    toy.bad_after = 5
    code, err = run_main(["train", "--env", "ppocmatest/Toy-v0", "--N", "40", "--K", "5", "--steps", "400",
                          "--action-repeat", "1", "--out", str(tmp_path / "new"), "--quiet"], capsys)
    assert code == 2 and "non-finite observation at simulator step 6 (step 6 of its episode)" in err
    assert not (tmp_path / "new").exists()
    (tmp_path / "empty").mkdir()  # an empty directory given as --out stays (empty)
    code, err = run_main(["train", "--env", "ppocmatest/Toy-v0", "--N", "40", "--K", "5", "--steps", "400",
                          "--action-repeat", "1", "--out", str(tmp_path / "empty"), "--quiet"], capsys)
    assert code == 2 and (tmp_path / "empty").is_dir() and not any((tmp_path / "empty").iterdir())
