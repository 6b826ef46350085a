"""What the book found, read from the shipped results the way the chapters read them.

The preface's summary and the closing chapter both call these functions, so that they state the
same numbers as the chapters that compute them at length: the quadratic's seed studies
(the preface and the PPO-CMA chapter, :mod:`ppocma.analysis.study`), the MuJoCo suite's returns at 1M simulator steps
and Humanoid's at 1M, 2M and 5M (the MuJoCo chapter, :func:`ppocma.runs.returns_at`).  Only numbers and
plain data come back; the words are the chapters'.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ppocma.analysis.study import TABLE1_VARIANTS, bootstrap_scores, load_study, normalised_scores
from ppocma.runs import comparison_window, read_run, returns_at
from ppocma.sweep.ship import shipped_runs

SUITE_SPECS = ("suite", "suite-sb3")
"""The specs of the MuJoCo suite's shipped runs: PPO-CMA-m and the paper's PPO, and ``sb3-ppo``."""

HUMANOID_SPECS = {"humanoid-ppo-cma-m": "ppo-cma-m", "humanoid-ppo": "ppo", "humanoid-sb3-ppo": "sb3-ppo"}
"""Humanoid's specs at the paper's settings, by the method each runs."""

HUMANOID_EXTRA_SPECS = ("humanoid-n8000", "humanoid-lr")
"""The Humanoid specs of other settings (their runs widen the MuJoCo chapter's comparison window)."""

MILESTONES = (1e6, 2e6, 5e6)
"""Simulator steps at which Humanoid's returns are compared."""


def _overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return not (a[1] < b[0] or b[1] < a[0])


def quadratic(didactic: str | Path) -> dict[str, Any]:
    """The quadratic's evidence: PPO against PPO-CMA-m over seeds (the teaser's study) and Table 1.

    ``methods`` holds the median final distance, its quartiles and the number of seeds of ``ppo``
    and ``ppo-cma-m``; ``table1`` per version (everything off first) its normalised score, 95%
    bootstrap interval, median final distance and seeds; ``best`` the best-scoring version;
    ``rank_mu_separates`` whether the version without rank-mu lies below every other version's
    interval; ``history_pays`` and ``mirror_pays`` whether adding the history (to the no-mirror
    version) and mirroring (to full PPO-CMA-m) lift the interval above the version without it."""
    summary = load_study("methods", didactic).summary()
    methods = {m: {k: summary[m][k] for k in ("median", "q1", "q3", "seeds")} for m in ("ppo", "ppo-cma-m")}
    t1 = load_study("table1", didactic)
    returns = {v: -t1.data[v]["f"][:, 1:].mean(axis=1) for v in t1.variants}
    score, ci = normalised_scores(returns), bootstrap_scores(returns)
    order = list(TABLE1_VARIANTS)
    table1 = {v: {"score": float(score[v]), "low": float(ci[v][0]), "high": float(ci[v][1]),
                  "final": float(np.median(t1.final(v))), "seeds": len(t1.seeds[v])} for v in order}
    above = lambda a, b: ci[a][0] > ci[b][1]  # noqa: E731  a's interval lies above b's
    return {
        "methods": methods,
        "table1": table1,
        "order": order,
        "best": max(order, key=score.get),
        "paper_order_holds": all(score[a] < score[b] for a, b in zip(order, order[1:])),
        "rank_mu_separates": all(ci[order[0]][1] < ci[v][0] for v in order[1:]),
        "history_pays": above("no mirror", "no mirror, no history"),
        "mirror_pays": above("full PPO-CMA-m", "no mirror"),
        "top_overlap": all(_overlap(ci[a], ci[b]) for a in order[1:] for b in order[1:]),
    }


def _by_env_and_method(run_dirs) -> dict[str, dict[str, list[Path]]]:
    groups: dict[str, dict[str, list[Path]]] = {}
    for p in run_dirs:
        info = read_run(p)["run"]
        groups.setdefault(info["env_id"], {}).setdefault(info["method"], []).append(Path(p))
    return groups


def suite_at(results: str | Path, steps: float = 1e6) -> dict[str, dict[str, np.ndarray]]:
    """``{task: {method: returns}}``: each shipped suite run's mean return at ``steps`` simulator
    steps over the MuJoCo chapter's window (the largest N among the runs, :func:`ppocma.runs.comparison_window`),
    per task (``Hopper``) and method, in the order the runs come."""
    results = Path(results)
    shipped = shipped_runs(results / "mujoco", [results / "specs" / f"{s}.toml" for s in SUITE_SPECS])
    runs = [d for s in shipped.values() for d in s["finished"]]
    window = comparison_window(runs)
    return {env.split("-")[0]: {m: returns_at(dirs, steps, window) for m, dirs in methods.items()}
            for env, methods in _by_env_and_method(runs).items()}


def humanoid_at(results: str | Path) -> dict[str, dict[float, np.ndarray]]:
    """``{method: {steps: returns}}``: each shipped Humanoid-v5 run at the paper's settings, its mean
    return at each of :data:`MILESTONES`, over the MuJoCo chapter's window (the largest N among these runs,
    the legacy Humanoid runs and those of :data:`HUMANOID_EXTRA_SPECS`)."""
    results = Path(results)
    specs = results / "specs"
    shipped = shipped_runs(results / "humanoid", [specs / f"{s}.toml" for s in HUMANOID_SPECS])
    extra = shipped_runs(results / "humanoid", [specs / f"{s}.toml" for s in HUMANOID_EXTRA_SPECS])
    legacy = sorted(p for p in (results / "legacy").iterdir() if p.name.startswith("Humanoid"))
    runs = {m: shipped[s]["finished"] for s, m in HUMANOID_SPECS.items()}
    window = comparison_window([p for r in runs.values() for p in r] + legacy
                               + [p for s in extra.values() for p in s["finished"]])
    return {m: {s: returns_at(dirs, s, window) for s in MILESTONES} for m, dirs in runs.items()}


def ahead(a: np.ndarray, b: np.ndarray) -> str:
    """``"ahead"`` when the mean of ``a`` is above that of ``b`` and the bands of one std do not
    overlap, ``"behind"`` the other way round, ``"level"`` when the bands overlap."""
    if _overlap((a.mean() - a.std(), a.mean() + a.std()), (b.mean() - b.std(), b.mean() + b.std())):
        return "level"
    return "ahead" if a.mean() > b.mean() else "behind"
