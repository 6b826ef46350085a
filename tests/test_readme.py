"""The README is short and starts with the two commands, its picture is the project's teaser, its links
lead somewhere, its Python example runs and its results are the shipped tables' numbers; the results
tables of book/results/README.md are the shipped runs' numbers (scripts/readme_tables.py), the suite's
built by the same library function that chapter 8 calls (ppocma.analysis.tables).  What the README held
before moved to the book's reference part (tests/test_reference.py)."""

from __future__ import annotations

import contextlib
import io
import re
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import readme_tables as RT  # noqa: E402

MAIN = ROOT / "README.md"


def section(title: str) -> str:
    """The text of one ``## title`` section of the README."""
    text = MAIN.read_text()
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def fenced(text: str, language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```$", text, re.M | re.S)


def test_the_readme_is_short_and_its_first_30_lines_hold_the_two_commands():
    lines = MAIN.read_text().splitlines()
    assert len(lines) <= 120, f"README.md has {len(lines)} lines; the reference part of the book takes the rest"
    top = "\n".join(lines[:30])
    (commands,) = fenced(top, "bash")
    assert [c.split("#")[0].strip() for c in commands.splitlines()] == ["make book", "make test"]
    assert "prints the path of index.html" in commands
    ci = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if line.startswith("make ")]
    assert ci == ["make test"] and all(c in top for c in ci)  # what CI runs, the README names verbatim
    for target in ("book", "test", "lab"):
        assert re.search(rf"^{target}:", (ROOT / "Makefile").read_text(), re.M), target


def test_the_readme_picture_is_the_teaser_the_project_draws():
    from PIL import Image

    from ppocma_viz import style
    from ppocma_viz.cli import build_parser

    text = MAIN.read_text()
    (target,) = re.findall(r"!\[[^\]]{40,}\]\(([^)]+)\)", text)  # one picture, with alt text that says what it shows
    command = f"ppocma-viz figure teaser --out {target}"
    assert f"`{command}`" in text  # the command that drew it
    args = build_parser().parse_args(command.split()[1:])
    assert (args.command, args.name, args.out) == ("figure", "teaser", target)
    image = Image.open(ROOT / target)
    # wider than tall: two rows of four panels and, under them, the distance/std panel over the seeds
    assert image.format == "PNG" and image.size[0] >= 1000 and 1.1 < image.size[0] / image.size[1] < 2.2
    colours = {tuple(c) for c in np.asarray(image.convert("RGB")).reshape(-1, 3)[::7]}
    for name in ("POSITIVE", "NEGATIVE", "MEAN"):  # the style's samples and policy mean are in it
        hex_ = getattr(style, name).lstrip("#")
        assert tuple(int(hex_[i:i + 2], 16) for i in (0, 2, 4)) in colours, name


def test_every_link_of_the_readme_leads_to_a_file():
    links = re.findall(r"\]\(([^)#]+)\)", MAIN.read_text())
    assert len(links) >= 10
    assert [link for link in links if "://" in link or not (ROOT / link).is_file()] == []
    assert {"book/reference/command_line.md", "book/reference/runs.md", "book/reference/sweeps.md",
            "book/reference/maintenance.md", "book/reference/api_algorithm.md", "book/results/README.md"} <= set(links)


def test_the_readme_says_where_the_algorithm_lives():
    text = section("Where the algorithm lives")
    files = re.findall(r"^\| `([^`]+)`(?:, `([^`]+)`)? \|", text, re.M)
    named = [f for pair in files for f in pair if f]
    assert "ppocma/agent.py" in named and all((ROOT / f).is_file() for f in named)
    assert all("/" not in f.removeprefix("ppocma/") for f in named)  # the top level: the algorithm only


def test_the_main_results_are_the_shipped_tables_words_and_numbers():
    """Each figure of the README's results paragraph is one that book/results/README.md's generated
    blocks hold (and test_the_results_readme_shows_the_shipped_runs_tables keeps those current)."""
    text = " ".join(section("Main results").split())
    blocks = RT.blocks()
    suite, humanoid, table1, fig4 = (" ".join(b.split()) for b in blocks)
    at_5m = {line.split(" | ")[0].lstrip("| ").split(",")[0]: line.split(" | ")[3]
             for line in blocks[1].splitlines()
             if line.startswith("| ") and "N 32000, minibatch" in line and "legacy" not in line}
    at_5m["sb3-ppo"] = next(line.split(" | ")[3] for line in blocks[1].splitlines() if line.startswith("| sb3-ppo"))
    assert at_5m == {"PPO-CMA-m": "4687 ± 152 (3)", "PPO": "496 ± 10 (2)", "sb3-ppo": "901 ± 168 (2)"}
    assert "PPO-CMA-m at N 32000 reaches 4687 ± 152 at 5M steps (3 seeds), against 496 ± 10 for the paper's PPO " \
           "and 901 ± 168 for Stable-Baselines3's tuned PPO (2 seeds each)" in text
    assert "above the paper's PPO, the bands of one std apart, on 5 of the 7 tasks" in text
    assert "Against the paper's PPO, over 7 tasks, it is above PPO's with the bands of one std apart on 5 tasks" in suite
    assert "every PPO-CMA-m cell with H of five or more scores above PPO's median cell, as in the paper" in text
    assert "every PPO-CMA-m cell with H of five or more scores above PPO's median cell, as in the paper" in fig4
    assert "do not rise with each component" in text and "do not rise with each component" in table1


def test_the_compare_output_in_the_readme_reads_as_it_says():
    """The README's `ppocma compare --seed 0` block, measured on one machine, and the shipped seed-0
    runs of the didactic study (another machine: the last digits differ, the reading does not)."""
    from ppocma.analysis.study import load_run
    from ppocma.config import METHODS

    (block,) = fenced(MAIN.read_text(), "text")
    assert block.startswith("$ ppocma compare --seed 0\nAfter 20 iterations (seed 0):")
    rows = {m: (float(d), float(s)) for m, d, s in re.findall(r"^\s*([\w-]+)\s+([\d.]+)\s+([\d.]+)$", block, re.M)}
    assert list(rows) == list(METHODS)
    shipped = {}
    for m in METHODS:
        _, run = load_run(ROOT / "book" / "results" / "didactic" / m / "quadratic-T20" / "seed-0.npz")
        shipped[m] = (float(run["distance"][-1]), float(np.mean(run["std"][-1])))
    for table in (rows, shipped):
        assert table["pg"][0] > 1.0  # PG walks away
        assert table["ppo"][0] > 5 * max(table["ppo-cma"][0], table["ppo-cma-m"][0])  # PPO stops short
        assert max(table["ppo-cma"][0], table["ppo-cma-m"][0]) < 0.02  # "within 0.02 of it"
    assert rows["pg-pos"] == pytest.approx(shipped["pg-pos"], abs=1e-4)
    assert rows["ppo-cma-m"] == pytest.approx(shipped["ppo-cma-m"], abs=1e-4)


@pytest.mark.slow
def test_the_python_example_runs_and_does_what_its_comments_say():
    (example,) = fenced(section("In Python"), "python")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        namespace: dict = {}
        exec(compile(example, "README.md", "exec"), namespace)
    K = namespace["trace"].meta["config"]["minibatch_steps"]
    assert namespace["trace"][0]["step_mean"].shape == (2 * K + 1, 1, 2)
    returns = [float(x) for x in out.getvalue().split()]
    assert len(returns) == 10 and all(np.isfinite(returns)) and returns[-1] > returns[0]


def test_the_results_readme_shows_the_shipped_runs_tables():
    assert RT.README == ROOT / "book" / "results" / "README.md"
    missing = RT.missing_from_readme()
    assert not missing, ("book/results/README.md's results tables differ from the shipped runs; "
                         "`python scripts/readme_tables.py --write` updates them:\n\n" + "\n\n".join(missing))


def test_a_number_that_drifts_is_caught_and_write_puts_it_back(tmp_path, monkeypatch):
    text = RT.README.read_text()
    made = RT.blocks()  # once: each call reads and bootstraps every shipped table (1.3 CPU s)
    suite, humanoid, table1, fig4 = made
    row = next(line for line in humanoid.splitlines() if line.startswith("| PPO-CMA-m, N 32000, minibatch 512"))
    drifted = text.replace(row, row.replace(" (3) |", " (4) |", 1))
    assert drifted != text and RT.missing_from_readme(drifted, made) == [humanoid]
    copy = tmp_path / "README.md"
    ant = next(line for line in suite.splitlines() if line.startswith("| Ant |"))
    copy.write_text(drifted.replace(ant, "| Ant | 1 | 2 | 3 |"))
    assert len(RT.missing_from_readme(copy.read_text(), made)) == 2
    suite_words = suite.split("\n\n")[-1]  # and so are the words under the suite's table
    assert suite_words.startswith("What the seeds support")
    assert all(f"{env.split('-')[0]} " in suite_words for env in RT.load_spec(RT.SPECS / "suite.toml").envs)
    flipped = suite_words.replace(" ahead by ", " behind by ", 1) if " ahead by " in suite_words else \
        suite_words.replace(" behind by ", " ahead by ", 1)
    assert RT.missing_from_readme(text.replace(suite_words, flipped), made) == [suite]
    verdict = humanoid.split("\n\n")[-1]  # the words under the Humanoid table are the data's too
    assert verdict.startswith("What the seeds support") and "against `sb3-ppo`" in verdict
    copy.write_text(copy.read_text().replace(verdict, verdict.replace("against `sb3-ppo`", "against CleanRL", 1)))
    assert humanoid in RT.missing_from_readme(copy.read_text(), made)
    monkeypatch.setattr(RT, "README", copy)
    RT.write_readme(made)
    assert copy.read_text() == text  # only the two blocks changed, the rest of the file as it was
    RT.write_readme(made)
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


def test_chapter_8_displays_the_suite_table_the_library_builds():
    """One builder for the suite's table (ppocma.analysis.tables.suite_markdown): chapter 8 calls it and
    builds no table of its own, and book/results/README.md's block holds what it returns."""
    chapter = (ROOT / "book" / "08_humanoid.md").read_text()
    assert "suite_markdown(" in chapter and '"| task | "' not in chapter
    from ppocma.analysis.tables import suite_markdown, suite_returns

    shipped = RT.shipped_runs(RT.RESULTS / "mujoco", [RT.SPECS / "suite.toml", RT.SPECS / "suite-sb3.toml"])
    suite = [p for s in shipped.values() for p in s["finished"]]
    table = suite_markdown(suite_returns(suite, 1e6, RT.comparison_window(suite)))  # as chapter 8 calls it
    assert table in RT.suite_block() and table in RT.README.read_text()
