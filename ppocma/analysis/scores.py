"""The paper's normalised scores (Appendix) and the interquartile mean with bootstrap intervals.

The Appendix: "The scores were normalized as R_norm = (R - R_min) / (R_max - R_min), where R is a
training run's average of the non-discounted episode return from the last iteration, and R_min,
R_max are the minimum and maximum R of the same task over all training runs and tested
hyperparameters.  After the averaging [over tasks and seeds], we perform a final normalization
over all tested parameter combinations and algorithms such that the best combination and algorithm
has score 1."  :func:`cell_scores` does exactly that over the rows of a results table
(``ppocma sweep``'s ``results.csv``, one row per run).

The paper gives no intervals.  We add the interquartile mean (IQM: the mean of the middle 50% of
the runs' R_norm) with a stratified-bootstrap 95% interval, as ``rliable`` (Agarwal et al. 2021)
does: each bootstrap sample redraws the runs of every task with replacement, within that task, and
the interval is the 2.5 and 97.5 percentiles of the resampled IQMs.  It is implemented here in a
few lines rather than with ``rliable`` itself, because rliable 1.2.0 pulls arch, statsmodels,
pandas, seaborn, formulaic and five more packages into the environment for these twenty lines.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Any, Hashable, Iterable, Sequence

import numpy as np


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean as rliable's ``aggregate_iqm``: ``scipy.stats.trim_mean(x, 0.25)``, the
    mean after dropping ``int(0.25 n)`` values at each end."""
    x = np.sort(np.asarray(values, dtype=np.float64).ravel())
    if x.size == 0:
        return math.nan
    cut = int(0.25 * x.size)
    return float(x[cut:x.size - cut].mean())


def stratified_bootstrap_iqm(strata: Sequence[Sequence[float]], reps: int = 2000, seed: int = 0,
                             size: float = 0.95) -> tuple[float, float, float]:
    """``(iqm, low, high)``: the IQM of all values and its percentile interval of coverage ``size``
    over ``reps`` bootstrap samples that redraw each stratum (task) with replacement."""
    strata = [np.asarray(s, dtype=np.float64) for s in strata if len(s)]
    if not strata:
        return math.nan, math.nan, math.nan
    point = iqm(np.concatenate(strata))
    rng = np.random.default_rng(seed)
    samples = np.concatenate([s[rng.integers(0, s.size, size=(reps, s.size))] for s in strata], axis=1)
    samples.sort(axis=1)
    cut = int(0.25 * samples.shape[1])
    boot = samples[:, cut:samples.shape[1] - cut].mean(axis=1)
    a = (1.0 - size) / 2.0
    return point, float(np.quantile(boot, a)), float(np.quantile(boot, 1.0 - a))


def normalized_returns(rows: Iterable[dict[str, Any]], task: str = "env", value: str = "score",
                       reference: Iterable[dict[str, Any]] | None = None) -> list[float]:
    """Each row's ``value`` (R) as ``(R - R_min) / (R_max - R_min)`` (NaN for rows without a finite
    value; 1 where every run of a task scored the same).

    ``R_min`` and ``R_max`` are those of the row's ``task`` over the *normalisation set*: the finished
    rows of ``reference`` together with ``rows`` themselves (so a normalised return stays in [0, 1]),
    or, with ``reference`` None, over ``rows`` alone.  The Appendix takes them "over all training runs
    and tested hyperparameters" of the task: pass every run made on it as ``reference``
    (:func:`ppocma.analysis.verdicts.paper_set`)."""
    rows = list(rows)
    per: dict[Any, list[float]] = {}
    extra = [r for r in (reference or ()) if r.get("status", "finished") == "finished"]
    for r in rows + extra:
        v = _float(r.get(value))
        if math.isfinite(v):
            per.setdefault(r[task], []).append(v)
    out = []
    for r in rows:
        v = _float(r.get(value))
        if not math.isfinite(v):
            out.append(math.nan)
            continue
        lo, hi = min(per[r[task]]), max(per[r[task]])
        out.append(1.0 if hi == lo else (v - lo) / (hi - lo))
    return out


