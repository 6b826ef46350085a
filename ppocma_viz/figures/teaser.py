"""Fig. 1, the teaser: PPO and PPO-CMA on the quadratic over iterations, from the same seed, as a
figure (:func:`teaser_figure`) and as an animation (:func:`teaser_animation`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.animation import FuncAnimation
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ppocma.records import PHASE_MEAN, Trace

from .. import draw, style
from .parts import (CONTOUR_RADII, TEASER_METHODS, Panel, didactic_traces, drawn_kinds, figure_legend,
                    freeze_layout, methods_for, n_steps, new_figure, optimum_of, panel_content, phase_states,
                    phases_of, policy_state, policy_traces, check_iterations, scaled_step, shared_view, step_label)

TEASER_ITERATIONS = (1, 5, 9, 20)
"""Iterations of the paper's teaser panels."""

SHIPPED_DIDACTIC = Path(__file__).resolve().parents[2] / "book" / "results" / "didactic"
"""The shipped seed studies (``ppocma study NAME --out book/results/didactic``)."""

RATIO_LABEL = "distance to the optimum / policy std"


def shipped_study(name: str = "methods", folder: str | Path | None = None):
    """The seed study ``name`` (:data:`ppocma.analysis.study.STUDIES`) from ``folder`` (default the
    shipped :data:`SHIPPED_DIDACTIC`), or None when the folder holds none of its runs."""
    from ppocma.analysis.study import load_study

    folder = Path(SHIPPED_DIDACTIC if folder is None else folder)
    if not folder.is_dir():
        return None
    try:
        return load_study(name, folder)
    except (FileNotFoundError, ValueError):
        return None


def ratio_series(study, variant: str) -> np.ndarray:
    """(seeds, T + 1) the distance of the policy mean to the optimum in units of the policy's std
    (the mean over axes of the std): how many std the optimum lies outside the sampling
    distribution.  Near 1 or below, the samples reach the optimum; far above, they do not."""
    return study.distance(variant) / study.std(variant)


def ratio_bands(study, variant: str) -> np.ndarray:
    """(3, T + 1) the first quartile, the median and the third quartile over the study's seeds of
    :func:`ratio_series` per iteration: what :func:`draw_ratio` draws."""
    return np.percentile(ratio_series(study, variant), [25, 50, 75], axis=0)


def ratio_summary(study, methods: Sequence[str] = TEASER_METHODS) -> dict[str, dict[str, Any]]:
    """What the teaser's ratio panel shows, in numbers, per method: ``low`` and ``high``, the
    smallest and largest median over the seeds of :func:`ratio_series` across the iterations
    (0 = the start); ``below_one``, the first iteration whose median is below 1 std (None if
    none is), and ``stays_below``, whether every later median is below 1 too; ``seeds``, the
    number of seeds.  The preface glues these into the teaser's caption."""
    missing = [m for m in methods if m not in study.variants]
    if missing:
        raise ValueError(f"ratio_summary: the study has no variant {missing[0]!r}; it has {', '.join(study.variants)}")
    out = {}
    for m in methods:
        med = ratio_bands(study, m)[1]
        below = np.flatnonzero(med < 1.0)
        first = int(below[0]) if below.size else None
        out[m] = {"low": float(med.min()), "high": float(med.max()), "below_one": first,
                  "stays_below": first is not None and bool((med[first:] < 1.0).all()),
                  "seeds": len(study.seeds[m])}
    return out


