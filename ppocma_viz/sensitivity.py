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
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ppocma.config import ABLATIONS
from ppocma.analysis.scores import cell_scores, some_of
from ppocma.sweep import read_results
from ppocma.runs import train_options

from . import style

FIG4_PANELS = (("ppo", "N", "eps"), ("ppo-cma-m", "N", "H"))
"""Fig. 4's two panels: (method, x setting, y setting)."""

ABLATION_LABELS = {
    "ablation-no-mirror-no-history-no-rankmu": "No mirroring, no evolution path, no rank-mu",
    "ablation-no-mirror-no-history": "No mirroring, no evolution path heuristic",
    "ablation-no-mirror": "No mirroring of negative-advantage actions",
    "ppo-cma-m": "Full PPO-CMA",
}
"""Table 1's row names."""

PAPER_TABLE1_SCORES = {
    "ablation-no-mirror-no-history-no-rankmu": 0.57,
    "ablation-no-mirror-no-history": 0.71,
    "ablation-no-mirror": 0.82,
    "ppo-cma-m": 1.0,
}
"""The paper's Table 1: each version's normalised score over its nine Roboschool tasks (5 seeds)."""

_SYMBOL = {"eps": "epsilon", "N": "N", "H": "H", "minibatch": "minibatch", "entropy": "w"}


def _rows(results) -> tuple[list[dict[str, Any]], Path | None]:
    if isinstance(results, (str, os.PathLike)):
        path = Path(results)
        return read_results(path), (path if path.is_dir() else path.parent)
    return list(results), None


def _cell_keys(rows: Sequence[dict[str, Any]]) -> tuple[str, ...]:
    return ("method",) + tuple(k for k in sorted(train_options()) if rows and k in rows[0])


def fewest_seeds(results) -> int:
    """The fewest finished seeds that any cell (method and settings) has on any task of a results
    table (path or rows): what a claim over its scores stands on.  0 for a table with no finished run."""
    rows = [r for r in _rows(results)[0] if r.get("status", "finished") == "finished"]
    keys = _cell_keys(rows)
    count: dict[tuple, int] = {}
    for r in rows:
        cell = (r["env"],) + tuple(r.get(k, "") for k in keys)
        count[cell] = count.get(cell, 0) + 1
    return min(count.values(), default=0)


def scores(results, reps: int = 2000, seed: int = 0) -> dict[tuple, dict[str, Any]]:
    """Every cell's score of a results table (path or rows), keyed by ``(method, setting, ...)``
    over the setting columns of :func:`ppocma.runs.train_options`; ``"settings"`` in each value
    gives them by name."""
    rows, _ = _rows(results)
    keys = _cell_keys(rows)
    cells = cell_scores(rows, keys, reps=reps, seed=seed)
    for key, c in cells.items():
        c["settings"] = dict(zip(keys, key))
    return cells


def grid_scores(results, method: str, x: str, y: str, reps: int = 2000) -> dict[str, Any]:
    """``{"x": values, "y": values, "score": 2-D array [y, x], "width": IQM interval widths}`` of
    ``method``'s cells over settings ``x`` and ``y`` (the best cell where other settings vary)."""
    cells = [c for c in scores(results, reps=reps).values() if c["settings"]["method"] == method]
    if not cells:
        raise ValueError(f"the results have no finished run of {method!r}")
    for k in (x, y):
        if all(c["settings"].get(k, "") == "" for c in cells):
            raise ValueError(f"the results' {method} runs have no setting {k!r}")
    xs = sorted({c["settings"][x] for c in cells})
    ys = sorted({c["settings"][y] for c in cells})
    score = np.full((len(ys), len(xs)), np.nan)
    width = np.full_like(score, np.nan)
    for c in cells:
        i, j = ys.index(c["settings"][y]), xs.index(c["settings"][x])
        if not score[i, j] >= c["score"]:  # NaN or a better cell
            score[i, j] = c["score"]
            width[i, j] = c["iqm_high"] - c["iqm_low"]
    return {"x": xs, "y": ys, "score": score, "width": width}


