"""Fig. 4, Table 1 and the per-task curves from a results table of real (tiny) quadratic runs, made
without Ray by the function a sweep's worker calls."""

from __future__ import annotations

import pytest

from ppocma import sweep as S
from ppocma.sweep.results import result_row
from ppocma.sweep import driver as D

pytestmark = pytest.mark.slow  # the module's fixture trains 32 quadratic runs, once in each xdist worker

SPEC = {"envs": ["ppocma/Quadratic-v0"],
        "methods": ["ppo", "ppo-cma-m", "ablation-no-mirror-no-history-no-rankmu", "ablation-no-mirror-no-history",
                    "ablation-no-mirror"],
        "seeds": 2, "steps": 64, "grid": {"N": [16, 32], "K": 5, "H": [1, 5], "ppo": {"eps": [0.05, 0.2]}}}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    spec = S.parse_spec(SPEC, "<test>")
    rows = []
    for run in spec.runs():
        D._train(run, out / run.name)
        rows.append(result_row(run, out, "finished"))
    S.write_results(out / S.RESULTS, rows)
    return out / S.RESULTS


def test_fig4_grid_scores(results):
    from ppocma_viz import sensitivity as V

    g = V.grid_scores(results, "ppo", "N", "eps", reps=100)
    assert g["x"] == [16, 32] and g["y"] == [0.05, 0.2] and g["score"].shape == (2, 2)
    g = V.grid_scores(results, "ppo-cma-m", "N", "H", reps=100)
    assert g["y"] == [1, 5] and (g["width"] >= 0).all()
    cells = V.scores(results, reps=100)
    assert max(c["score"] for c in cells.values()) == 1.0
    with pytest.raises(ValueError, match="no setting 'H'"):
        V.grid_scores(results, "ppo", "N", "H")
    rows = S.read_results(results)
    assert V.fewest_seeds(rows) == 2 and V.fewest_seeds([]) == 0
    assert V.fewest_seeds(rows[1:]) == 1  # the first cell lost a seed
    assert V.fewest_seeds([dict(rows[0], status="failed")] + rows[1:]) == 1  # a failed run is no seed