def draw_ratio(ax, study, methods: Sequence[str], seed: int | None = 0) -> None:
    """The ratio panel of the teaser: per method, the median over the study's seeds of
    :func:`ratio_series` per iteration (line) and its interquartile band, in the method's colour,
    and the run of ``seed`` (the one drawn above it) as a thin dotted line."""
    missing = [m for m in methods if m not in study.variants]
    if missing:
        raise ValueError(f"teaser_figure: the study has no variant {missing[0]!r}; it has {', '.join(study.variants)}")
    it = np.arange(study.iterations + 1)
    for m in methods:
        r = ratio_series(study, m)
        q1, med, q3 = ratio_bands(study, m)
        c = style.method_color(m)
        ax.fill_between(it, q1, q3, color=c, alpha=0.2, lw=0, gid=f"{m}:band")
        ax.plot(it, med, color=c, lw=1.5, ls=style.QUANTITY_LINESTYLES["ratio"], gid=f"{m}:median",
                label=f"{style.method_label(m)}, median and IQR of {len(study.seeds[m])} seeds")
        if seed is not None and seed in study.seeds[m]:
            ax.plot(it, r[list(study.seeds[m]).index(seed)], color=c, lw=0.9, ls=":", gid=f"{m}:seed",
                    label=f"{style.method_label(m)}, seed {seed}")
    ax.axhline(1.0, color=style.TRAIL, lw=0.7, ls="-", zorder=0)
    ax.set_yscale("log")
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi * 6)   # room for the legend above the curves
    ax.set_xlim(0, study.iterations)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("iteration")
    ax.set_ylabel(RATIO_LABEL)
    ax.legend(loc="upper left", ncols=2, fontsize=style.FONT_SIZE - 1)



def draw_iteration(ax, trace: Trace, iteration: int, state: int = 0, mirrored: bool = True,
                   trail: bool = True, limits=None, reference: bool = False, ticks: bool = True) -> None:
    """One panel: the samples of ``iteration`` (1-based) coloured by the sign of their recorded
    advantage, their mirrored copies, the trail of the sampling means of iterations 1..iteration
    and the policy (mean and 1-std ellipse) after ``state`` recorded minibatch steps (0 = the
    distribution the samples were drawn from).

    ``limits`` ``(x0, x1, y0, y1)`` default to a view that frames the samples and the ellipse;
    when the samples or the mean lie outside it, the panel says so in its corner."""
    e = trace[iteration - 1]
    if limits is None:
        keep, off = panel_content(trace, iteration, [state], mirrored)
        limits = shared_view([(trace, keep, off)])
    xmin, xmax, ymin, ymax = limits
    draw.setup_axes(ax, (xmin, xmax), (ymin, ymax), ticks=ticks)
    draw.draw_contours(ax, optimum=optimum_of(trace), radii=CONTOUR_RADII)
    draw.draw_samples(ax, e["actions"], e["advantages_raw"])
    if mirrored and e["mirrored_actions"].shape[0]:
        draw.draw_mirrored(ax, e["mirrored_actions"])
    mean, cov = policy_state(e, state)
    if trail:
        past = [trace[j]["step_mean"][0, 0] for j in range(iteration)]
        if state > 0:
            past.append(mean)
        if len(past) > 1:
            draw.draw_trail(ax, np.asarray(past))
    if reference and state > 0:
        draw.draw_reference(ax, *policy_state(e, 0))
    draw.draw_policy(ax, mean, cov)
    draw.draw_note(ax, draw.off_view_note(limits, e["actions"], mean))