def sensitivity_figure(results, panels: Sequence[tuple[str, str, str]] = FIG4_PANELS, reps: int = 2000):
    """Fig. 4: one heatmap per ``(method, x, y)`` panel, each cell its score (1 = the best cell of
    the whole table) and, below it as ``±``, half the width of its IQM's 95% interval."""
    import matplotlib.pyplot as plt

    with style.apply_style():
        # the text column's width (style.CONTENT_WIDTH): wider, the page would shrink the cells' text
        fig, axes = plt.subplots(1, len(panels), figsize=(min(2.2 * len(panels) + 0.6, style.CONTENT_WIDTH), 2.9),
                                 squeeze=False, constrained_layout=True)
        for ax, (method, x, y) in zip(axes[0], panels):
            g = grid_scores(results, method, x, y, reps=reps)
            im = ax.imshow(g["score"], origin="lower", cmap="viridis", vmin=0, vmax=1, aspect="auto")
            for i in range(len(g["y"])):
                for j in range(len(g["x"])):
                    s, w = g["score"][i, j], g["width"][i, j]
                    if math.isfinite(s):
                        ax.text(j, i, f"{s:.2f}\n±{w / 2:.2f}", ha="center", va="center", fontsize=7,
                                color="white" if s < 0.6 else "black")
            ax.set_xticks(range(len(g["x"])), [f"{v:g}" for v in g["x"]])
            ax.set_yticks(range(len(g["y"])), [f"{v:g}" for v in g["y"]])
            ax.set_xlabel(_SYMBOL.get(x, x))
            ax.set_ylabel(_SYMBOL.get(y, y))
            ax.set_title(style.method_label(method))
        fig.colorbar(im, ax=list(axes[0]), shrink=0.8, label="normalised score (best = 1)")
    return fig


def fig4_verdict(results, basis: str, reps: int = 2000) -> dict[str, Any]:
    """The reduced Fig. 4 in words, against the paper's two claims about it (Sec. 6.1): PPO-CMA is good
    over a wide range with H of five or more, and PPO needs N and epsilon tuned together.

    Returns ``{"wide": whether every PPO-CMA-m cell with H >= 5 scores above PPO's median cell,
    "weakest", "ppo_median", "ppo_best": those three scores, "n": PPO's values of N, "best_eps": its
    best epsilon at each, "verdict", "interaction": both in words, "history": at which N the best
    PPO-CMA-m cell with H >= 5 beats the best with a shorter history, in words (None without H < 5)}``;
    ``basis`` says what they stand on.  Chapter 10 and ``book/results/README.md`` say it so."""
    g_ppo = grid_scores(results, "ppo", "N", "eps", reps=reps)
    g_cma = grid_scores(results, "ppo-cma-m", "N", "H", reps=reps)
    high_h = [i for i, h in enumerate(g_cma["y"]) if h >= 5]
    if not high_h:
        raise ValueError(f"the results' ppo-cma-m runs have no H of five or more (H: {g_cma['y']})")
    sub = g_cma["score"][high_h]
    weakest = np.unravel_index(int(np.nanargmin(sub)), sub.shape)
    median = float(np.nanmedian(g_ppo["score"]))
    wide = bool(np.nanmin(sub) > median)
    best_i = [int(np.nanargmax(g_ppo["score"][:, j])) for j in range(len(g_ppo["x"]))]
    best_eps = [g_ppo["y"][i] for i in best_i]
    verdict = ("every PPO-CMA-m cell with H of five or more scores above PPO's median cell, as in the paper"
               if wide else "not every PPO-CMA-m cell with H of five or more scores above PPO's median cell, "
               "unlike the paper") + (
        f", {basis}: the weakest of those cells scores {np.nanmin(sub):.2f} (N = {g_cma['x'][weakest[1]]:g}, "
        f"H = {g_cma['y'][high_h[weakest[0]]]:g}), PPO's median cell {median:.2f} and its best "
        f"{np.nanmax(g_ppo['score']):.2f}")
    interaction = ("PPO's best epsilon changes with N (" if len(set(best_eps)) > 1 else
                   "PPO's best epsilon is the same at every N (") + "; ".join(
        f"{e:g} at N = {n:g}, scoring {g_ppo['score'][i, j]:.2f}"
        for j, (n, e, i) in enumerate(zip(g_ppo["x"], best_eps, best_i))) + ")"
    low_h = [i for i, h in enumerate(g_cma["y"]) if h < 5]
    history = None
    if low_h:
        pairs = [(n, float(np.nanmax(sub[:, j])), float(np.nanmax(g_cma["score"][low_h, j])))
                 for j, n in enumerate(g_cma["x"])]
        ahead = [f"{n:g}" for n, long, short in pairs if long > short]
        history = ("PPO-CMA-m's best cell with H of five or more against its best with a shorter history: "
                   + ", ".join(f"{long:.2f} against {short:.2f} at N = {n:g}" for n, long, short in pairs)
                   + ("; the longer history is ahead at every N" if len(ahead) == len(pairs) else
                      "; the longer history is ahead at no N" if not ahead else
                      f"; the longer history is ahead at N = {', '.join(ahead)} only"))
    return {"wide": wide, "weakest": float(np.nanmin(sub)), "ppo_median": median,
            "ppo_best": float(np.nanmax(g_ppo["score"])), "n": list(g_ppo["x"]), "best_eps": best_eps,
            "verdict": verdict, "interaction": interaction, "history": history}


