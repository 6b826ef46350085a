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
    line = one_line_error(err)
    assert code == 2 and "no space left on device" in line and "nothing was kept" in line
    assert not out.exists()  # neither the lock file nor the folder made for the run
    out.mkdir()
    code, err = run_main(["train", *QUAD, "--steps", "32", "--out", out], capsys)
    assert code == 2 and not any(out.iterdir())


def test_a_full_disk_at_a_new_runs_run_json_is_the_one_line_message(tmp_path, capsys, monkeypatch):
    from ppocma.runs import train as train_module

    real = train_module.atomic_write

    def full(path, data, *args, **kwargs):
        if Path(path).name == "run.json":
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, data, *args, **kwargs)

    monkeypatch.setattr(train_module, "atomic_write", full)
    out = tmp_path / "run"
    code, err = run_main(["train", *QUAD, "--steps", "32", "--out", out], capsys)
    line = one_line_error(err)
    assert code == 2 and "run.json" in line and "nothing was kept: the new run had not begun" in line
    assert not out.exists()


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


# --- 5, 7, 8. a sweep spec is bounded, finite, in range and UTF-8 -----------------------------------

SPEC_HEAD = 'envs = ["ppocma/Quadratic-v0"]\nmethods = ["ppo-cma-m"]\n'


def spec_file(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def sweep_status(spec: Path, tmp_path: Path, capsys, *more):
    return run_main(["sweep", spec, "--out", tmp_path / "out", "--status", *more], capsys)


def test_a_billion_seeds_is_refused_by_the_cap_naming_it_and_the_flag(tmp_path, capsys):
    spec = spec_file(tmp_path, SPEC_HEAD + "seeds = 1000000000\nsteps = 32\n")
    code, err = sweep_status(spec, tmp_path, capsys)
    line = one_line_error(err)
    assert code == 2 and f"{spec}: seeds: 1000000000 seeds exceed the cap of 100000 runs" in line
    assert "--max-runs allows at most 10000000, so split the spec" in line


def test_a_billion_run_grid_is_counted_not_listed(tmp_path, capsys):
    n = ", ".join(str(16 + k) for k in range(1000))
    m = ", ".join(str(1 + k) for k in range(1000))
    spec = spec_file(tmp_path, SPEC_HEAD + f"seeds = 1000\nsteps = 32\n[grid]\nN = [{n}]\nminibatch = [{m}]\n")
    code, err = sweep_status(spec, tmp_path, capsys)
    line = one_line_error(err)
    assert code == 2 and "1000000000 runs (1 envs x 1 methods with their grids x 1000 seeds) exceed the cap" in line


def test_max_runs_raises_the_cap_and_the_error_says_how(tmp_path, capsys):
    spec = spec_file(tmp_path, SPEC_HEAD + "seeds = 3\nsteps = 32\n[grid]\nN = [16, 32]\n")
    code, err = sweep_status(spec, tmp_path, capsys, "--max-runs", "5")
    assert code == 2 and "6 runs" in one_line_error(err) and "pass --max-runs 6 to go past it" in err
    code, err = sweep_status(spec, tmp_path, capsys, "--max-runs", "6")
    assert code == 0, err
    with pytest.raises(SystemExit) as exit:
        sweep_status(spec, tmp_path, capsys, "--max-runs", "10000001")
    assert exit.value.code == 2 and "--max-runs: expected an integer 1..10000000" in capsys.readouterr().err


def test_runs_of_one_name_are_refused_in_one_pass(tmp_path):
    from ppocma.sweep import Spec, sweep
    from ppocma.sweep.spec import SpecError, repeated_names

    assert repeated_names(["a", "b", "a", "c", "b", "a"]) == ["a", "b"]
    assert repeated_names(iter(str(k) for k in range(100_000))) == []
    spec = Spec(path="in-code", envs=["ppocma/Quadratic-v0", "ppocma/Quadratic-v0"], methods=["pg"],
                seeds=[0], steps=32)
    with pytest.raises(SpecError, match="in-code: runs share the directory name ppocma_Quadratic-v0-pg-0"):
        sweep(spec, tmp_path / "out", serial=True, progress=False)
    assert not (tmp_path / "out").exists()  # refused before DIR is made


@pytest.mark.parametrize("value, key", [("inf", "grid.eps"), ("-inf", "grid.eps"), ("nan", "grid.eps"),
                                        ("1e400", "grid.eps"), ("inf", "steps"), ("nan", "steps")])
def test_an_infinite_or_nan_number_names_the_file_and_key(tmp_path, capsys, value, key):
    text = SPEC_HEAD.replace("ppo-cma-m", "ppo") + "seeds = 1\n"
    text += f"steps = {value}\n" if key == "steps" else f"steps = 32\n[grid]\neps = [0.2, {value}]\n"
    spec = spec_file(tmp_path, text)
    code, err = sweep_status(spec, tmp_path, capsys)
    line = one_line_error(err)
    assert code == 2 and f"{spec}: {key}: " in line and "is not a finite number" in line


@pytest.mark.parametrize("seeds", ["[0, 4294967296]", "[-1]"])
def test_a_seed_out_of_range_is_refused_by_the_spec_check(tmp_path, capsys, seeds):
    spec = spec_file(tmp_path, SPEC_HEAD + f"seeds = {seeds}\nsteps = 32\n")
    code, err = sweep_status(spec, tmp_path, capsys)
    assert code == 2 and f"{spec}: seeds: seed " in one_line_error(err) and "allowed: 0..4294967295" in err


def test_a_discrete_action_env_is_refused_by_the_spec_check(tmp_path, capsys):
    spec = spec_file(tmp_path, 'envs = ["CartPole-v1"]\nmethods = ["ppo"]\nseeds = 1\nsteps = 32\n')
    code, err = sweep_status(spec, tmp_path, capsys)
    line = one_line_error(err)
    assert code == 2 and f"{spec}: envs: 'CartPole-v1'" in line and "Box action space" in line
    assert not (tmp_path / "out").exists()


def test_the_spec_check_writes_nothing_into_the_working_folder(tmp_path, capsys, monkeypatch):
    """Making the suite's seven MuJoCo tasks to look at their action spaces wrote MuJoCo's
    MUJOCO_LOG.TXT (Ant-v5's deprecated settotalmass) where --status ran."""
    pytest.importorskip("mujoco")
    suite = Path(__file__).resolve().parents[1] / "book" / "results" / "specs" / "suite.toml"
    monkeypatch.chdir(tmp_path)
    code, err = sweep_status(suite, tmp_path, capsys)
    assert code == 0, err
    assert list(tmp_path.iterdir()) == []


def test_a_spec_that_is_not_utf8_names_its_file(tmp_path, capsys):
    spec = tmp_path / "latin1.toml"
    spec.write_bytes((SPEC_HEAD + "seeds = 1\nsteps = 32\n# caf\xe9\n").encode("latin-1"))
    code, err = sweep_status(spec, tmp_path, capsys)
    assert code == 2 and f"{spec}: not UTF-8 text (byte 0xe9" in one_line_error(err)


# --- 6, 12. the step budget is part of a run's identity; "finished" needs a sound checkpoint and log -----

def _quad_spec(steps: int):
    from ppocma.sweep import parse_spec

    return parse_spec({"envs": ["ppocma/Quadratic-v0"], "methods": ["ppo-cma-m"], "seeds": 2, "steps": steps,
                       "grid": {"N": 16, "K": 3}}, f"<{steps} steps>")


@pytest.mark.slow  # trains two quadratic runs of 96 steps
def test_a_finished_run_of_a_larger_budget_is_not_this_specs_run(tmp_path):
    """Issue 31's case: a 48-step spec swept into a folder of the same runs at a larger budget."""
    from ppocma.sweep import read_results, status, sweep
    from ppocma.sweep.driver import _train

    out = tmp_path / "out"
    for run in _quad_spec(96).runs():
        _train(run, out / run.name)
    short = _quad_spec(48)
    assert {r["state"] for r in status(short, out)} == {"mismatch"}
    rows = sweep(short, out, serial=True, progress=False, log=lambda s: None)
    assert [r["status"] for r in rows] == ["failed", "failed"]
    assert all("step budget 96 (the spec's: 48)" in r["error"] for r in rows)
    assert {r["status"] for r in read_results(out)} == {"failed"}  # no 96-step score in the 48-step table
    assert {r["state"] for r in status(_quad_spec(96), out)} == {"finished"}  # and the runs are still theirs


@pytest.mark.slow  # several seconds: out of make test-fast's two minutes
def test_a_resume_to_a_new_budget_is_a_run_of_that_budget(tmp_path):
    from ppocma.sweep import status
    from ppocma.sweep.driver import _train
    from ppocma.sweep.rundirs import finished_here

    out = tmp_path / "out"
    run = _quad_spec(48).runs()[0]
    _train(run, out / run.name)
    _train(_quad_spec(96).runs()[0], out / run.name)  # --resume with --steps 96
    assert finished_here(out / run.name, 96) and not finished_here(out / run.name, 48)
    assert status(_quad_spec(96), out)[0]["state"] == "finished"
    assert status(_quad_spec(48), out)[0]["state"] == "mismatch"


@pytest.mark.slow  # several seconds: out of make test-fast's two minutes
def test_a_finished_checkpoint_without_its_log_or_with_a_bad_checksum_is_damaged(tmp_path, capsys):
    from ppocma.sweep import status, sweep
    from ppocma.sweep.driver import _train

    spec = _quad_spec(32)
    out = tmp_path / "out"
    a, b = spec.runs()
    for run in (a, b):
        _train(run, out / run.name)
    (out / a.name / "progress.csv").unlink()
    ck = out / b.name / "checkpoint.pt"
    data = bytearray(ck.read_bytes())
    payload = torch.load(ck, weights_only=True)
    weight = payload["agent"]["policy"]
    name = next(k for k, v in weight.items() if v.numel() > 4)
    needle = weight[name].reshape(-1)[:4].numpy().tobytes()
    at = bytes(data).index(needle)
    data[at] ^= 0x01  # one bit of a policy weight
    ck.write_bytes(bytes(data))
    assert [r["state"] for r in status(spec, out)] == ["damaged", "damaged"]
    before = digest(out)
    rows = sweep(spec, out, serial=True, progress=False, log=lambda s: None, retries=0)
    assert [r["status"] for r in rows] == ["failed", "failed"]
    assert "progress.csv: missing, but the checkpoint beside it is at 32 steps" in rows[0]["error"]
    assert "checksum mismatch" in rows[1]["error"]
    assert {k: v for k, v in digest(out).items() if not k.startswith(("results.csv", ".locks"))} == before


# --- 2, 9, 10. ship reads only inside SWEEP_DIR, writes only inside DEST, and checks what it vouches for --

SHIP_SPEC = SPEC_HEAD + 'seeds = 2\nsteps = 32\n[grid]\nN = 16\nK = 3\nnetwork = "plain"\n'
CLEAN = "0123456789abcdef0123456789abcdef01234567"


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """A sweep folder with seed 0 finished (made from a 'clean' commit) and seed 1 pending."""
    from ppocma.sweep import load_spec, write_results
    from ppocma.sweep.driver import run_task
    from ppocma.sweep.results import RESULTS, result_row

    root = tmp_path_factory.mktemp("ship")
    spec = spec_file(root, SHIP_SPEC, "spec.toml")
    out = root / "sweep"
    out.mkdir()
    done, todo = load_spec(spec).runs()
    run_task(done, str(out), False, "k")
    info = json.loads((out / done.name / "run.json").read_text())
    (out / done.name / "run.json").write_text(json.dumps(dict(info, commit=CLEAN)))
    write_results(out / RESULTS, [result_row(done, out, "finished"), result_row(todo, out, "pending")])
    return spec, out, done.name


def _copy_sweep(swept, tmp_path: Path) -> tuple[Path, Path, str]:
    spec, out, done = swept
    shutil.copytree(out, tmp_path / "sweep")
    return spec, tmp_path / "sweep", done


def _set_run_dir(sweep_dir: Path, name: str, run_dir: str) -> None:
    from ppocma.sweep import read_results, write_results

    rows = read_results(sweep_dir / "results.csv")
    for r in rows:
        if r["name"] == name:
            r["run_dir"] = run_dir
    write_results(sweep_dir / "results.csv", rows)


def ship_main(sweep_dir, dest, spec, capsys):
    return run_main(["ship", sweep_dir, dest, "--spec", spec], capsys)


@pytest.mark.parametrize("where", ["../payload", "absolute"])
def test_ship_refuses_a_run_dir_outside_the_sweep_folder(swept, tmp_path, capsys, where):
    """Issue 31's case: ../../payload in results.csv read a run from outside and wrote outside DEST."""
    spec, sweep_dir, done = _copy_sweep(swept, tmp_path)
    payload = tmp_path / "payload"
    shutil.copytree(sweep_dir / done, payload)
    _set_run_dir(sweep_dir, done, "../payload" if where == "../payload" else str(payload))
    before = digest(tmp_path)
    code, err = ship_main(sweep_dir, tmp_path / "dest" / "inner", spec, capsys)
    assert code == 2 and "is not a folder name in" in one_line_error(err)
    assert digest(tmp_path) == before and not (tmp_path / "dest").exists()


def test_ship_refuses_links_that_lead_out_of_the_sweep_folder_or_dest(swept, tmp_path, capsys, victim):
    spec, sweep_dir, done = _copy_sweep(swept, tmp_path)
    elsewhere = tmp_path / "elsewhere"
    shutil.move(sweep_dir / done, elsewhere)
    (sweep_dir / done).symlink_to(elsewhere, target_is_directory=True)  # the run folder is a link
    code, err = ship_main(sweep_dir, tmp_path / "dest", spec, capsys)
    assert code == 2 and "the run folder resolves to" in one_line_error(err) and "outside" in err
    (sweep_dir / done).unlink()
    shutil.move(elsewhere, sweep_dir / done)
    log = sweep_dir / done / "progress.csv"
    victim.write_text(log.read_text())
    log.unlink()
    log.symlink_to(victim)  # a file of the run is a link
    code, err = ship_main(sweep_dir, tmp_path / "dest", spec, capsys)
    assert code == 2 and "the run's progress.csv resolves to" in one_line_error(err)
    log.unlink()
    log.write_text(victim.read_text())
    dest = tmp_path / "dest"
    dest.mkdir()
    outside = tmp_path / "outside"
    outside.mkdir()
    (dest / done).symlink_to(outside, target_is_directory=True)  # a planted folder in DEST
    code, err = ship_main(sweep_dir, dest, spec, capsys)
    assert code == 2 and "the shipped run's folder resolves to" in one_line_error(err)
    assert not any(outside.iterdir()) and not (dest / "results.csv").exists()
    (dest / done).unlink()
    code, err = ship_main(sweep_dir, dest, spec, capsys)
    assert code == 0, err
    assert (dest / done / "progress.csv").read_bytes() == log.read_bytes()


@pytest.mark.parametrize("edit, message", [
    (lambda info: dict(info, commit=None), "made or resumed by null, not a clean commit"),
    (lambda info: dict(info, commit="unknown"), "made or resumed by unknown, not a clean commit"),
    (lambda info: dict(info, resumes=[{"commit": None}]), "made or resumed by null"),
    (lambda info: dict(info, resumes=None), "'resumes' is null; expected a list of objects"),
    (lambda info: dict(info, resumes=[3]), "'resumes' is [3]; expected a list of objects"),
    (lambda info: dict(info, command="ppocma train"), "'command' is \"ppocma train\"; expected a list"),
    (lambda info: [info], "a JSON list, not an object"),
    (lambda info: "{not json", "not readable JSON"),
])
def test_ship_checks_the_run_json_it_vouches_for(swept, tmp_path, capsys, edit, message):
    spec, sweep_dir, done = _copy_sweep(swept, tmp_path)
    path = sweep_dir / done / "run.json"
    new = edit(json.loads(path.read_text()))
    path.write_text(new if isinstance(new, str) else json.dumps(new))
    code, err = ship_main(sweep_dir, tmp_path / "dest", spec, capsys)
    line = one_line_error(err)
    assert code == 2 and message in line and (str(path) in line or str(path.parent) in line)
    assert not (tmp_path / "dest").exists()


def test_ship_onto_the_sweep_folder_or_over_other_specs_is_refused(swept, tmp_path, capsys):
    from ppocma.sweep import read_results

    spec, sweep_dir, done = _copy_sweep(swept, tmp_path)
    before = digest(sweep_dir)
    for dest in (sweep_dir, sweep_dir / "shipped"):
        code, err = ship_main(sweep_dir, dest, spec, capsys)
        assert code == 2 and "ship to a folder of its own" in one_line_error(err)
    assert digest(sweep_dir) == before and not (sweep_dir / "shipped").exists()
    dest = tmp_path / "dest"
    zero = spec_file(tmp_path, SHIP_SPEC.replace("seeds = 2", "seeds = [0]"), "zero.toml")  # the finished run
    one = spec_file(tmp_path, SHIP_SPEC.replace("seeds = 2", "seeds = [1]"), "one.toml")  # the pending one
    assert ship_main(sweep_dir, dest, one, capsys)[0] == 0
    code, err = ship_main(sweep_dir, dest, zero, capsys)  # would rewrite results.csv without one.toml's row
    line = one_line_error(err)
    assert code == 2 and "lists 1 run(s) of other specs" in line and "add their --spec" in line
    assert not (dest / done).exists()
    code, err = run_main(["ship", sweep_dir, dest, "--spec", zero, "--spec", one], capsys)
    assert code == 0, err
    assert [r["name"] for r in read_results(dest)] == [done, done[:-1] + "1"]
    assert ship_main(sweep_dir, dest, spec, capsys)[0] == 0  # spec.toml plans both: nothing left unlisted


# --- 11. a resume continues only the checkpoint's own log and run.json ---------------------------------

@pytest.fixture(scope="module")
def other_seed(tmp_path_factory):
    return quad_run(tmp_path_factory.mktemp("h") / "run", seed=4)


def _edit_log(out: Path, row: int, column: str, value: str) -> None:
    lines = (out / "progress.csv").read_text().splitlines(keepends=True)
    header = lines[0].strip().split(",")
    cells = lines[row].rstrip("\n").split(",")
    cells[header.index(column)] = value
    lines[row] = ",".join(cells) + "\n"
    (out / "progress.csv").write_text("".join(lines))


def _edit_json(out: Path, **change) -> None:
    info = json.loads((out / "run.json").read_text())
    for key, value in change.items():
        if key in info["config"]:
            info["config"][key] = value
        else:
            info[key] = value
    (out / "run.json").write_text(json.dumps(info))


@pytest.mark.parametrize("damage, message", [
    ("other seed's log", "are not the ones the checkpoint was written after"),
    ("nan row", "are not the ones the checkpoint was written after"),
    ("1e308 row", "are not the ones the checkpoint was written after"),
    ("seed", "run.json: does not describe the checkpoint's run; its seed 9 (the checkpoint's: 3)"),
    ("H", "its history_len 7 (the checkpoint's: "),
    ("threads", "its threads 2 (the checkpoint's: 1)"),
    ("workers", "its workers 2 (the checkpoint's: 1)"),
])
def test_a_resume_refuses_a_log_or_run_json_that_is_not_the_checkpoints(tmp_path, finished, other_seed, capsys,
                                                                        damage, message):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    if damage == "other seed's log":
        shutil.copyfile(other_seed / "progress.csv", out / "progress.csv")
    elif damage == "nan row":
        _edit_log(out, 1, "mean_return", "nan")
    elif damage == "1e308 row":
        _edit_log(out, 2, "median_return", "1e308")
    elif damage == "H":
        _edit_json(out, history_len=7)
    else:
        _edit_json(out, **{damage: {"seed": 9, "threads": 2, "workers": 2}[damage]})
    before = digest(out)
    code, err = run_main(["train", "--out", out, "--resume", "--steps", "48", "--quiet"], capsys)
    assert code == 2 and message in one_line_error(err) and "Nothing was changed" in err
    assert digest(out) == before


def test_a_resume_of_the_runs_own_files_goes_on(tmp_path, finished, capsys):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    code, err = run_main(["train", "--out", out, "--resume", "--steps", "48", "--quiet"], capsys)
    assert code == 0, err
    ck = read_checkpoint(out)
    assert ck["meta"]["log"]["iteration"] == 3 and len(read_progress(out / "progress.csv")) == 3


# --- 14. a killed sweep driver's local Ray is cleared at the next start ---------------------------------

def test_a_killed_drivers_ray_processes_and_folder_are_reaped(tmp_path):
    """What SIGKILL of a driver leaves: Ray's processes running from $TMPDIR/ppocma-ray-*, and the folder.
    Here a sleeping process whose command line names the folder stands in for Ray's agents."""
    import subprocess
    import sys

    import psutil

    from ppocma.sweep.ray_backend import DRIVER_MARK, reap_stale_ray

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    created = psutil.Process(dead.pid).create_time()
    dead.wait()
    gone = tmp_path / "ppocma-ray-deaddead"
    (gone / "ray").mkdir(parents=True)
    (gone / DRIVER_MARK).write_text(f"{dead.pid} {created!r}\n")
    orphan = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)", str(gone / "ray" / "session")])
    live = tmp_path / "ppocma-ray-livelive"
    live.mkdir()
    (live / DRIVER_MARK).write_text(f"{os.getpid()} {psutil.Process().create_time()!r}\n")
    bystander = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)", str(live / "x")])
    unmarked = tmp_path / "ppocma-ray-nomarkxx"  # an older version's, or a start under way
    unmarked.mkdir()
    try:
        assert reap_stale_ray(tmp_path) == [str(gone)]
        assert orphan.wait() == -9  # SIGKILL, by its PID
        assert not gone.exists() and live.is_dir() and unmarked.is_dir()
        assert bystander.poll() is None
    finally:
        for p in (orphan, bystander):
            if p.poll() is None:
                p.kill()
                p.wait()
