"""``ppocma sweep`` on a real local Ray (one per module, 2 CPUs, bound to 127.0.0.1): a quadratic sweep,
adoption, a killed worker, a run that always fails, and a SIGKILLed driver.  The runs use the plain
network (a third of the authors' networks' cost): what is checked here is the sweep, not the network.
Waits are on the progress of this process's threads and descendants (Ray's workers among them),
never on a fixed wall-clock time (tests/waiting.py)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from waiting import family, run as run_process, until

ray = pytest.importorskip("ray")

from ppocma import sweep as S  # noqa: E402
from ppocma.sweep.rundirs import LOCKS
from ppocma.runs import read_progress  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

QUADRATIC = """
envs = ["ppocma/Quadratic-v0"]
methods = ["ppo", "ppo-cma-m"]
seeds = 2
steps = {steps}
[grid]
N = [16, 32]
H = 3
K = {K}
network = "plain"
"""


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    scratch = tmp_path_factory.mktemp("scratch")
    old = os.environ.get("PPOCMA_SWEEP_SCRATCH")
    os.environ["PPOCMA_SWEEP_SCRATCH"] = str(scratch)  # the workers inherit it
    info = S.start_local_ray(num_cpus=2)
    yield {**info, "scratch": scratch}
    S.stop_local_ray(info)
    if old is None:
        os.environ.pop("PPOCMA_SWEEP_SCRATCH", None)
    else:
        os.environ["PPOCMA_SWEEP_SCRATCH"] = old


def _spec(tmp_path, steps=160, K=10, name="q.toml"):
    p = tmp_path / name
    p.write_text(QUADRATIC.format(steps=steps, K=K))
    return p


def _iterations(run_dir: Path) -> list[int]:
    return [r["iteration"] for r in read_progress(run_dir / "progress.csv", strict=True)]


def test_local_ray_is_bound_to_loopback(local_ray):
    assert local_ray["address"].startswith("127.0.0.1:")
    assert {n["NodeManagerAddress"] for n in ray.nodes()} == {"127.0.0.1"}


def test_quadratic_sweep_rows_scores_and_adoption(local_ray, tmp_path):
    from ppocma.analysis.scores import cell_scores

    out = tmp_path / "out"
    # a plain `ppocma train` run made earlier under the sweep's name is adopted, not retrained
    early = out / "ppocma_Quadratic-v0-ppo-K=10-N=16-network=plain-0"
    argv = S.Run("ppocma/Quadratic-v0", "ppo", 0, 160, (("K", 10), ("N", 16), ("network", "plain"))).argv(early)
    got = run_process([sys.executable, "-m", "ppocma", *argv], cpu=120, cwd=ROOT)
    assert got.returncode == 0, got.stderr
    mtime = (early / "progress.csv").stat().st_mtime_ns
    lines = []
    rows = S.sweep(S.load_spec(_spec(tmp_path)), out, progress=False, log=lines.append)
    assert (early / "progress.csv").stat().st_mtime_ns == mtime
    assert len(rows) == 8 and all(r["status"] == "finished" for r in rows)
    assert lines[0] == f"ppocma sweep: 8 runs in {tmp_path / 'q.toml'}: 1 finished in {out}, 0 the same as " \
        "finished runs there under other names, 0 to resume, 7 to start"
    assert len(lines) == 8 and all("score" in ln for ln in lines[1:])  # then one line per run trained here
    table = S.read_results(out / "results.csv")
    assert [r["name"] for r in table] == [r["name"] for r in rows]
    ppo = [r for r in table if r["method"] == "ppo"]
    cma = [r for r in table if r["method"] == "ppo-cma-m"]
    assert len(ppo) == 4 and len(cma) == 4
    assert all(r["H"] == "" and r["eps"] == 0.005 for r in ppo)  # PPO is not crossed with H
    assert all(r["H"] == 3 and r["eps"] == "" for r in cma)
    assert {(r["N"], r["seed"]) for r in ppo} == {(16, 0), (16, 1), (32, 0), (32, 1)}
    for r in table:
        assert r["steps"] >= 160 and r["iterations"] == len(_iterations(out / r["run_dir"]))
        assert r["score"] == read_progress(out / r["run_dir"] / "progress.csv")[-1]["mean_return"]
        assert r["wall_time"] > 0
    cells = cell_scores(table, ("method", "N", "H", "eps"), reps=200)
    assert len(cells) == 4 and max(c["score"] for c in cells.values()) == 1.0
    assert all(0 <= c["iqm_low"] <= c["iqm"] <= c["iqm_high"] <= 1 and c["runs"] == 2 for c in cells.values())

    again = S.sweep(S.load_spec(_spec(tmp_path)), out, progress=False, log=lines.append)
    assert [r["status"] for r in again] == ["finished"] * 8 and "all 8 runs" in lines[-1]

    # the figures read the table alone
    import matplotlib

    matplotlib.use("Agg")
    from ppocma_viz import sensitivity as V

    fig = V.sensitivity_figure(out / "results.csv", panels=(("ppo", "N", "eps"), ("ppo-cma-m", "N", "H")))
    assert len(fig.axes) >= 2
    fig = V.task_curves_figure(out / "results.csv")
    assert fig.axes[0].get_title() == "ppocma/Quadratic-v0"


def test_killed_worker_is_retried_and_resumes(local_ray, tmp_path):
    spec_file = tmp_path / "one.toml"
    spec_file.write_text('envs = ["ppocma/Quadratic-v0"]\nmethods = ["ppo-cma-m"]\nseeds = [5]\nsteps = 1200\n'
                         '[grid]\nN = 16\nK = 40\nnetwork = "plain"\n')
    spec = S.load_spec(spec_file)
    (run,) = spec.runs()
    out = tmp_path / "out"
    lock = out / LOCKS / f"{run.name}.lock"
    result = {}
    thread = threading.Thread(target=lambda: result.update(rows=S.sweep(spec, out, progress=False, log=print)))
    thread.start()

    def trained_three():
        return lock.is_file() and (out / run.name / "checkpoint.pt").is_file() and len(_iterations(out / run.name)) >= 3

    waited = until(lambda: trained_three() or not thread.is_alive(), family(), cpu=300)
    assert waited and thread.is_alive(), f"the run never started: {waited}"
    killed = int(lock.read_text().split()[0])
    os.kill(killed, signal.SIGKILL)
    waited = until(lambda: not thread.is_alive(), family(), cpu=300)
    assert waited, f"the sweep did not end after the kill: {waited}"
    thread.join()
    (row,) = result["rows"]
    assert row["status"] == "finished", row["error"]
    iters = _iterations(out / run.name)
    assert iters == list(range(1, len(iters) + 1))  # no iteration lost or logged twice
    info = json.loads((out / run.name / "run.json").read_text())
    assert info["resumes"], "the retry should have resumed from the checkpoint"
    assert int(lock.read_text().split()[0]) != killed


def test_always_failing_run_becomes_a_failed_row(local_ray, tmp_path):
    spec = S.load_spec(_spec(tmp_path))
    out = tmp_path / "out"
    bad = out / spec.runs()[0].name
    bad.mkdir(parents=True)
    (bad / "checkpoint.pt").write_bytes(b"not a checkpoint")
    lines = []
    rows = S.sweep(spec, out, retries=1, progress=False, log=lines.append)
    failed = [r for r in rows if r["status"] == "failed"]
    assert [r["name"] for r in failed] == [bad.name]
    assert "not a readable checkpoint" in failed[0]["error"] and str(bad) in failed[0]["error"]
    assert failed[0]["attempts"] == 2
    assert sum(r["status"] == "finished" for r in rows) == 7
    table = S.read_results(out / "results.csv")
    assert [r["status"] for r in table].count("failed") == 1
    assert (bad / "checkpoint.pt").read_bytes() == b"not a checkpoint"  # never overwritten
    assert any("FAILED" in ln for ln in lines)


def test_killed_driver_loses_no_finished_run(local_ray, tmp_path):
    spec = _spec(tmp_path, steps=480, K=30)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "ppocma", "sweep", str(spec), "--out", str(out), "--address",
           local_ray["address"], "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    finished: list[str] = []

    def one_finished():
        if (out / "results.csv").is_file():
            with open(out / "results.csv") as fh:
                finished[:] = [r["name"] for r in csv.DictReader(fh) if r["status"] == "finished"]
        return finished or proc.poll() is not None

    waited = until(one_finished, family(), cpu=600, poll=0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert finished and len(finished) < 8, f"the driver should be killed mid-sweep: {waited}"
    mtimes = {n: (out / n / "progress.csv").stat().st_mtime_ns for n in finished}
    rerun = run_process(cmd + ["--json"], cpu=600, watch=family(), cwd=ROOT, env=env)
    assert rerun.returncode == 0, rerun.stderr
    rows = json.loads(rerun.stdout)
    assert sorted(r["name"] for r in rows) == sorted(r.name for r in S.load_spec(spec).runs())  # each once
    assert all(r["status"] == "finished" for r in rows)
    for n, t in mtimes.items():
        assert (out / n / "progress.csv").stat().st_mtime_ns == t  # not retrained
    for r in rows:
        iters = _iterations(out / r["name"])
        assert iters == list(range(1, len(iters) + 1)) and r["iterations"] == len(iters)
        assert (out / r["name"] / "checkpoint.pt").is_file()


def _naming(folder: Path) -> list[int]:
    """PIDs of this user's live processes whose command line names ``folder`` (zombies left out)."""
    import psutil

    out = []
    for p in psutil.process_iter(["pid", "cmdline", "status", "uids"]):
        try:
            if (p.info["status"] != psutil.STATUS_ZOMBIE and p.info["uids"].real == os.getuid()
                    and str(folder) in " ".join(p.info["cmdline"] or [])):
                out.append(p.pid)
        except (psutil.Error, TypeError):
            pass
    return out


