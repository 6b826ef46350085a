"""``ppocma ship``: a sweep folder's finished runs, a slim checkpoint on request, the table and provenance."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ppocma.sweep import ship as SH
from ppocma import sweep as S
from ppocma.sweep.results import result_row
from ppocma.sweep import driver as D
import shutil
from ppocma.runs import read_checkpoint

SPEC = """envs = ["ppocma/Quadratic-v0"]
methods = ["ppo-cma-m"]
seeds = 2
steps = 32
[grid]
N = 16
K = 3
network = "plain"
"""


def _set_commit(run_dir: Path, commit: str) -> None:
    p = run_dir / "run.json"
    run = json.loads(p.read_text())
    run["commit"] = commit
    p.write_text(json.dumps(run))


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """A quadratic sweep folder made by the sweep's own task body (no Ray): seed 0 finished, seed 1 not run."""
    root = tmp_path_factory.mktemp("ship")
    spec_path = root / "spec.toml"
    spec_path.write_text(SPEC)
    out = root / "sweep"
    out.mkdir()
    done, todo = S.load_spec(spec_path).runs()
    D.run_task(done, str(out), False, "k")
    _set_commit(out / done.name, "0123456789abcdef0123456789abcdef01234567")
    S.write_results(out / S.RESULTS, [result_row(done, out, "finished"), result_row(todo, out, "pending")])
    return spec_path, out, done.name, todo.name


def test_ship_copies_finished_runs_table_provenance_and_a_slim_checkpoint(swept, tmp_path):
    spec, out, done, todo = swept
    dest = tmp_path / "dest"
    p = SH.ship(out, dest, [spec], checkpoints=[done], log=lambda s: None)
    assert p["finished"] == [done] and p["missing"] == [todo]
    assert sorted(f.name for f in (dest / done).iterdir()) == ["checkpoint.pt", "progress.csv", "run.json"]
    assert (dest / done / "progress.csv").read_bytes() == (out / done / "progress.csv").read_bytes()
    assert read_checkpoint(dest / done)["meta"]["slim"] is True
    assert not (dest / todo).exists()
    rows = S.read_results(dest / S.RESULTS)
    assert [(r["name"], r["status"]) for r in rows] == [(done, "finished"), (todo, "pending")]
    text = (dest / SH.PROVENANCE).read_text()
    assert f"ppocma sweep {spec} --out {out}" in text and f"## {done}" in text
    assert "1 of 2 runs are finished and shipped" in text and f"- {todo}: pending" in text
    assert "0123456789ab" in text
    got = SH.shipped_runs(dest, [spec])["spec"]
    assert got == {"finished": [dest / done], "missing": [todo], "expected": 2}
    assert SH.shipped_runs(tmp_path / "nothing", [spec])["spec"]["missing"] == [done, todo]


def test_runs_of_a_spec_the_sweep_has_not_started_are_counted_and_listed(swept, tmp_path):
    spec, out, done, todo = swept
    other = tmp_path / "other.toml"  # a second spec sharing the folder, not swept at all yet
    other.write_text(SPEC.replace("seeds = 2", "seeds = [5]").replace("N = 16", "N = 24"))
    said = []
    p = SH.ship(out, tmp_path / "dest", [spec, other], log=said.append)
    (new,) = [r.name for r in S.load_spec(other).runs()]
    assert p["missing"] == [todo, new] and said == [f"ppocma ship: 1 of 3 runs shipped to {tmp_path / 'dest'}; "
                                                     "not finished: 2"]
    text = (tmp_path / "dest" / SH.PROVENANCE).read_text()
    assert "1 of 3 runs are finished and shipped" in text and f"- {new}: not started" in text


def test_a_run_resumed_on_a_machine_with_other_kernels_says_so(swept, tmp_path):
    spec, out, done, _ = swept
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    p = moved / done / "run.json"
    run = json.loads(p.read_text())
    start = run["machine"]
    run["resumes"] = [{"command": ["ppocma", "train", "--resume"], "date": "d1", "from_iteration": 1, "commit": run["commit"],
                       "machine": dict(start)},  # the same machine: nothing more to say
                      {"command": ["ppocma", "train", "--resume"], "date": "d2", "from_iteration": 2, "commit": run["commit"],
                       "machine": dict(start, numerics="feedfacecafe", cpu="Other CPU", cpu_capability="AVX512")}]
    p.write_text(json.dumps(run))
    SH.ship(moved, tmp_path / "dest", [spec], log=lambda s: None)
    text = (tmp_path / "dest" / SH.PROVENANCE).read_text()
    (same,) = [line for line in text.splitlines() if line.startswith("- resumed at iteration 1 ")]
    (other,) = [line for line in text.splitlines() if line.startswith("- resumed at iteration 2 ")]
    assert "another machine" not in same
    assert "on another machine, whose floating-point kernels differ" in other and "Other CPU (AVX512), numerics feedfacecafe" in other
    assert f"numerics {start['numerics']}" in text  # the machine it started on names its kernels too
    run["machine"] = {k: v for k, v in start.items() if k not in ("numerics", "cpu", "cpu_capability")}
    run["resumes"] = run["resumes"][:1]  # recorded before the fingerprint existed, then resumed on the same uname
    p.write_text(json.dumps(run))
    SH.ship(moved, tmp_path / "dest", [spec], log=lambda s: None)
    assert "another machine" not in (tmp_path / "dest" / SH.PROVENANCE).read_text()


