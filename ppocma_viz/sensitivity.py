"""The paper's evaluation figures from a ``ppocma sweep`` results table: Fig. 4, Table 1, the per-task curves.

Everything here reads ``results.csv`` (one row per run; :func:`ppocma.sweep.read_results`) and,
for the curves, the run directories it names; the scores are :func:`ppocma.analysis.scores.cell_scores`
(the Appendix's normalisation, best cell 1, and the IQM with a stratified-bootstrap 95% interval).

- :func:`sensitivity_figure`: Fig. 4's heatmaps, PPO over N x epsilon and PPO-CMA over N x H.  Each
  cell shows its score and the width of its IQM interval.  Where the table has other settings too
  (say minibatch sizes), a cell shows the best of them, as the paper does ("We tested minibatch
  sizes 128, ..., 2048 and use the best performing ones").
- :func:`ablation_rows`, :func:`ablation_markdown`, :func:`ablation_figure`: Table 1 as rows, as a
  Markdown table and as bars (the IQM with its interval; the score is written beside each bar).
- :func:`task_curves_figure`: the Appendix's training curves per task, mean and std over seeds
  (:func:`ppocma_viz.curves.learning_curves` on the table's finished runs).
- :func:`task_scores_figure`: each task's final scores, a dot per run, from the table alone.

The numbers and the readings in words (:func:`fig4_verdict`, :func:`ablation_verdict`, :func:`scores`,
:func:`grid_scores`...) are analysis, computed in :mod:`ppocma.analysis.verdicts` and imported here by
their public names; every function takes the normalisation set as ``reference`` (see there).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ppocma.config import ABLATIONS
from ppocma.analysis.verdicts import (ABLATION_LABELS, FIG4_PANELS, PAPER_TABLE1_SCORES, ablation_verdict,
                                      fewest_seeds, fig4_per_task, fig4_per_task_words, fig4_verdict, grid_scores,
                                      scores, table_rows)
from ppocma.analysis import verdicts as _verdicts

from . import style

_SYMBOL = {"eps": "epsilon", "N": "N", "H": "H", "minibatch": "minibatch", "entropy": "w"}


def sensitivity_figure(results, panels: Sequence[tuple[str, str, str]] = FIG4_PANELS, reps: int = 2000,
                       reference=None):
    """Fig. 4: one heatmap per ``(method, x, y)`` panel, each cell its score (1 = the best cell of
    the whole table) and, below it as ``±``, half the width of its IQM's 95% interval; ``reference``
    is the normalisation set (:mod:`ppocma.analysis.verdicts`; None: the table's own runs)."""
    import matplotlib.pyplot as plt

    with style.apply_style():
        # the text column's width (style.CONTENT_WIDTH): wider, the page would shrink the cells' text
        fig, axes = plt.subplots(1, len(panels), figsize=(min(2.2 * len(panels) + 0.6, style.CONTENT_WIDTH), 2.9),
                                 squeeze=False, constrained_layout=True)
        for ax, (method, x, y) in zip(axes[0], panels):
            g = grid_scores(results, method, x, y, reps=reps, reference=reference)
            im = ax.imshow(g["score"], origin="lower", cmap=style.VALUE_CMAP, vmin=0, vmax=1, aspect="auto")
            for i in range(len(g["y"])):
                for j in range(len(g["x"])):
                    s, w = g["score"][i, j], g["width"][i, j]
                    if math.isfinite(s):
                        ax.text(j, i, f"{s:.2f}\n±{w / 2:.2f}", ha="center", va="center", fontsize=7,
                                color=style.PAPER if s < 0.6 else style.INK)
            ax.set_xticks(range(len(g["x"])), [f"{v:g}" for v in g["x"]])
            ax.set_yticks(range(len(g["y"])), [f"{v:g}" for v in g["y"]])
            ax.set_xlabel(_SYMBOL.get(x, x))
            ax.set_ylabel(_SYMBOL.get(y, y))
            ax.set_title(style.method_label(method))
        fig.colorbar(im, ax=list(axes[0]), shrink=0.8, label="normalised score (best = 1)")
    return fig


def fig4_per_task_markdown(per_task: Sequence[dict[str, Any]]) -> str:
    """:func:`fig4_per_task`'s rows as a Markdown table: a row per task with the weakest PPO-CMA-m cell
    of H >= 5, PPO's median and best cells, PPO's best epsilon at each N and whether the paper's
    reading holds on that task."""
    if not per_task:
        raise ValueError("no task to tabulate: fig4_per_task found no finished run")
    ns = per_task[0]["n"]
    if any(t["n"] != ns for t in per_task):
        raise ValueError(f"the tasks' PPO cells have different N values ({[t['n'] for t in per_task]}); "
                         "pass only tasks on which every cell has a finished seed")
    lines = ["| task | weakest PPO-CMA-m cell, H ≥ 5 | PPO's median cell | PPO's best cell | "
             "PPO's best epsilon at " + ", ".join(f"N {n:g}" for n in ns) + " | as in the paper |",
             "| --- | ---: | ---: | ---: | --- | --- |"]
    for t in per_task:
        lines.append(f"| {t['env']} | {t['weakest']:.2f} | {t['ppo_median']:.2f} | {t['ppo_best']:.2f} | "
                     + ", ".join(f"{e:g}" for e in t["best_eps"]) + f" | {'yes' if t['wide'] else 'no'} |")
    return "\n".join(lines)


FIG4_TABLE_HEAD = "| method | setting |"
"""How :func:`fig4_markdown`'s table starts (its N columns follow)."""


def fig4_markdown(results, panels: Sequence[tuple[str, str, str]] = FIG4_PANELS, reps: int = 2000,
                  labels: dict[str, str] | None = None, reference=None, beside=None) -> str:
    """The reduced Fig. 4 as one Markdown table: a row per method and setting (epsilon for PPO, H for
    PPO-CMA-m), a column per N, each cell its score (the best cell of the table 1) and, after ±, half
    its IQM interval's width, as :func:`sensitivity_figure` writes them.  ``labels`` names the methods
    (default: the presets' names, ``PPO`` and ``PPO-CMA-m``, as :func:`fig4_verdict` words them).
    ``reference`` is the normalisation set (None: the table's own runs); with ``beside`` (another
    set, rows), each cell also gives in brackets its score normalised over that one."""
    labels = {"ppo": "PPO", "ppo-cma-m": "PPO-CMA-m"} if labels is None else labels
    grids = [(method, y, grid_scores(results, method, x, y, reps=reps, reference=reference)) for method, x, y in panels]
    others = ([grid_scores(results, method, x, y, reps=reps, reference=beside) for method, x, y in panels]
              if beside is not None else [None] * len(grids))
    xs = sorted({v for _, _, g in grids for v in g["x"]})
    x_name = _SYMBOL.get(panels[0][1], panels[0][1])
    lines = [FIG4_TABLE_HEAD + "".join(f" {x_name} {v:g} |" for v in xs),
             "| --- | --- |" + " ---: |" * len(xs)]
    for (method, y, g), o in zip(grids, others):
        for i, v in enumerate(g["y"]):
            cells = []
            for x in xs:
                j = g["x"].index(x) if x in g["x"] else None
                s = np.nan if j is None else g["score"][i, j]
                cells.append("-" if not math.isfinite(s) else f"{s:.2f} ± {g['width'][i, j] / 2:.2f}"
                             + ("" if o is None else f" ({o['score'][i, j]:.2f})"))
            lines.append(f"| {labels.get(method, method)} | {_SYMBOL.get(y, y)} {v:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def ablation_rows(results, methods: Sequence[str] = ABLATIONS, reps: int = 2000, reference=None) -> list[dict[str, Any]]:
    """:func:`ppocma.analysis.verdicts.ablation_rows`, a method outside Table 1 named by its display
    name (:func:`ppocma_viz.style.method_label`)."""
    return _verdicts.ablation_rows(results, methods, reps=reps, reference=reference,
                                   labels={m: style.method_label(m) for m in methods})


ABLATION_TABLE_HEAD = ("| Algorithm version | Score | IQM [95% interval] | runs | the paper's score |\n"
                       "| --- | ---: | ---: | ---: | ---: |")
"""The header of :func:`ablation_markdown`'s table."""


def ablation_markdown(results, methods: Sequence[str] = ABLATIONS, reps: int = 2000, reference=None,
                      beside=None, beside_name: str = "the other set") -> str:
    """Table 1 as a Markdown table: version, score (the Appendix's normalisation over ``reference``,
    None: the table's own runs), IQM [95% interval], runs, and the paper's score
    (:data:`PAPER_TABLE1_SCORES`); with ``beside`` (another normalisation set, rows), two more
    columns give the score and IQM normalised over that one, headed with ``beside_name``."""
    rows = ablation_rows(results, methods, reps=reps, reference=reference)
    other = ablation_rows(results, methods, reps=reps, reference=beside) if beside is not None else None
    head = ABLATION_TABLE_HEAD.splitlines()
    if other is not None:
        head = [head[0] + f" Score over {beside_name} | IQM over {beside_name} |", head[1] + " ---: | ---: |"]
    lines = head
    for k, r in enumerate(rows):
        paper = PAPER_TABLE1_SCORES.get(r["method"])
        line = (f"| {r['label']} | {r['score']:.2f} | {r['iqm']:.2f} [{r['iqm_low']:.2f}, {r['iqm_high']:.2f}] "
                f"| {r['runs']} | {'-' if paper is None else f'{paper:.2f}'} |")
        if other is not None:
            o = other[k]
            line += f" {o['score']:.2f} | {o['iqm']:.2f} [{o['iqm_low']:.2f}, {o['iqm_high']:.2f}] |"
        lines.append(line)
    return "\n".join(lines)


def ablation_figure(results, methods: Sequence[str] = ABLATIONS, reps: int = 2000, reference=None):
    """Table 1 as bars: each version's IQM of normalised returns with its 95% stratified-bootstrap
    interval, its Appendix score written at the bar's end; ``reference`` is the normalisation set."""
    import matplotlib.pyplot as plt

    rows = ablation_rows(results, methods, reps=reps, reference=reference)
    with style.apply_style():
        fig, ax = plt.subplots(figsize=(6.0, 0.6 + 0.5 * len(rows)), constrained_layout=True)
        y = np.arange(len(rows))
        iqm = np.array([r["iqm"] for r in rows])
        err = np.array([[r["iqm"] - r["iqm_low"] for r in rows], [r["iqm_high"] - r["iqm"] for r in rows]])
        ax.barh(y, iqm, xerr=err, color=[style.method_color(r["method"]) for r in rows], capsize=3)
        for k, r in enumerate(rows):
            ax.text(r["iqm_high"] + 0.02, k, f"score {r['score']:.2f}", va="center", fontsize=8)
        ax.set_yticks(y, [r["label"] for r in rows])
        ax.set_xlim(0, 1.25)
        ax.set_xlabel("IQM of normalised returns (95% stratified-bootstrap interval)")
    return fig


def task_scores_figure(results, methods: Sequence[str] | None = None):
    """Each task's final scores R (the mean return of a run's last iteration), one dot per finished
    run, one column per method, a bar at the mean over its seeds: what the normalised scores start
    from, drawn from the results table alone (no run directory needed).

    The panels form a grid as wide as the book's text column (:data:`ppocma_viz.style.CONTENT_WIDTH`),
    up to four per row, so that seven tasks do not shrink to an unreadable strip."""
    import matplotlib.pyplot as plt

    rows, _ = table_rows(results)
    rows = [r for r in rows if r.get("status") == "finished" and isinstance(r.get("score"), (int, float))
            and math.isfinite(r["score"])]
    if not rows:
        raise ValueError("the results have no finished run with a score")
    envs = list(dict.fromkeys(r["env"] for r in rows))
    methods = list(methods) if methods else list(dict.fromkeys(r["method"] for r in rows))
    nrows, ncols = style.grid_shape(len(envs), min_width=1.6, max_cols=4)
    width = style.CONTENT_WIDTH if len(envs) > 2 else 1.2 + 1.6 * len(envs)
    with style.apply_style():
        fig, grid = plt.subplots(nrows, ncols, figsize=(width, 1.9 * nrows + 0.35), squeeze=False,
                                 constrained_layout=True)
        axes = grid.ravel()
        for ax in axes[len(envs):]:
            ax.set_visible(False)
        for p, (ax, env) in enumerate(zip(axes, envs)):
            for k, m in enumerate(methods):
                vals = [r["score"] for r in rows if r["env"] == env and r["method"] == m]
                if not vals:
                    continue
                colour = style.method_color(m)
                ax.plot([k] * len(vals), vals, "o", color=colour, ms=4, alpha=0.8,
                        label=style.method_label(m) if env == envs[0] else None)
                ax.hlines(float(np.mean(vals)), k - 0.3, k + 0.3, color=colour, lw=2)
            ax.set_xticks(range(len(methods)), ["" for _ in methods])
            ax.set_xlim(-0.6, len(methods) - 0.4)
            ax.set_title(env.replace("-v5", ""))
            if p % ncols == 0:
                ax.set_ylabel("final score R")
        fig.legend(loc="outside lower center", ncols=len(methods))
    return fig


def task_curves_figure(results, y: str = "mean_return", title: str | None = None):
    """The Appendix's training curves: one panel per task, one curve per method and setting, mean
    and std over seeds, from the run directories of the table's finished runs."""
    from .curves import learning_curves

    rows, base = table_rows(results)
    if base is None:
        raise ValueError("task_curves_figure needs the path of results.csv (the run directories sit beside it)")
    dirs = [base / r["run_dir"] for r in rows if r["status"] == "finished"]
    if not dirs:
        raise ValueError(f"{base}: the results have no finished run")
    return learning_curves(dirs, y=y, title=title)


__all__ = ["ABLATION_LABELS", "ABLATION_TABLE_HEAD", "FIG4_PANELS", "FIG4_TABLE_HEAD", "PAPER_TABLE1_SCORES", "ablation_figure",
           "ablation_markdown", "ablation_rows", "ablation_verdict", "fewest_seeds", "fig4_markdown", "fig4_per_task",
           "fig4_per_task_markdown", "fig4_per_task_words", "fig4_verdict", "grid_scores", "scores", "sensitivity_figure",
           "table_rows", "task_curves_figure", "task_scores_figure"]
