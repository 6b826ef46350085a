"""The didactic claims over many seeds: median and interquartile band per iteration.

Reads a :class:`ppocma.analysis.study.SeedStudy` (precomputed, ``book/results/didactic``) and draws, for
each variant, the median over seeds of the distance of the mean to the optimum and of the policy
std per iteration, with the band between the 25th and 75th percentiles.  The single-seed animation
shows one run; this figure shows whether the run is typical.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from . import style

QUANTITIES = {"distance": "distance of the mean to the optimum", "std": "policy std (mean over axes)",
              "f": "objective at the mean, f(mu)",
              "aspect": "std along axis 1 / along axis 2"}


def _values(study, variant: str, what: str) -> np.ndarray:
    if what == "std":
        return study.std(variant)
    if what == "aspect":
        return study.aspect(variant)
    if what in ("distance", "f"):
        return study.data[variant][what]
    raise ValueError(f"band_figure: unknown quantity {what!r}; choose from {', '.join(QUANTITIES)}")


def band_figure(study, variants: Sequence[str] | None = None, quantities: Sequence[str] = ("distance", "std"),
                title: str | None = None, log: bool = True) -> Figure:
    """One panel per quantity (``distance``, ``std``, ``f``, ``aspect``): per variant the median over seeds per
    iteration (line) and the interquartile range (band), iteration 0 being the start.  Colours, line
    styles and names come from :mod:`ppocma_viz.style` (:func:`~ppocma_viz.style.variant_styles`): a
    method's colour, or the sequential value map when the variants are one method at several values
    of one hyperparameter."""
    variants = list(study.variants) if variants is None else list(variants)
    unknown = [v for v in variants if v not in study.variants]
    if unknown:
        raise ValueError(f"band_figure: the study has no variant {unknown[0]!r}; it has {', '.join(study.variants)}")
    if not variants:
        raise ValueError("band_figure: give at least one variant")
    it = np.arange(study.iterations + 1)
    looks = style.variant_styles({v: study.variants[v] for v in variants})
    with style.apply_style():
        width = min(style.PANEL_SIZE * 1.6 * len(quantities), style.CONTENT_WIDTH)  # the text column's width at most
        fig = Figure(figsize=(width, style.PANEL_SIZE * 1.35), layout="constrained")
        FigureCanvasAgg(fig)
        axes = np.atleast_1d(fig.subplots(1, len(quantities), squeeze=False)[0])
        for ax, what in zip(axes, quantities):
            for i, v in enumerate(variants):
                x = _values(study, v, what)
                q1, med, q3 = np.percentile(x, [25, 50, 75], axis=0)
                c = looks[v]["color"]
                ax.fill_between(it, q1, q3, color=c, alpha=0.2, lw=0)
                ax.plot(it, med, color=c, ls=looks[v]["linestyle"], lw=1.5, label=style.variant_label(study.variants[v]),
                        gid=f"{v}:{what}")
            if log:
                ax.set_yscale("log")
            ax.set_xlabel("iteration")
            ax.set_ylabel(QUANTITIES[what])
            ax.set_xlim(0, study.iterations)
        axes[0].legend(loc="best", fontsize="small")
        fig.suptitle(title or f"median and interquartile band over {seeds_label(study, variants)}", fontsize="medium")
    return fig


def seeds_label(study, variants: Sequence[str]) -> str:
    """How many seeds each shown variant has: "10 seeds", or "10 (PPO) and 20 (PPO-CMA) seeds"
    when the variants differ (``study.seeds`` holds the seeds per variant)."""
    counts = {v: len(study.seeds[v]) for v in variants}
    if len(set(counts.values())) == 1:
        n = next(iter(counts.values()))
        return f"{n} seed" + ("" if n == 1 else "s")
    specs = getattr(study, "variants", {})
    parts = [f"{n} ({style.variant_label(specs[v]) if v in specs else style.method_label(v)})" for v, n in counts.items()]
    return ", ".join(parts[:-1]) + " and " + parts[-1] + " seeds"


def final_table(study, what: str = "distance") -> list[tuple[str, float, float, float, int]]:
    """Rows (variant, median, q1, q3, runs with a jump) of the last iteration's ``what``."""
    return [(v, r["median"], r["q1"], r["q3"], r["runs_with_jumps"]) for v, r in study.summary(what).items()]


__all__ = ["band_figure", "final_table", "seeds_label"]
