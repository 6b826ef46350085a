"""The teaser in numbers: the policy std and the distance of its mean to the optimum per iteration,
for every method (:func:`variance_figure`, read from the records by :func:`variance_series`)."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from ppocma.config import METHODS
from ppocma.records import Trace

from .. import style
from .parts import didactic_traces, methods_for, new_figure, optimum_of, policy_traces



def variance_series(trace: Trace) -> dict[str, np.ndarray]:
    """Per iteration 0..n (0 = the initial policy): the policy std (mean over the action
    dimensions of sqrt(diag C)) and the distance of the mean to the optimum, after each
    iteration's update, read from the records."""
    opt = optimum_of(trace)
    means = [trace[0]["step_mean"][0, 0]] + [e["step_mean"][-1, 0] for e in trace]
    covs = [trace[0]["step_cov"][0, 0]] + [e["step_cov"][-1, 0] for e in trace]
    return {
        "iteration": np.arange(len(means)),
        "std": np.array([np.mean(np.sqrt(np.diag(c))) for c in covs]),
        "distance": np.array([np.linalg.norm(m - opt) for m in means]),
    }


def variance_figure(traces: Mapping[str, Trace] | None = None, seed: int = 0,
                    methods: Sequence[str] = METHODS, iterations: int = 20) -> Figure:
    """The teaser in numbers: the policy std and the distance of its mean to the optimum per
    iteration, for every method, on one pair of axes (log scale).  PPO's std collapses while its
    mean is still far away; PPO-CMA's std first grows, then falls as the mean reaches the
    optimum; PG's std collapses as its mean walks off."""
    methods = methods_for(traces, methods, METHODS, "variance_figure")
    if traces is None:
        traces = didactic_traces(methods, seed=seed, iterations=iterations)
    traces = policy_traces(traces, "variance_figure", methods)
    with style.apply_style():
        fig = new_figure(style.PANEL_SIZE * 3.2, style.PANEL_SIZE * 1.35)
        ax_std, ax_dist = fig.subplots(1, 2, squeeze=True)
        for m, tr in traces.items():
            s = variance_series(tr)
            kw = dict(color=style.method_color(m), lw=1.4, marker="o", ms=2.5, label=style.method_label(m), gid=m)
            ax_std.plot(s["iteration"], s["std"], **kw)
            ax_dist.plot(s["iteration"], s["distance"], **kw)
        ax_std.set_yscale("log")
        ax_dist.set_yscale("log")
        ax_std.set_xlabel("iteration")
        ax_dist.set_xlabel("iteration")
        ax_std.set_ylabel("policy std (mean over dimensions)")
        ax_dist.set_ylabel("distance of the mean to the optimum")
        ax_std.set_title("exploration variance")
        ax_dist.set_title("progress")
        ax_dist.legend(loc="best")
    return fig
