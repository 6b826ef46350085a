"""Issue 15's command-line cases: every bad input ends in one line on stderr that names the problem,
exit code 2 and no traceback; and a fuzz test over every numeric option of both command lines."""

import json
import math
from pathlib import Path

import pytest

from ppocma.cli.quadratic import _finite_json
from ppocma.cli import main as ppocma_main
from ppocma_viz.cli import main as viz_main

LONG_NAME = "a" * 300


def run(main, argv, capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    return code, capsys.readouterr().err


def one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    assert ppocma_main(["train", "--env", "InvertedPendulum-v5", "--N", "200", "--minibatch", "64", "--K", "2",
                        "--network", "plain", "--steps", "200", "--quiet", "--out", str(out)]) == 0
    return out


CASES = {  # name: (command line, argv with RUN for the run directory, what the line must say)
    # read-only output
    "train-read-only": ("ppocma", ["train", "--env", "InvertedPendulum-v5", "--out", "/sys/ppocma-run"],
                        ["/sys/ppocma-run", "not permitted"]),
    "plot-read-only": ("ppocma-viz", ["plot", "RUN", "--out", "/sys/c.png"], ["/sys/c.png", "permission denied"]),
    "figure-read-only": ("viz", ["figure", "rank-mu", "--out", "/sys/f.png"], ["/sys/f.png", "permission denied"]),
    "animate-read-only": ("viz", ["animate", "rank-mu", "--out", "/sys/a.gif"], ["/sys/a.gif", "permission denied"]),
    "export-read-only": ("viz", ["viewer", "--checkpoint", "RUN", "--export", "/sys/e.html"],
                         ["/sys/e.html", "permission denied"]),
    # bad paths
    "under-a-file": ("viz", ["figure", "rank-mu", "--out", "/etc/hostname/f.png"],
                     ["/etc/hostname/f.png", "a part of the path is a file"]),
    "too-long": ("ppocma", ["train", "--env", "InvertedPendulum-v5", "--out", f"/tmp/{LONG_NAME}"],
                 ["file name too long", "at most 255 bytes"]),
    "under-proc": ("ppocma-viz", ["plot", "RUN", "--out", "/proc/c.png"], ["/proc/c.png", "kernel's views"]),
    # registered envs that cannot be built
    "box2d": ("ppocma", ["train", "--env", "LunarLanderContinuous-v3", "--out", "OUT"],
              ["'LunarLanderContinuous-v3' is registered but cannot be built", "Box2D"]),
    "ant-v2": ("ppocma", ["train", "--env", "Ant-v2", "--out", "OUT"],
               ["'Ant-v2' is registered but cannot be built", "gymnasium-robotics", "Ant-v5"]),
    "shimmy": ("ppocma", ["train", "--env", "GymV26Environment-v0", "--out", "OUT"], ["cannot be built", "shimmy"]),
    # huge sizes, with their limits and reasons
    "es-dim": ("ppocma", ["es", "--dim", "1e5"], ["argument --dim", "at most 1000", "D x D covariance"]),
    "quadratic-dim": ("ppocma", ["quadratic", "--dim", "1e6"], ["argument --dim", "at most 64"]),
    "dpi-huge": ("viz", ["figure", "rank-mu", "--dpi", "1e6", "--out", "OUT/f.png"], ["argument --dpi", "<= 1200"]),
    # numeric edges
    "sigma0": ("ppocma", ["es", "--sigma0", "1e300"], ["argument --sigma0", "<= 1e+50"]),
    "evaluate-seed": ("ppocma", ["evaluate", "RUN", "--seed", "-1"], ["argument --seed", "0..4294967295"]),
    "fps-inf": ("viz", ["animate", "teaser", "--fps", "inf", "--out", "OUT/a.gif"], ["argument --fps", "<= 100"]),
    "fps-tiny": ("viz", ["animate", "teaser", "--fps", "1e-9", "--out", "OUT/a.gif"], ["argument --fps", ">= 0.1"]),
    # values outside JSON
    "x0": ("ppocma", ["es", "--x0", "1e300", "--json"], ["argument --x0", "stay finite"]),
    # messages that name the option
    "seed-negative": ("ppocma", ["quadratic", "--seed", "-1"], ["argument --seed", "expected a seed"]),
    "seed-2-64": ("ppocma", ["train", "--env", "InvertedPendulum-v5", "--seed", str(2**64), "--out", "OUT"],
                  ["argument --seed", "at most 4294967295"]),
    "dpi-nan": ("ppocma-viz", ["plot", "RUN", "--out", "OUT/c.png", "--dpi", "nan"], ["argument --dpi", "'nan'"]),
    "viewer-seed": ("viz", ["viewer", "--seed", str(2**64)], ["argument --seed", "at most 4294967295"]),
    # accepted and ignored before
    "method-empty": ("ppocma", ["train", "--env", "InvertedPendulum-v5", "--method", "", "--out", "OUT"],
                     ["argument --method", "empty"]),
    "methods-empty": ("viz", ["figure", "variance", "--methods", "", "--out", "OUT/v.png"], ["argument --methods"]),
    "dpi-zero": ("viz", ["figure", "rank-mu", "--dpi", "0", "--out", "OUT/f.png"], ["argument --dpi", ">= 20"]),
}


@pytest.mark.parametrize("name", list(CASES))
def test_issue_15_case_is_one_line_exit_2(name, run_dir, tmp_path, capsys):
    prog, argv, needles = CASES[name]
    argv = [str(run_dir) if a == "RUN" else a.replace("OUT", str(tmp_path / "out")) for a in argv]
    code, err = run(ppocma_main if prog == "ppocma" else viz_main, argv, capsys)
    line = one_line(err)
    assert code == 2 and "error:" in line and all(n in line for n in needles), line
    assert not (tmp_path / "out").exists()


def test_eps_for_a_method_without_clipping_is_warned(tmp_path, capsys):
    out = tmp_path / "run"
    assert ppocma_main(["train", "--env", "InvertedPendulum-v5", "--method", "ppo-cma", "--eps", "0.1", "--N", "200",
                        "--minibatch", "64", "--K", "2", "--network", "plain", "--steps", "200", "--quiet",
                        "--out", str(out)]) == 0
    assert "--eps 0.1 has no effect: ppo-cma does not clip" in capsys.readouterr().err


def test_speed_inf_is_accepted_as_the_help_says():
    from ppocma_viz import viewer

    parser = viewer.build_parser()
    assert parser.parse_args(["--speed", "inf"]).speed == math.inf
    assert "inf = as fast as possible" in " ".join(parser.format_help().split())
    with pytest.raises(SystemExit):
        parser.parse_args(["--speed", "nan"])


def test_non_finite_results_are_valid_json():
    doc = _finite_json({"f": math.inf, "x": [1.0, -math.inf, math.nan], "n": 3})
    assert json.loads(json.dumps(doc, allow_nan=False)) == {"f": "inf", "x": [1.0, "-inf", "nan"], "n": 3}


# --- fuzz: every numeric option against values it must refuse ---------------------------------------

COMMON = ["nan", "inf", "-inf", "abc", "", "1e400", "0x10", "1,5"]
KINDS = {
    "int": COMMON + ["-1", "0.5", "1e30", "2^64", str(2**64)],
    "seed": COMMON + ["-1", "1.5", "4294967296", "2^64"],
    "positive": COMMON + ["0", "-1", "-1e-300"],
    "finite": COMMON,
    "speed": ["nan", "abc", "", "0", "-1", "-inf"],
}
OPTIONS = [  # (command line, subcommand argv, option, kind)
    *[("ppocma", ["quadratic"], o, k) for o, k in [("--N", "int"), ("--K", "int"), ("--H", "int"), ("--eps", "finite"),
                                                   ("--lr", "positive"), ("--minibatch", "int"),
                                                   ("--iterations", "int"), ("--seed", "seed"), ("--dim", "int")]],
    *[("ppocma", ["es"], o, k) for o, k in [("--dim", "int"), ("--x0", "finite"), ("--sigma0", "positive"),
                                            ("--target", "finite"), ("--max-evals", "int"), ("--seed", "seed")]],
    *[("ppocma", ["train"], o, k) for o, k in [("--steps", "int"), ("--N", "int"), ("--minibatch", "int"),
                                               ("--H", "int"), ("--K", "int"), ("--eps", "finite"),
                                               ("--lr", "positive"), ("--entropy", "finite"),
                                               ("--action-repeat", "int"), ("--gamma", "finite"),
                                               ("--gae-lambda", "finite"), ("--seed", "seed"), ("--threads", "int")]],
    ("ppocma", ["evaluate", "x"], "--episodes", "int"), ("ppocma", ["evaluate", "x"], "--seed", "seed"),
    ("ppocma-viz", ["plot", "x", "--out", "c.png"], "--dpi", "positive"),
    *[("viz", ["figure", "teaser", "--out", "f.png"], o, k)
      for o, k in [("--seed", "seed"), ("--iterations", "int"), ("--N", "int"), ("--K", "int"), ("--H", "int"),
                   ("--eps", "finite"), ("--lr", "positive"), ("--dpi", "positive")]],
    ("viz", ["animate", "teaser", "--out", "a.gif"], "--fps", "positive"),
    ("viz", ["animate", "teaser", "--out", "a.gif"], "--step-stride", "int"),
    *[("viz", ["viewer"], o, k) for o, k in [("--port", "int"), ("--duration", "positive"), ("--N", "int"),
                                             ("--H", "int"), ("--eps", "positive"), ("--K", "int"),
                                             ("--lr", "positive"), ("--seed", "seed"), ("--iterations", "int"),
                                             ("--speed", "speed"), ("--episodes", "int"), ("--max-steps", "int")]],
]


@pytest.mark.parametrize("prog, argv, option, kind", OPTIONS, ids=[f"{a[0]}-{o}" for _, a, o, _ in OPTIONS])
def test_fuzz_numeric_options(prog, argv, option, kind, capsys):
    main = ppocma_main if prog == "ppocma" else viz_main
    for value in KINDS[kind]:
        code, err = run(main, [*argv, f"{option}={value}"], capsys)
        line = one_line(err)
        assert code == 2 and f"argument {option}" in line, (value, line)
    assert not Path("c.png").exists() and not Path("f.png").exists()