def teaser_figure(traces: Mapping[str, Trace] | None = None, iterations: Sequence[int] = TEASER_ITERATIONS,
                  seed: int = 0, methods: Sequence[str] = TEASER_METHODS, study: Any = None) -> Figure:
    """Fig. 1: PPO and PPO-CMA on the quadratic over iterations, from the same seed.

    Rows are methods (add ``"pg"`` and ``"pg-pos"`` to ``methods`` for the authors' four-row
    version), columns the ``iterations``.  Each panel shows that iteration's N samples (green
    A > 0, red A <= 0, mirrored ones as open green circles), the black mean and 1-std ellipse of
    the policy they were sampled from, and the grey trail of earlier means.  Every panel has the
    same axes, so the sizes of the clouds and ellipses compare across iterations and methods:
    PPO's shrinks while its mean is still several std from the optimum.

    ``study`` (a :class:`~ppocma.analysis.study.SeedStudy` with the figure's methods, a folder
    holding the ``methods`` study, or ``"shipped"`` for :data:`SHIPPED_DIDACTIC`) adds a panel
    under the rows: the distance to the optimum in units of the policy's std over the study's
    seeds, median and interquartile band, with the run of ``seed`` dotted (:func:`draw_ratio`).
    """
    methods = methods_for(traces, methods, TEASER_METHODS, "teaser_figure")
    if traces is None:
        iters = list(iterations)
        if not iters or any(isinstance(i, bool) or int(i) != i or i < 1 for i in iters):
            raise ValueError(f"teaser_figure: iterations must be positive integers, got {iterations!r}")
        traces = didactic_traces(methods, seed=seed, iterations=max(iters))
    traces = policy_traces(traces, "teaser_figure", methods)
    if isinstance(study, (str, Path)):
        folder = None if str(study) == "shipped" else study
        loaded = shipped_study("methods", folder)
        if loaded is None:
            raise ValueError(f"teaser_figure: no `methods` seed study in {folder or SHIPPED_DIDACTIC}; run "
                             "`ppocma study methods --out DIR` or pass study=None")
        study = loaded
    with style.apply_style():
        cols = {m: check_iterations(tr, iterations, "teaser_figure") for m, tr in traces.items()}
        ncol = len(next(iter(cols.values())))
        extra = 0.0 if study is None else style.PANEL_SIZE * 1.1
        fig = new_figure(style.PANEL_SIZE * ncol, style.PANEL_SIZE * len(traces) + 0.55 + extra)
        if study is None:
            axes = fig.subplots(len(traces), ncol, squeeze=False)
        else:
            gs = fig.add_gridspec(len(traces) + 1, ncol, height_ratios=[1.0] * len(traces) + [1.1])
            axes = np.array([[fig.add_subplot(gs[r, c]) for c in range(ncol)] for r in range(len(traces))])
        # one view for every panel, so that the clouds' and ellipses' sizes compare across the
        # iterations and the methods (a view per column hid PPO's collapse in its tick labels)
        limits = shared_view([(tr, *panel_content(tr, it, [0])) for m, tr in traces.items() for it in cols[m]])
        for c in range(ncol):
            for r, (m, tr) in enumerate(traces.items()):
                ax = axes[r, c]
                draw_iteration(ax, tr, cols[m][c], limits=limits)
                if r == 0:
                    ax.set_title(f"iteration {cols[m][c]}")
                if c == 0:
                    ax.set_ylabel(style.method_label(m), fontsize=style.TITLE_SIZE)
                else:
                    ax.tick_params(labelleft=False)
                if r < len(traces) - 1:
                    ax.tick_params(labelbottom=False)
        figure_legend(fig, drawn_kinds(fig))
        if study is not None:
            draw_ratio(fig.add_subplot(gs[-1, :]), study, list(traces), seed=seed)
    return fig


def teaser_frames(traces: Mapping[str, Trace], per_step: bool = False, step_stride: int = 1) -> list[tuple[int, int]]:
    """The frames of :func:`teaser_animation` as ``(iteration, k)`` pairs: one per iteration with
    k = 0, or with ``per_step`` each iteration's k = 0, stride, ..., K (K = the smallest number of
    recorded steps of the methods that are not PPO-CMA, see :func:`scaled_step`)."""
    n = min(len(tr) for tr in traces.values())
    if not per_step:
        return [(i, 0) for i in range(1, n + 1)]
    if isinstance(step_stride, bool) or int(step_stride) != step_stride or step_stride < 1:
        raise ValueError(f"teaser_animation: step_stride must be a positive integer, got {step_stride!r}")
    K = _frame_k(traces)
    ks = list(range(0, K + 1, int(step_stride)))
    if ks[-1] != K:
        ks.append(K)
    return [(i, k) for i in range(1, n + 1) for k in ks]


def _frame_k(traces: Mapping[str, Trace]) -> int:
    """K of the animation: the number of steps of a joint method, or half those of PPO-CMA."""
    ks = []
    for tr in traces.values():
        e = tr[0]
        phases = phases_of(tr)
        ks.append(len(phase_states(e, phases[0])) - 1)
    return min(ks)


