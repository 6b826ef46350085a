"""ppocma-viz figure / animate: files from the command line."""

import subprocess
import sys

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