@pytest.mark.ray
@pytest.mark.slow
def test_a_sigkilled_drivers_local_ray_dies_with_it(tmp_path):
    """Issue 31, item 14: SIGKILL of a driver that started its own local Ray, mid-sweep, leaves no Ray
    process of that session and no $TMPDIR/ppocma-ray-* folder, without another start to reap them
    (the driver's watchdog, ppocma.sweep.ray_backend.WATCHDOG).  Before, the GCS and raylet died with
    the driver but its two agents lived 1-2 minutes more and the folder stayed until the next start."""
    import shutil
    import tempfile

    spec = _spec(tmp_path, steps=480, K=30)
    out = tmp_path / "out"
    tmp = Path(tempfile.mkdtemp(prefix="pr-", dir="/tmp"))  # short: Ray's socket paths stay under 108 bytes
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TMPDIR": str(tmp)}
    proc = subprocess.Popen([sys.executable, "-m", "ppocma", "sweep", str(spec), "--out", str(out), "--quiet",
                             "--cpus", "2"], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        def training() -> bool:  # Ray is up and a worker trains a run
            return any(out.glob("*/progress.csv")) or proc.poll() is not None

        until(training, family(), cpu=900, poll=0.1)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        (folder,) = tmp.glob("ppocma-ray-*")
        ray_pids = _naming(folder / "ray")
        assert len(ray_pids) >= 3, ray_pids  # the GCS, the raylet, its agents and a worker
        proc.send_signal(signal.SIGKILL)
        proc.wait()

        def gone() -> bool:
            return not _naming(folder) and not folder.exists()

        until(gone, lambda: _naming(folder), cpu=300, poll=0.1)
        assert not _naming(folder), "processes of the killed driver's Ray live on"
        assert not folder.exists() and not list(tmp.glob("ppocma-ray-*"))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in _naming(tmp):
            os.kill(pid, signal.SIGKILL)
        shutil.rmtree(tmp, ignore_errors=True)