def test_figures_and_table1(results, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from ppocma_viz import sensitivity as V
    from ppocma_viz.cli import main

    rows = V.ablation_rows(results, reps=100)
    assert [r["method"] for r in rows][-1] == "ppo-cma-m" and all(r["runs"] == 2 for r in rows)
    assert all(r["iqm_low"] <= r["iqm"] <= r["iqm_high"] for r in rows)
    md = V.ablation_markdown(results, reps=100)
    assert md.count("\n") == 5 and "Full PPO-CMA" in md and md.splitlines()[-1].endswith("| 1.00 |")  # the paper's
    from ppocma_viz import style

    fig = V.sensitivity_figure(results, reps=100)  # three heatmaps in the text column, cell text readable
    assert fig.get_figwidth() <= style.CONTENT_WIDTH and style.shown_px(7, fig.get_figwidth()) >= 9
    for name in ("sensitivity", "ablation", "task-curves"):
        out = tmp_path / f"{name}.png"
        assert main(["figure", name, "--results", str(results), "--out", str(out)]) == 0
        assert out.read_bytes()[:4] == b"\x89PNG"
    assert main(["figure", "ablation", "--out", str(tmp_path / "x.png")]) == 2  # --results is needed


def test_task_scores_figure_draws_a_dot_per_finished_run(results):
    import matplotlib

    matplotlib.use("Agg")
    from ppocma_viz import sensitivity as V

    rows = S.read_results(results)
    rows[0]["status"] = "pending"   # a run still training is not drawn
    fig = V.task_scores_figure(rows, methods=["ppo", "ppo-cma-m"])
    (ax,) = fig.axes
    dots = sum(len(line.get_xdata()) for line in ax.lines)
    assert dots == sum(r["status"] == "finished" and r["method"] in ("ppo", "ppo-cma-m") for r in rows)
    assert ax.get_title() == "ppocma/Quadratic-v0"
    with pytest.raises(ValueError, match="no finished run"):
        V.task_scores_figure([dict(r, status="pending") for r in rows])


def _chapter_cell(marker: str) -> str:
    """The source of chapter 10's code cell that contains ``marker``, without its figure options."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "book" / "10_sensitivity.md").read_text()
    cell = next(c for c in re.findall(r"```\{code-cell\} ipython3\n(.*?)```", text, re.S) if marker in c)
    return cell.split("---\n", 2)[2] if cell.startswith("---") else cell


def test_chapter_10_reads_table1_and_fig4_from_a_partial_table(results):
    """Chapter 10's MuJoCo cells on a table where only some tasks have every cell (what the shipped
    sweeps hold while they run): the verdicts name the tasks and seeds they stand on and the
    intervals, and nothing fails.  The shipped data does not reach these branches yet."""
    from pathlib import Path

    import numpy as np

    from ppocma.analysis.scores import some_of
    from ppocma_viz import sensitivity as V

    rows = S.read_results(results)
    glued = {}
    from ppocma.analysis import verdicts as A

    ns = {"S": S, "V": V, "A": A, "np": np, "some_of": some_of, "tables": {"mujoco": rows}, "PAPER_SET": A.paper_set(rows), "SPECS": Path(__file__).resolve().parents[1] / "book" / "results" / "specs",
          "Markdown": str, "display": lambda *a, **k: None, "command": lambda name: f"ppocma sweep {name}",
          "glue": lambda key, value, display=False: glued.__setitem__(key, value),
          "cov": {"table1": {"envs": ["InvertedPendulum-v5"], "envs_rows": rows, "finished": rows, "runs": 56},
                  "fig4-reduced": {"envs": ["Hopper-v5"], "envs_rows": rows, "finished": rows, "runs": 108}}}
    exec(_chapter_cell("t1 = cov"), ns)
    exec(_chapter_cell("f4 = cov"), ns)
    assert "on 1 of the spec's 7 tasks (InvertedPendulum), with at least 2 seed(s) per cell" in glued["t1_verdict"]
    assert "of the 3 neighbouring pairs of versions do not overlap" in glued["t1_verdict"]
    assert glued["t1_verdict"].startswith(("the scores rise", "the scores do not rise"))
    assert ("the best version is " in glued["t1_verdict"]) != ("so these seeds do not single out a best version"
                                                                in glued["t1_verdict"])
    assert "normalised over the ablation's own " in glued["t1_verdict"]   # the other normalisation set, beside
    assert "normalised over the grid's own " in glued["f4_verdict"]
    assert "on 1 of the spec's 3 tasks (Hopper), with at least 2 seed(s) per cell: the weakest of those cells" in glued["f4_verdict"]
    assert glued["f4_interaction"].startswith(("PPO's best epsilon", "PPO's highest-scoring epsilon"))
    assert glued["f4_history"].startswith("PPO-CMA-m's best cell with H of five or more")
    exec(_chapter_cell("f4_tasks = "), ns)  # the task-by-task reading, of the rows' one task
    assert glued["f4_per_task"].startswith("only ppocma/Quadratic has every cell, so the reading task by task")


def test_fig4_verdict_and_markdown_read_the_grids(results):
    """fig4_verdict's two claims are the grids' numbers; fig4_markdown shows every cell of both."""
    import numpy as np

    from ppocma_viz import sensitivity as V

    g_ppo = V.grid_scores(results, "ppo", "N", "eps", reps=100)
    g_cma = V.grid_scores(results, "ppo-cma-m", "N", "H", reps=100)
    w = V.fig4_verdict(results, "on the quadratic", reps=100)
    assert w["wide"] == (np.nanmin(g_cma["score"][[1]]) > np.nanmedian(g_ppo["score"]))  # H 5 is row 1
    j = int(np.nanargmin(g_cma["score"][1]))                              # the weakest cell of H 5
    order = sorted((g_ppo["score"][i, k], i, k) for i in range(2) for k in range(2))
    _, mi, mk = order[len(order) // 2]                                     # PPO's median cell (upper middle)
    told = g_cma["high"][1, j] < g_ppo["low"][mi, mk] or g_ppo["high"][mi, mk] < g_cma["low"][1, j]
    assert w["wide_apart"] == (w["wide"] and told)
    assert w["verdict"].startswith("the weakest PPO-CMA-m cell" if not told else "every " if w["wide"] else "not every ")
    assert ", on the quadratic: " in w["verdict"]
    assert f"the weakest of those cells scores {np.nanmin(g_cma['score'][[1]]):.2f}" in w["verdict"]
    assert f"PPO's median cell {np.nanmedian(g_ppo['score']):.2f}" in w["verdict"]
    assert w["best_eps"] == [g_ppo["y"][int(np.argmax(g_ppo["score"][:, j]))] for j in range(2)]
    assert w["interaction"].count(" at N = ") == 2
    long, short = np.nanmax(g_cma["score"][[1]], axis=0), g_cma["score"][0]   # H 5 and H 1 at each N
    assert w["history"].startswith("PPO-CMA-m's best cell with H of five or more against its best with a shorter")
    lo, hi = g_cma["low"], g_cma["high"]
    for j, n in enumerate(g_cma["x"]):
        assert f"{long[j]:.2f} (IQM {g_cma['iqm'][1, j]:.2f} [{lo[1, j]:.2f}, {hi[1, j]:.2f}]) against {short[j]:.2f}" in w["history"]
        overlap = not (hi[1, j] < lo[0, j] or hi[0, j] < lo[1, j])
        assert w["history_at"][j] == ("within" if overlap else "ahead" if long[j] > short[j] else "behind")
    if "within" in w["history_at"]:
        assert "the two lie within overlapping intervals, which these seeds do not tell apart" in w["history"]
    only_long = [r for r in S.read_results(results) if not (r["method"] == "ppo-cma-m" and r["H"] == 1)]
    assert V.fig4_verdict(only_long, "x", reps=50)["history"] is None   # no shorter history to compare
    md = V.fig4_markdown(results, reps=100).splitlines()
    assert md[0] == "| method | setting | N 16 | N 32 |" and len(md) == 2 + 2 + 2
    assert md[2].startswith("| PPO | epsilon 0.05 | ") and md[-1].startswith("| PPO-CMA-m | H 5 | ")
    assert f"{g_cma['score'][1, 1]:.2f} ± {g_cma['width'][1, 1] / 2:.2f}" in md[-1]
    rows = [r for r in S.read_results(results) if not (r["method"] == "ppo-cma-m" and r["H"] == 5)]
    with pytest.raises(ValueError, match="no H of five or more"):
        V.fig4_verdict(rows, "x", reps=100)


def test_fig4_per_task_reads_each_task_on_its_own(results):
    """Each task's reading is fig4_verdict on that task alone: a second task whose returns are the
    first's negated (every ranking reversed) neither moves the first task's numbers nor hides its own
    reading, which the average over both would."""
    import numpy as np

    from ppocma_viz import sensitivity as V

    rows = S.read_results(results)
    flipped = [dict(r, env="ppocma/Flipped-v0", score=-r["score"]) for r in rows]
    per_task = V.fig4_per_task(rows + flipped, reps=50)
    assert [t["env"] for t in per_task] == ["ppocma/Quadratic-v0", "ppocma/Flipped-v0"]
    alone = V.fig4_verdict(rows, "alone", reps=50)
    assert {k: per_task[0][k] for k in ("wide", "weakest", "ppo_median", "ppo_best", "n", "best_eps")} == \
        {k: alone[k] for k in ("wide", "weakest", "ppo_median", "ppo_best", "n", "best_eps")}
    g = V.grid_scores(rows, "ppo", "N", "eps", reps=50)
    worst_eps = [g["y"][int(np.nanargmin(g["score"][:, j]))] for j in range(len(g["x"]))]
    assert per_task[1]["best_eps"] == worst_eps  # the reversed task's best epsilon is the first's worst
    assert per_task[1]["wide"] != per_task[0]["wide"]
    md = V.fig4_per_task_markdown(per_task).splitlines()
    assert md[0].startswith("| task |") and "N 16, N 32" in md[0] and len(md) == 4
    assert md[2].startswith("| ppocma/Quadratic-v0 | ") and md[2].endswith(("| yes |" if alone["wide"] else "| no |"))
    assert f"| {alone['weakest']:.2f} | {alone['ppo_median']:.2f} | {alone['ppo_best']:.2f} |" in md[2]
    words = V.fig4_per_task_words(per_task)
    held = "ppocma/Quadratic" if alone["wide"] else "ppocma/Flipped"
    assert words.startswith("task by task, each scored on its own (its best cell 1), the reading holds on 1 of the 2 tasks")
    assert f"({held})" in words and words.count(" and not on ") == 1
    assert V.fig4_per_task_words(per_task[:1]).startswith("only ppocma/Quadratic has every cell")
    assert V.fig4_per_task_words([]).startswith("no task")
    with pytest.raises(ValueError, match="different N values"):
        V.fig4_per_task_markdown([per_task[0], dict(per_task[1], n=[16])])
    with pytest.raises(ValueError, match="no task"):
        V.fig4_per_task_markdown([])
