"""ppocma-viz figure / animate: files from the command line."""

import re
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from ppocma_viz.cli import main

FAST = ["--K", "3", "--N", "16"]


def test_figure_rank_mu_writes_the_same_bytes_for_the_same_seed(tmp_path, capsys):
    for name in ("a.png", "b.png", "c.svg"):
        assert main(["figure", "rank-mu", "--seed", "4", "--out", str(tmp_path / name)]) == 0
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    assert (tmp_path / "c.svg").read_text().lstrip().startswith("<?xml")
    assert "wrote" in capsys.readouterr().out


def test_figures_from_runs(tmp_path):
    out = tmp_path / "div.pdf"
    assert main(["figure", "divergence", "--steps", "0,1,3", "--out", str(out), *FAST]) == 0
    assert out.read_bytes().startswith(b"%PDF")
    out = tmp_path / "var.png"
    assert main(["figure", "variance", "--iterations", "2", "--methods", "ppo,ppo-cma-m", "--out", str(out), *FAST]) == 0
    out = tmp_path / "teaser.png"
    assert main(["figure", "teaser", "--panels", "1,2", "--out", str(out), *FAST]) == 0
    with Image.open(out) as im:
        assert im.size[0] > 400 and im.size[1] > 400  # two rows, two columns and a legend


@pytest.mark.slow  # several seconds: out of make test-fast's two minutes
def test_animations_from_the_command_line(tmp_path, capsys):
    gif = tmp_path / "r.gif"
    assert main(["animate", "rank-mu", "--out", str(gif)]) == 0
    with Image.open(gif) as im:
        assert im.n_frames == 26
    html = tmp_path / "d.html"
    assert main(["animate", "divergence", "--out", str(html), *FAST]) == 0
    assert html.read_text().count("data:image/png;base64,") == 2 * 3 + 1  # PPO-CMA's 2K steps + 1 frames
    mp4 = tmp_path / "t.mp4"
    assert main(["animate", "teaser", "--iterations", "2", "--out", str(mp4), *FAST]) == 0
    assert mp4.stat().st_size > 1000
    assert "(2 frames)" in capsys.readouterr().out


def test_bad_input_is_refused_with_the_reason(tmp_path, capsys):
    assert main(["figure", "teaser", "--out", str(tmp_path / "x.jpg")]) == 2
    assert ".png, .svg, .pdf" in capsys.readouterr().err
    assert main(["animate", "teaser", "--out", str(tmp_path / "x.png")]) == 2
    assert ".gif, .mp4, .html" in capsys.readouterr().err
    assert main(["figure", "variance", "--methods", "trpo", "--out", str(tmp_path / "v.png"), *FAST]) == 2
    assert "unknown preset 'trpo'" in capsys.readouterr().err
    assert main(["figure", "divergence", "--steps", "0,9", "--out", str(tmp_path / "d.png"), *FAST]) == 2
    assert "allowed 0..3" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["figure", "nope", "--out", str(tmp_path / "n.png")])
    assert list(tmp_path.iterdir()) == []


def test_console_entry_and_a_quick_import():
    code = "import sys, ppocma_viz; print('matplotlib' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
    res = subprocess.run([sys.executable, "-m", "ppocma_viz.cli", "figure", "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "teaser" in res.stdout and "--out" in res.stdout


def test_a_resolution_too_low_to_draw_text_is_refused_and_the_lowest_allowed_draws(tmp_path, capsys):
    """``--dpi 5`` made FreeType fail on the smallest text (a matplotlib traceback, issue 31 item 15);
    the command lines now start at MIN_DPI, the least at which every figure draws."""
    from ppocma.utils.argtypes import MIN_DPI
    from ppocma_viz.figures import rank_mu_figure, save_figure

    for name, dpi in (("divergence", "5"), ("rank-mu", "1"), ("rank-mu", str(MIN_DPI - 0.5))):
        with pytest.raises(SystemExit) as exc:
            main(["figure", name, "--dpi", dpi, "--out", str(tmp_path / "f.png"), *FAST])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert "argument --dpi" in err and f">= {MIN_DPI}" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(ValueError, match=f"dpi must be a number {MIN_DPI}..1200"):
        save_figure(rank_mu_figure(seed=0), tmp_path / "r.png", dpi=5)
    for name in ("divergence", "rank-mu"):
        assert main(["figure", name, "--dpi", str(MIN_DPI), "--out", str(tmp_path / f"{name}.png"), *FAST]) == 0
    with Image.open(tmp_path / "rank-mu.png") as im:
        assert 0 < im.size[0] < 400
    assert sorted(p.name for p in tmp_path.iterdir()) == ["divergence.png", "rank-mu.png"]


@pytest.mark.parametrize("option, value", [("--N", "20000"), ("--N", "16,20000"), ("--K", "1e11"), ("--H", "101"),
                                           ("--iterations", "1e6"), ("--processes", "1000"), ("--eps", "nan"),
                                           ("--eps", "0.2,inf"), ("--eps", "0"), ("--seeds", "4294967296"),
                                           ("--step-stride", "1e9")])
def test_panel_data_options_are_bounded_like_every_other_command(option, value, tmp_path, capsys):
    """``panel-data`` took N 20,000, ``--K 1e11`` (it ran until killed) and NaN epsilon (issue 31,
    item 16): each is refused when the command line is read, before any run, with its limit."""
    from ppocma_viz.cli import build_parser

    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["panel-data", "--out", str(tmp_path / "p"), f"{option}={value}"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "p").exists()


def test_panel_grid_refuses_settings_past_the_limits():
    import math

    from ppocma_viz.panel_data import MAX_PROCESSES, PanelGrid, build_panel_data

    for fields, needle in [({"N": (16, 20_000)}, "N = 20000 is above its limit 10000"),
                           ({"H": (0,)}, "H must be an integer 1..100"),
                           ({"seed": (2**32,)}, "seed = 4294967296 is above its limit 4294967295"),
                           ({"epsilon": (math.nan,)}, "epsilon must be a number > 0 and <= 1"),
                           ({"epsilon": (0.2, math.inf)}, "epsilon must be"),
                           ({"iterations": 10**6}, "iterations = 1000000 is above its limit 10000"),
                           ({"overrides": {"minibatch_steps": 10**11}}, "minibatch_steps = 100000000000 is above its limit 1000")]:
        with pytest.raises(ValueError, match=re.escape(needle)):
            PanelGrid(**fields)
    with pytest.raises(ValueError, match=f"processes must be an integer 1..{MAX_PROCESSES}"):
        build_panel_data("never-written", PanelGrid(), processes=1000)
    assert not Path("never-written").exists()
