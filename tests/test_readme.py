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
    suite, humanoid, table1, fig4 = RT.blocks()
    row = next(line for line in humanoid.splitlines() if line.startswith("| PPO-CMA-m, N 32000, minibatch 512"))
    drifted = text.replace(row, row.replace(" (3) |", " (4) |", 1))
    assert drifted != text and RT.missing_from_readme(drifted) == [humanoid]
    copy = tmp_path / "README.md"
    ant = next(line for line in suite.splitlines() if line.startswith("| Ant |"))
    copy.write_text(drifted.replace(ant, "| Ant | 1 | 2 | 3 |"))
    assert len(RT.missing_from_readme(copy.read_text())) == 2
    suite_words = suite.split("\n\n")[-1]  # and so are the words under the suite's table
    assert suite_words.startswith("What the seeds support")
    assert all(f"{env.split('-')[0]} " in suite_words for env in RT.load_spec(RT.SPECS / "suite.toml").envs)
    flipped = suite_words.replace(" ahead by ", " behind by ", 1) if " ahead by " in suite_words else \
        suite_words.replace(" behind by ", " ahead by ", 1)
    assert RT.missing_from_readme(text.replace(suite_words, flipped)) == [suite]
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


def _empty_shipped_table(tmp_path, monkeypatch):
    """Point the README script at a shipped MuJoCo table in ``tmp_path`` that has no rows yet."""
    from ppocma import sweep as S

    monkeypatch.setattr(RT, "RESULTS", tmp_path)
    (tmp_path / "mujoco").mkdir()
    S.write_results(tmp_path / "mujoco" / S.RESULTS, [])


def test_the_table1_block_keeps_its_shape_with_and_without_a_complete_task(tmp_path, monkeypatch):
    """A table, then one paragraph of words, whether or not a task has every version yet: --write
    finds the block again by that shape when the first task completes."""
    from ppocma import sweep as S
    from ppocma.sweep.results import result_row

    spec = S.load_spec(RT.SPECS / "table1.toml")
    _empty_shipped_table(tmp_path, monkeypatch)
    empty = RT.table1_block()
    assert "| not yet | - | - | 0 | - |" in empty and empty.endswith("so there is no Table 1 to read.")
    runs = [r for r in spec.runs() if r.env == "InvertedPendulum-v5"]
    rows = [dict(result_row(r, tmp_path / "mujoco", "finished"), score=100.0 * (i // 2 + 1) + r.seed, steps=r.steps)
            for i, r in enumerate(runs)]  # each version above the one before it
    S.write_results(tmp_path / "mujoco" / S.RESULTS, rows)
    full = RT.table1_block()
    assert "over the 1 of the 7 tasks where every version has finished runs (InvertedPendulum)" in " ".join(full.split())
    assert "the scores rise with each component, as in the paper" in " ".join(full.split())
    for block in (empty, full):
        parts = block.split("\n\n")
        assert len(parts) == 3 and parts[1].startswith("| Algorithm version") and parts[2].startswith("What the seeds")


def test_the_fig4_block_keeps_its_shape_and_says_what_the_cells_show(tmp_path, monkeypatch):
    """The reduced Fig. 4's block: a table, then one paragraph, with or without a task that has every
    cell; once one has, a row per method and setting, a column per N, and the paper's two claims in
    words (here the data is made to agree with the first and to move PPO's best epsilon with N)."""
    from ppocma import sweep as S
    from ppocma.sweep.results import result_row

    spec = S.load_spec(RT.SPECS / "fig4-reduced.toml")
    _empty_shipped_table(tmp_path, monkeypatch)
    empty = RT.fig4_block()
    assert "| not yet | - | - |" in empty and empty.endswith("so there is no Fig. 4 to read.")

    def score(r):
        s = dict(r.settings)
        if r.method == "ppo-cma-m":
            return 9000.0 + 100 * s["H"] + r.seed
        best = {2000: 0.005, 8000: 0.02, 32000: 0.2}[s["N"]]   # PPO's best epsilon grows with N
        return (5000.0 if s["eps"] == best else 1000.0) + r.seed

    runs = [r for r in spec.runs() if r.env == "Hopper-v5"]
    rows = [dict(result_row(r, tmp_path / "mujoco", "finished"), score=score(r), steps=r.steps) for r in runs]
    S.write_results(tmp_path / "mujoco" / S.RESULTS, rows)
    full = RT.fig4_block()
    words = " ".join(full.split())
    assert "over the 1 of the 3 tasks where every cell has finished runs (Hopper)" in words
    assert "every PPO-CMA-m cell with H of five or more scores above PPO's median cell, as in the paper" in words
    assert ("PPO's best epsilon changes with N (0.005 at N = 2000, scoring 0.45; 0.02 at N = 8000, scoring 0.45; "
            "0.2 at N = 32000, scoring 0.45)") in words
    assert ("the weakest of those cells scores 0.96 (IQM 0.96 [0.95, 0.96]; N = 2000, H = 5), PPO's median cell 0.00 "
            "(IQM 0.00 [0.00, 0.00]) and its best 0.45") in words
    assert "as in the paper, and the weakest one's 95% interval lies above the median cell's" in words
    assert "each task normalised over all 36 shipped runs of our methods on these tasks" in words
    table = full.split("\n\n")[1].splitlines()
    assert table[0] == "| method | setting | N 2000 | N 8000 | N 32000 |"
    assert len(table) == 2 + 3 + 3   # header, rule, three epsilons, three H
    assert table[-1].startswith("| PPO-CMA-m | H 9 | 1.00 ± 0.00 (1.00) |")  # the best cell: 1, over either set
    assert "only Hopper has every cell, so the reading task by task is the one above (it holds there)" in words
    assert words.endswith("As for H itself: PPO-CMA-m's best cell with H of five or more against its best with a "
                          "shorter history: 1.00 (IQM 1.00 [1.00, 1.00]) against 0.91 (IQM 0.91 [0.91, 0.91]) at N = "
                          "2000, 1.00 (IQM 1.00 [1.00, 1.00]) against 0.91 (IQM 0.91 [0.91, 0.91]) at N = 8000, 1.00 "
                          "(IQM 1.00 [1.00, 1.00]) against 0.91 (IQM 0.91 [0.91, 0.91]) at N = 32000; the longer "
                          "history is ahead, the intervals apart, at every N. Last, normalised over the table's own "
                          "36 runs instead, every one of these readings stays as it is.")  # (9100.5 - 1000) / 8900.5
    # a second task on which PPO-CMA-m is made the worse method: the average may still hold, the
    # reading task by task names the task where it does not
    walker = [dict(result_row(r, tmp_path / "mujoco", "finished"), score=20000.0 - score(r), steps=r.steps)
              for r in spec.runs() if r.env == "Walker2d-v5"]
    S.write_results(tmp_path / "mujoco" / S.RESULTS, rows + walker)
    two = RT.fig4_block()
    assert ("task by task, each scored on its own (its best cell 1), the reading holds on 1 of the 2 tasks (Hopper) and "
            "not on Walker2d.") in " ".join(two.split())
    for block in (empty, full, two):
        parts = block.split("\n\n")
        assert len(parts) == 3 and parts[1].startswith("| method | setting |") and parts[2].startswith("What the seeds")
