"""scripts/lanes.sh: cooperating background sweep drivers, started, watched and stopped."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ppocma import sweep as S
from waiting import groups, run, until

ROOT = Path(__file__).resolve().parents[1]
LANES = ROOT / "scripts" / "lanes.sh"
SPEC = """envs = ["ppocma/Quadratic-v0"]
methods = ["ppo-cma-m"]
seeds = 4
steps = 32
[grid]
N = 16
K = 3
network = "plain"
"""

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="lanes.sh uses setsid and /proc")


def _lanes(*args, cwd=None, **env):
    """lanes.sh's start, status or stop (``status`` runs ``ppocma sweep --status``: a few CPU seconds)."""
    return run(["bash", str(LANES), *map(str, args)], cpu=120, cwd=cwd, env=dict(os.environ, PYTHON=sys.executable, **env))


def _alive(pgids):
    out = []
    for pg in pgids:
        try:
            os.killpg(pg, 0)
            out.append(pg)
        except ProcessLookupError:
            pass
    return out


def _wait_for(pgids, what, cpu):
    """Wait for the lanes' process groups to end, for as long as they work: they run at nice 19 in an
    autogroup of nice 19, so on a busy machine they get a sliver of a core and no wall-clock limit
    fits; give up only when they have used ``cpu`` CPU seconds (several times what the sweep takes)
    or hang (:func:`waiting.until`)."""
    waited = until(lambda: not _alive(pgids), groups(pgids), cpu=cpu, poll=0.5)
    assert waited, f"the lanes did not finish {what}: {waited}"


def _stop(pgids, runs):
    """Stop the lanes, and kill what is left of them."""
    _lanes("stop", runs)
    for pg in _alive(pgids):
        os.killpg(pg, 9)


def test_lanes_run_at_the_lowest_priority_and_a_second_start_is_refused(tmp_path):
    """By default each lane lowers its session's autogroup to nice 19 first thing (its sweep runs at the
    same LANES_NICE: the training test below sees it at 1).  The lanes are stopped as soon as that is
    seen: at nice 19 beside a busy test worker they get a sliver of a core."""
    spec = tmp_path / "quad.toml"
    spec.write_text(SPEC)
    runs = tmp_path / "runs"
    got = _lanes("start", runs, f"quad:{spec}", LANES="2", LANES_STAGGER="0.2")
    assert got.returncode == 0, got.stderr
    pgids = [int(p) for p in (runs / "lanes.pids").read_text().split()]
    assert len(pgids) == 2 and "started 2 lanes" in got.stdout
    try:
        again = _lanes("start", runs, f"quad:{spec}", LANES="2")  # while they run: refused, nothing started
        assert again.returncode == 2 and "already run" in again.stderr
        if Path("/proc/self/autogroup").is_file():  # the kernel schedules sessions first: each lane's is lowered
            seen = {}

            def lowered():
                seen.update({pg: Path(f"/proc/{pg}/autogroup").read_text() for pg in _alive(pgids)})
                return len(seen) == 2 and all("nice 19" in a for a in seen.values())
            assert until(lowered, groups(pgids), cpu=30), seen
    finally:
        _stop(pgids, runs)
    bad = _lanes("start", tmp_path / "runs2", f"quad:{spec}", LANES_NICE="20")
    assert bad.returncode == 2 and "LANES_NICE must be an integer 0-19" in bad.stderr
    assert not (tmp_path / "runs2").exists()


def _sweep_nices(pgids) -> dict[int, int]:
    """The nice value of each lane's running ``ppocma sweep`` process, by pid."""
    out = {}
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and os.getpgid(int(proc.name)) in pgids and \
                    {b"ppocma", b"sweep"} <= set((proc / "cmdline").read_bytes().split(b"\0")):
                out[int(proc.name)] = os.getpriority(os.PRIO_PROCESS, int(proc.name))
        except OSError:  # gone meanwhile
            pass
    return out


