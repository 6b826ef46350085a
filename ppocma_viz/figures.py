"""The paper's figures (Fig. 1 teaser, Fig. 2 divergence, Fig. 3 rank-mu, and the variance over
iterations), each as a function returning a matplotlib ``Figure`` and a companion returning an
animation.

Every function reads records and draws them; nothing here computes an update.  The inputs are

* ``traces``: a dict ``{method: Trace}`` of ``"policy"`` traces recorded by
  :func:`ppocma.didactic.run_didactic` (fields in :mod:`ppocma.records`), or
* ``data``: the dict of :func:`ppocma.es.rank_mu_vs_emna` (Fig. 3),

and when they are ``None`` the function makes them from a real run with ``seed``.  Figures are
built on ``matplotlib.figure.Figure`` with an Agg canvas (no pyplot state, safe in a thread);
:func:`save_figure` writes PNG, SVG or PDF with the timestamps removed, so the same seed writes
the same bytes.

The paper's settings are the defaults (those of ``DidacticExample.py`` in the authors'
``ppocma/ppocma`` repository): N = 64 actions per iteration, K = 100 minibatch steps, minibatch
64, Adam lr 5e-4, epsilon = 0.2, H = 5, start mean (-1, -1) with std 0.25, the same seed for every method, panels at iterations 1, 5, 9 and 20, and
contour circles of radius 0.5, 1, ..., 2.5.  The axes are not the authors' fixed [-2, 1] box: each
view frames the samples and ellipses it shows (:func:`ppocma_viz.draw.view_limits`), and a panel
whose samples or mean are outside its view (PG's, once it has walked off) says so in its corner.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.animation import FuncAnimation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ppocma.config import METHODS
from ppocma.utils.fileio import atomic_path
from ppocma.records import PHASE_JOINT, PHASE_MEAN, PHASE_NAMES, PHASE_VARIANCE, Trace, require_kind

from . import draw, style

TEASER_LIMITS = (-2.0, 1.0)
"""Axes of the authors' teaser animation, both coordinates (the slider panel's view before its first run)."""
CONTOUR_RADII = (0.5, 1.0, 1.5, 2.0, 2.5)
"""Contour circles of the objective -||a||^2 (the authors' animation)."""
TEASER_ITERATIONS = (1, 5, 9, 20)
"""Iterations of the paper's teaser panels."""
TEASER_METHODS = ("ppo", "ppo-cma-m")
"""PPO and PPO-CMA side by side; ``pg`` and ``pg-pos`` can be added."""
DIVERGENCE_METHODS = ("pg", "ppo", "ppo-cma-m")
"""The methods of Fig. 2: PG, PPO and PPO-CMA (whose two phases get a row each)."""

SAVE_SUFFIXES = (".png", ".svg", ".pdf")
"""File types :func:`save_figure` writes."""

_METADATA = {
    ".png": {"Software": None},
    ".svg": {"Date": None, "Creator": None},
    ".pdf": {"CreationDate": None, "ModDate": None, "Creator": None, "Producer": None},
}


# --- runs and input checks ------------------------------------------------------------------------

def didactic_traces(methods: Sequence[str] = TEASER_METHODS, seed: int = 0, iterations: int = 20,
                    **overrides: Any) -> dict[str, Trace]:
    """Run :func:`ppocma.didactic.run_didactic` for each method from the same seed.

    Keyword arguments override :class:`ppocma.config.Config` fields (``iteration_budget`` = N,
    ``minibatch_steps`` = K, ``history_len`` = H, ``clip_eps`` = epsilon, ...).
    """
    from ppocma.didactic import run_didactic

    methods = _method_list(methods, "didactic_traces")
    return {m: run_didactic(m, seed=seed, iterations=iterations, **overrides) for m in methods}


def _method_list(methods, what: str) -> list[str]:
    if isinstance(methods, str):
        methods = [methods]
    methods = list(methods)
    if not methods:
        raise ValueError(f"{what}: needs at least one method (known: {', '.join(METHODS)})")
    if len(set(methods)) != len(methods):
        raise ValueError(f"{what}: methods must not repeat, got {methods}")
    return methods


def _methods_for(traces, methods, default, what: str) -> list[str]:
    """The methods to draw: ``methods``; with ``traces`` given and ``methods`` left at its default,
    every method in ``traces`` (a dict keeps its order)."""
    if traces is not None and methods is default:
        if isinstance(traces, Trace):
            return [str(traces.meta.get("config", {}).get("name", "trace"))]
        if isinstance(traces, Mapping):
            return _method_list(list(traces), what)
        return list(default)
    return _method_list(methods, what)


def _policy_traces(traces, what: str, methods: Sequence[str] | None = None,
                   min_iterations: int = 1) -> dict[str, Trace]:
    """Check a dict of 2-D ``"policy"`` traces (a single Trace is accepted as ``{name: trace}``)."""
    if isinstance(traces, Trace):
        name = str(traces.meta.get("config", {}).get("name", "trace")) if isinstance(traces.meta, dict) else "trace"
        traces = {name: traces}
    if not isinstance(traces, Mapping):
        raise ValueError(f"{what} needs a dict {{method: Trace}} of 'policy' traces (from "
                         f"ppocma.didactic.run_didactic), got {type(traces).__name__}")
    if methods is not None:
        missing = [m for m in methods if m not in traces]
        if missing:
            raise ValueError(f"{what}: no trace for {missing}; it needs one per method in {list(methods)}, "
                             f"got traces for {list(traces)}")
        traces = {m: traces[m] for m in methods}
    if not traces:
        raise ValueError(f"{what} needs at least one 'policy' trace")
    for name, tr in traces.items():
        require_kind(tr, "policy", f"{what} ({name})")
        for key in ("actions", "advantages_raw", "step_mean", "step_cov", "step_phase"):
            if key not in tr[0]:
                raise ValueError(f"{what} ({name}): the trace's entries have no {key!r} field; "
                                 "it needs the per-minibatch-step records of ppocma.agent.Agent(record=True)")
        dim = tr[0]["actions"].shape[1]
        if dim != 2:
            raise ValueError(f"{what} ({name}) draws a 2-D action space; the trace has D = {dim}")
        if len(tr) < min_iterations:
            raise ValueError(f"{what} ({name}) needs at least {min_iterations} iterations, "
                             f"the trace has {len(tr)}")
    return dict(traces)


def _optimum(trace: Trace) -> np.ndarray:
    opt = trace.meta.get("optimum") if isinstance(trace.meta, dict) else None
    return np.zeros(2) if opt is None else np.asarray(opt, dtype=np.float64)


def _check_iterations(trace: Trace, iterations: Sequence[int], what: str) -> list[int]:
    out = []
    for i in iterations:
        if isinstance(i, bool) or int(i) != i or not 1 <= i <= len(trace):
            raise ValueError(f"{what}: iteration {i!r} is out of range; allowed 1..{len(trace)} "
                             f"(the trace has {len(trace)} iterations)")
        out.append(int(i))
    return out


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _state(entry: Mapping[str, np.ndarray], s: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean (2,) and covariance (2, 2) of the policy at the first probe after ``s`` recorded steps."""
    return entry["step_mean"][s, 0], entry["step_cov"][s, 0]


def n_steps(entry: Mapping[str, np.ndarray]) -> int:
    """S: the number of minibatch steps recorded in one iteration (K, or 2K for PPO-CMA)."""
    return int(entry["step_phase"].shape[0])


def scaled_step(k: int, K: int, S: int) -> int:
    """The recorded state shown at frame ``k`` of K: ``round(k S / K)``.

    For PG and PPO S = K, so frame k is minibatch step k.  For PPO-CMA S = 2K (K variance steps,
    then K mean steps), so frame k is recorded step 2k: the first half of the frames walk the
    variance phase, the second half the mean phase.
    """
    return int(round(k * S / K)) if K > 0 else 0


def phase_states(entry: Mapping[str, np.ndarray], phase: int) -> np.ndarray:
    """Indices into ``step_mean``/``step_cov`` of one phase: the state before its first step, then
    the state after each of its steps (length K_phase + 1).  ``phase`` is a ``ppocma.records.PHASE_*``."""
    idx = np.flatnonzero(entry["step_phase"] == phase)
    if idx.size == 0:
        return idx
    return np.concatenate([[idx[0]], idx + 1])


def _phase_of(trace: Trace) -> list[int]:
    phases = set(np.unique(trace[0]["step_phase"]).tolist())
    return [p for p in (PHASE_VARIANCE, PHASE_MEAN, PHASE_JOINT) if p in phases]


# --- the view -------------------------------------------------------------------------------------

WALK_OFF_MARGIN = 0.5
"""How far outside the box of its own samples (as a fraction of the box's larger side) an update
may take the mean before the method counts as having walked off (PG in its first iteration)."""


def _sample_box(entry) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(entry["actions"], dtype=np.float64)
    lo, hi = a.min(axis=0), a.max(axis=0)
    pad = WALK_OFF_MARGIN * float(np.max(hi - lo))
    return lo - pad, hi + pad


def _outside(point, box) -> bool:
    lo, hi = box
    p = np.asarray(point, dtype=np.float64)
    return bool(np.any(p < lo) or np.any(p > hi))


def walk_off_iteration(trace: Trace) -> int:
    """The first iteration (1-based) whose update took the mean well outside the samples it was
    fitted to (outside their box widened by :data:`WALK_OFF_MARGIN`), as plain PG's does; one past
    the last iteration when that never happens.  From the iteration after it on, the method's
    samples and ellipses do not widen a shared view, and its panels say where they went
    (:func:`ppocma_viz.draw.off_view_note`)."""
    for i, e in enumerate(trace, start=1):
        if _outside(e["step_mean"][-1, 0], _sample_box(e)):
            return i
    return len(trace) + 1


def _content(trace: Trace, iteration: int, states: Sequence[int], mirrored: bool = True,
             history: bool = False) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """What a panel of ``iteration`` draws, split into what should frame the view and what walked
    off (:func:`walk_off_iteration`): the samples, the mirrored samples and the ellipses of the
    recorded ``states``."""
    e = trace[iteration - 1]
    gone = iteration > walk_off_iteration(trace)
    box = _sample_box(e)
    keep, off = [], []
    (off if gone else keep).append(e["actions"])
    if mirrored and e["mirrored_actions"].shape[0]:
        (off if gone else keep).append(e["mirrored_actions"])
    if history:
        keep.append(history_samples(trace, iteration))
    for s in states:
        mean, cov = _state(e, int(s))
        (off if gone or _outside(mean, box) else keep).append(draw.ellipse_points(mean, cov, n=32))
    return keep, off


def _view(panels: Sequence[tuple[Trace, list[np.ndarray], list[np.ndarray]]]) -> tuple[float, float, float, float]:
    """One view for panels that share axes: it frames every panel's kept content and the optimum;
    only when nothing is kept (every method walked off) does it frame the rest."""
    keep = [p for _, k, _ in panels for p in k]
    if not keep:
        keep = [p for _, _, o in panels for p in o]
    return draw.view_limits(keep + [_optimum(tr) for tr, _, _ in panels])


def run_view(runs: Sequence[Sequence[Mapping[str, np.ndarray]]], optimum=(0.0, 0.0)) -> tuple[float, float, float, float]:
    """One view ``(x0, x1, y0, y1)`` for whole runs shown on shared axes (the browser viewer's
    panels): it frames, over every iteration of every run, the samples, the mirrored samples and
    the policy's ellipses before and after the update, and the optimum, leaving out what a method
    walked off with (:func:`walk_off_iteration`), as the figures' views do.  ``runs`` are lists of
    ``"policy"`` entries (a :class:`~ppocma.records.Trace` or a list of its entries)."""
    panels = []
    for run in runs:
        if not len(run):
            continue
        for it in range(1, len(run) + 1):
            keep, off = _content(run, it, [0, n_steps(run[it - 1])])
            panels.append((keep, off))
    keep = [p for k, _ in panels for p in k] or [p for _, o in panels for p in o]
    return draw.view_limits(keep + [np.asarray(optimum, dtype=np.float64).reshape(1, 2)])


def history_samples(trace: Trace, iteration: int) -> np.ndarray:
    """The positive-advantage samples of the earlier iterations in PPO-CMA's history at
    ``iteration`` (1-based): iterations max(1, iteration - H + 1) .. iteration - 1, H the trace's
    ``history_len``.  The variance network trains on these together with the current iteration's
    (Alg. 2 line 9); empty for methods without a separate variance network or at iteration 1."""
    cfg = trace.meta.get("config", {}) if isinstance(trace.meta, dict) else {}
    if not cfg.get("separate_networks", False):
        return np.zeros((0, 2))
    H = int(cfg.get("history_len", 1))
    parts = [trace[j]["actions"][trace[j]["advantages"] > 0] for j in range(max(0, iteration - H), iteration - 1)]
    return np.concatenate(parts) if parts else np.zeros((0, 2))


# --- one panel ------------------------------------------------------------------------------------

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
        keep, off = _content(trace, iteration, [state], mirrored)
        limits = _view([(trace, keep, off)])
    xmin, xmax, ymin, ymax = limits
    draw.setup_axes(ax, (xmin, xmax), (ymin, ymax), ticks=ticks)
    draw.draw_contours(ax, optimum=_optimum(trace), radii=CONTOUR_RADII)
    draw.draw_samples(ax, e["actions"], e["advantages_raw"])
    if mirrored and e["mirrored_actions"].shape[0]:
        draw.draw_mirrored(ax, e["mirrored_actions"])
    mean, cov = _state(e, state)
    if trail:
        past = [trace[j]["step_mean"][0, 0] for j in range(iteration)]
        if state > 0:
            past.append(mean)
        if len(past) > 1:
            draw.draw_trail(ax, np.asarray(past))
    if reference and state > 0:
        draw.draw_reference(ax, *_state(e, 0))
    draw.draw_policy(ax, mean, cov)
    draw.draw_note(ax, draw.off_view_note(limits, e["actions"], mean))


LEGEND_ORDER = ("positive", "negative", "mirrored", "history", "mean", "reference", "trail", "optimum")
"""The kinds of artist a panel legend can list, in its order."""


def legend_handles(kinds, reference_label: str = "policy before the update") -> list[Line2D]:
    """Legend handles for the ``kinds`` (keys of :data:`ppocma_viz.draw.GIDS`) that are drawn."""
    make = {
        "positive": lambda: Line2D([], [], ls="", marker="o", ms=4, color=style.POSITIVE, label="sample, A > 0"),
        "negative": lambda: Line2D([], [], ls="", marker="o", ms=4, color=style.NEGATIVE, label="sample, A \u2264 0"),
        "mirrored": lambda: Line2D([], [], ls="", marker="o", ms=4.5, mfc="none", mec=style.MIRRORED,
                                   label="mirrored 2\u03bc \u2212 a"),
        "history": lambda: Line2D([], [], ls="", marker="o", ms=3.2, color=style.HISTORY,
                                  label="history: earlier A > 0"),
        "mean": lambda: Line2D([], [], color=style.MEAN, marker="o", ms=4, lw=style.LINE_WIDTH,
                               label="policy mean, 1 std"),
        "reference": lambda: Line2D([], [], color=style.OLD, ls=(0, style.REFERENCE_DASHES),
                                    lw=style.REFERENCE_WIDTH, label=reference_label),
        "trail": lambda: Line2D([], [], color=style.TRAIL, marker="o", ms=2.0, lw=style.TRAIL_WIDTH,
                                label="path of the mean"),
        "optimum": lambda: Line2D([], [], ls="", marker="+", ms=6, color=style.OPTIMUM, label="optimum"),
    }
    return [make[k]() for k in LEGEND_ORDER if k in set(kinds)]


def drawn_kinds(fig: Figure) -> set[str]:
    """The kinds of artist (keys of :data:`ppocma_viz.draw.GIDS`) that some panel of ``fig`` draws
    with at least one point."""
    found = set()
    for ax in fig.axes:
        for kind in LEGEND_ORDER:
            for a in draw.find(ax, kind):
                n = len(a.get_offsets()) if hasattr(a, "get_offsets") else len(a.get_xydata())
                if n:
                    found.add(kind)
    return found


def _legend(fig: Figure, kinds, reference_label: str = "policy before the update"):
    """The figure's legend below its panels, listing only the ``kinds`` drawn, in as many rows as
    the figure's width needs (so no entry is cut off at its edges)."""
    handles = legend_handles(kinds, reference_label)
    width = fig.get_figwidth()
    ncols = max(1, min(len(handles), int(width / 1.45)))
    return fig.legend(handles=handles, loc="outside lower center", ncols=ncols, handlelength=1.6,
                      columnspacing=1.0)


# --- Fig. 1: the teaser -------------------------------------------------------------------------------

def teaser_figure(traces: Mapping[str, Trace] | None = None, iterations: Sequence[int] = TEASER_ITERATIONS,
                  seed: int = 0, methods: Sequence[str] = TEASER_METHODS) -> Figure:
    """Fig. 1: PPO and PPO-CMA on the quadratic over iterations, from the same seed.

    Rows are methods (add ``"pg"`` and ``"pg-pos"`` to ``methods`` for the authors' four-row
    version), columns the ``iterations``.  Each panel shows that iteration's N samples (green
    A > 0, red A <= 0, mirrored ones as open green circles), the black mean and 1-std ellipse of
    the policy they were sampled from, and the grey trail of earlier means.  PPO's variance
    shrinks before it reaches the optimum; PPO-CMA's grows while it makes progress and shrinks
    only near the optimum.
    """
    methods = _methods_for(traces, methods, TEASER_METHODS, "teaser_figure")
    if traces is None:
        iters = list(iterations)
        if not iters or any(isinstance(i, bool) or int(i) != i or i < 1 for i in iters):
            raise ValueError(f"teaser_figure: iterations must be positive integers, got {iterations!r}")
        traces = didactic_traces(methods, seed=seed, iterations=max(iters))
    traces = _policy_traces(traces, "teaser_figure", methods)
    with style.apply_style():
        cols = {m: _check_iterations(tr, iterations, "teaser_figure") for m, tr in traces.items()}
        ncol = len(next(iter(cols.values())))
        fig = _new_figure(style.PANEL_SIZE * ncol, style.PANEL_SIZE * len(traces) + 0.55)
        axes = fig.subplots(len(traces), ncol, squeeze=False)
        for c in range(ncol):
            # one view per column (iteration), shared by the methods: the samples and ellipses
            # of that iteration, not a fixed box in which late iterations are a dot
            limits = _view([(tr, *_content(tr, cols[m][c], [0])) for m, tr in traces.items()])
            for r, (m, tr) in enumerate(traces.items()):
                ax = axes[r, c]
                draw_iteration(ax, tr, cols[m][c], limits=limits)
                if r == 0:
                    ax.set_title(f"iteration {cols[m][c]}")
                if c == 0:
                    ax.set_ylabel(style.method_label(m), fontsize=style.TITLE_SIZE)
        _legend(fig, drawn_kinds(fig))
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
        phases = _phase_of(tr)
        ks.append(len(phase_states(e, phases[0])) - 1)
    return min(ks)


def teaser_animation(traces: Mapping[str, Trace] | None = None, per_step: bool = False, seed: int = 0,
                     methods: Sequence[str] = TEASER_METHODS, iterations: int = 20, step_stride: int = 1,
                     interval: int | None = None) -> FuncAnimation:
    """The teaser as an animation: one frame per iteration, or with ``per_step`` one frame per
    minibatch step (every ``step_stride``-th), PPO and PPO-CMA side by side.

    Per-step frames map frame k (0..K) of a method with S recorded steps to step round(k S / K)
    (:func:`scaled_step`), so PPO-CMA's K variance steps take the first half of an iteration's
    frames and its K mean steps the second half.  The view follows the iterations: each one frames
    that iteration's samples and ellipses (``anim.frame_limits``), and a panel whose samples or
    mean are outside says so.  ``anim.frame_specs`` lists the frames.
    """
    methods = _methods_for(traces, methods, TEASER_METHODS, "teaser_animation")
    if traces is None:
        traces = didactic_traces(methods, seed=seed, iterations=iterations)
    traces = _policy_traces(traces, "teaser_animation", methods)
    frames = teaser_frames(traces, per_step=per_step, step_stride=step_stride)
    K = _frame_k(traces) if per_step else 1
    ks = sorted({k for _, k in frames})
    views: dict[int, tuple[float, float, float, float]] = {}
    for it in sorted({i for i, _ in frames}):
        views[it] = _view([(tr, *_content(tr, it, sorted({scaled_step(k, K, n_steps(tr[it - 1])) if per_step else 0
                                                          for k in ks})))
                           for tr in traces.values()])
    kinds = {"positive", "negative", "mean", "optimum"}
    if any(tr[i]["mirrored_actions"].shape[0] for tr in traces.values() for i in range(len(tr))):
        kinds.add("mirrored")
    if max(i for i, _ in frames) > 1 or per_step:
        kinds.add("trail")
    if per_step:
        kinds.add("reference")
    with style.apply_style():
        fig = _new_figure(style.PANEL_SIZE * 1.45 * len(traces), style.PANEL_SIZE * 1.45 + 0.9)
        axes = list(fig.subplots(1, len(traces), squeeze=False)[0])
        _legend(fig, kinds)
        title = fig.suptitle("iteration 1")
        panels = [_Panel(ax, views[frames[0][0]], _optimum(tr)) for ax, tr in zip(axes, traces.values())]
        for ax, m in zip(axes, traces):
            ax.set_title(style.method_label(m) + ("\nbefore the update" if per_step else ""))
        _freeze_layout(fig)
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
            panel.set_policy(*_state(e, s), trail=np.asarray(means),
                             reference=_state(e, 0) if s > 0 else None)
            panel.set_note(draw.off_view_note(views[it], e["actions"], _state(e, s)[0]))
            if per_step:
                panel.ax.title.set_text(f"{style.method_label(list(traces)[j])}\n{_step_label(e['step_phase'], s)}")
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


class _Panel:
    """A panel of an animation whose artists are made once and then updated in place (much
    faster than redrawing every frame): contours, history samples, samples, mirrored samples, the
    reference ellipse, the trail of means, the policy ellipse and mean, and the off-view note."""

    def __init__(self, ax, limits, optimum):
        self.ax = ax
        draw.setup_axes(ax, limits[:2], limits[2:], ticks=True)
        draw.draw_contours(ax, optimum=optimum, radii=CONTOUR_RADII)
        empty = np.zeros((0, 2))
        self.history = draw.draw_history(ax, empty)
        self.pos, self.neg = draw.draw_samples(ax, empty, np.zeros(0))
        self.mirrored = draw.draw_mirrored(ax, empty)
        (self.reference,) = ax.plot([], [], color=style.OLD, ls=(0, style.REFERENCE_DASHES), lw=style.REFERENCE_WIDTH,
                                    gid=draw.GIDS["reference"], zorder=style.REFERENCE_ZORDER)
        (self.trail,) = ax.plot([], [], color=style.TRAIL, lw=1.2, marker="o", ms=2.0, gid=draw.GIDS["trail"], zorder=2)
        (self.ellipse,) = ax.plot([], [], color=style.MEAN, lw=style.LINE_WIDTH, gid=draw.GIDS["ellipse"], zorder=4)
        self.dot = ax.scatter([np.nan], [np.nan], s=style.MEAN_SIZE, color=style.MEAN, gid=draw.GIDS["mean"],
                              zorder=5, linewidths=0)
        self.note = draw.draw_note(ax, "")

    def set_view(self, limits) -> None:
        self.ax.set_xlim(*limits[:2])
        self.ax.set_ylim(*limits[2:])

    def set_note(self, text: str) -> None:
        self.note.set_text(text)

    def set_history(self, actions=None) -> None:
        self.history.set_offsets(np.zeros((0, 2)) if actions is None else np.asarray(actions).reshape(-1, 2))

    def set_samples(self, actions, advantages, mirrored=None) -> None:
        pos, neg = draw.sign_masks(advantages)
        self.pos.set_offsets(actions[pos].reshape(-1, 2))
        self.neg.set_offsets(actions[neg].reshape(-1, 2))
        self.mirrored.set_offsets(np.zeros((0, 2)) if mirrored is None else np.asarray(mirrored).reshape(-1, 2))

    def set_policy(self, mean, cov, trail=None, reference=None) -> None:
        pts = draw.ellipse_points(mean, cov)
        self.ellipse.set_data(pts[:, 0], pts[:, 1])
        self.dot.set_offsets(np.asarray(mean).reshape(1, 2))
        if trail is not None and len(trail) > 1:
            self.trail.set_data(trail[:, 0], trail[:, 1])
        else:
            self.trail.set_data([], [])
        if reference is not None:
            ref = draw.ellipse_points(*reference)
            self.reference.set_data(ref[:, 0], ref[:, 1])
        else:
            self.reference.set_data([], [])


def _freeze_layout(fig: Figure) -> None:
    """Lay the figure out once (constrained layout), then keep it fixed for every frame."""
    fig.canvas.draw()
    fig.set_layout_engine("none")


def _step_label(phases: np.ndarray, s: int) -> str:
    """'before the update', or '<phase> step j/K' for recorded state s."""
    if s == 0:
        return "before the update"
    p = int(phases[s - 1])
    same = np.flatnonzero(phases == p)
    j = int(np.searchsorted(same, s - 1)) + 1
    return f"{PHASE_NAMES[p]} step {j}/{same.size}" if p != PHASE_JOINT else f"step {j}/{same.size}"


# --- Fig. 2: divergence within one iteration ----------------------------------------------------------

def divergence_rows(traces: Mapping[str, Trace]) -> list[tuple[str, str, int]]:
    """The rows of Fig. 2 as ``(method, label, phase)``: one row for a method trained jointly
    (PG, PPO), two for PPO-CMA (its variance phase, then its mean phase, which uses the mirrored
    samples)."""
    rows = []
    for m, tr in traces.items():
        phases = _phase_of(tr)
        if phases == [PHASE_JOINT]:
            rows.append((m, style.method_label(m), PHASE_JOINT))
        else:
            for p in phases:
                rows.append((m, f"{style.method_label(m)}\n{PHASE_NAMES[p]} phase", p))
    return rows


def _default_steps(K: int) -> list[int]:
    return sorted({0, max(1, K // 10), max(1, K // 4), max(1, K // 2), K})


def _divergence_panel(ax, tr: Trace, iteration: int, phase: int, k: int, limits) -> None:
    e = tr[iteration - 1]
    states = phase_states(e, phase)
    draw.setup_axes(ax, limits[:2], limits[2:], ticks=True)
    draw.draw_contours(ax, optimum=_optimum(tr), radii=CONTOUR_RADII)
    if phase == PHASE_VARIANCE:
        draw.draw_history(ax, history_samples(tr, iteration))
    draw.draw_samples(ax, e["actions"], e["advantages_raw"])
    if phase == PHASE_MEAN and e["mirrored_actions"].shape[0]:
        draw.draw_mirrored(ax, e["mirrored_actions"])
    if k > 0:
        draw.draw_reference(ax, *_state(e, states[0]))
        draw.draw_trail(ax, e["step_mean"][states[: k + 1], 0], marker="", lw=1.2)
    mean = _state(e, states[k])[0]
    draw.draw_policy(ax, *_state(e, states[k]))
    draw.draw_note(ax, draw.off_view_note(limits, e["actions"], mean))


def divergence_figure(traces: Mapping[str, Trace] | None = None, seed: int = 0,
                      steps: Sequence[int] | None = None, iteration: int = 1,
                      methods: Sequence[str] = DIVERGENCE_METHODS) -> Figure:
    """Fig. 2: the minibatch steps of one iteration, from the same samples, for PG, PPO and PPO-CMA.

    Rows: PG, PPO, PPO-CMA's variance phase (K steps on the Eq. 3 loss, mean held fixed; from
    iteration 2 on, the light-green dots are the earlier positive samples of its history, which it
    trains on too) and PPO-CMA's mean phase (K steps, variance held fixed, with the mirrored
    samples as open green circles).  Columns: the minibatch ``steps`` k of each row's phase (0 =
    before it; default 0, K/10, K/4, K/2, K).  Each panel draws one black 1-std ellipse, the policy
    after step k of its row, over the dashed purple ellipse it started from and the path of its
    mean.  PG walks off (away from the red samples, past the optimum, its variance collapsing),
    PPO's clipping stops early, PPO-CMA first stretches the variance towards the optimum and then
    moves the mean.

    Every panel shares one view, framing the samples and the ellipses of the methods that stay
    near them; a panel whose mean leaves the view (PG's) says where it went.
    """
    traces, rows, K, limits = _divergence_setup(traces, methods, seed, iteration, "divergence_figure")
    steps = _default_steps(K) if steps is None else list(steps)
    for k in steps:
        if isinstance(k, bool) or int(k) != k or not 0 <= k <= K:
            raise ValueError(f"divergence_figure: step {k!r} is out of range; allowed 0..{K} "
                             f"(K = {K} minibatch steps per phase)")
    if not steps:
        raise ValueError("divergence_figure: steps must name at least one minibatch step")
    with style.apply_style():
        # small multiples: a panel of 0.75 PANEL_SIZE keeps five columns at about the text width of a
        # book page, so its labels stay legible there instead of being scaled down to half size
        fig = _new_figure(style.PANEL_SIZE * 0.75 * len(steps) + 0.4, style.PANEL_SIZE * 0.75 * len(rows) + 0.7)
        axes = fig.subplots(len(rows), len(steps), squeeze=False)
        for r, (m, label, phase) in enumerate(rows):
            for c, k in enumerate(steps):
                ax = axes[r, c]
                _divergence_panel(ax, traces[m], iteration, phase, int(k), limits)
                if r == 0:
                    ax.set_title("before the update" if k == 0 else f"minibatch step {k}")
                if c == 0:
                    ax.set_ylabel(label, fontsize=style.TITLE_SIZE)
        _legend(fig, drawn_kinds(fig), reference_label="policy before the phase")
    return fig


def _divergence_setup(traces, methods, seed, iteration, who: str):
    """What Fig. 2's figure and animation share: validated traces (run when None), the panel rows,
    K (minibatch steps per phase of the shortest row) and the view: the samples, the history, the
    optimum and every recorded state of the iteration that has not walked off
    (:func:`walk_off_iteration`)."""
    methods = _methods_for(traces, methods, DIVERGENCE_METHODS, who)
    if isinstance(iteration, bool) or int(iteration) != iteration or iteration < 1:
        raise ValueError(f"{who}: iteration must be a positive integer, got {iteration!r}")
    if traces is None:
        traces = didactic_traces(methods, seed=seed, iterations=int(iteration))
    traces = _policy_traces(traces, who, methods, min_iterations=int(iteration))
    rows = divergence_rows(traces)
    K = min(len(phase_states(traces[m][iteration - 1], p)) - 1 for m, _, p in rows)
    limits = _view([(tr, *_content(tr, iteration, range(n_steps(tr[iteration - 1]) + 1), history=True))
                    for tr in traces.values()])
    return traces, rows, K, limits


def divergence_frames(traces: Mapping[str, Trace], iteration: int = 1, step_stride: int = 1) -> list[int]:
    """The frames of :func:`divergence_animation`: 0, stride, ..., F, with F the largest number of
    recorded steps S of the methods (K for PG and PPO, 2K for PPO-CMA)."""
    F = max(n_steps(tr[iteration - 1]) for tr in traces.values())
    frames = list(range(0, F + 1, int(step_stride)))
    if frames[-1] != F:
        frames.append(F)
    return frames


def divergence_animation(traces: Mapping[str, Trace] | None = None, seed: int = 0, iteration: int = 1,
                         methods: Sequence[str] = DIVERGENCE_METHODS, interval: int = 80,
                         step_stride: int = 1) -> FuncAnimation:
    """Fig. 2 as an animation, one panel per method, one frame per recorded minibatch step.

    PPO-CMA records 2K steps: K variance steps, then K mean steps.  Its panel plays them in that
    order, the variance phase first (the ellipse stretches towards the optimum around the old mean;
    from iteration 2 on over the light-green positive samples of its history), then the mean phase
    (the mean follows, with the mirrored samples as open circles), because that order is the point
    of the rank-mu update.  PG and PPO, with K joint steps, spread theirs over the same frames
    (:func:`scaled_step`).  Frame 0 is the policy before the update.  ``step_stride`` > 1 keeps
    every n-th frame (and the last), for a lighter page.

    ``anim.frame_specs`` lists the frames; ``anim.frame_phases[method]`` the phase
    (``ppocma.records.PHASE_*``, or None before the update) each frame of that method shows.
    """
    traces, rows, K, limits = _divergence_setup(traces, methods, seed, iteration, "divergence_animation")
    if isinstance(step_stride, bool) or int(step_stride) != step_stride or step_stride < 1:
        raise ValueError(f"divergence_animation: step_stride must be a positive integer, got {step_stride!r}")
    frames = divergence_frames(traces, iteration, int(step_stride))
    F = frames[-1]
    entries = {m: tr[iteration - 1] for m, tr in traces.items()}
    state_of = {m: [scaled_step(f, F, n_steps(e)) for f in frames] for m, e in entries.items()}
    phase_of = {m: [None if s == 0 else int(entries[m]["step_phase"][s - 1]) for s in state_of[m]] for m in traces}
    history = {m: history_samples(tr, iteration) for m, tr in traces.items()}
    kinds = {"positive", "negative", "mean", "reference", "trail", "optimum"}
    if any(e["mirrored_actions"].shape[0] and PHASE_MEAN in phase_of[m] for m, e in entries.items()):
        kinds.add("mirrored")
    if any(h.shape[0] for h in history.values()):
        kinds.add("history")
    with style.apply_style():
        n = len(traces)
        fig = _new_figure(max(style.PANEL_SIZE * 1.35 * n, 4.6), style.PANEL_SIZE * 1.35 + 1.05)
        axes = list(fig.subplots(1, n, squeeze=False)[0])
        _legend(fig, kinds)
        title = fig.suptitle(f"iteration {iteration}")
        panels = []
        for ax, (m, e) in zip(axes, entries.items()):
            panel = _Panel(ax, limits, _optimum(traces[m]))
            panel.set_samples(e["actions"], e["advantages_raw"])
            ax.set_title(f"{style.method_label(m)}\nbefore the update")
            panels.append((m, panel, e))
        _freeze_layout(fig)

    def update(f):
        j = frames.index(f)
        for m, panel, e in panels:
            s = state_of[m][j]
            phase = phase_of[m][j]
            panel.set_samples(e["actions"], e["advantages_raw"],
                              e["mirrored_actions"] if phase == PHASE_MEAN else None)
            panel.set_history(history[m] if phase == PHASE_VARIANCE else None)
            mean, cov = _state(e, s)
            panel.set_policy(mean, cov, trail=e["step_mean"][: s + 1, 0],
                             reference=_state(e, 0) if s > 0 else None)
            panel.set_note(draw.off_view_note(limits, e["actions"], mean))
            panel.ax.title.set_text(f"{style.method_label(m)}\n{_step_label(e['step_phase'], s)}")
        title.set_text(f"iteration {iteration}" + ("" if f == 0 else f", frame {f} of {F}"))  # panels name the step
        return []

    anim = FuncAnimation(fig, update, frames=frames, init_func=lambda: update(0), interval=interval,
                         blit=False, repeat=True, cache_frame_data=False)
    anim.frame_specs = frames
    anim.frame_phases = phase_of
    anim.frame_states = state_of
    anim.limits = limits
    anim.description = (f"Animation of the minibatch steps of iteration {iteration} for "
                        f"{', '.join(style.method_label(m) for m in traces)}, from the same samples")
    return anim


# --- Fig. 3: rank-mu versus EMNA ----------------------------------------------------------------------

RANK_MU_MEAN = (-1.0, -1.0)
RANK_MU_SIGMA = 0.4
RANK_MU_POPSIZE = 32


def rank_mu_data(seed: int = 0, mean: Sequence[float] = RANK_MU_MEAN, sigma: float = RANK_MU_SIGMA,
                 popsize: int = RANK_MU_POPSIZE) -> dict[str, np.ndarray]:
    """One real generation for Fig. 3: ``popsize`` samples from a fresh :class:`ppocma.es.CMAES`
    at ``mean`` with step size ``sigma``, ranked on the sphere ||x||^2 (the quadratic's
    objective), and the two estimates of :func:`ppocma.es.rank_mu_vs_emna` from them.  Adds
    ``old_cov`` (the covariance the samples were drawn from) for panel A."""
    from ppocma.es import CMAES, rank_mu_vs_emna
    from ppocma.problems import sphere

    es = CMAES(np.asarray(mean, dtype=np.float64), sigma, popsize=popsize, seed=seed)
    X = es.ask()
    data = rank_mu_vs_emna(X, sphere(X), es.mean)
    data["old_cov"] = es.cov
    return data


_RANK_MU_KEYS = ("samples", "fitness", "weights", "old_mean", "new_mean", "emna_cov", "rankmu_cov")


def _rank_mu_input(data, what: str) -> dict[str, np.ndarray]:
    if isinstance(data, Trace):
        require_kind(data, "es", what)
        e = data[0]
        from ppocma.es import rank_mu_vs_emna

        out = rank_mu_vs_emna(e["samples"], e["fitness"], e["old_mean"])
        out["old_cov"] = np.asarray(e["old_cov"])
        data = out
    if not isinstance(data, Mapping):
        raise ValueError(f"{what} needs the dict of ppocma.es.rank_mu_vs_emna (keys {', '.join(_RANK_MU_KEYS)}) "
                         f"or an 'es' Trace, got {type(data).__name__}")
    missing = [k for k in _RANK_MU_KEYS if k not in data]
    if missing:
        raise ValueError(f"{what} needs the dict of ppocma.es.rank_mu_vs_emna; missing keys {missing}")
    x = np.asarray(data["samples"], dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"{what} draws 2-D samples; got samples of shape {x.shape}")
    out = {k: np.asarray(v, dtype=np.float64) for k, v in data.items()}
    if "old_cov" not in out:
        # Not recorded: the unweighted spread of the samples around the old mean stands in for the
        # distribution they were drawn from (drawing only; panels C and D do not use it).
        d = x - out["old_mean"]
        out["old_cov"] = d.T @ d / x.shape[0]
    return out


def _rank_mu_limits(d: Mapping[str, np.ndarray]) -> tuple[float, float, float, float]:
    pts = np.concatenate([d["samples"], draw.ellipse_points(d["new_mean"], d["rankmu_cov"]),
                          draw.ellipse_points(d["old_mean"], d["old_cov"])])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, half = (lo + hi) / 2, max(hi - lo) / 2 * 1.12
    return c[0] - half, c[0] + half, c[1] - half, c[1] + half


def _weighted(ax, d, sel) -> None:
    """Selected samples sized by weight (Fig. 3 B), pruned ones faint."""
    w = d["weights"]
    x = d["samples"]
    ax.scatter(x[~sel, 0], x[~sel, 1], s=style.SAMPLE_SIZE * 0.6, color=style.PRUNED, linewidths=0,
               gid=draw.GIDS["pruned"], zorder=3)
    ax.scatter(x[sel, 0], x[sel, 1], s=weight_sizes(w[sel]), color=style.POSITIVE, linewidths=0,
               gid=draw.GIDS["weighted"], zorder=3)


def weight_sizes(weights) -> np.ndarray:
    """Scatter sizes growing linearly with the weights: 0.6x a plain sample for a weight near 0,
    5x for the largest weight."""
    w = np.asarray(weights, dtype=np.float64)
    top = w.max() if w.size and w.max() > 0 else 1.0
    return style.SAMPLE_SIZE * (0.6 + 4.4 * w / top)


def _rank_mu_panel(ax, d, panel: str, limits, cov=None, mean=None, t_label: str | None = None) -> None:
    sel = d["weights"] > 0
    draw.setup_axes(ax, limits[:2], limits[2:], ticks=False)
    draw.draw_contours(ax, optimum=(0.0, 0.0), radii=np.arange(0.25, 4.01, 0.25))
    if panel == "A":
        ax.scatter(d["samples"][:, 0], d["samples"][:, 1], s=style.SAMPLE_SIZE, color=style.TRAIL,
                   linewidths=0, gid="sample", zorder=3)
        draw.draw_policy(ax, d["old_mean"], d["old_cov"])
        return
    _weighted(ax, d, sel)
    if panel == "B":
        draw.draw_policy(ax, d["old_mean"], d["old_cov"])
        return
    draw.draw_reference(ax, d["old_mean"], d["old_cov"])
    new_mean = d["new_mean"] if mean is None else mean
    if cov is None:
        cov = d["emna_cov"] if panel == "C" else d["rankmu_cov"]
    ax.annotate("", xy=new_mean, xytext=d["old_mean"], zorder=4,
                arrowprops=dict(arrowstyle="->", color=style.TRAIL, lw=1.0, shrinkA=0, shrinkB=0))
    draw.draw_policy(ax, new_mean, cov)


RANK_MU_TITLES = {
    "A": "A) sampling",
    "B": "B) pruning and weighting",
    "C": "C) EMNA: mean and\ncovariance jointly",
    "D": "D) CMA-ES rank-\u03bc: covariance\nfirst, then the mean",
}


def rank_mu_figure(data: Mapping[str, np.ndarray] | Trace | None = None, seed: int = 0) -> Figure:
    """Fig. 3: joint versus separate updating of the mean and covariance, from the same samples.

    A) the samples and the distribution they came from; B) the worst half pruned (grey), the rest
    sized by their rank weight; C) EMNA: the weighted mean and the covariance around the NEW mean,
    which shrinks; D) CMA-ES's rank-mu update: the covariance around the OLD mean, then the mean
    moves, which elongates the ellipse along the progress direction.  The dashed ellipse is the
    old distribution; the arrow the step of the mean.

    ``data`` is the dict of :func:`ppocma.es.rank_mu_vs_emna` (optionally with ``old_cov``) or an
    ``"es"`` Trace (its first generation); ``None`` makes one generation with ``seed``
    (:func:`rank_mu_data`).
    """
    d = _rank_mu_input(rank_mu_data(seed) if data is None else data, "rank_mu_figure")
    limits = _rank_mu_limits(d)
    with style.apply_style():
        fig = _new_figure(style.PANEL_SIZE * 4, style.PANEL_SIZE + 0.45)
        axes = fig.subplots(1, 4, squeeze=False)[0]
        for ax, panel in zip(axes, "ABCD"):
            _rank_mu_panel(ax, d, panel, limits)
            ax.set_title(RANK_MU_TITLES[panel], loc="left")
    return fig


def rank_mu_animation(data: Mapping[str, np.ndarray] | Trace | None = None, seed: int = 0,
                      tween: int = 12, interval: int = 120) -> FuncAnimation:
    """Fig. 3 as an animation, EMNA (left) beside CMA-ES rank-mu (right), from the same samples.

    Frames: the samples (A), the pruning and weights (B), then ``2 * tween`` frames that move each
    distribution from the old one to its recorded new one.  The EMNA panel moves mean and
    covariance together; the rank-mu panel first changes the covariance with the mean at the old
    mean (the first ``tween`` frames), then moves the mean (the next ``tween``).  The in-between
    frames interpolate linearly between the two recorded end states; they are a picture of the
    order of the update, not iterates of it.
    """
    d = _rank_mu_input(rank_mu_data(seed) if data is None else data, "rank_mu_animation")
    if isinstance(tween, bool) or int(tween) != tween or tween < 1:
        raise ValueError(f"rank_mu_animation: tween must be a positive integer, got {tween!r}")
    tween = int(tween)
    limits = _rank_mu_limits(d)
    frames = ["A", "B"] + [("t", j) for j in range(1, 2 * tween + 1)]
    with style.apply_style():
        fig = _new_figure(style.PANEL_SIZE * 2.6, style.PANEL_SIZE * 1.3 + 0.5)
        axes = list(fig.subplots(1, 2, squeeze=False)[0])
        title = fig.suptitle("")

    def update(frame):
        with style.apply_style():
            for ax in axes:
                ax.cla()
            if frame in ("A", "B"):
                for ax, name in zip(axes, ("EMNA", "CMA-ES rank-\u03bc")):
                    _rank_mu_panel(ax, d, frame, limits)
                    ax.set_title(name)
                title.set_text(RANK_MU_TITLES[frame].replace("\n", " "))
                return []
            j = frame[1]
            t = j / (2 * tween)
            emna_mean = (1 - t) * d["old_mean"] + t * d["new_mean"]
            emna_cov = (1 - t) * d["old_cov"] + t * d["emna_cov"]
            t_cov, t_mean = min(1.0, j / tween), max(0.0, (j - tween) / tween)
            rm_cov = (1 - t_cov) * d["old_cov"] + t_cov * d["rankmu_cov"]
            rm_mean = (1 - t_mean) * d["old_mean"] + t_mean * d["new_mean"]
            _rank_mu_panel(axes[0], d, "C", limits, cov=emna_cov, mean=emna_mean)
            _rank_mu_panel(axes[1], d, "D", limits, cov=rm_cov, mean=rm_mean)
            axes[0].set_title("C) EMNA: mean and covariance jointly")
            axes[1].set_title("D) rank-\u03bc: " + ("covariance first" if j <= tween else "then the mean"))
            title.set_text(f"update, frame {j} of {2 * tween}")
        return []

    anim = FuncAnimation(fig, update, frames=frames, init_func=lambda: update("A"), interval=interval,
                         blit=False, repeat=True, cache_frame_data=False)
    anim.frame_specs = frames
    anim.description = ("Animation of one generation: EMNA moves mean and covariance together, "
                        "CMA-ES's rank-mu update first reshapes the covariance at the old mean, then moves the mean")
    return anim


# --- the variance over iterations ---------------------------------------------------------------------

def variance_series(trace: Trace) -> dict[str, np.ndarray]:
    """Per iteration 0..n (0 = the initial policy): the policy std (mean over the action
    dimensions of sqrt(diag C)) and the distance of the mean to the optimum, after each
    iteration's update, read from the records."""
    opt = _optimum(trace)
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
    methods = _methods_for(traces, methods, METHODS, "variance_figure")
    if traces is None:
        traces = didactic_traces(methods, seed=seed, iterations=iterations)
    traces = _policy_traces(traces, "variance_figure", methods)
    with style.apply_style():
        fig = _new_figure(style.PANEL_SIZE * 3.2, style.PANEL_SIZE * 1.35)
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


# --- saving ---------------------------------------------------------------------------------------------

def save_figure(fig: Figure, path: str | os.PathLike, dpi: float | None = None) -> Path:
    """Write ``fig`` to ``path`` (.png, .svg or .pdf) without timestamps or version strings, so the
    same figure writes the same bytes; written to a temporary file first, then renamed, so a
    failure leaves an existing file untouched."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SAVE_SUFFIXES:
        raise ValueError(f"save_figure: cannot write {path.name!r}; the file name must end in "
                         f"{', '.join(SAVE_SUFFIXES)}")
    if not path.parent.exists():
        raise ValueError(f"save_figure: the folder {str(path.parent)!r} does not exist")
    import matplotlib as mpl

    with atomic_path(path, suffix=suffix) as tmp, mpl.rc_context({"svg.hashsalt": "ppocma"}):
        fig.savefig(tmp, format=suffix[1:], dpi=dpi or style.DPI, metadata=_METADATA[suffix])
    return path


FIGURES = {
    "teaser": teaser_figure,
    "divergence": divergence_figure,
    "rank-mu": rank_mu_figure,
    "variance": variance_figure,
}
"""Figure functions by their command-line name."""

ANIMATIONS = {
    "teaser": teaser_animation,
    "divergence": divergence_animation,
    "rank-mu": rank_mu_animation,
}
"""Animation functions by their command-line name."""
