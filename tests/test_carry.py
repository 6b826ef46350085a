"""scripts/carry_runs.py: unfinished sweep runs, and finished ones not shipped yet, go into the repository and
come back; shipped ones stay out."""

from __future__ import annotations

import sys
from pathlib import Path

from ppocma import sweep as S
from ppocma.sweep.results import result_row
from ppocma.sweep import driver as D

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import carry_runs as C  # noqa: E402
from test_ship import SPEC  # noqa: E402  (the same two-seed quadratic sweep)


def test_save_carries_only_unfinished_runs_and_restore_puts_them_back(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    sweep = tmp_path / "runs" / "quad"
    sweep.mkdir(parents=True)
    done, todo = S.load_spec(spec).runs()
    for run in (done, todo):
        D.run_task(run, str(sweep), False, "k")
    (sweep / todo.name / "train.lock").write_text("123\n")  # a stale lock is not carried
    S.write_results(sweep / S.RESULTS, [result_row(done, sweep, "finished"), result_row(todo, sweep, "running")])

    carry, shipped = tmp_path / "carry", tmp_path / "shipped"
    assert C.save([sweep], dest=carry, shipped=shipped) == [carry / "quad" / done.name, carry / "quad" / todo.name]
    (shipped / "quad" / done.name).mkdir(parents=True)  # finished and shipped: it is in the repository already
    saved = C.save([sweep, tmp_path / "runs" / "empty"], dest=carry, shipped=shipped)
    assert saved == [carry / "quad" / todo.name]
    assert sorted(p.name for p in saved[0].iterdir()) == sorted(C.FILES)
    assert [r["name"] for r in S.read_results(carry / "quad" / S.RESULTS)] == [todo.name]
    readme = (carry / "README.md").read_text()
    assert f"quad/{todo.name}" in readme and done.name not in readme

    fresh = tmp_path / "machine2"
    assert C.restore(fresh, src=carry) == [fresh / "quad" / todo.name]
    got = fresh / "quad" / todo.name
    assert (got / "checkpoint.pt").read_bytes() == (sweep / todo.name / "checkpoint.pt").read_bytes()
    assert {r["name"]: r["status"] for r in S.read_results(fresh / "quad" / S.RESULTS)} == {todo.name: "running"}
    # a sweep folder that has gone further than the carried copy is left alone
    with open(got / "progress.csv", "a") as fh:
        fh.write("99,9999,0,0,0,0,0\n")
    assert C.restore(fresh, src=carry) == []
    assert (got / "progress.csv").read_text().endswith("99,9999,0,0,0,0,0\n")
    # once the carried run has finished, the next save drops it (and the README that listed it)
    S.write_results(sweep / S.RESULTS, [result_row(done, sweep, "finished"), result_row(todo, sweep, "finished")])
    assert C.save([sweep], dest=carry, shipped=shipped) == [carry / "quad" / todo.name]  # finished, not shipped
    (shipped / "quad" / todo.name).mkdir()
    assert C.save([sweep], dest=carry, shipped=shipped) == []
    assert not (carry / "quad").exists() and not (carry / "README.md").exists()