@pytest.mark.slow  # two lanes train a 4-run sweep (about 9 CPU s)
def test_two_lanes_share_a_spec_and_train_each_run_once(tmp_path):
    spec = tmp_path / "quad.toml"
    spec.write_text(SPEC)
    runs = tmp_path / "runs"
    # at nice 1, not the default 19: beside a busy test worker nice 19 gets a sliver of a core
    got = _lanes("start", runs, f"quad:{spec}", LANES="2", LANES_STAGGER="0.2", LANES_NICE="1")
    assert got.returncode == 0, got.stderr
    pgids = [int(p) for p in (runs / "lanes.pids").read_text().split()]
    nices: dict[int, int] = {}
    try:
        waited = until(lambda: nices.update(_sweep_nices(pgids)) or not _alive(pgids), groups(pgids), cpu=150,
                       poll=0.2)  # it takes about 9
        assert waited, f"the lanes did not finish a 4-run quadratic sweep: {waited}"
        assert nices and set(nices.values()) == {1}, nices  # each sweep ran at LANES_NICE
    finally:
        _stop(pgids, runs)
    rows = S.read_results(runs / "quad" / S.RESULTS)
    assert sorted(r["status"] for r in rows) == ["finished"] * 4
    logs = [(runs / f"lane-{k}.log").read_text() for k in (1, 2)]
    assert all(f"quad:{spec}" in log and "exit 0" in log for log in logs), logs
    for r in rows:  # each run trained once, by one lane: one score line in all the logs, no resume
        assert sum(line.startswith(f"{r['name']}: score ") for log in logs for line in log.splitlines()) == 1, logs
        assert json.loads((runs / "quad" / r["name"] / "run.json").read_text())["resumes"] == []
    assert not set(pgids) & {os.getpgrp(), os.getsid(0)}  # each lane ran in a session of its own
    status = _lanes("status", runs)
    assert status.returncode == 0 and "lane-1.log" in status.stdout and "lane-2.log" in status.stdout
    assert f"--- quad: {spec}" in status.stdout  # the spec's own --status, once for both lanes
    assert status.stdout.count("ppocma sweep --status: 4 runs in ") == 1 and ": 4 finished (0 of them" in status.stdout


def test_bad_arguments_are_refused_before_anything_starts(tmp_path):
    got = _lanes("start", tmp_path / "runs", "quad:" + str(tmp_path / "missing.toml"))
    assert got.returncode == 2 and "is not SWEEP:SPEC with SPEC a file" in got.stderr
    assert not (tmp_path / "runs").exists()
    got = _lanes("start", tmp_path / "runs")
    assert got.returncode == 2 and "at least one SWEEP:SPEC" in got.stderr
    got = _lanes("restart", tmp_path / "runs")
    assert got.returncode == 2 and "unknown command 'restart'" in got.stderr
    got = _lanes()
    assert got.returncode == 2 and "Train sweeps in the background" in got.stdout
    got = _lanes("stop", tmp_path)
    assert got.returncode == 2 and "no lanes.pids" in got.stderr


@pytest.mark.slow  # a lane trains a 1-run sweep
def test_the_lanes_train_codes_ppocma_whatever_folder_they_are_started_from(tmp_path):
    """Started from another checkout (here a folder whose own ``ppocma`` would fail on import), with a
    spec path relative to it, the lanes still train CODE's package and record CODE's commit:
    ``python -m`` puts the working folder before PYTHONPATH, so the lanes must run in CODE."""
    elsewhere = tmp_path / "other-checkout"
    (elsewhere / "ppocma").mkdir(parents=True)
    (elsewhere / "ppocma" / "__init__.py").write_text('raise ImportError("the caller\'s own ppocma was imported")\n')
    (elsewhere / "quad.toml").write_text(SPEC.replace("seeds = 4", "seeds = 1"))
    runs = tmp_path / "runs"
    got = _lanes("start", runs, "quad:quad.toml", cwd=elsewhere, LANES="1", LANES_NICE="1")
    assert got.returncode == 0, got.stderr
    pgids = [int(p) for p in (runs / "lanes.pids").read_text().split()]
    try:
        _wait_for(pgids, "a 1-run quadratic sweep", cpu=60)  # it takes about 3
    finally:
        _stop(pgids, runs)
    log = (runs / "lane-1.log").read_text()
    assert f"ppocma from {ROOT / 'ppocma'}" in log and "exit 0" in log, log
    assert f"quad:{elsewhere / 'quad.toml'}" in log  # the spec, made absolute before the lane left the folder
    (row,) = S.read_results(runs / "quad" / S.RESULTS)
    assert row["status"] == "finished"
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert json.loads((runs / "quad" / row["name"] / "run.json").read_text())["commit"].startswith(head or "unknown")
