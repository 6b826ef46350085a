"""The figures of the book's conclusion and appendix: what was found, and what the runs cost.

Both read plain data (:mod:`ppocma.analysis.findings`, the runs' progress logs) and draw with the
style table of :mod:`ppocma_viz.style`, one colour per method.
"""

from __future__ import annotations

import textwrap
from typing import Mapping, Sequence

import numpy as np

from ppocma_viz.style import CONTENT_WIDTH, NEUTRAL, method_color, method_label


def findings_figure(suite: Mapping[str, Mapping[str, np.ndarray]],
                    humanoid: Mapping[str, Mapping[float, np.ndarray]],
                    methods: Sequence[str] = ("ppo-cma-m", "ppo", "sb3-ppo"), steps: float = 5e6):
    """Left: each method's mean return at 1M steps per suite task, divided by the best method's on
    that task (one dot per method and task).  Right: Humanoid's return at ``steps``, mean and std
    over seeds, one bar per method.  ``suite`` and ``humanoid`` are
    :func:`ppocma.analysis.findings.suite_at` and :func:`~ppocma.analysis.findings.humanoid_at`."""
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(CONTENT_WIDTH, 3.6), constrained_layout=True,
                                      gridspec_kw={"width_ratios": [1.8, 1]})
    tasks = list(suite)
    for k, m in enumerate(methods):
        rel = []
        for t in tasks:
            means = {mm: suite[t][mm].mean() for mm in methods if mm in suite[t] and len(suite[t][mm])}
            lo, hi = min(means.values()), max(means.values())
            rel.append((means[m] - lo) / (hi - lo) if m in means and hi > lo else np.nan)
        left.plot(np.arange(len(tasks)) + (k - 1) * 0.15, rel, "o", color=method_color(m), label=method_label(m))
    left.set_xticks(range(len(tasks)), tasks, rotation=30, ha="right")
    left.set_ylabel("return at 1M steps\n(0 worst, 1 best method)")
    left.set_ylim(-0.08, 1.08)
    left.set_title("MuJoCo suite, mean over seeds")
    left.legend(loc="upper center", bbox_to_anchor=(0.5, -0.42), ncol=len(methods), fontsize="small",
                frameon=False)
    for k, m in enumerate(methods):
        x = np.asarray(humanoid[m][steps])
        right.bar(k, x.mean(), yerr=x.std(), color=method_color(m), capsize=3)
        right.text(k, x.mean() + x.std(), f"{x.mean():.0f} ({len(x)})", ha="center", va="bottom", fontsize="small")
    right.set_xticks(range(len(methods)), [textwrap.fill(method_label(m), 11) for m in methods], fontsize="x-small")
    right.set_ylabel(f"return at {steps / 1e6:g}M steps")
    right.set_title("Humanoid-v5, mean ± std")
    right.set_ylim(0, 1.2 * max(float(np.asarray(humanoid[m][steps]).mean() + np.asarray(humanoid[m][steps]).std())
                                for m in methods))
    return fig


def wall_time_figure(groups: Mapping[str, Sequence[float]]):
    """The wall time of each shipped run in hours, one row of dots per group (a spec), with the
    group's total written at its end."""
    import matplotlib.pyplot as plt

    names = list(groups)
    fig, ax = plt.subplots(figsize=(CONTENT_WIDTH, 0.35 * len(names) + 1.0), constrained_layout=True)
    for k, name in enumerate(names):
        hours = np.asarray(groups[name], dtype=float)
        ax.plot(hours, np.full(len(hours), k), "o", color=NEUTRAL, alpha=0.7, ms=4)
        ax.text(hours.max() * 1.15 if len(hours) else 1, k, f"{hours.sum():.0f} h in all", va="center",
                fontsize="small")
    ax.set_yticks(range(len(names)), names)
    ax.set_xscale("log")
    ax.set_xlabel("wall time of one run (hours, log scale)")
    ax.invert_yaxis()
    ax.margins(x=0.25)
    return fig
