"""Fig. 2, divergence within one iteration: the minibatch steps of PG, PPO and PPO-CMA from the
same samples, as a figure (:func:`divergence_figure`) and as an animation (:func:`divergence_animation`)."""

from __future__ import annotations

from typing import Mapping, Sequence

from matplotlib.animation import FuncAnimation
from matplotlib.figure import Figure

from ppocma.records import PHASE_JOINT, PHASE_MEAN, PHASE_NAMES, PHASE_VARIANCE, Trace

from .. import draw, style
from .parts import (CONTOUR_RADII, Panel, didactic_traces, drawn_kinds, figure_legend, freeze_layout, history_samples,
                    methods_for, n_steps, new_figure, optimum_of, panel_content, phase_states, phases_of, policy_state,
                    policy_traces, scaled_step, shared_view, step_label)

DIVERGENCE_METHODS = ("pg", "ppo", "ppo-cma-m")
"""The methods of Fig. 2: PG, PPO and PPO-CMA (whose two phases get a row each)."""



def divergence_rows(traces: Mapping[str, Trace]) -> list[tuple[str, str, int]]:
    """The rows of Fig. 2 as ``(method, label, phase)``: one row for a method trained jointly
    (PG, PPO), two for PPO-CMA (its variance phase, then its mean phase, which uses the mirrored
    samples)."""
    rows = []
    for m, tr in traces.items():
        phases = phases_of(tr)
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
    draw.draw_contours(ax, optimum=optimum_of(tr), radii=CONTOUR_RADII)
    if phase == PHASE_VARIANCE:
        draw.draw_history(ax, history_samples(tr, iteration))
    draw.draw_samples(ax, e["actions"], e["advantages_raw"])
    if phase == PHASE_MEAN and e["mirrored_actions"].shape[0]:
        draw.draw_mirrored(ax, e["mirrored_actions"])
    if k > 0:
        draw.draw_reference(ax, *policy_state(e, states[0]))
        draw.draw_trail(ax, e["step_mean"][states[: k + 1], 0], marker="", lw=1.2)
    mean = policy_state(e, states[k])[0]
    draw.draw_policy(ax, *policy_state(e, states[k]))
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
        fig = new_figure(style.PANEL_SIZE * 0.75 * len(steps) + 0.4, style.PANEL_SIZE * 0.75 * len(rows) + 0.7)
        axes = fig.subplots(len(rows), len(steps), squeeze=False)
        for r, (m, label, phase) in enumerate(rows):
            for c, k in enumerate(steps):
                ax = axes[r, c]
                _divergence_panel(ax, traces[m], iteration, phase, int(k), limits)
                if r == 0:
                    ax.set_title("before the update" if k == 0 else f"minibatch step {k}")
                if c == 0:
                    ax.set_ylabel(label, fontsize=style.TITLE_SIZE)
        figure_legend(fig, drawn_kinds(fig), reference_label="policy before the phase")
    return fig


def _divergence_setup(traces, methods, seed, iteration, who: str):
    """What Fig. 2's figure and animation share: validated traces (run when None), the panel rows,
    K (minibatch steps per phase of the shortest row) and the view: the samples, the history, the
    optimum and every recorded state of the iteration that has not walked off
    (:func:`walk_off_iteration`)."""
    methods = methods_for(traces, methods, DIVERGENCE_METHODS, who)
    if isinstance(iteration, bool) or int(iteration) != iteration or iteration < 1:
        raise ValueError(f"{who}: iteration must be a positive integer, got {iteration!r}")
    if traces is None:
        traces = didactic_traces(methods, seed=seed, iterations=int(iteration))
    traces = policy_traces(traces, who, methods, min_iterations=int(iteration))
    rows = divergence_rows(traces)
    K = min(len(phase_states(traces[m][iteration - 1], p)) - 1 for m, _, p in rows)
    limits = shared_view([(tr, *panel_content(tr, iteration, range(n_steps(tr[iteration - 1]) + 1), history=True))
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
        fig = new_figure(max(style.PANEL_SIZE * 1.35 * n, 4.6), style.PANEL_SIZE * 1.35 + 1.05)
        axes = list(fig.subplots(1, n, squeeze=False)[0])
        figure_legend(fig, kinds)
        title = fig.suptitle(f"iteration {iteration}")
        panels = []
        for ax, (m, e) in zip(axes, entries.items()):
            panel = Panel(ax, limits, optimum_of(traces[m]))
            panel.set_samples(e["actions"], e["advantages_raw"])
            ax.set_title(f"{style.method_label(m)}\nbefore the update")
            panels.append((m, panel, e))
        freeze_layout(fig)

    def update(f):
        j = frames.index(f)
        for m, panel, e in panels:
            s = state_of[m][j]
            phase = phase_of[m][j]
            panel.set_samples(e["actions"], e["advantages_raw"],
                              e["mirrored_actions"] if phase == PHASE_MEAN else None)
            panel.set_history(history[m] if phase == PHASE_VARIANCE else None)
            mean, cov = policy_state(e, s)
            panel.set_policy(mean, cov, trail=e["step_mean"][: s + 1, 0],
                             reference=policy_state(e, 0) if s > 0 else None)
            panel.set_note(draw.off_view_note(limits, e["actions"], mean))
            panel.ax.title.set_text(f"{style.method_label(m)}\n{step_label(e['step_phase'], s)}")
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
