"""Issue 31, the second round of hardening: locks that follow no link, scratch folders that cannot be
planted, ship inside its source and destination, a clean message on a full disk, bounded sweep
specs, the step budget in a run's identity, resumes tied to their logs.  What each command promises
on bad input is listed in tests/BAD_INPUT.md."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import stat
from pathlib import Path

import pytest
import torch

from ppocma.cli import main
from ppocma.runs import read_checkpoint, read_progress, train_run, training_config
from ppocma.runs import rundir

QUAD = ["--env", "ppocma/Quadratic-v0", "--method", "ppo-cma-m", "--N", "16", "--K", "3", "--network", "plain",
        "--quiet"]


def digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and not p.is_symlink()}


def one_line_error(err: str) -> str:
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def run_main(args, capsys):
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def quad_run(out: Path, steps: int = 32, seed: int = 3, **over) -> Path:
    config = training_config("ppo-cma-m", iteration_budget=16, minibatch_steps=3, network="plain", **over)
    train_run(out, env_id="ppocma/Quadratic-v0", config=config, seed=seed, steps=steps, progress=False, threads=1)
    return out


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A two-iteration quadratic run, copied by the tests that damage it."""
    return quad_run(tmp_path_factory.mktemp("h") / "run")


@pytest.fixture
def victim(tmp_path):
    p = tmp_path / "victim.txt"
    p.write_text("the user's precious file\n")
    return p


# --- 1. locks follow no link, and never rewrite a file that is not a lock -----------------------------

def test_a_train_lock_planted_as_a_link_is_refused_and_its_target_untouched(tmp_path, victim, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "train.lock").symlink_to(victim)
    code, err = run_main(["train", *QUAD, "--steps", "32", "--out", out], capsys)
    assert code == 2 and "train.lock: is a symbolic link; refusing to use it as a lock" in one_line_error(err)
    assert victim.read_text() == "the user's precious file\n"
    (out / "train.lock").unlink()
    os.link(victim, out / "train.lock")  # a hard link: the same file under a second name
    code, err = run_main(["train", *QUAD, "--steps", "32", "--out", out], capsys)
    assert code == 2 and "has 2 hard links" in one_line_error(err)
    assert victim.read_text() == "the user's precious file\n"


def test_a_train_lock_that_holds_something_else_is_left_as_it_was(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "train.lock").write_text("not a pid, a file of the user's\n")
    code, err = run_main(["train", *QUAD, "--steps", "32", "--out", out], capsys)
    assert code == 2 and "not a lock's PID line" in one_line_error(err)
    assert (out / "train.lock").read_text() == "not a pid, a file of the user's\n"


def test_a_planted_fifo_neither_hangs_the_status_nor_the_lock(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    os.mkfifo(out / "train.lock")
    assert rundir.holder(out) is None  # would block in open() without O_NONBLOCK
    code, err = run_main(["train", *QUAD, "--steps", "32", "--out", out], capsys)
    assert code == 2 and "is not a regular file" in one_line_error(err)


def test_the_sweeps_locks_follow_no_link(tmp_path, victim):
    from ppocma.sweep.results import save_results
    from ppocma.sweep.rundirs import LOCKS, run_lock
    from ppocma.utils.lockfile import LockFileError

    locks = tmp_path / "sweep" / LOCKS
    locks.mkdir(parents=True)
    (locks / "a-run.lock").symlink_to(victim)
    with pytest.raises(LockFileError, match="a-run.lock: is a symbolic link"):
        with run_lock(locks, "a-run", timeout=0):
            pass
    (locks / "results.csv.lock").symlink_to(victim)
    with pytest.raises(LockFileError, match="results.csv.lock: is a symbolic link"):
        save_results(tmp_path / "sweep", [])
    assert victim.read_text() == "the user's precious file\n"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "other" ).mkdir()
    (tmp_path / "other" / LOCKS).symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(LockFileError, match="a folder of lock files is a symbolic link"):
        with run_lock(tmp_path / "other" / LOCKS, "a-run", timeout=0):
            pass
    assert not any(elsewhere.iterdir())
    with run_lock(tmp_path / "fresh", "a-run", timeout=0) as path:  # and a good lock still works
        assert path.read_text().split()[0] == str(os.getpid())