def fig4_per_task(results, reps: int = 200) -> list[dict[str, Any]]:
    """:func:`fig4_verdict` on each task of a results table alone, in the table's order of tasks:
    ``[{"env", "wide", "weakest", "ppo_median", "ppo_best", "n", "best_eps"}]``.  Each task's scores are
    normalised over that task's cells only (its best cell 1), so a task on which the average's reading
    does not hold shows here.  Pass only tasks on which every cell has a finished seed.  ``reps`` sets
    only the bootstrap of the intervals, which these rows leave out."""
    rows, _ = _rows(results)
    rows = [r for r in rows if r.get("status", "finished") == "finished"]
    envs = list(dict.fromkeys(r["env"] for r in rows))
    keep = ("wide", "weakest", "ppo_median", "ppo_best", "n", "best_eps")
    out = []
    for env in envs:
        w = fig4_verdict([r for r in rows if r["env"] == env], env, reps=reps)
        out.append({"env": env, **{k: w[k] for k in keep}})
    return out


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


def fig4_per_task_words(per_task: Sequence[dict[str, Any]]) -> str:
    """:func:`fig4_per_task`'s rows in words: on how many tasks, each normalised alone, every
    PPO-CMA-m cell with H >= 5 scores above PPO's median cell, and which.  Chapter 10 and ``book/results/README.md``
    say it so."""
    def name(t):
        return t["env"].split("-")[0]

    held, missed = [name(t) for t in per_task if t["wide"]], [name(t) for t in per_task if not t["wide"]]
    if not per_task:
        return "no task has a finished run of every cell yet, so there is no task to read on its own"
    if len(per_task) == 1:
        return (f"only {name(per_task[0])} has every cell, so the reading task by task is the one above "
                f"({'it holds' if held else 'it does not hold'} there)")
    return (f"task by task, each normalised over its own cells, the reading holds on "
            f"{some_of(len(held), len(per_task), 'tasks')}" + (f" ({', '.join(held)})" if held else "")
            + (f" and not on {', '.join(missed)}" if missed else ""))


FIG4_TABLE_HEAD = "| method | setting |"
"""How :func:`fig4_markdown`'s table starts (its N columns follow)."""