def cell_scores(rows: Iterable[dict[str, Any]], cell: Sequence[str], task: str = "env", value: str = "score",
                reps: int = 2000, seed: int = 0,
                reference: Iterable[dict[str, Any]] | None = None) -> "OrderedDict[tuple, dict[str, Any]]":
    """The Appendix's score of every cell (a method and its settings), and its IQM with an interval.

    ``rows`` are runs (dicts, e.g. ``ppocma.sweep.read_results``); rows whose ``status`` is not
    ``finished`` are left out.  ``cell`` names the columns that make a cell, e.g. ``("method", "N",
    "H", "eps")``.  Returns ``{cell values: {"score", "mean", "iqm", "iqm_low", "iqm_high", "runs",
    "tasks"}}`` in the order cells first appear: ``mean`` is the average normalised return over the
    cell's runs (tasks and seeds), ``score`` that divided by the best cell's ``mean`` (the best cell
    is 1), ``iqm`` and its 95% stratified-bootstrap interval are over the same normalised returns.
    ``reference`` is the normalisation set of :func:`normalized_returns` (default: ``rows`` alone).
    """
    rows = [r for r in rows if r.get("status", "finished") == "finished"]
    norm = normalized_returns(rows, task=task, value=value, reference=reference)
    cells: "OrderedDict[tuple, dict[Hashable, list[float]]]" = OrderedDict()
    for r, z in zip(rows, norm):
        if math.isfinite(z):
            cells.setdefault(tuple(r.get(c) for c in cell), {}).setdefault(r[task], []).append(z)
    out: "OrderedDict[tuple, dict[str, Any]]" = OrderedDict()
    for key, by_task in cells.items():
        values = [z for zs in by_task.values() for z in zs]
        point, lo, hi = stratified_bootstrap_iqm(list(by_task.values()), reps=reps, seed=seed)
        out[key] = {"mean": float(np.mean(values)), "iqm": point, "iqm_low": lo, "iqm_high": hi,
                    "runs": len(values), "tasks": len(by_task)}
    best = max((c["mean"] for c in out.values()), default=math.nan)
    for c in out.values():
        c["score"] = c["mean"] / best if best > 0 else math.nan
    return out


def prose_number(x: float) -> str:
    """A return or a gap in prose: whole numbers from 10 up, two significant digits below."""
    return f"{x:.0f}" if abs(x) >= 10 else f"{x:.2g}"


def seeds_apart(x: Sequence[float], y: Sequence[float]) -> bool:
    """Whether the bands of one std (mean ± ``np.std``) of returns ``x`` and ``y`` do not overlap."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    return bool(x.mean() - x.std() > y.mean() + y.std() or y.mean() - y.std() > x.mean() + x.std())


def compare_seeds(x: Sequence[float], y: Sequence[float]) -> str | None:
    """Returns ``x`` against returns ``y`` (one per seed) in words: ``"ahead by 120 (the bands of one
    std do not overlap)"``, ``"behind by 3.2 (...)"``, or, where the bands overlap, no lead at all:
    ``"within the bands of one std, the means 3.2 apart"``; None when either has fewer than two
    seeds, since one seed has no band.  The gap is of the means over seeds, the band of each is its
    mean ± its std (``np.std``)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size < 2 or y.size < 2:
        return None
    gap = x.mean() - y.mean()
    if not seeds_apart(x, y):
        return f"within the bands of one std, the means {prose_number(abs(gap))} apart"
    return f"{'ahead' if gap > 0 else 'behind'} by {prose_number(abs(gap))} (the bands of one std do not overlap)"