def teaser_animation(traces: Mapping[str, Trace] | None = None, per_step: bool = False, seed: int = 0,
                     methods: Sequence[str] = TEASER_METHODS, iterations: int = 20, step_stride: int = 1,
                     interval: int | None = None) -> FuncAnimation:
    """The teaser as an animation: one frame per iteration, or with ``per_step`` one frame per
    minibatch step (every ``step_stride``-th), PPO and PPO-CMA side by side.

    Per-step frames map frame k (0..K) of a method with S recorded steps to step round(k S / K)
    (:func:`scaled_step`), so PPO-CMA's K variance steps take the first half of an iteration's
    frames and its K mean steps the second half.  The view is fixed: one view frames every frame's
    samples and ellipses (``anim.frame_limits`` lists it per frame), so that a shrinking cloud is
    seen to shrink, and a panel whose samples or mean are outside says so.  ``anim.frame_specs``
    lists the frames.
    """
    methods = methods_for(traces, methods, TEASER_METHODS, "teaser_animation")
    if traces is None:
        traces = didactic_traces(methods, seed=seed, iterations=iterations)
    traces = policy_traces(traces, "teaser_animation", methods)
    frames = teaser_frames(traces, per_step=per_step, step_stride=step_stride)
    K = _frame_k(traces) if per_step else 1
    ks = sorted({k for _, k in frames})
    view = shared_view([(tr, *panel_content(tr, it, sorted({scaled_step(k, K, n_steps(tr[it - 1])) if per_step else 0
                                                           for k in ks})))
                        for it in sorted({i for i, _ in frames}) for tr in traces.values()])
    views = {it: view for it in sorted({i for i, _ in frames})}
    kinds = {"positive", "negative", "mean", "optimum"}
    if any(tr[i]["mirrored_actions"].shape[0] for tr in traces.values() for i in range(len(tr))):
        kinds.add("mirrored")
    if max(i for i, _ in frames) > 1 or per_step:
        kinds.add("trail")
    if per_step:
        kinds.add("reference")
    with style.apply_style():
        fig = new_figure(style.PANEL_SIZE * 1.45 * len(traces), style.PANEL_SIZE * 1.45 + 0.9)
        axes = list(fig.subplots(1, len(traces), squeeze=False)[0])
        figure_legend(fig, kinds)
        title = fig.suptitle("iteration 1")
        panels = [Panel(ax, views[frames[0][0]], optimum_of(tr)) for ax, tr in zip(axes, traces.values())]
        for ax, m in zip(axes, traces):
            ax.set_title(style.method_label(m) + ("\nbefore the update" if per_step else ""))
        freeze_layout(fig)
    shown = [0] * len(panels)

    def update(frame):
        it, k = frame
        for j, (panel, tr) in enumerate(zip(panels, traces.values())):
            e = tr[it - 1]
            if shown[j] != it:
                panel.set_view(views[it])
                shown[j] = it
            s = scaled_step(k, K, n_steps(e)) if per_step else 0
            # per step, the mirrored samples show where they are used: in PPO-CMA's mean phase
            in_mean = s > 0 and int(e["step_phase"][s - 1]) == PHASE_MEAN
            panel.set_samples(e["actions"], e["advantages_raw"], e["mirrored_actions"] if not per_step or in_mean else None)
            means = [tr[i]["step_mean"][0, 0] for i in range(it)]
            if s > 0:
                means.append(e["step_mean"][s, 0])
            panel.set_policy(*policy_state(e, s), trail=np.asarray(means),
                             reference=policy_state(e, 0) if s > 0 else None)
            panel.set_note(draw.off_view_note(views[it], e["actions"], policy_state(e, s)[0]))
            if per_step:
                panel.ax.title.set_text(f"{style.method_label(list(traces)[j])}\n{step_label(e['step_phase'], s)}")
        title.set_text(f"iteration {it}" + (f", frame {k}/{K}" if per_step else ""))
        return []

    anim = FuncAnimation(fig, update, frames=frames, init_func=lambda: update(frames[0]),
                         interval=interval or (60 if per_step else 400), blit=False, repeat=True,
                         cache_frame_data=False)
    anim.frame_specs = frames
    anim.frame_limits = [views[it] for it, _ in frames]
    anim.description = (f"Animation of {' and '.join(style.method_label(m) for m in traces)} on the quadratic, "
                        + ("one frame per minibatch step" if per_step else "one frame per iteration"))
    return anim
