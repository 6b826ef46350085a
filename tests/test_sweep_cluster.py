"""``ppocma sweep --address`` on two Ray nodes on loopback (``ray.cluster_utils.Cluster``), each node with
its own scratch folder, so the run directories must come back to DIR as files.  The runs use the plain
network: what is checked is where the runs go, not what they train."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from ppocma import sweep as S  # noqa: E402
from ppocma.sweep.ray_backend import quiet_ray_env  # noqa: E402

from ppocma.runs import read_checkpoint, read_progress  # noqa: E402

SPEC = """
envs = ["ppocma/Quadratic-v0"]
methods = ["ppo-cma-m"]
seeds = 2
steps = 480
[grid]
N = [16, 32]
K = 30
network = "plain"
"""


@pytest.fixture(scope="module")
def two_nodes(tmp_path_factory):
    from ray.cluster_utils import Cluster

    quiet_ray_env(loopback=True)
    tmp = tempfile.mkdtemp(prefix="ppocma-rc-")  # short, for Ray's socket paths
    old = {k: os.environ.get(k) for k in ("RAY_TMPDIR", "PPOCMA_SWEEP_SCRATCH")}
    os.environ["RAY_TMPDIR"] = tmp
    scratch = [tmp_path_factory.mktemp("head"), tmp_path_factory.mktemp("worker")]
    # each raylet, and the workers it starts, inherit the scratch folder set when it starts
    for attempt in range(3):  # on a loaded machine a node can miss Ray's fixed start-up time (start_local_ray)
        os.environ["PPOCMA_SWEEP_SCRATCH"] = str(scratch[0])
        cluster = Cluster(shutdown_at_exit=True)
        try:
            cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1", include_dashboard=False,
                             temp_dir=os.path.join(tmp, "ray"))
            os.environ["PPOCMA_SWEEP_SCRATCH"] = str(scratch[1])
            cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1")
            break
        except Exception:
            cluster.shutdown()
            if attempt == 2:
                raise
    yield {"address": cluster.address, "scratch": scratch}
    if ray.is_initialized():
        ray.shutdown()
    cluster.shutdown()
    shutil.rmtree(tmp, ignore_errors=True)
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def test_sweep_spreads_over_two_nodes_and_ships_runs_back(two_nodes, tmp_path):
    assert two_nodes["address"].startswith("127.0.0.1:")
    spec_file = tmp_path / "two.toml"
    spec_file.write_text(SPEC)
    spec = S.load_spec(spec_file)
    out = tmp_path / "out"
    rows = S.sweep(spec, out, address=two_nodes["address"], progress=False, log=print)
    assert not ray.is_initialized()  # the driver left the cluster, which keeps running
    assert [r["status"] for r in rows] == ["finished"] * 4
    used = []
    for scratch in two_nodes["scratch"]:
        trained = {p.name for p in scratch.glob("*/*") if (p / "checkpoint.pt").is_file()}
        used.append(trained)
    assert used[0] and used[1], f"both nodes should train runs, got {used}"
    assert used[0] | used[1] == {r.name for r in spec.runs()} and not used[0] & used[1]
    for run in spec.runs():
        d = out / run.name
        assert sorted(p.name for p in d.iterdir()) == ["checkpoint.pt", "progress.csv", "run.json"]
        assert read_checkpoint(d)["meta"]["slim"] is True  # the slim copy came back, not the scratch dir
        rows_ = read_progress(d / "progress.csv", strict=True)
        assert [r["iteration"] for r in rows_] == list(range(1, len(rows_) + 1)) and rows_[-1]["total_steps"] >= 480
    table = S.read_results(out / "results.csv")
    assert sorted(r["name"] for r in table) == sorted(r.name for r in spec.runs())
