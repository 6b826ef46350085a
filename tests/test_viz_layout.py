"""Small-multiples grids (one panel per task) stay readable in the book's text column: as wide as
the column at most, no panel narrower than the house minimum, and their text shown at 9 px or more
once the page has scaled the PNG to the column (ppocma_viz.style.shown_px)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

from ppocma_viz import style  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TASKS = ["Humanoid-v5", "Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Ant-v5", "InvertedPendulum-v5", "Reacher-v5"]


def _smallest_text_px(fig) -> float:
    """The smallest text of the figure's visible axes and legends, in CSS px on the page."""
    fig.canvas.draw()
    sizes = [t.get_fontsize() for ax in fig.axes if ax.get_visible()
             for t in [ax.title, ax.xaxis.label, ax.yaxis.label, *ax.get_xticklabels(), *ax.get_yticklabels()]
             if t.get_text()]
    sizes += [t.get_fontsize() for leg in fig.legends for t in leg.get_texts()]
    return style.shown_px(min(sizes), fig.get_figwidth())


def _check_grid(fig, panels: int) -> None:
    fig.canvas.draw()  # constrained layout places the axes on drawing
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == panels
    assert fig.get_figwidth() <= style.CONTENT_WIDTH + 1e-9
    widths = [ax.get_position().width * fig.get_figwidth() for ax in visible]
    assert min(widths) >= 1.0, f"a panel's plotting area is only {min(widths):.2f} in wide"
    assert _smallest_text_px(fig) >= 9.0


def test_grid_shape_fills_rows_and_keeps_panels_wide():
    assert style.grid_shape(7) == (3, 3)
    assert style.grid_shape(2) == (1, 2)
    assert style.grid_shape(7, min_width=1.6, max_cols=4) == (2, 4)
    assert style.grid_shape(1) == (1, 1)
    with pytest.raises(ValueError, match="at least one panel"):
        style.grid_shape(0)
    # what the column does to a wide grid: the old 12-inch, four-column curves showed 8 pt at 6.4 px
    assert style.shown_px(8, 12.0) < 7 < 10 < style.shown_px(8, style.CONTENT_WIDTH)


def test_task_scores_of_seven_tasks_are_a_readable_grid():
    from ppocma_viz.sensitivity import task_scores_figure

    rows = [{"env": t, "method": m, "status": "finished", "score": float(10 * i + s + (m == "ppo"))}
            for i, t in enumerate(TASKS) for m in ("ppo", "ppo-cma-m") for s in range(2)]
    fig = task_scores_figure(rows, methods=("ppo", "ppo-cma-m"))
    _check_grid(fig, len(TASKS))
    assert sum(len(line.get_xdata()) for ax in fig.axes for line in ax.lines) == len(rows)
    assert [ax.get_ylabel() for ax in fig.axes if ax.get_visible()].count("final score R") == 2  # left column


def test_learning_curves_of_the_shipped_suite_are_a_readable_grid_with_one_legend():
    from ppocma_viz.curves import curve_groups, learning_curves

    runs = sorted(p.parent for p in (ROOT / "book" / "results" / "mujoco").glob("*/progress.csv"))
    if len({p.name.rsplit("-v5", 1)[0] for p in runs}) < 2:
        pytest.fail("book/results/mujoco should ship runs of at least two tasks")
    groups = curve_groups(runs)
    fig = learning_curves(runs)
    _check_grid(fig, len(groups))
    assert len(fig.legends) == 1 and not any(ax.get_legend() for ax in fig.axes)
    names = {name for methods in groups.values() for name in methods}
    assert len(fig.legends[0].get_texts()) == len(names)
    # into given axes, each panel keeps its own legend (chapter 8's Reacher and Humanoid panels)
    import matplotlib.pyplot as plt

    _, ax = plt.subplots()
    learning_curves([r for r in runs if r.name.startswith("Reacher")], axes=[ax])
    assert ax.get_legend() is not None
    plt.close("all")