def test_a_progress_log_is_not_appended_through_a_link(tmp_path, finished, victim):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    text = (out / "progress.csv").read_text()
    victim.write_text(text)  # a link to a file holding the very same log: the append would go through it
    (out / "progress.csv").unlink()
    (out / "progress.csv").symlink_to(victim)
    train_run(out, steps=48, resume=True, progress=False)
    assert victim.read_text() == text
    assert not (out / "progress.csv").is_symlink() and len(read_progress(out / "progress.csv")) == 3


def test_scratch_folders_are_private_and_a_planted_one_is_refused(tmp_path, monkeypatch):
    from ppocma.sweep import driver as D
    from ppocma.utils.lockfile import LockFileError

    base = tmp_path / "tmp"
    base.mkdir()
    monkeypatch.setattr(D.tempfile, "gettempdir", lambda: str(base))
    monkeypatch.delenv("PPOCMA_SWEEP_SCRATCH", raising=False)
    root = D._scratch_root("abc")
    for p in (base / "ppocma-sweep", root):
        st = os.lstat(p)
        assert stat.S_IMODE(st.st_mode) == 0o700 and st.st_uid == os.geteuid()
    shutil.rmtree(base / "ppocma-sweep")
    (base / "ppocma-sweep").mkdir(mode=0o777)
    os.chmod(base / "ppocma-sweep", 0o777)  # made by someone else on a shared node, writable by all
    with pytest.raises(LockFileError, match=r"ppocma-sweep: is writable by other users \(mode 0777\).*"
                                            "PPOCMA_SWEEP_SCRATCH"):
        D._scratch_root("abc")
    os.rmdir(base / "ppocma-sweep")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir(mode=0o700)
    (base / "ppocma-sweep").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(LockFileError, match="ppocma-sweep: is a symbolic link"):
        D._scratch_root("abc")
    assert not any(elsewhere.iterdir())
    if os.geteuid() == 0:  # only root can give a folder to another user
        (base / "ppocma-sweep").unlink()
        (base / "ppocma-sweep").mkdir(mode=0o700)
        os.chown(base / "ppocma-sweep", 12345, 12345)
        with pytest.raises(LockFileError, match="is owned by uid 12345, not this user"):
            D._scratch_root("abc")


# --- 4. a full disk -------------------------------------------------------------------------------

def _fd_path(fd: int) -> str:
    try:
        return os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        return ""


def test_a_totally_full_disk_leaves_no_empty_lock_file(tmp_path, capsys, monkeypatch):
    """The lock file's inode can still be made when its PID no longer fits (seen on a full disk)."""
    real_write, real_pwrite = os.write, os.pwrite

    def full(fd, data, *offset):
        if _fd_path(fd).endswith("train.lock"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return (real_pwrite if offset else real_write)(fd, data, *offset)

    monkeypatch.setattr(os, "write", lambda fd, data: full(fd, data))
    monkeypatch.setattr(os, "pwrite", lambda fd, data, off: full(fd, data, off))
    out = tmp_path / "run"
    code, err = run_main(["train", *QUAD, "--steps", "32", "--out", out], capsys)
    assert code == 2 and "no space left on device" in one_line_error(err)
    assert not out.exists()  # neither the lock file nor the folder made for the run
    out.mkdir()
    code, err = run_main(["train", *QUAD, "--steps", "32", "--out", out], capsys)
    assert code == 2 and not any(out.iterdir())


@pytest.mark.parametrize("at", [1, 2])
def test_torch_saves_runtime_error_on_a_full_disk_is_the_one_line_message(tmp_path, capsys, monkeypatch, at):
    """torch.save's zip writer reports a short write as RuntimeError, not OSError (seen on a full disk)."""
    save = torch.save

    def full(obj, f, *args, **kwargs):
        if isinstance(obj, dict) and obj.get("meta", {}).get("iteration") == at:
            Path(f).write_bytes(b"PK\x03\x04 half a checkpoint")
            raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 2432 vs 2326")
        return save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", full)
    out = tmp_path / "run"
    code, err = run_main(["train", *QUAD, "--steps", "48", "--out", out], capsys)
    line = one_line_error(err)
    assert code == 2 and "checkpoint.pt" in line and "unexpected pos" in line
    if at == 1:
        assert "nothing was kept" in line and not out.exists()
    else:
        assert "kept at iteration 1" in line and read_checkpoint(out)["meta"]["iteration"] == 1
        assert not list(out.glob("*.tmp"))
