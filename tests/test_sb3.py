"""``ppocma train --method sb3-ppo``: Stable-Baselines3's PPO in our run directories.

The run directory is read by read_run, the curves and ``ppocma evaluate`` like ours; each row's
return is that of the Monitor's episodes that ended in its window; a resumed run repeats the
uninterrupted one row for row; run.json names the hyperparameters' source; ppocma imports SB3 only
for this method; options without an SB3 equivalent are refused before anything is written.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from ppocma.cli import main
from ppocma.runs import CSV_COLUMNS, CheckpointError, load_agent, read_progress, read_run, row_at, without_times
from waiting import run

pytestmark = pytest.mark.mujoco

# rl-zoo3's InvertedPendulum settings: 32 steps an iteration, so 3000 steps are 94 iterations
IP = ["--method", "sb3-ppo", "--env", "InvertedPendulum-v5", "--seed", "1", "--quiet"]


def rows_of(run_dir: Path) -> list[dict]:
    return read_progress(run_dir / "progress.csv", strict=True)




@pytest.fixture(scope="module")
def sb3_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sb3") / "reference"
    assert main(["train", *IP, "--steps", "3000", "--out", str(out)]) == 0
    return out


def test_run_directory_log_checkpoint_and_provenance(sb3_run):
    rows = rows_of(sb3_run)
    assert (sb3_run / "progress.csv").read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    its, steps = [r["iteration"] for r in rows], [r["total_steps"] for r in rows]
    assert its == sorted(set(its)) and steps == sorted(set(steps)) and steps[-1] >= 3000 > steps[-2]
    assert all(s == 32 * i for i, s in zip(its, steps))  # n_steps 32, one env: SB3's num_timesteps
    assert all(np.isfinite(r["mean_return"]) and r["policy_std"] > 0 and np.isfinite(r["critic_loss"])
               for r in rows)

    ck = torch.load(sb3_run / "checkpoint.pt", weights_only=True)
    assert set(ck) == {"agent", "env_id", "meta", "sha256"} and ck["meta"]["method"] == "sb3-ppo"
    assert ck["meta"]["total_steps"] == steps[-1] and ck["agent"]["vec_normalize"]["obs_count"] > steps[-1]
    run = json.loads((sb3_run / "run.json").read_text())
    assert run["method"] == "sb3-ppo" and run["env_id"] == "InvertedPendulum-v5" and run["seed"] == 1
    assert run["hyperparameters"] == {
        "source": "rl-zoo3", "entry": "InvertedPendulum-v2", "file": "rl_zoo3/hyperparams/ppo.yml",
        "version": "rl-zoo3 2.9.2",
        "note": "rl-zoo3's InvertedPendulum-v2 settings applied to InvertedPendulum-v5 (tuned)"}
    assert run["config"]["n_steps"] == 32 and run["config"]["normalize"] is True
    assert run["config"]["learning_rate"] == 0.000222425 and run["stable_baselines3"] == "2.9.2"
    assert run["command"][:4] == ["ppocma", "train", "--env", "InvertedPendulum-v5"]
    assert run["commit"] and run["date"] and run["machine"]["uname"]


def test_each_row_is_the_mean_return_of_the_episodes_that_ended_in_its_window(sb3_run):
    """The Monitor's episodes (raw rewards), by the step at which each ended, split at the rows."""
    rows = rows_of(sb3_run)
    monitor = torch.load(sb3_run / "checkpoint.pt", weights_only=True)["agent"]["envs"][0]["monitor"]
    ended_at = np.cumsum(monitor["episode_lengths"])
    returns = np.asarray(monitor["episode_returns"])
    assert returns.size > len(rows) and returns.min() >= 1  # InvertedPendulum: +1 a step
    lo = 0
    for r in rows:
        window = returns[(ended_at > lo) & (ended_at <= r["total_steps"])]
        assert window.size >= 1
        assert r["mean_return"] == pytest.approx(window.mean()) and r["median_return"] == pytest.approx(np.median(window))
        lo = r["total_steps"]