def test_a_dirty_run_is_refused_and_nothing_is_written(swept, tmp_path):
    spec, out, done, _ = swept
    dirty = tmp_path / "dirty"
    shutil.copytree(out, dirty)
    _set_commit(dirty / done, "0123456789abcdef0123456789abcdef01234567-dirty")
    with pytest.raises(SH.ShipError, match="not a clean commit"):
        SH.ship(dirty, tmp_path / "dest", [spec], log=lambda s: None)
    assert not (tmp_path / "dest").exists()


def test_a_checkpoint_of_an_unfinished_run_is_refused(swept, tmp_path):
    spec, out, _, todo = swept
    with pytest.raises(SH.ShipError, match="not a finished run"):
        SH.plan(out, [spec], checkpoints=[todo])
    with pytest.raises(SH.ShipError, match="no results.csv"):
        SH.plan(tmp_path, [spec])


def test_ship_on_the_command_line_fails_in_one_line(swept, tmp_path, capsys):
    from ppocma.cli import main

    spec, out, _, todo = swept
    assert main(["ship", str(out), str(tmp_path / "d"), "--spec", str(spec), "--checkpoint", todo]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a finished run" in err[0]


def test_no_two_shipped_runs_of_different_settings_trained_the_same_numbers():
    """Every shipped run directory of a task and seed has its own learning curve: two versions whose
    curves agree to the bit trained the same thing under two names (as Table 1's no-evolution-path
    runs once did, given H = 9 by paper_settings)."""
    import hashlib

    results = Path(__file__).resolve().parents[1] / "book" / "results"
    seen: dict[tuple, str] = {}
    checked = 0
    for table in sorted(results.glob("*/results.csv")):
        for row in S.read_results(table):
            log = table.parent / row["run_dir"] / "progress.csv"
            if row["status"] != "finished" or not log.is_file():
                continue
            lines = log.read_text().splitlines()
            col = lines[0].split(",").index("mean_return")
            curve = hashlib.sha256("\n".join(line.split(",")[col] for line in lines[1:]).encode()).hexdigest()
            key = (row["env"], row["seed"], curve)
            where = f"{table.parent.name}/{row['run_dir']}"
            assert seen.setdefault(key, where) == where, f"{where} has the very curve of {seen[key]}"
            checked += 1
    assert checked >= 40  # the shipped suite, Humanoid and Table 1 runs


def _shipped_folders():
    """The shipped folders of book/results whose PROVENANCE.md a `ppocma ship` wrote, with the
    specs, sweep folder and checkpoints of the ship command it records."""
    import shlex

    root = Path(__file__).resolve().parents[1]
    out = []
    for prov in sorted((root / "book" / "results").glob(f"*/{SH.PROVENANCE}")):
        ship_line = next((line for line in prov.read_text().splitlines() if line.startswith("ppocma ship ")), None)
        if ship_line is None:
            continue  # written by another tool (the didactic studies, the legacy runs)
        argv = shlex.split(ship_line)[2:]
        specs = [root / argv[i + 1] for i, a in enumerate(argv) if a == "--spec"]
        checkpoints = [argv[i + 1] for i, a in enumerate(argv) if a == "--checkpoint"]
        out.append((prov.parent, argv[1], specs, argv[0], checkpoints))
    return out


def test_provenance_counts_each_tables_commits_from_the_shipped_run_json_files(monkeypatch):
    """Each shipped PROVENANCE.md's table of commits per spec holds the counts that the shipped run.json
    files give (made and resumed), and the whole file is what ship writes from the folder today
    (``refresh_provenance`` after a change to it)."""
    folders = _shipped_folders()
    assert {p.name for p, *_ in folders} >= {"mujoco", "humanoid", "reacher-uncentred", "control"}
    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)   # the ship command's paths are relative to the repository
    for folder, dest, specs, sweep_dir, checkpoints in folders:
        text = (folder / SH.PROVENANCE).read_text()
        rows = {r["name"]: r for r in S.read_results(folder / S.RESULTS)}
        expected = []
        for spec in specs:
            commits, runs = set(), 0
            for run in S.load_spec(spec).runs():
                expected += [] if run.name in expected else [run.name]
                row = rows.get(run.name)
                if not row or row["status"] != "finished":
                    continue
                info = json.loads((folder / row["run_dir"] / "run.json").read_text())
                commits |= {info["commit"]} | {r["commit"] for r in info.get("resumes", [])}
                runs += 1
            line = f"| `{spec.name}` | {runs} | {len(commits)}: {', '.join(sorted(c[:12] for c in commits))} |"
            assert line in text, f"{folder.name}/{SH.PROVENANCE} lacks {line!r}"
        assert f"`python scripts/remake_run.py {dest}/RUN`" in text
        written = SH.provenance_markdown(dest, list(rows.values()), [str(s.relative_to(root)) for s in specs],
                                         sweep_dir, checkpoints, expected, agreement=SH.read_agreement(dest))
        assert written == text, f"{folder.name}/{SH.PROVENANCE} is not what ship writes today: run refresh_provenance"