def fig4_markdown(results, panels: Sequence[tuple[str, str, str]] = FIG4_PANELS, reps: int = 2000,
                  labels: dict[str, str] | None = None) -> str:
    """The reduced Fig. 4 as one Markdown table: a row per method and setting (epsilon for PPO, H for
    PPO-CMA-m), a column per N, each cell its score (the best cell of the table 1) and, after ±, half
    its IQM interval's width, as :func:`sensitivity_figure` writes them.  ``labels`` names the methods
    (default: the presets' names, ``PPO`` and ``PPO-CMA-m``, as :func:`fig4_verdict` words them)."""
    labels = {"ppo": "PPO", "ppo-cma-m": "PPO-CMA-m"} if labels is None else labels
    grids = [(method, y, grid_scores(results, method, x, y, reps=reps)) for method, x, y in panels]
    xs = sorted({v for _, _, g in grids for v in g["x"]})
    x_name = _SYMBOL.get(panels[0][1], panels[0][1])
    lines = [FIG4_TABLE_HEAD + "".join(f" {x_name} {v:g} |" for v in xs),
             "| --- | --- |" + " ---: |" * len(xs)]
    for method, y, g in grids:
        for i, v in enumerate(g["y"]):
            cells = []
            for x in xs:
                j = g["x"].index(x) if x in g["x"] else None
                s = np.nan if j is None else g["score"][i, j]
                cells.append("-" if not math.isfinite(s) else f"{s:.2f} ± {g['width'][i, j] / 2:.2f}")
            lines.append(f"| {labels.get(method, method)} | {_SYMBOL.get(y, y)} {v:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def ablation_rows(results, methods: Sequence[str] = ABLATIONS, reps: int = 2000) -> list[dict[str, Any]]:
    """Table 1's rows: ``{"method", "label", "score", "iqm", "iqm_low", "iqm_high", "runs", "tasks"}``
    for each method (its best cell where a method has several)."""
    cells = scores(results, reps=reps)
    out = []
    for m in methods:
        mine = [c for c in cells.values() if c["settings"]["method"] == m]
        if not mine:
            raise ValueError(f"the results have no finished run of {m!r}")
        best = max(mine, key=lambda c: c["score"])
        out.append({"method": m, "label": ABLATION_LABELS.get(m, style.method_label(m)),
                    **{k: best[k] for k in ("score", "iqm", "iqm_low", "iqm_high", "runs", "tasks")}})
    return out


ABLATION_TABLE_HEAD = ("| Algorithm version | Score | IQM [95% interval] | runs | the paper's score |\n"
                       "| --- | ---: | ---: | ---: | ---: |")
"""The header of :func:`ablation_markdown`'s table."""


def ablation_markdown(results, methods: Sequence[str] = ABLATIONS, reps: int = 2000) -> str:
    """Table 1 as a Markdown table: version, score (the Appendix's normalisation), IQM [95% interval],
    runs, and the paper's score (:data:`PAPER_TABLE1_SCORES`)."""
    lines = ABLATION_TABLE_HEAD.splitlines()
    for r in ablation_rows(results, methods, reps=reps):
        paper = PAPER_TABLE1_SCORES.get(r["method"])
        lines.append(f"| {r['label']} | {r['score']:.2f} | {r['iqm']:.2f} [{r['iqm_low']:.2f}, {r['iqm_high']:.2f}] "
                     f"| {r['runs']} | {'-' if paper is None else f'{paper:.2f}'} |")
    return "\n".join(lines)


def ablation_verdict(rows: Sequence[dict[str, Any]], basis: str) -> str:
    """Table 1 in words, from :func:`ablation_rows` (from everything off to full PPO-CMA): whether
    each component raises the score as in the paper, ``basis`` (what it stands on), the best version
    and how many neighbouring pairs' 95% IQM intervals are apart.  Chapter 10 and
    ``book/results/README.md`` say it so."""
    ordered = all(x["score"] < y["score"] for x, y in zip(rows, rows[1:]))
    apart = [(x, y) for x, y in zip(rows, rows[1:]) if x["iqm_high"] < y["iqm_low"] or y["iqm_high"] < x["iqm_low"]]
    best = max(rows, key=lambda r: r["score"])
    which = "" if not apart else " (" + "; ".join(f"{x['label']} against {y['label']}" for x, y in apart) + ")"
    return (("the scores rise with each component, as in the paper" if ordered else
             "the scores do not rise with each component as they do in the paper")
            + f", {basis}; the best version is {best['label']} (IQM {best['iqm']:.2f}), and the 95% intervals of "
            f"{len(apart)} of the {len(rows) - 1} neighbouring pairs of versions do not overlap{which}")


def ablation_figure(results, methods: Sequence[str] = ABLATIONS, reps: int = 2000):
    """Table 1 as bars: each version's IQM of normalised returns with its 95% stratified-bootstrap
    interval, its Appendix score written at the bar's end."""
    import matplotlib.pyplot as plt

    rows = ablation_rows(results, methods, reps=reps)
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

    rows, _ = _rows(results)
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

    rows, base = _rows(results)
    if base is None:
        raise ValueError("task_curves_figure needs the path of results.csv (the run directories sit beside it)")
    dirs = [base / r["run_dir"] for r in rows if r["status"] == "finished"]
    if not dirs:
        raise ValueError(f"{base}: the results have no finished run")
    return learning_curves(dirs, y=y, title=title)


__all__ = ["ABLATION_LABELS", "FIG4_PANELS", "ablation_figure", "ablation_markdown", "ablation_rows", "ablation_verdict", "ABLATION_TABLE_HEAD", "PAPER_TABLE1_SCORES",
           "fewest_seeds", "grid_scores", "scores", "sensitivity_figure", "task_curves_figure", "task_scores_figure"]
