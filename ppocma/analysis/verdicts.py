"""The paper's evaluation read in words from a ``ppocma sweep`` results table: Table 1 and Fig. 4.

Everything here is computed from ``results.csv`` rows (:func:`ppocma.sweep.read_results`), with the
scores of :func:`ppocma.analysis.scores.cell_scores`; ``ppocma_viz.sensitivity`` draws the same
numbers and book/results/README.md and the sensitivity chapter print these words.

**The normalisation set.**  A score normalises each run's return R by the smallest and largest R of
its task over a set of runs.  The Appendix takes them "over all training runs and tested
hyperparameters", so the primary set here is :func:`paper_set`: every finished run of our methods on
the task in the shipped table (Table 1's, Fig. 4's and the suite's runs alike), not only the runs of
the table being scored.  Every function takes it as ``reference`` (rows; None normalises over the
table's own rows, the book's choice before), and :func:`changed_readings` says in words which reading
turns when the other set is used.

**Certainty.**  No reading calls a difference a lead when the 95% intervals of the two IQMs (the
stratified bootstrap of :func:`ppocma.analysis.scores.stratified_bootstrap_iqm`) overlap: it says
that the intervals overlap and that the seeds do not tell the two apart.  The scores (best cell 1)
order the cells; the intervals of their IQMs say whether the order is told apart.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ppocma.analysis.scores import cell_scores, some_of
from ppocma.config import ABLATIONS, PRESETS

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


def table_rows(results) -> tuple[list[dict[str, Any]], Path | None]:
    """A results table's rows (from a path to ``results.csv`` or its folder, or rows) and the folder
    its run directories are in (None for rows)."""
    from ppocma.sweep import read_results

    if isinstance(results, (str, os.PathLike)):
        path = Path(results)
        return read_results(path), (path if path.is_dir() else path.parent)
    return list(results), None


def _cell_keys(rows: Sequence[dict[str, Any]]) -> tuple[str, ...]:
    from ppocma.runs import train_options

    return ("method",) + tuple(k for k in sorted(train_options()) if rows and k in rows[0])


def paper_set(results) -> list[dict[str, Any]]:
    """The Appendix's normalisation set: every finished run of our methods (a preset of
    :data:`ppocma.config.PRESETS`, not an outside baseline such as ``sb3-ppo``) in a results table
    (path or rows), each run once (a row that reuses another's ``run_dir`` is left out)."""
    seen, out = set(), []
    for r in table_rows(results)[0]:
        if r.get("status", "finished") != "finished" or r.get("method") not in PRESETS:
            continue
        key = r.get("run_dir") or r.get("name") or id(r)
        if key not in seen:
            seen.add(key)
            out.append(r)
    return out


def apart(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether the 95% IQM intervals (``iqm_low``, ``iqm_high``) of cells ``a`` and ``b`` do not overlap."""
    return bool(a["iqm_high"] < b["iqm_low"] or b["iqm_high"] < a["iqm_low"])


def _interval(c: dict[str, Any]) -> str:
    return f"IQM {c['iqm']:.2f} [{c['iqm_low']:.2f}, {c['iqm_high']:.2f}]"


def fewest_seeds(results) -> int:
    """The fewest finished seeds that any cell (method and settings) has on any task of a results
    table (path or rows): what a claim over its scores stands on.  0 for a table with no finished run."""
    rows = [r for r in table_rows(results)[0] if r.get("status", "finished") == "finished"]
    keys = _cell_keys(rows)
    count: dict[tuple, int] = {}
    for r in rows:
        cell = (r["env"],) + tuple(r.get(k, "") for k in keys)
        count[cell] = count.get(cell, 0) + 1
    return min(count.values(), default=0)


def scores(results, reps: int = 2000, seed: int = 0, reference=None) -> dict[tuple, dict[str, Any]]:
    """Every cell's score of a results table (path or rows), keyed by ``(method, setting, ...)``
    over the setting columns of :func:`ppocma.runs.train_options`; ``"settings"`` in each value
    gives them by name.  ``reference``: the normalisation set (rows or a path; None: the table's rows)."""
    rows, _ = table_rows(results)
    ref = None if reference is None else table_rows(reference)[0]
    keys = _cell_keys(rows)
    cells = cell_scores(rows, keys, reps=reps, seed=seed, reference=ref)
    for key, c in cells.items():
        c["settings"] = dict(zip(keys, key))
    return cells


def grid_scores(results, method: str, x: str, y: str, reps: int = 2000, reference=None) -> dict[str, Any]:
    """``{"x": values, "y": values, "score": 2-D array [y, x], "width", "low", "high", "iqm"}`` of
    ``method``'s cells over settings ``x`` and ``y`` (the best cell where other settings vary):
    scores, IQM interval widths, the intervals' ends and the IQMs."""
    cells = [c for c in scores(results, reps=reps, reference=reference).values() if c["settings"]["method"] == method]
    if not cells:
        raise ValueError(f"the results have no finished run of {method!r}")
    for k in (x, y):
        if all(c["settings"].get(k, "") == "" for c in cells):
            raise ValueError(f"the results' {method} runs have no setting {k!r}")
    xs = sorted({c["settings"][x] for c in cells})
    ys = sorted({c["settings"][y] for c in cells})
    score = np.full((len(ys), len(xs)), np.nan)
    width, low, high, mid = (np.full_like(score, np.nan) for _ in range(4))
    for c in cells:
        i, j = ys.index(c["settings"][y]), xs.index(c["settings"][x])
        if not score[i, j] >= c["score"]:  # NaN or a better cell
            score[i, j] = c["score"]
            width[i, j] = c["iqm_high"] - c["iqm_low"]
            low[i, j], high[i, j], mid[i, j] = c["iqm_low"], c["iqm_high"], c["iqm"]
    return {"x": xs, "y": ys, "score": score, "width": width, "low": low, "high": high, "iqm": mid}


def _cell(g: dict[str, Any], i: int, j: int) -> dict[str, Any]:
    return {"score": float(g["score"][i, j]), "iqm": float(g["iqm"][i, j]), "iqm_low": float(g["low"][i, j]),
            "iqm_high": float(g["high"][i, j])}


def _median_cell(g: dict[str, Any]) -> tuple[float, dict[str, Any]]:
    """The median score of a grid and the cell that stands for it: the middle cell by score (of an
    even count, the upper of the two middle ones, so "above the median cell" is not an easier test)."""
    flat = [(g["score"][i, j], i, j) for i in range(len(g["y"])) for j in range(len(g["x"]))
            if math.isfinite(g["score"][i, j])]
    flat.sort()
    _, i, j = flat[len(flat) // 2]
    return float(np.nanmedian(g["score"])), _cell(g, i, j)


def fig4_verdict(results, basis: str, reps: int = 2000, reference=None) -> dict[str, Any]:
    """The reduced Fig. 4 in words, against the paper's two claims about it (Sec. 6.1): PPO-CMA is good
    over a wide range with H of five or more, and PPO needs N and epsilon tuned together.

    Returns ``{"wide": whether every PPO-CMA-m cell with H >= 5 scores above PPO's median cell,
    "wide_apart": whether also the weakest such cell's interval lies apart from the median cell's (the
    words then say the reading; where the two intervals overlap they say that the seeds do not tell),
    "weakest", "ppo_median", "ppo_best": those three scores, "n": PPO's values of N, "best_eps": its
    highest-scoring epsilon at each, "eps_shown": whether the seeds show the best epsilon change with N
    (two N whose sets of epsilons within overlapping intervals of the top one are disjoint),
    "history_at": per N of PPO-CMA-m ``"ahead"``, ``"behind"`` or ``"within"`` (overlapping
    intervals) for the best cell with H >= 5 against the best with a shorter history, "verdict",
    "interaction", "history": the three in words (history None without H < 5)}``; ``basis`` says
    what they stand on and ``reference`` is the normalisation set.  The sensitivity chapter and ``book/results/README.md`` say it so."""
    g_ppo = grid_scores(results, "ppo", "N", "eps", reps=reps, reference=reference)
    g_cma = grid_scores(results, "ppo-cma-m", "N", "H", reps=reps, reference=reference)
    high_h = [i for i, h in enumerate(g_cma["y"]) if h >= 5]
    if not high_h:
        raise ValueError(f"the results' ppo-cma-m runs have no H of five or more (H: {g_cma['y']})")
    sub = g_cma["score"][high_h]
    wi, wj = np.unravel_index(int(np.nanargmin(sub)), sub.shape)
    weakest = _cell(g_cma, high_h[wi], wj)
    median, mid_cell = _median_cell(g_ppo)
    wide = bool(np.nanmin(sub) > median)
    told = apart(weakest, mid_cell)
    wide_apart = wide and told
    if not told:
        head = ("the weakest PPO-CMA-m cell with H of five or more and PPO's median cell lie within overlapping 95% "
                "intervals, so these seeds do not tell whether every such cell scores above PPO's median cell, as "
                "in the paper")
    elif wide:
        head = ("every PPO-CMA-m cell with H of five or more scores above PPO's median cell, as in the paper, and "
                "the weakest one's 95% interval lies above the median cell's")
    else:
        head = ("not every PPO-CMA-m cell with H of five or more scores above PPO's median cell, unlike the paper: "
                "the weakest one's 95% interval lies below the median cell's")
    verdict = head + (
        f", {basis}: the weakest of those cells scores {weakest['score']:.2f} ({_interval(weakest)}; N = "
        f"{g_cma['x'][wj]:g}, H = {g_cma['y'][high_h[wi]]:g}), PPO's median cell {median:.2f} "
        f"({_interval(mid_cell)}) and its best {np.nanmax(g_ppo['score']):.2f}")

    best_i = [int(np.nanargmax(g_ppo["score"][:, j])) for j in range(len(g_ppo["x"]))]
    best_eps = [g_ppo["y"][i] for i in best_i]
    tied = []  # per N, the epsilons whose interval overlaps the top one's
    for j, i in enumerate(best_i):
        top = _cell(g_ppo, i, j)
        tied.append([g_ppo["y"][k] for k in range(len(g_ppo["y"])) if math.isfinite(g_ppo["score"][k, j])
                     and (k == i or not apart(top, _cell(g_ppo, k, j)))])
    eps_shown = any(not set(a) & set(b) for a in tied for b in tied)
    at_n = "; ".join(
        f"{e:g} at N = {n:g}, scoring {g_ppo['score'][i, j]:.2f}"
        + ("" if len(t) == 1 else f", its interval overlapping that of epsilon {', '.join(f'{x:g}' for x in t if x != e)}")
        for j, (n, e, i, t) in enumerate(zip(g_ppo["x"], best_eps, best_i, tied)))
    if eps_shown:
        interaction = f"PPO's best epsilon changes with N ({at_n})"
    elif len(set(best_eps)) > 1:
        interaction = (f"PPO's highest-scoring epsilon differs between values of N ({at_n}), but within overlapping "
                       "intervals: these seeds do not show that the best epsilon changes with N")
    else:
        interaction = f"PPO's highest-scoring epsilon is the same at every N ({at_n})"

    low_h = [i for i, h in enumerate(g_cma["y"]) if h < 5]
    history, history_at = None, []
    if low_h:
        pairs = []
        for j, n in enumerate(g_cma["x"]):
            li = high_h[int(np.nanargmax(sub[:, j]))]
            si = low_h[int(np.nanargmax(g_cma["score"][low_h, j]))]
            long, short = _cell(g_cma, li, j), _cell(g_cma, si, j)
            how = ("within" if not apart(long, short) else "ahead" if long["score"] > short["score"] else "behind")
            pairs.append((n, long, short, how))
            history_at.append(how)

        def at(kind):
            return [f"{n:g}" for n, _, _, how in pairs if how == kind]

        parts = []
        for kind, words in (("ahead", "the longer history is ahead, the intervals apart,"),
                            ("behind", "the longer history is behind, the intervals apart,"),
                            ("within", "the two lie within overlapping intervals, which these seeds do not tell apart,")):
            if at(kind):
                parts.append(f"{words} at {'every N' if len(at(kind)) == len(pairs) else 'N = ' + ', '.join(at(kind))}")
        history = ("PPO-CMA-m's best cell with H of five or more against its best with a shorter history: "
                   + ", ".join(f"{long['score']:.2f} ({_interval(long)}) against {short['score']:.2f} "
                               f"({_interval(short)}) at N = {n:g}" for n, long, short, _ in pairs)
                   + "; " + "; ".join(parts))
    return {"wide": wide, "wide_apart": wide_apart, "weakest": weakest["score"], "ppo_median": median,
            "ppo_best": float(np.nanmax(g_ppo["score"])), "n": list(g_ppo["x"]), "best_eps": best_eps,
            "eps_shown": eps_shown, "history_at": history_at, "history_n": list(g_cma["x"]) if low_h else [],
            "verdict": verdict, "interaction": interaction, "history": history}


FIG4_READINGS = {
    "wide": ("every PPO-CMA-m cell with H of five or more scores above PPO's median cell",
             "not every PPO-CMA-m cell with H of five or more scores above PPO's median cell"),
    "wide_apart": ("the weakest such cell's interval lies above the median cell's",
                   "the weakest such cell's interval does not lie above the median cell's"),
    "eps_shown": ("the seeds show PPO's best epsilon change with N",
                  "the seeds do not show PPO's best epsilon change with N"),
}
""":func:`fig4_verdict`'s yes-or-no readings in words, (yes, no), for :func:`changed_readings`."""


def fig4_readings(w: dict[str, Any]) -> dict[str, str]:
    """The readings of a :func:`fig4_verdict` that :func:`changed_readings` compares, in words."""
    out = {k: yes if w[k] else no for k, (yes, no) in FIG4_READINGS.items()}
    out["best_eps"] = "PPO's highest-scoring epsilon is " + ", ".join(
        f"{e:g} at N = {n:g}" for n, e in zip(w["n"], w["best_eps"]))
    if w["history"] is not None:
        out["history"] = "against a shorter history, H of five or more is " + ", ".join(
            f"{'within overlapping intervals' if h == 'within' else h} at N = {n:g}"
            for n, h in zip(w["history_n"], w["history_at"]))
    return out


def fig4_per_task(results, reps: int = 200, reference=None) -> list[dict[str, Any]]:
    """:func:`fig4_verdict` on each task of a results table alone, in the table's order of tasks:
    ``[{"env", "wide", "wide_apart", "weakest", "ppo_median", "ppo_best", "n", "best_eps"}]``.  Each
    task's scores are normalised over that task's runs only (its best cell 1; with ``reference``, over
    that task's runs of it), so a task on which the average's reading does not hold shows here.  Pass
    only tasks on which every cell has a finished seed.  ``reps`` sets the bootstrap of the intervals."""
    rows, _ = table_rows(results)
    rows = [r for r in rows if r.get("status", "finished") == "finished"]
    ref = None if reference is None else table_rows(reference)[0]
    envs = list(dict.fromkeys(r["env"] for r in rows))
    keep = ("wide", "wide_apart", "weakest", "ppo_median", "ppo_best", "n", "best_eps")
    out = []
    for env in envs:
        w = fig4_verdict([r for r in rows if r["env"] == env], env, reps=reps,
                         reference=None if ref is None else [r for r in ref if r["env"] == env])
        out.append({"env": env, **{k: w[k] for k in keep}})
    return out


def fig4_per_task_words(per_task: Sequence[dict[str, Any]]) -> str:
    """:func:`fig4_per_task`'s rows in words: on how many tasks, each normalised alone, every
    PPO-CMA-m cell with H >= 5 scores above PPO's median cell, which, and on how many of those the
    weakest such cell's interval lies apart from the median cell's.  The sensitivity chapter and ``book/results/README.md`` say it so."""
    def name(t):
        return t["env"].split("-")[0]

    held, missed = [name(t) for t in per_task if t["wide"]], [name(t) for t in per_task if not t["wide"]]
    loose = [name(t) for t in per_task if t["wide"] and not t.get("wide_apart", True)]
    if not per_task:
        return "no task has a finished run of every cell yet, so there is no task to read on its own"
    if len(per_task) == 1:
        return (f"only {name(per_task[0])} has every cell, so the reading task by task is the one above "
                f"({'it holds' if held else 'it does not hold'} there)")
    return (f"task by task, each scored on its own (its best cell 1), the reading holds on "
            f"{some_of(len(held), len(per_task), 'tasks')}" + (f" ({', '.join(held)})" if held else "")
            + (f" and not on {', '.join(missed)}" if missed else "")
            + (f"; on {', '.join(loose)} the weakest such cell's interval overlaps the median cell's, so there it "
               "is not told apart" if loose else ""))


def ablation_rows(results, methods: Sequence[str] = ABLATIONS, reps: int = 2000, reference=None,
                  labels: dict[str, str] | None = None) -> list[dict[str, Any]]:
    """Table 1's rows: ``{"method", "label", "score", "iqm", "iqm_low", "iqm_high", "runs", "tasks"}``
    for each method (its best cell where a method has several); ``reference`` is the normalisation
    set, ``labels`` names methods that :data:`ABLATION_LABELS` does not (default: the method's name)."""
    cells = scores(results, reps=reps, reference=reference)
    labels = {**(labels or {}), **ABLATION_LABELS}
    out = []
    for m in methods:
        mine = [c for c in cells.values() if c["settings"]["method"] == m]
        if not mine:
            raise ValueError(f"the results have no finished run of {m!r}")
        best = max(mine, key=lambda c: c["score"])
        out.append({"method": m, "label": labels.get(m, m),
                    **{k: best[k] for k in ("score", "iqm", "iqm_low", "iqm_high", "runs", "tasks")}})
    return out


def ablation_verdict(rows: Sequence[dict[str, Any]], basis: str) -> str:
    """Table 1 in words, from :func:`ablation_rows` (from everything off to full PPO-CMA): whether
    each component raises the score as in the paper, ``basis`` (what it stands on), how many
    neighbouring pairs' 95% IQM intervals are apart, and the version with the highest score, named the
    best only when its interval lies apart from every other version's.  The sensitivity chapter and ``book/results/README.md`` say it so."""
    ordered = all(x["score"] < y["score"] for x, y in zip(rows, rows[1:]))
    steps = list(zip(rows, rows[1:]))
    sep = [(x, y) for x, y in steps if apart(x, y)]
    top = max(rows, key=lambda r: r["score"])
    near = [r for r in rows if r is not top and not apart(top, r)]
    which = "" if not sep else " (" + "; ".join(f"{x['label']} against {y['label']}" for x, y in sep) + ")"
    if ordered and len(sep) < len(steps):
        order = (f"the scores rise with each component, as in the paper, but {len(steps) - len(sep)} of the "
                 f"{len(steps)} steps lie within overlapping intervals")
    elif ordered:
        order = "the scores rise with each component, as in the paper"
    else:
        order = "the scores do not rise with each component as they do in the paper"
    if near:
        best = (f"the highest score is {top['label']}'s ({top['score']:.2f}, {_interval(top)}), but its interval "
                f"overlaps that of {', '.join(r['label'] for r in near)}, so these seeds do not single out a best version")
    else:
        best = (f"the best version is {top['label']} ({top['score']:.2f}, {_interval(top)}), its interval apart "
                "from every other version's")
    return (f"{order}, {basis}; the 95% intervals of {len(sep)} of the {len(steps)} neighbouring pairs of versions "
            f"do not overlap{which}; {best}")


def ablation_readings(rows: Sequence[dict[str, Any]]) -> dict[str, str]:
    """The readings of Table 1 that :func:`changed_readings` compares, in words."""
    ordered = all(x["score"] < y["score"] for x, y in zip(rows, rows[1:]))
    top = max(rows, key=lambda r: r["score"])
    sep = [f"{x['label']} against {y['label']}" for x, y in zip(rows, rows[1:]) if apart(x, y)]
    return {"order": "the scores rise with each component" if ordered else "the scores do not rise with each component",
            "top": f"the highest score is {top['label']}'s",
            "single": ("its interval is apart from every other version's"
                       if all(apart(top, r) for r in rows if r is not top) else
                       "its interval overlaps another version's"),
            "apart": "the intervals of " + (", ".join(sep) if sep else "no neighbouring pair") + " lie apart"}


def pair_verdict(a: dict[str, Any], b: dict[str, Any], a_name: str, b_name: str) -> str:
    """Two cells (:func:`ppocma.analysis.scores.cell_scores` values) in words: which scores higher
    only where their 95% IQM intervals do not overlap; where they overlap, that the data does not
    tell the two apart."""
    if apart(a, b):
        hi, lo = (a_name, b_name) if a["score"] > b["score"] else (b_name, a_name)
        return f"{hi} scores higher than {lo}, and the IQM intervals do not overlap"
    return (f"the IQM intervals of {a_name} and {b_name} overlap, so with this many runs the data does not tell the "
            "two apart")


def changed_readings(primary: dict[str, str], other: dict[str, str], other_name: str) -> str:
    """Which readings (``{key: words}``, e.g. :func:`ablation_readings`) turn when the scores are
    normalised over another set, in words: ``"normalised over OTHER instead, X (rather than Y)"``,
    or that every one stays."""
    turned = [f"{other[k]} (rather than: {primary[k]})" for k in primary if k in other and other[k] != primary[k]]
    if not turned:
        return f"normalised over {other_name} instead, every one of these readings stays as it is"
    return f"normalised over {other_name} instead, the readings turn: " + "; ".join(turned)


__all__ = ["ABLATION_LABELS", "FIG4_PANELS", "FIG4_READINGS", "PAPER_TABLE1_SCORES", "ablation_readings", "ablation_rows",
           "ablation_verdict", "apart", "changed_readings", "fewest_seeds", "fig4_per_task", "fig4_per_task_words",
           "fig4_readings", "fig4_verdict", "grid_scores", "pair_verdict", "paper_set", "scores", "table_rows"]