def tally_seeds(pairs: dict[str, tuple[Sequence[float], Sequence[float]]]) -> dict[str, list[str]]:
    """Method x against method y task by task (``{task: (x's returns, y's returns)}``), sorted by
    :func:`compare_seeds`: ``{"ahead": tasks where x's band lies above y's, "behind": below, "within":
    the bands overlap, "short": fewer than two seeds of either}``."""
    out: dict[str, list[str]] = {"ahead": [], "behind": [], "within": [], "short": []}
    for task, (x, y) in pairs.items():
        w = compare_seeds(x, y)
        out["short" if w is None else "within" if w.startswith("within") else w.split()[0]].append(task)
    return out


def tally_words(tally: dict[str, list[str]], y_name: str) -> str:
    """:func:`tally_seeds` in words: ``"above sb3-ppo's with the bands of one std apart on 2 tasks
    (Reacher, Hopper), below them with the bands apart on 3 (...), and within the bands on 2 (...)"``."""
    def tasks(k):
        n = len(tally[k])
        return f"{n} task{'' if n == 1 else 's'}" + (f" ({', '.join(tally[k])})" if n else "")

    words = [f"above {y_name}'s with the bands of one std apart on {tasks('ahead')}",
             f"below them with the bands apart on {tasks('behind')}",
             f"within the bands of one std, which these seeds do not tell apart, on {tasks('within')}"]
    if tally["short"]:
        words.append(f"not compared yet (fewer than two seeds of each) on {tasks('short')}")
    return ", ".join(words[:-1]) + " and " + words[-1]


def milestone_verdict(x_at: dict[float, Sequence[float]], y_at: dict[float, Sequence[float]], x_name: str,
                      y_name: str) -> str:
    """Method x against method y at each step count (``{steps: returns, one per seed}``, in order) in
    words (:func:`compare_seeds`): ``"at 1M ahead by 131 (...); at 2M within the bands of one std, the
    means 24 apart; at 5M not compared yet:
    X has 3 seed(s) and Y 1, and a band needs two of each"``."""
    out, short = [], []
    for steps in x_at:
        at = f"{steps / 1e6:g}M"
        words = compare_seeds(x_at[steps], y_at[steps])
        if words is None:
            short.append((at, len(x_at[steps]), len(y_at[steps])))
        else:
            out.append(f"at {at} {words}")
    if short:
        out.append(f"at {', '.join(a for a, _, _ in short)} not compared yet: {x_name} has {short[0][1]} seed(s) "
                   f"and {y_name} {short[0][2]}, and a band needs two of each")
    return "; ".join(out)


def some_of(k: int, n: int, noun: str, whose: str = "the") -> str:
    """``k`` of ``n`` things in words: "2 of the 3 tasks", or "all 3 tasks" when ``k == n`` ("the one
    task" for one of one).  ``noun`` is plural; ``whose`` stands before ``n`` ("the spec's")."""
    if k == n:
        return f"all {n} {noun}" if n != 1 else f"the one {noun[:-1] if noun.endswith('s') else noun}"
    return f"{k} of {whose} {n} {noun}"


def per_task_verdict(pairs: dict[str, tuple[Sequence[float], Sequence[float]]]) -> str:
    """Method x against method y task by task (``{task: (x's returns, y's returns)}``, one per seed)
    in words (:func:`compare_seeds`): ``"Hopper ahead by 1933 (...); Ant not compared yet (fewer than
    two seeds of each)"``, or ``"no task has both yet"``."""
    words = []
    for task, (x, y) in pairs.items():
        w = compare_seeds(x, y)
        words.append(f"{task} {w}" if w else f"{task} not compared yet (fewer than two seeds of each)")
    return "; ".join(words) if words else "no task has both yet"


def _float(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


__all__ = ["cell_scores", "compare_seeds", "iqm", "milestone_verdict", "normalized_returns", "per_task_verdict", "prose_number",
           "seeds_apart", "some_of", "stratified_bootstrap_iqm", "tally_seeds", "tally_words"]