def test_read_run_curves_row_at_and_evaluate_accept_it(sb3_run, tmp_path, capsys):
    from ppocma_viz.curves import curve_groups, learning_curves

    run = read_run(sb3_run)
    assert run["run"]["method"] == "sb3-ppo" and len(run["columns"]["total_steps"]) == len(run["rows"])
    assert row_at(run["rows"], 1000)["total_steps"] == 1024
    group = curve_groups([sb3_run])["InvertedPendulum-v5"]["sb3-ppo"]
    assert group["method"] == "sb3-ppo" and group["mean"][-1] == run["rows"][-1]["mean_return"]
    learning_curves([sb3_run]).savefig(tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 1000

    capsys.readouterr()
    assert main(["evaluate", str(sb3_run), "--episodes", "2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["method"] == "sb3-ppo" and doc["episodes"] == 2 and doc["total_steps"] == run["rows"][-1]["total_steps"]
    assert all(1 <= r <= 1000 for r in doc["returns"])
    assert doc["distances"] == [None, None]  # InvertedPendulum reports no x position
    assert all(0 <= n - r <= 1 for n, r in zip(doc["lengths"], doc["returns"]))  # 1 per step it stays up
    assert main(["evaluate", str(sb3_run), "--episodes", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["returns"] == doc["returns"]  # deterministic
    with pytest.raises(CheckpointError, match="sb3-ppo run"):
        load_agent(sb3_run)  # our agents' loader names what to use instead


def test_resume_repeats_the_uninterrupted_run(sb3_run, tmp_path):
    """Resumed mid-episode, after a row logged past the checkpoint and a torn line are dropped."""
    out = tmp_path / "run"
    assert main(["train", *IP, "--steps", "1500", "--out", str(out)]) == 0
    first = rows_of(out)
    csv = out / "progress.csv"
    fake = first[-1]["iteration"] + 1
    csv.write_text(csv.read_text() + f"{fake},{32 * fake},9.0,9.0,1.0,1.0,99.0,98.0\n" + f"{fake + 1},{32 * fake}")
    assert main(["train", "--out", str(out), "--resume", "--steps", "3000", "--quiet"]) == 0
    rows = rows_of(out)
    assert without_times(rows) == without_times(rows_of(sb3_run))
    its = [r["iteration"] for r in rows]
    assert len(its) == len(set(its)) and len(rows) > len(first)  # no iteration twice
    assert all(b["wall_time"] > a["wall_time"] for a, b in zip(rows, rows[1:]))
    run = json.loads((out / "run.json").read_text())
    assert [(r["from_iteration"], r["exact"]) for r in run["resumes"]] == [(47, True)]


def test_hyperparameters_table_fallback_and_overrides(tmp_path, capsys):
    from ppocma.baselines import method_options
    from ppocma.baselines.sb3 import hyperparameters

    assert method_options("sb3-ppo") == {"N", "minibatch", "eps", "lr", "entropy", "gamma", "gae_lambda"}

    s, src = hyperparameters("Humanoid-v5")
    assert src["entry"] == "Humanoid-v4" and src["source"] == "rl-zoo3"
    assert (s["n_steps"], s["batch_size"], s["gamma"], s["learning_rate"], s["clip_range"]) == (512, 256, 0.95, 3.56987e-05, 0.3)
    assert s["policy_kwargs"]["net_arch"] == {"pi": [256, 256], "vf": [256, 256]} and s["normalize"]
    assert hyperparameters("Ant-v5")[0]["n_steps"] == 2048  # the &mujoco-defaults anchor
    s, src = hyperparameters("Pusher-v5")
    assert src["source"] == "sb3-defaults" and (s["n_steps"], s["batch_size"], s["normalize"]) == (2048, 64, True)
    s, src = hyperparameters("Swimmer-v5", {"n_steps": 2048})
    assert s["n_envs"] == 4 and s["n_steps"] == 512 and src["overrides"] == {"n_steps": 512}

    # --N maps to n_steps * n_envs and is recorded
    out = tmp_path / "mapped"
    assert main(["train", *IP, "--N", "64", "--lr", "1e-3", "--steps", "128", "--out", str(out)]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["n_steps"] == 64 and run["hyperparameters"]["overrides"] == {"n_steps": 64, "learning_rate": 1e-3}
    assert [r["total_steps"] for r in rows_of(out)][-1] == 128


@pytest.mark.parametrize("extra, message", [
    (["--H", "5"], "--H: no such setting in SB3's PPO"),
    (["--K", "10", "--action-repeat", "2"], "--K, --action-repeat: no such setting"),
    (["--no-center-advantages"], "--center-advantages"),
    (["--network", "plain", "--obs-scaler", "paper"], "--network, --obs-scaler: no such setting"),
])
def test_options_without_an_sb3_equivalent_are_refused(tmp_path, capsys, extra, message):
    out = tmp_path / "bad"
    assert main(["train", *IP, *extra, "--steps", "64", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Allowed: --N (SB3's n_steps" in err and not out.exists()


def test_bad_resumes_are_refused_and_change_nothing(sb3_run, tmp_path, capsys):
    before = {p.name: p.read_bytes() for p in sb3_run.iterdir()}
    assert main(["train", "--out", str(sb3_run), "--resume", "--lr", "0.1", "--quiet"]) == 2
    assert "learning_rate=0.1 (the run's: 0.000222425)" in capsys.readouterr().err
    assert main(["train", "--out", str(sb3_run), "--resume", "--method", "ppo", "--quiet"]) == 2
    assert "--method ppo differs from the run's sb3-ppo" in capsys.readouterr().err
    assert main(["train", *IP, "--steps", "64", "--out", str(sb3_run)]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in sb3_run.iterdir()} == before
    assert main(["train", "--method", "sb3-ppo", "--env", "Swimmer-v5", "--N", "1001", "--steps", "64",
                 "--out", str(tmp_path / "s"), "--quiet"]) == 2
    assert "must be a multiple of 4" in capsys.readouterr().err and not (tmp_path / "s").exists()
    assert main(["train", *IP[:2], "--env", "CartPole-v1", "--steps", "64", "--out", str(tmp_path / "d")]) == 2
    assert "a Discrete action space" in capsys.readouterr().err and not (tmp_path / "d").exists()
    assert main(["train", *IP[:2], "--env", "InvertedPendulum-v9", "--steps", "64", "--out", str(tmp_path / "u")]) == 2
    assert "did you mean" in capsys.readouterr().err and not (tmp_path / "u").exists()


@pytest.fixture(scope="module")
def sb3_other_seed(tmp_path_factory):
    out = tmp_path_factory.mktemp("sb3") / "seed2"
    assert main(["train", *IP[:-3], "--seed", "2", "--quiet", "--steps", "1500", "--out", str(out)]) == 0
    return out


def _edit_run_json(out: Path, **change) -> None:
    info = json.loads((out / "run.json").read_text())
    for key, value in change.items():
        (info["config"] if key in info["config"] else info)[key] = value
    (out / "run.json").write_text(json.dumps(info))


@pytest.mark.parametrize("damage, message", [
    ("other seed's log", "progress.csv: its rows up to iteration "),
    ("nan row", "are not the ones the checkpoint was written after (their SHA-256 differs"),
    ("other seed's run.json", "run.json: does not describe the checkpoint's run; its run id "),
    ("seed", "run.json: does not describe the checkpoint's run; its seed 9 (the checkpoint's: 1)"),
    ("learning_rate", "run.json: does not describe the checkpoint's run; its learning_rate 0.1 (the checkpoint's: "
                      "0.000222425)"),
    ("env_id", "run.json: does not describe the checkpoint's run; its env 'Hopper-v5' (the checkpoint's: "
               "'InvertedPendulum-v5')"),
])
def test_a_resume_refuses_a_log_or_run_json_that_is_not_the_checkpoints(sb3_run, sb3_other_seed, tmp_path, capsys,
                                                                        damage, message):
    """As ppocma's own resumes (issue 31, item 11): the checkpoint records its log's digest and its run id,
    and run.json's env, seed and settings must be the checkpoint's; each refusal names the file."""
    import shutil

    out = tmp_path / "run"
    shutil.copytree(sb3_run, out)
    if damage.startswith("other seed's"):
        name = "progress.csv" if damage.endswith("log") else "run.json"
        shutil.copyfile(sb3_other_seed / name, out / name)
    elif damage == "nan row":
        lines = (out / "progress.csv").read_text().splitlines(keepends=True)
        cells = lines[3].split(",")
        cells[CSV_COLUMNS.index("mean_return")] = "nan"
        lines[3] = ",".join(cells)
        (out / "progress.csv").write_text("".join(lines))
    else:
        _edit_run_json(out, **{damage: {"seed": 9, "learning_rate": 0.1, "env_id": "Hopper-v5"}[damage]})
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["train", "--out", str(out), "--resume", "--steps", "4000", "--quiet"]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1 and "Traceback" not in err and message in lines[0] and "Nothing was changed" in err, err
    assert lines[0].startswith(f"ppocma train: error: {out / ('run.json' if 'run.json' in message else 'progress.csv')}: ")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_checkpoint_records_its_logs_digest_and_run_id(sb3_run):
    from ppocma.runs.progress import log_digest

    ck = torch.load(sb3_run / "checkpoint.pt", weights_only=True)
    run = json.loads((sb3_run / "run.json").read_text())
    assert ck["meta"]["log"] == {"iteration": ck["meta"]["iteration"], "sha256": log_digest(rows_of(sb3_run))}
    assert ck["meta"]["run_id"] == run["run_id"] and run["run_id"]


def test_a_second_writer_of_an_sb3_run_is_refused_naming_the_first(sb3_run, tmp_path, capsys):
    """sb3-ppo runs take the run directory's lock like our methods' (ppocma.runs.rundir.RunLock)."""
    import os

    from ppocma.runs.rundir import RunLock

    before = {p.name: p.read_bytes() for p in sb3_run.iterdir()}
    with RunLock(sb3_run):  # another writer holds the run
        assert main(["train", "--out", str(sb3_run), "--resume", "--steps", "4000", "--quiet"]) == 2
        assert f"PID {os.getpid()}" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in sb3_run.iterdir()} == before
    fresh = tmp_path / "new"
    fresh.mkdir()
    with RunLock(fresh):
        assert main(["train", *IP, "--steps", "64", "--out", str(fresh)]) == 2
        assert "in use by another writer" in capsys.readouterr().err
    assert not (fresh / "run.json").exists()


def test_non_mujoco_env_resumes_with_fresh_episodes(tmp_path):
    out = tmp_path / "pendulum"
    base = ["train", "--method", "sb3-ppo", "--env", "Pendulum-v1", "--N", "256", "--minibatch", "128",
            "--quiet", "--out", str(out)]
    assert main([*base, "--steps", "512"]) == 0
    assert main(["train", "--out", str(out), "--resume", "--steps", "1024", "--quiet"]) == 0
    rows = rows_of(out)
    assert [r["total_steps"] for r in rows] == [256 * k for k in (1, 2, 3, 4)]  # 200-step episodes
    note = json.loads((out / "run.json").read_text())["resumes"][0]
    assert note["exact"] is False and "episodes in progress" in note["note"]


@pytest.mark.slow  # a fresh process that imports the library and trains
def test_ppocma_imports_sb3_only_for_sb3_ppo(tmp_path):
    code = ("import sys; import ppocma, ppocma.runs, ppocma.cli, ppocma.baselines, ppocma_viz.curves; "
            "from ppocma.cli import main; "
            f"assert main(['train', '--env', 'InvertedPendulum-v5', '--method', 'ppo', '--N', '200', '--K', '5', '--network', 'plain', "
            f"'--steps', '200', '--quiet', '--out', {str(tmp_path / 'ppo')!r}]) == 0; "
            f"assert main(['evaluate', {str(tmp_path / 'ppo')!r}, '--episodes', '1']) == 0; "
            "print('stable_baselines3' in sys.modules, 'ppocma.baselines.sb3' in sys.modules)")
    out = run([sys.executable, "-c", code], cpu=120)  # on its progress, not the wall clock (tests/waiting.py)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "False False"
