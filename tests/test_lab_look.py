"""scripts/lab_look.py as a test (issue 30, item 9): the chapter runs in JupyterLab as `make lab`
serves it, its glued values show, its equation numbers are the HTML's, its {cite}/{ref}/{numref}
read as text, and moving a slider redraws the panel.  Skipped only where Chromium is missing."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _lab_look():
    spec = importlib.util.spec_from_file_location("lab_look", ROOT / "scripts" / "lab_look.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.browser
def test_a_chapter_in_the_lab_reads_as_the_html_does(browser, tmp_path, capsys):
    """In the session's Chromium (a second Playwright in this process would fail before the lab opens)."""
    status = _lab_look().look("02_blackbox", "N", tmp_path, timeout=600, browser=browser)
    captured = capsys.readouterr()
    out = captured.out + captured.err
    assert status == 0, out
    assert "0 of jupyterlab-myst's own shown" in out and "0 left as warnings" in out, out
    assert "the picture changed" in out, out
    assert (tmp_path / "lab_02_blackbox_panel_after.png").exists()
