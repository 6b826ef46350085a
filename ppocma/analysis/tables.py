"""Results tables that the book's chapters and ``book/results/README.md`` share.

The v5 suite's table at 1M steps (the MuJoCo chapter displays it; ``scripts/readme_tables.py`` writes it into
``book/results/README.md``) is built here once: :func:`suite_returns` reads each task's returns per
method from the shipped run directories, :func:`suite_markdown` lays them out with the outside
references beside them, and :func:`suite_pairs` gives the per-task pairs that
:func:`ppocma.analysis.scores.per_task_verdict` words.

A cell (:func:`cell`) is the mean ± std (``np.std``, over seeds) of each run's mean return at that
many simulator steps over a window of steps (:func:`ppocma.runs.mean_return_at`), with the number of
seeds in brackets; one seed has no ± (an illustration, not a comparison).  Returns of 100 or more are
given to the unit, smaller ones to a tenth.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from typing import Mapping, Sequence

import numpy as np

from ppocma.baselines import CLEANRL_PPO_V4_1M, RL_ZOO3_PPO_V3_1M
from ppocma.runs import read_run, returns_at

SUITE_METHODS = {"ppo-cma-m": "PPO-CMA-m", "ppo": "PPO (paper)", "sb3-ppo": "sb3-ppo, tuned (outside baseline)"}
"""The suite table's methods, in column order, with their column labels."""

SUITE_REFERENCES = {
    "CleanRL v4, published (outside reference)": CLEANRL_PPO_V4_1M,
    "rl-zoo3 PPO v3, one run, deterministic (outside reference)": RL_ZOO3_PPO_V3_1M,
}
"""The outside references at 1M steps beside the suite's methods (not runs of ours): column label to
``{task: return}``; a task without a figure shows ``-``."""


def cell(values: Sequence[float], empty: str = "not yet") -> str:
    """``mean ± std (n)``, ``value (1)`` for one seed, ``empty`` for none."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return empty
    d = 0 if abs(v.mean()) >= 100 else 1
    return f"{v[0]:.{d}f} (1)" if v.size == 1 else f"{v.mean():.{d}f} ± {v.std():.{d}f} ({v.size})"


def task_name(env_id: str) -> str:
    """``Hopper-v5`` -> ``Hopper``."""
    return env_id.split("-")[0]


def suite_returns(run_dirs: Sequence[str | os.PathLike], steps: float = 1e6, window: float = 0,
                  envs: Sequence[str] | None = None) -> "OrderedDict[str, dict[str, np.ndarray]]":
    """``{task: {method: each run's return at steps}}`` of the runs' ``run.json`` env and method
    (:func:`ppocma.runs.returns_at` over ``window`` steps; the runs that have not got there leave no
    value).  Tasks in the order of ``envs`` (every one of them, with no methods where it has no runs),
    else in the order the runs come."""
    by: dict[str, dict[str, list]] = OrderedDict((e, {}) for e in envs or ())
    for p in run_dirs:
        info = read_run(p)["run"]
        if envs is not None and info["env_id"] not in by:
            continue
        by.setdefault(info["env_id"], {}).setdefault(info["method"], []).append(p)
    return OrderedDict((task_name(env), {m: returns_at(runs, steps, window) for m, runs in methods.items()})
                       for env, methods in by.items())


def suite_markdown(returns: Mapping[str, Mapping[str, np.ndarray]], methods: Mapping[str, str] = SUITE_METHODS,
                   references: Mapping[str, Mapping[str, object]] = SUITE_REFERENCES) -> str:
    """The suite table in Markdown: a row per task, a column per method (:func:`cell`, ``not yet``
    where a method has no return), then a column per outside reference."""
    lines = ["| task | " + " | ".join(list(methods.values()) + list(references)) + " |",
             "| --- |" + " ---: |" * (len(methods) + len(references))]
    for task, got in returns.items():
        lines.append(f"| {task} | " + " | ".join([cell(got.get(m, ())) for m in methods]
                                                + [str(ref.get(task, "-")) for ref in references.values()]) + " |")
    return "\n".join(lines)


def suite_pairs(returns: Mapping[str, Mapping[str, np.ndarray]], a: str, b: str
                ) -> "OrderedDict[str, tuple[np.ndarray, np.ndarray]]":
    """``{task: (a's returns, b's returns)}`` on the tasks where both methods have one, for
    :func:`ppocma.analysis.scores.per_task_verdict`."""
    return OrderedDict((task, (got[a], got[b])) for task, got in returns.items()
                       if len(got.get(a, ())) and len(got.get(b, ())))


def ahead_on(pairs: Mapping[str, tuple[Sequence[float], Sequence[float]]]) -> list[str]:
    """The tasks of :func:`suite_pairs` where the first method's mean is above the second's."""
    return [task for task, (x, y) in pairs.items() if np.mean(x) > np.mean(y)]
