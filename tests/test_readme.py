"""The README's results tables are the shipped runs' numbers (scripts/readme_tables.py)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import readme_tables as RT  # noqa: E402


def test_the_readme_shows_the_shipped_runs_tables():
    missing = RT.missing_from_readme()
    assert not missing, ("README.md's results tables differ from the shipped runs; "
                         "`python scripts/readme_tables.py --write` updates them:\n\n" + "\n\n".join(missing))


def test_a_number_that_drifts_is_caught_and_write_puts_it_back(tmp_path, monkeypatch):
    text = RT.README.read_text()
    suite, humanoid = RT.blocks()
    row = next(line for line in humanoid.splitlines() if line.startswith("| PPO-CMA-m, N 32000, minibatch 512"))
    drifted = text.replace(row, row.replace(" (3) |", " (4) |", 1))
    assert drifted != text and RT.missing_from_readme(drifted) == [humanoid]
    copy = tmp_path / "README.md"
    copy.write_text(drifted.replace(suite.splitlines()[-1], "| Ant | 1 | 2 | 3 |"))
    assert len(RT.missing_from_readme(copy.read_text())) == 2
    verdict = humanoid.split("\n\n")[-1]  # the words under the Humanoid table are the data's too
    assert verdict.startswith("What the seeds support") and "against `sb3-ppo`" in verdict
    copy.write_text(copy.read_text().replace(verdict, verdict.replace("against `sb3-ppo`", "against CleanRL", 1)))
    assert humanoid in RT.missing_from_readme(copy.read_text())
    monkeypatch.setattr(RT, "README", copy)
    RT.write_readme()
    assert copy.read_text() == text  # only the two blocks changed, the rest of the README as it was
    RT.write_readme()
    assert copy.read_text() == text  # and again: the paragraph after the block is not taken for the block's


def test_cells_follow_the_stated_format():
    assert RT.cell([]) == "not yet"
    assert RT.cell([9355.2]) == "9355 (1)"
    assert RT.cell([1000.0, 1000.0]) == "1000 ± 0 (2)"
    assert RT.cell([-4.0, -4.6]) == "-4.3 ± 0.3 (2)"
    assert RT.cell([0.0, 177.0]) == "88.5 ± 88.5 (2)"
