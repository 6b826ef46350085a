"""Run directories under attack and accident: two writers, kills in iteration 1 and during each write,
swapped, damaged and NaN checkpoints, threads on resume, a full disk (issue 15)."""

import errno
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import torch

from ppocma.cli import main
from ppocma.runs import payload_sha256, read_checkpoint, read_progress, train_run, training_config, without_times
from waiting import run as run_process, tree, until

# 200 steps an iteration, K = 5: a fraction of a second an iteration of InvertedPendulum; the plain
# networks skip the authors' 2000 pretraining steps, which would cost each process seconds.
SMALL = ["--env", "InvertedPendulum-v5", "--N", "200", "--minibatch", "64", "--K", "5", "--network", "plain",
         "--quiet"]
STEPS = "800"  # four iterations
LONG = "1e6"  # a run that is killed long before its end
HERE = Path(__file__).parent
ROOT = HERE.parent


def digest(run_dir: Path) -> dict[str, str]:
    return {str(p.relative_to(run_dir)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(run_dir.rglob("*")) if p.is_file()}


def rows(run_dir: Path) -> list[dict]:
    return without_times(read_progress(run_dir / "progress.csv", strict=True))


def train_cmd(out: Path, steps: str = STEPS) -> list[str]:
    return [sys.executable, "-m", "ppocma", "train", *SMALL, "--steps", steps, "--seed", "3", "--out", str(out)]


def env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}


def run_main(args, capsys):
    code = main(args)
    err = capsys.readouterr().err
    return code, err