def test_provenance_says_what_the_re_made_runs_agreed_to(tmp_path):
    rec = {"run": "mujoco/R-0", "shipped_commit": "a" * 40, "remade_commit": "b" * 40, "shipped_numerics": "x",
           "remade_numerics": "y", "date": "2026-12-25T01:00:00+00:00", "command": "python scripts/remake_run.py R",
           "iterations": [{"iteration": 1, "equal": True, "max_rel": 0.0, "column": None},
                          {"iteration": 2, "equal": False, "max_rel": 2.3e-8, "column": "median_return"}],
           "log_sha256": "f" * 64}
    (tmp_path / "dest").mkdir()
    (tmp_path / "dest" / SH.AGREEMENT).write_text(json.dumps([rec, dict(rec, remade_commit="c" * 40)]))
    text = SH.provenance_markdown(tmp_path / "dest", [], [], "sweep", agreement=SH.read_agreement(tmp_path / "dest"))
    assert ("re-made by bbbbbbbbbbbb on 2026-12-25 on a machine whose floating-point kernels differ from the run's "
            "(numerics y against x): the log agrees at iteration 1 bit for bit, iteration 2 to a relative 2.3e-08 "
            "(median_return)") in text
    assert "by bbbbbbbbbbbb and cccccccccccc, on the same machine, wrote the same log bit for bit" in text
    assert "none of these runs has been re-made yet" in SH.provenance_markdown(tmp_path / "dest", [], [], "sweep")


def test_provenance_quotes_only_its_own_folders_re_made_runs(tmp_path):
    """read_agreement reads DEST's own agreement.json, not one in DEST's parent: a sibling folder's
    re-made runs (book/results/mujoco's, say) are not quoted as this folder's (issue 31, the humanoid
    and reacher PROVENANCE.md quoted mujoco's Hopper re-makes)."""
    rec = {"run": "mujoco/R-0", "shipped_commit": "a" * 40, "remade_commit": "b" * 40, "shipped_numerics": "x",
           "remade_numerics": "x", "date": "2026-12-25T01:00:00+00:00", "command": "python scripts/remake_run.py R",
           "iterations": [{"iteration": 1, "equal": True, "max_rel": 0.0, "column": None}]}
    for d in ("mujoco", "humanoid"):
        (tmp_path / d).mkdir()
    (tmp_path / SH.AGREEMENT).write_text(json.dumps([rec]))  # beside both folders: neither's
    assert SH.read_agreement(tmp_path / "humanoid") == [] and SH.read_agreement(tmp_path / "mujoco") == []
    (tmp_path / "mujoco" / SH.AGREEMENT).write_text(json.dumps([rec]))
    assert SH.read_agreement(tmp_path / "mujoco") == [rec]
    assert SH.read_agreement(tmp_path / "humanoid") == []
    other = SH.provenance_markdown(tmp_path / "humanoid", [], [], "sweep",
                                   agreement=SH.read_agreement(tmp_path / "humanoid"))
    assert "mujoco/R-0" not in other and "none of these runs has been re-made yet" in other
    own = SH.provenance_markdown(tmp_path / "mujoco", [], [], "sweep", agreement=SH.read_agreement(tmp_path / "mujoco"))
    assert "`mujoco/R-0` (made by aaaaaaaaaaaa), re-made by bbbbbbbbbbbb" in own


def test_remake_run_compares_logs_iteration_by_iteration():
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    import remake_run as RR

    shipped = [{"iteration": "1", "mean_return": "13.25", "wall_time": "1.5"},
               {"iteration": "2", "mean_return": "73.5", "wall_time": "3.1"}]
    remade = [dict(shipped[0], wall_time="9.9"), dict(shipped[1], mean_return="73.50001")]
    d = RR.differences(shipped, remade)
    assert d[0] == {"iteration": 1, "equal": True, "max_rel": 0.0, "column": None}   # clocks are left out
    assert not d[1]["equal"] and d[1]["column"] == "mean_return" and d[1]["max_rel"] == pytest.approx(1e-5 / 73.50001)
    assert RR.digest(shipped) == RR.digest([dict(r, wall_time="0") for r in shipped]) != RR.digest(remade)
