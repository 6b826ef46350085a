"""Fig. 4, Table 1 and the per-task curves from a results table of real (tiny) quadratic runs, made
without Ray by the function a sweep's worker calls."""

from __future__ import annotations

import pytest

from ppocma import sweep as S

SPEC = {"envs": ["ppocma/Quadratic-v0"],
        "methods": ["ppo", "ppo-cma-m", "ablation-no-mirror-no-history-no-rankmu", "ablation-no-mirror-no-history",
                    "ablation-no-mirror"],
        "seeds": 2, "steps": 64, "grid": {"N": [16, 32], "K": 5, "H": [1, 3], "ppo": {"eps": [0.05, 0.2]}}}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    spec = S.parse_spec(SPEC, "<test>")
    rows = []
    for run in spec.runs():
        S._train(run, out / run.name)
        rows.append(S._row(run, out, "finished"))
    S.write_results(out / S.RESULTS, rows)
    return out / S.RESULTS


def test_fig4_grid_scores(results):
    from ppocma_viz import sensitivity as V

    g = V.grid_scores(results, "ppo", "N", "eps", reps=100)
    assert g["x"] == [16, 32] and g["y"] == [0.05, 0.2] and g["score"].shape == (2, 2)
    g = V.grid_scores(results, "ppo-cma-m", "N", "H", reps=100)
    assert g["y"] == [1, 3] and (g["width"] >= 0).all()
    cells = V.scores(results, reps=100)
    assert max(c["score"] for c in cells.values()) == 1.0
    with pytest.raises(ValueError, match="no setting 'H'"):
        V.grid_scores(results, "ppo", "N", "H")


def test_figures_and_table1(results, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from ppocma_viz import sensitivity as V
    from ppocma_viz.cli import main

    rows = V.ablation_rows(results, reps=100)
    assert [r["method"] for r in rows][-1] == "ppo-cma-m" and all(r["runs"] == 2 for r in rows)
    assert all(r["iqm_low"] <= r["iqm"] <= r["iqm_high"] for r in rows)
    md = V.ablation_markdown(results, reps=100)
    assert md.count("\n") == 5 and "Full PPO-CMA" in md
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