def one_line_error(err: str) -> str:
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted ten-iteration run, the reference for every interrupted one."""
    out = tmp_path_factory.mktemp("rundir") / "reference"
    assert main(["train", *SMALL, "--steps", "2000", "--seed", "3", "--out", str(out)]) == 0
    return out


def same_as_reference(out: Path, reference: Path) -> bool:
    got = rows(out)
    return got == rows(reference)[:len(got)] and len(got) >= 1


def wait_for(predicate, proc, procs=()):
    """Wait until ``predicate()``, False if ``proc`` ends first; on the progress of ``proc`` (or of
    ``procs``), never on the wall clock (tests/waiting.py)."""
    watched = [proc] if proc is not None else list(procs)
    waited = until(lambda: predicate() or (proc is not None and proc.poll() is not None),
                   tree(*(p.pid for p in watched)), cpu=120, poll=0.005)
    assert waited, waited
    return bool(predicate())


def kill(proc) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.wait()


# --- one writer ------------------------------------------------------------------------------------

@pytest.mark.slow  # two `ppocma train` processes
def test_two_new_writers_at_once_one_is_refused_naming_the_other(tmp_path, reference):
    out = tmp_path / "run"
    procs = [subprocess.Popen(train_cmd(out, LONG), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              env=env()) for _ in range(2)]
    try:
        assert wait_for(lambda: any(p.poll() is not None for p in procs), None, procs)
        loser = next(p for p in procs if p.poll() is not None)
        winner = next(p for p in procs if p is not loser)
        assert loser.returncode == 2 and winner.poll() is None
        err = loser.stderr.read()
        assert f"in use by another writer (PID {winner.pid} holds train.lock)" in one_line_error(err)
        assert wait_for(lambda: (out / "checkpoint.pt").exists(), winner)
    finally:
        for p in procs:
            kill(p)
            p.stderr.close()
    assert same_as_reference(out, reference)  # every iteration logged once, by the winner


@pytest.mark.slow  # a `ppocma train` process, then a resume
def test_resume_of_a_running_run_is_refused_and_a_killed_writers_lock_does_not_block(tmp_path, reference, capsys):
    out = tmp_path / "run"
    proc = subprocess.Popen(train_cmd(out, LONG), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env())
    try:
        assert wait_for(lambda: (out / "checkpoint.pt").exists(), proc)
        code, err = run_main(["train", "--out", str(out), "--resume", "--quiet"], capsys)
        assert code == 2 and f"PID {proc.pid}" in one_line_error(err)
        code, err = run_main(["train", *SMALL, "--out", str(out)], capsys)  # nor a new run over it
        assert code == 2 and f"PID {proc.pid}" in one_line_error(err)
    finally:
        kill(proc)
    assert (out / "train.lock").read_text().strip() == str(proc.pid)  # left behind by the kill: stale
    k = read_checkpoint(out)["meta"]["iteration"]
    assert main(["train", "--out", str(out), "--resume", "--steps", str(200 * (k + 1)), "--quiet"]) == 0
    assert len(rows(out)) == k + 1 and same_as_reference(out, reference) and not (out / "train.lock").exists()


# --- kills ------------------------------------------------------------------------------------------

@pytest.mark.slow  # a `ppocma train` process, then a resume
def test_kill_in_iteration_1_leaves_a_run_that_resumes_or_restarts(tmp_path, reference, capsys):
    out = tmp_path / "run"
    proc = subprocess.Popen(train_cmd(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env())
    try:
        assert wait_for(lambda: (out / "run.json").exists(), proc)
    finally:
        kill(proc)
    assert not (out / "checkpoint.pt").exists()
    if (out / "progress.csv").exists():
        assert len(read_progress(out / "progress.csv")) <= 1
    run_id = json.loads((out / "run.json").read_text())["run_id"]
    again = tmp_path / "again"
    shutil.copytree(out, again)

    code, err = run_main(["train", "--out", str(out), "--resume", "--quiet"], capsys)
    assert code == 0 and "has no checkpoint yet" in err and "starting it over from its run.json" in err
    assert len(rows(out)) == 4 and same_as_reference(out, reference)
    assert json.loads((out / "run.json").read_text())["run_id"] == run_id

    code, err = run_main(["train", *SMALL, "--steps", STEPS, "--seed", "3", "--out", str(again)], capsys)
    assert code == 0 and "held a run stopped before its first checkpoint" in err
    assert len(rows(again)) == 4 and same_as_reference(again, reference)


@pytest.mark.slow  # a `ppocma train` process per case, then a resume
@pytest.mark.parametrize("what", ["checkpoint", "progress"])
def test_kill_during_a_write_then_resume(tmp_path, reference, capsys, what):
    """SIGKILL half-way through iteration 2's checkpoint or log row: the next start removes the
    leaked temporary file and the resumed log equals the uninterrupted one."""
    out = tmp_path / "run"
    proc = run_process([sys.executable, str(HERE / "killwrite.py"), what, "2", "--", *train_cmd(out)[3:]],
                       cpu=300, env=env())
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert read_checkpoint(out)["meta"]["iteration"] == 1
    leaked = list(out.glob("*.tmp"))
    assert bool(leaked) == (what == "checkpoint")
    code, err = run_main(["train", "--out", str(out), "--resume", "--quiet"], capsys)
    assert code == 0, err
    if what == "checkpoint":
        assert "removed 1 temporary file(s)" in err
    assert not list(out.glob("*.tmp")) and len(rows(out)) == 4 and same_as_reference(out, reference)


def test_kill_during_the_resumes_run_json_update_keeps_its_provenance(tmp_path, reference, capsys):
    out = tmp_path / "run"
    assert main(["train", *SMALL, "--steps", "400", "--seed", "3", "--out", str(out)]) == 0
    proc = run_process([sys.executable, str(HERE / "killwrite.py"), "run.json", "0", "--", "train", "--out",
                        str(out), "--resume", "--steps", STEPS, "--quiet"], cpu=300, env=env())
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert json.loads((out / "run.json").read_text())["resumes"] == []  # the kill came before the rename
    assert read_checkpoint(out)["meta"]["iteration"] == 3  # ... and after the checkpoint that carries it
    code, err = run_main(["train", "--out", str(out), "--resume", "--quiet"], capsys)
    assert code == 0, err
    resumes = json.loads((out / "run.json").read_text())["resumes"]
    assert [r["from_iteration"] for r in resumes] == [2, 3]  # the killed resume's entry was recovered
    assert resumes[0]["steps"] == int(STEPS) and len(rows(out)) == 4 and same_as_reference(out, reference)


# --- checkpoints that prove what they are ----------------------------------------------------------

def test_a_checkpoint_from_another_run_is_refused_saying_what_differs(tmp_path, reference, capsys):
    others = {"ppo": (["--env", "InvertedPendulum-v5", "--method", "ppo"],
                      ["run id", "method ppo (run.json: ppo-cma-m)"]),
              "seed": (["--env", "InvertedPendulum-v5", "--seed", "4"], ["run id"]),
              "swimmer": (["--env", "Swimmer-v5"], ["run id", "env Swimmer-v5 (run.json: InvertedPendulum-v5)"])}
    for name, (options, expected) in others.items():
        other = tmp_path / name
        assert main(["train", *options, *SMALL[2:], "--steps", "200", "--out", str(other)]) == 0
        run = tmp_path / f"run-{name}"
        shutil.copytree(reference, run)
        shutil.copy(other / "checkpoint.pt", run / "checkpoint.pt")
        before = digest(run)
        code, err = run_main(["train", "--out", str(run), "--resume", "--steps", "4000", "--quiet"], capsys)
        line = one_line_error(err)
        assert code == 2 and "belongs to another run" in line and all(e in line for e in expected), line
        assert digest(run) == before


def _flip(path: Path, entry: str) -> None:
    """Flip one byte in the middle of a stored entry of a torch zip file (tensor data or the pickle)."""
    with zipfile.ZipFile(path) as z:
        info = max((i for i in z.infolist() if entry in i.filename), key=lambda i: i.file_size)
    with open(path, "r+b") as fh:
        fh.seek(info.header_offset + 26)
        name_len, extra_len = int.from_bytes(fh.read(2), "little"), int.from_bytes(fh.read(2), "little")
        at = info.header_offset + 30 + name_len + extra_len + info.file_size // 2
        fh.seek(at)
        b = fh.read(1)
        fh.seek(at)
        fh.write(bytes([b[0] ^ 0x10]))


@pytest.mark.parametrize("where", ["tensor", "metadata"])
def test_a_damaged_checkpoint_fails_its_checksum_and_nothing_changes(tmp_path, reference, capsys, where):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    ck = run / "checkpoint.pt"
    if where == "tensor":
        _flip(ck, "/data/")
    else:  # gamma 0.99 -> 0.9786, written back without a new checksum (a change that still unpickles)
        state = torch.load(ck, weights_only=True)
        state["agent"]["config"]["gamma"] = 0.9786
        torch.save(state, ck)
    before = digest(run)
    for args in (["train", "--out", str(run), "--resume", "--steps", "4000", "--quiet"],
                 ["evaluate", str(run), "--episodes", "1"]):
        code, err = run_main(args, capsys)
        assert code == 2 and "checksum mismatch" in one_line_error(err), err
    assert digest(run) == before


def test_nan_weights_are_refused_naming_the_tensor(tmp_path, reference, capsys):
    from ppocma_viz import viewer

    run = tmp_path / "run"
    shutil.copytree(reference, run)
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    name = next(k for k, v in state["agent"]["policy"].items() if v.is_floating_point() and v.dim() == 2)
    state["agent"]["policy"][name][0, 0] = float("nan")
    state["sha256"] = payload_sha256({k: v for k, v in state.items() if k != "sha256"})
    torch.save(state, run / "checkpoint.pt")
    before = digest(run)
    for args in (["evaluate", str(run), "--episodes", "1"],
                 ["train", "--out", str(run), "--resume", "--steps", "4000", "--quiet"]):
        code, err = run_main(args, capsys)
        assert code == 2 and f"tensor policy.{name} holds 1 non-finite value(s)" in one_line_error(err)
    assert viewer.main(["--checkpoint", str(run), "--export", str(tmp_path / "x.html")]) == 2
    assert f"tensor policy.{name}" in one_line_error(capsys.readouterr().err)
    assert digest(run) == before and not (tmp_path / "x.html").exists()


def test_an_old_format_checkpoint_loads_without_a_checksum(tmp_path, reference, capsys):
    run = tmp_path / "old"  # a whole run of format 1: no run id, no checksum, no threads; resumes
    shutil.copytree(reference, run)
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    state.pop("sha256")
    state["meta"] = {k: v for k, v in state["meta"].items() if k not in ("run_id", "threads")} | {"format": 1}
    torch.save(state, run / "checkpoint.pt")
    info = json.loads((run / "run.json").read_text())
    info = {k: v for k, v in info.items() if k not in ("run_id", "threads")} | {"format": 1}
    (run / "run.json").write_text(json.dumps(info))
    code, err = run_main(["train", "--out", str(run), "--resume", "--steps", "2200", "--quiet"], capsys)
    assert code == 0 and "without a run id" in err
    assert read_checkpoint(run)["meta"]["format"] == 2


# --- threads, full disk --------------------------------------------------------------------------------

def test_threads_are_part_of_the_run(tmp_path, capsys):
    out = tmp_path / "run"
    config = training_config("ppo-cma-m", iteration_budget=200, minibatch_size=64, minibatch_steps=5,
                             network="plain")
    train_run(out, env_id="InvertedPendulum-v5", config=config, seed=3, steps=200, progress=False, threads=2)
    assert json.loads((out / "run.json").read_text())["threads"] == 2
    assert torch.get_num_threads() == 1  # set back after the run
    seen = []
    train_run(out, steps=400, resume=True, progress=False, callback=lambda a, s: seen.append(torch.get_num_threads()))
    assert seen == [2] and torch.get_num_threads() == 1
    before = digest(out)
    code, err = run_main(["train", "--out", str(out), "--resume", "--steps", "800", "--threads", "1", "--quiet"],
                         capsys)
    assert code == 2 and "--threads 1 differs from the run's 2" in one_line_error(err)
    assert digest(out) == before


@pytest.mark.parametrize("at", [1, 2])
def test_a_full_disk_says_so_and_what_was_kept(tmp_path, capsys, monkeypatch, at):
    save = torch.save

    def full(obj, f, *args, **kwargs):
        if isinstance(obj, dict) and obj.get("meta", {}).get("iteration") == at:
            raise OSError(errno.ENOSPC, "No space left on device", str(f))
        return save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", full)
    out = tmp_path / "run"
    code, err = run_main(["train", *SMALL, "--steps", STEPS, "--out", str(out)], capsys)
    line = one_line_error(err)
    assert code == 2 and "no space left on device" in line
    if at == 1:
        assert "nothing was kept" in line and not out.exists()
    else:
        assert "kept at iteration 1" in line and read_checkpoint(out)["meta"]["iteration"] == 1
        assert not list(out.glob("*.tmp"))
        monkeypatch.setattr(torch, "save", save)
        assert main(["train", "--out", str(out), "--resume", "--quiet"]) == 0
