"""The command line: quadratic, compare and es, their JSON documents and their errors."""

import json
import subprocess
import sys

import pytest

from ppocma.cli import main
from waiting import communicate, run


def run_cli(*args):
    proc = run([sys.executable, "-m", "ppocma", *args], cpu=600)  # on its progress (tests/waiting.py)
    return proc.returncode, proc.stdout, proc.stderr


@pytest.mark.slow  # several seconds: out of make test-fast's two minutes
def test_quadratic_json(capsys):
    assert main(["quadratic", "--method", "ppo-cma-m", "--N", "32", "--K", "10", "--H", "3",
                 "--iterations", "3", "--seed", "1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = doc["iterations"]
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    assert all(len(r["mean"]) == 2 and len(r["std"]) == 2 and isinstance(r["objective"], float) for r in rows)
    # iteration 1 samples come from N((-1,-1), 0.25^2): mean objective about -2.1
    assert -2.6 < rows[0]["objective"] < -1.7


def test_quadratic_dim_and_optimum(capsys):
    assert main(["quadratic", "--method", "ppo", "--K", "5", "--iterations", "1", "--dim", "3",
                 "--optimum", "1,0,-1", "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["iterations"][0]["mean"]) == 3


def test_quadratic_table_output(capsys):
    assert main(["quadratic", "--method", "pg", "--K", "5", "--iterations", "2"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 2 and "mean (" in out[0] and "objective" in out[0]


def test_es_json(capsys):
    assert main(["es", "--method", "cma-es", "--function", "sphere", "--dim", "2", "--seed", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["f"] < 1e-8 and 100 < doc["evaluations"] < 1000 and len(doc["x"]) == 2


def test_es_emna_runs(capsys):
    assert main(["es", "--method", "emna", "--function", "sphere", "--dim", "2", "--max-evals", "300"]) == 0
    assert "evaluations" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["quadratic", "--method", "ppo-cmaa"], "unknown preset 'ppo-cmaa'; did you mean"),
        (["quadratic", "--method", "ppo", "--H", "5"], "H > 1 needs separate_networks"),
        (["quadratic", "--method", "ppo", "--eps", "0"], "clip_eps = 0.0"),
        (["quadratic", "--optimum", "1,2,3"], "optimum must have 2 coordinates"),
        (["es", "--function", "sphre"], "sphere"),
    ],
)
def test_errors_exit_2_with_message(args, message, capsys):
    assert main(args) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow  # two fresh `python -m ppocma` processes
def test_argparse_rejects_bad_numbers():
    code, _, err = run_cli("quadratic", "--N", "0")
    assert code == 2 and "argument --N: expected an integer 1..10000, got '0'" in err
    code, _, err = run_cli("quadratic", "--optimum", "a,b")
    assert code == 2 and "comma-separated numbers" in err


@pytest.mark.slow  # a fresh `python -m ppocma` that runs every method
def test_module_entry_point_runs_compare():
    code, out, err = run_cli("compare", "--K", "3", "--iterations", "1", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert set(doc["methods"]) == {"pg", "pg-pos", "ppo", "ppo-cma", "ppo-cma-m"}


@pytest.mark.parametrize("command", [["ppocma", "quadratic", "--method", "ppo", "--iterations", "20"],
                                     ["ppocma_viz.cli", "figure", "rank-mu", "--seed", "4", "--out", "{tmp}/f.png"]],
                         ids=["ppocma", "ppocma-viz"])
@pytest.mark.slow  # a fresh process per command, each importing torch or matplotlib
def test_a_reader_that_goes_away_ends_the_command_quietly(command, tmp_path):
    """`ppocma ... | head`: when stdout's reader has gone, the command stops with the shell's SIGPIPE
    status (141) and no error message or traceback (it used to print 'error: broken pipe' and exit 2)."""
    args = [a.format(tmp=tmp_path) for a in command]
    proc = subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # before the child's first write: every write it makes fails with EPIPE
    _, err = communicate(proc, cpu=120)  # on its progress, not the wall clock (tests/waiting.py)
    err = err.decode()
    assert proc.returncode == 141, err
    assert err == ""
