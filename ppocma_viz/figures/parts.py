"""What the paper's didactic figures share: the runs they draw, the checks of their inputs, the
policy at a recorded minibatch step, the view that frames a panel, the legend, and the panel of an
animation whose artists are updated in place.

The figures (:mod:`.teaser`, :mod:`.divergence`, :mod:`.variance`) and the slider panel
(:mod:`ppocma_viz.widgets`) are made of these; nothing here computes an update.  The axes are not
the authors' fixed [-2, 1] box: each view frames the samples and ellipses it shows
(:func:`ppocma_viz.draw.view_limits`), and a panel whose samples or mean are outside its view (PG's,
once it has walked off) says so in its corner.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ppocma.config import METHODS
from ppocma.records import PHASE_JOINT, PHASE_MEAN, PHASE_NAMES, PHASE_VARIANCE, Trace, require_kind

from .. import draw, style

TEASER_LIMITS = (-2.0, 1.0)
"""Axes of the authors' teaser animation, both coordinates (the slider panel's view before its first run)."""
CONTOUR_RADII = (0.5, 1.0, 1.5, 2.0, 2.5)
"""Contour circles of the objective -||a||^2 (the authors' animation)."""
TEASER_METHODS = ("ppo", "ppo-cma-m")
"""PPO and PPO-CMA side by side; ``pg`` and ``pg-pos`` can be added."""


# --- runs and input checks ------------------------------------------------------------------------

def didactic_traces(methods: Sequence[str] = TEASER_METHODS, seed: int = 0, iterations: int = 20,
                    **overrides: Any) -> dict[str, Trace]:
    """Run :func:`ppocma.didactic.run_didactic` for each method from the same seed.

    Keyword arguments override :class:`ppocma.config.Config` fields (``iteration_budget`` = N,
    ``minibatch_steps`` = K, ``history_len`` = H, ``clip_eps`` = epsilon, ...).
    """
    from ppocma.didactic import run_didactic

    methods = method_list(methods, "didactic_traces")
    return {m: run_didactic(m, seed=seed, iterations=iterations, **overrides) for m in methods}


def method_list(methods, what: str) -> list[str]:
    if isinstance(methods, str):
        methods = [methods]
    methods = list(methods)
    if not methods:
        raise ValueError(f"{what}: needs at least one method (known: {', '.join(METHODS)})")
    if len(set(methods)) != len(methods):
        raise ValueError(f"{what}: methods must not repeat, got {methods}")
    return methods


def methods_for(traces, methods, default, what: str) -> list[str]:
    """The methods to draw: ``methods``; with ``traces`` given and ``methods`` left at its default,
    every method in ``traces`` (a dict keeps its order)."""
    if traces is not None and methods is default:
        if isinstance(traces, Trace):
            return [str(traces.meta.get("config", {}).get("name", "trace"))]
        if isinstance(traces, Mapping):
            return method_list(list(traces), what)
        return list(default)
    return method_list(methods, what)


def policy_traces(traces, what: str, methods: Sequence[str] | None = None,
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


def optimum_of(trace: Trace) -> np.ndarray:
    opt = trace.meta.get("optimum") if isinstance(trace.meta, dict) else None
    return np.zeros(2) if opt is None else np.asarray(opt, dtype=np.float64)


def check_iterations(trace: Trace, iterations: Sequence[int], what: str) -> list[int]:
    out = []
    for i in iterations:
        if isinstance(i, bool) or int(i) != i or not 1 <= i <= len(trace):
            raise ValueError(f"{what}: iteration {i!r} is out of range; allowed 1..{len(trace)} "
                             f"(the trace has {len(trace)} iterations)")
        out.append(int(i))
    return out


def new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def policy_state(entry: Mapping[str, np.ndarray], s: int) -> tuple[np.ndarray, np.ndarray]:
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


def phases_of(trace: Trace) -> list[int]:
    phases = set(np.unique(trace[0]["step_phase"]).tolist())
    return [p for p in (PHASE_VARIANCE, PHASE_MEAN, PHASE_JOINT) if p in phases]


# --- the view -------------------------------------------------------------------------------------

WALK_OFF_MARGIN = 0.5
"""How far outside the box of its own samples (as a fraction of the box's larger side) an update
may take the mean before the method counts as having walked off (PG in its first iteration)."""


def sample_box(entry) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(entry["actions"], dtype=np.float64)
    lo, hi = a.min(axis=0), a.max(axis=0)
    pad = WALK_OFF_MARGIN * float(np.max(hi - lo))
    return lo - pad, hi + pad


def outside_box(point, box) -> bool:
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
        if outside_box(e["step_mean"][-1, 0], sample_box(e)):
            return i
    return len(trace) + 1


def panel_content(trace: Trace, iteration: int, states: Sequence[int], mirrored: bool = True,
             history: bool = False) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """What a panel of ``iteration`` draws, split into what should frame the view and what walked
    off (:func:`walk_off_iteration`): the samples, the mirrored samples and the ellipses of the
    recorded ``states``."""
    e = trace[iteration - 1]
    gone = iteration > walk_off_iteration(trace)
    box = sample_box(e)
    keep, off = [], []
    (off if gone else keep).append(e["actions"])
    if mirrored and e["mirrored_actions"].shape[0]:
        (off if gone else keep).append(e["mirrored_actions"])
    if history:
        keep.append(history_samples(trace, iteration))
    for s in states:
        mean, cov = policy_state(e, int(s))
        (off if gone or outside_box(mean, box) else keep).append(draw.ellipse_points(mean, cov, n=32))
    return keep, off


def shared_view(panels: Sequence[tuple[Trace, list[np.ndarray], list[np.ndarray]]]) -> tuple[float, float, float, float]:
    """One view for panels that share axes: it frames every panel's kept content and the optimum;
    only when nothing is kept (every method walked off) does it frame the rest."""
    keep = [p for _, k, _ in panels for p in k]
    if not keep:
        keep = [p for _, _, o in panels for p in o]
    return draw.view_limits(keep + [optimum_of(tr) for tr, _, _ in panels])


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
            keep, off = panel_content(run, it, [0, n_steps(run[it - 1])])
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


def figure_legend(fig: Figure, kinds, reference_label: str = "policy before the update"):
    """The figure's legend below its panels, listing only the ``kinds`` drawn, in as many rows as
    the figure's width needs (so no entry is cut off at its edges)."""
    handles = legend_handles(kinds, reference_label)
    width = fig.get_figwidth()
    ncols = max(1, min(len(handles), int(width / 1.45)))
    return fig.legend(handles=handles, loc="outside lower center", ncols=ncols, handlelength=1.6,
                      columnspacing=1.0)



class Panel:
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


def freeze_layout(fig: Figure) -> None:
    """Lay the figure out once (constrained layout), then keep it fixed for every frame."""
    fig.canvas.draw()
    fig.set_layout_engine("none")


def step_label(phases: np.ndarray, s: int) -> str:
    """'before the update', or '<phase> step j/K' for recorded state s."""
    if s == 0:
        return "before the update"
    p = int(phases[s - 1])
    same = np.flatnonzero(phases == p)
    j = int(np.searchsorted(same, s - 1)) + 1
    return f"{PHASE_NAMES[p]} step {j}/{same.size}" if p != PHASE_JOINT else f"step {j}/{same.size}"
