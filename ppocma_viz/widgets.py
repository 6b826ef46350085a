"""Slider explorer of the didactic problem: change N, H, epsilon, K, the learning rate, the seed or
the method and watch PPO or PPO-CMA re-train, then scrub through its iterations and minibatch steps.

``explore()`` returns an :class:`Explorer`, an ``ipywidgets.VBox``.  Training runs in a background
thread; setting changes are debounced (a burst of changes starts one run, with the last values) and
a run that a newer change supersedes stops at its next iteration.  The picture is an
``ipywidgets.Image`` updated in place with PNG bytes as iterations arrive, so it works in JupyterLab
without any plotting extension, and the explorer's ``image/png`` output is its current frame, which
a static page keeps.

Nothing here trains anything itself: each run is :func:`ppocma.didactic.didactic_agent` and its
``iterate()``; the picture reads the agent's records (:mod:`ppocma.records`) through the same
drawing pieces as the figures.
"""

from __future__ import annotations

import io
import threading
import time
from typing import Any

import ipywidgets as widgets
import numpy as np
import PIL.Image
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ppocma.config import METHODS, preset
from ppocma.records import Trace

from . import style
from . import draw
from .figures.parts import TEASER_LIMITS, Panel, legend_handles, n_steps, panel_content, shared_view, step_label
from .figures.variance import variance_series
from .sliders import StaticPicture
from .threads import one_torch_thread

BOUNDS: dict[str, tuple[float, float]] = {
    "N": (8, 512),
    "H": (1, 20),
    "epsilon": (0.001, 0.5),
    "K": (1, 200),
    "lr": (1e-5, 1e-2),
    "seed": (0, 999),
    "iterations": (1, 100),
}
"""Allowed range of each setting (the sliders' bounds)."""

LR_OPTIONS = (1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 3e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2)
"""Learning rates on the lr slider (3e-4 is the paper's table, 5e-4 the authors' code)."""
EPSILON_OPTIONS = (0.001, 0.0025, 0.005, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)
"""Clip ranges on the epsilon slider (0.2 the didactic example; 0.005 and 0.0025 the paper's
Roboschool and Humanoid PPO).

Both are sliders over fixed values because a float slider snaps its value to its step in the
browser and sends the snapped value back (0.125 becomes 0.13000000000000003, a log slider's 5e-4
becomes 5.0119e-4), which would re-run the training with a setting nobody chose.  The integer
sliders have step 1 for the same reason."""


def _options(values, value: float) -> list[float]:
    """The fixed values with ``value`` (already checked to lie in the bounds) added."""
    return sorted(set(values) | {float(value)})


DEFAULTS: dict[str, Any] = {"N": 64, "H": 5, "epsilon": 0.2, "K": 100, "lr": 5e-4}
"""The authors' didactic settings."""


def _check(name: str, value, integer: bool):
    lo, hi = BOUNDS[name]
    ok_type = (isinstance(value, (int, np.integer)) if integer else isinstance(value, (int, float, np.number)))
    if isinstance(value, bool) or not ok_type or not lo <= value <= hi:
        kind = "an integer" if integer else "a number"
        raise ValueError(f"explore: {name} must be {kind} in [{lo}, {hi}], got {value!r}")
    return int(value) if integer else float(value)


class Explorer(StaticPicture, widgets.VBox):
    """The slider panel; make it with :func:`explore`.  Its output is the live widget and its
    current frame as ``image/png`` (:class:`~ppocma_viz.sliders.StaticPicture`; :meth:`snapshot`
    gives the frame's PNG bytes).

    Attributes
    ----------
    sliders:
        ``{"N", "H", "epsilon", "K", "lr", "seed"}`` -> bounded ipywidgets sliders (N: actions per
        iteration; H: iterations of history for the variance network; epsilon: PPO's clip range;
        K: minibatch steps per phase; lr: Adam's learning rate).
    method:
        Dropdown of the methods (PG, PG-pos, PPO, PPO-CMA without and with mirroring).
    iteration, step:
        Scrubbers over the iterations of the last run and the recorded minibatch steps of one
        iteration (0 = before the update; PPO-CMA records K variance steps, then K mean steps).
    image:
        The picture, an ``ipywidgets.Image`` with PNG bytes.
    status:
        A line of text: running, done, or the error of the last run.
    run_count:
        Training runs started so far.
    trace:
        The :class:`~ppocma.records.Trace` of the last run (growing while it runs).
    """

    def __init__(self, method: str = "ppo-cma-m", seed: int = 0, N: int = 64, H: int = 5,
                 epsilon: float = 0.2, K: int = 100, lr: float = 5e-4, iterations: int = 20,
                 debounce: float = 0.15, redraw_interval: float = 0.5, dpi: float = 80, scale: float = 2.0):
        if method not in METHODS:
            raise ValueError(f"explore: unknown method {method!r}; choose one of {', '.join(METHODS)}")
        N, H, K, seed = (_check(n, v, True) for n, v in (("N", N), ("H", H), ("K", K), ("seed", seed)))
        epsilon, lr = _check("epsilon", epsilon, False), _check("lr", lr, False)
        self.iterations = _check("iterations", iterations, True)
        if not debounce >= 0 or not redraw_interval >= 0:
            raise ValueError(f"explore: debounce and redraw_interval must be >= 0 seconds, got "
                             f"{debounce!r} and {redraw_interval!r}")
        self.debounce = float(debounce)
        self.redraw_interval = float(redraw_interval)
        if not dpi > 0 or not scale >= 1:
            raise ValueError(f"explore: dpi must be > 0 and scale >= 1, got {dpi!r} and {scale!r}")
        self.dpi = float(dpi)
        self.scale = float(scale)

        wide = widgets.Layout(width="320px")
        sd = {"description_width": "70px"}
        self.sliders: dict[str, widgets.Widget] = {
            "N": widgets.IntSlider(value=N, min=BOUNDS["N"][0], max=BOUNDS["N"][1], step=1,
                                   description="N", tooltip="actions sampled per iteration", layout=wide, style=sd),
            "H": widgets.IntSlider(value=H, min=BOUNDS["H"][0], max=BOUNDS["H"][1], step=1,
                                   description="H", tooltip="iterations of history for the variance network",
                                   layout=wide, style=sd),
            "epsilon": widgets.SelectionSlider(options=[(f"{v:g}", v) for v in _options(EPSILON_OPTIONS, epsilon)],
                                               value=epsilon, description="\u03b5", tooltip="PPO's clip range",
                                               layout=wide, style=sd),
            "K": widgets.IntSlider(value=K, min=BOUNDS["K"][0], max=BOUNDS["K"][1], step=1, description="K",
                                   tooltip="minibatch steps per phase", layout=wide, style=sd),
            "lr": widgets.SelectionSlider(options=[(f"{v:.0e}", v) for v in _options(LR_OPTIONS, lr)], value=lr,
                                          description="lr", tooltip="Adam learning rate", layout=wide, style=sd),
            "seed": widgets.IntSlider(value=seed, min=BOUNDS["seed"][0], max=BOUNDS["seed"][1], step=1,
                                      description="seed", layout=wide, style=sd),
        }
        self.method = widgets.Dropdown(options=[(style.method_label(m), m) for m in METHODS], value=method,
                                       description="method", layout=wide, style=sd)
        self.iteration = widgets.IntSlider(value=1, min=1, max=1, description="iteration", layout=wide,
                                           style=sd, continuous_update=True)
        self.step = widgets.IntSlider(value=0, min=0, max=1, description="step", layout=wide, style=sd,
                                      continuous_update=True)
        # drawn at scale x dpi and shown at dpi: sharp on a high-density (laptop) screen
        self.image = widgets.Image(format="png", value=b"", width=f"{round(7.6 * self.dpi)}px")
        self.status = widgets.HTML(value="")

        self.run_count = 0
        self.last_error: BaseException | None = None
        self.trace: Trace | None = None
        self._settings_run: dict[str, Any] | None = None
        self._follow = True
        self._suspend = 0
        self._last_render = 0.0
        self._render_lock = threading.RLock()
        self._cond = threading.Condition()
        self._requested = 1          # the first run is requested at once, without debouncing
        self._started = 0
        self._finished = 0
        self._running = False
        self._closed = False
        self._last_change = -np.inf

        with style.apply_style():
            self.figure = Figure(figsize=(7.6, 3.9), dpi=self.dpi * self.scale, layout="constrained")
            FigureCanvasAgg(self.figure)
            self._ax_policy, self._ax_curve = self.figure.subplots(1, 2, width_ratios=[1.0, 1.15])
        self._make_artists()

        for w in list(self.sliders.values()) + [self.method]:
            w.observe(self._on_setting, names="value")
        self.iteration.observe(self._on_scrub, names="value")
        self.step.observe(self._on_scrub, names="value")
        self._enable_for_method()

        s = self.sliders
        super().__init__([
            widgets.HBox([self.method, s["seed"]]),
            widgets.HBox([s["N"], s["K"]]),
            widgets.HBox([s["H"], s["epsilon"]]),
            widgets.HBox([s["lr"]]),
            self.image,
            widgets.HBox([self.iteration, self.step]),
            self.status,
        ])
        self._set_status("starting")
        self._worker = threading.Thread(target=self._loop, name="ppocma-explorer", daemon=True)
        self._worker.start()

    # --- settings -------------------------------------------------------------------------------
    def settings(self) -> dict[str, Any]:
        """The current values: method, N, H, epsilon, K, lr, seed."""
        out = {k: w.value for k, w in self.sliders.items()}
        out["method"] = self.method.value
        return out

    def config_overrides(self, settings: dict[str, Any] | None = None) -> dict[str, Any]:
        """The :class:`ppocma.config.Config` fields a run with ``settings`` uses: N is
        ``iteration_budget``, K ``minibatch_steps``, H ``history_len`` (1 for the methods without a
        separate variance network), epsilon ``clip_eps``, lr ``learning_rate``."""
        s = self.settings() if settings is None else settings
        return dict(iteration_budget=int(s["N"]), minibatch_steps=int(s["K"]),
                    history_len=int(s["H"]) if preset(s["method"]).keeps_history else 1, clip_eps=float(s["epsilon"]),
                    learning_rate=float(s["lr"]))

    def _enable_for_method(self) -> None:
        cfg = preset(self.method.value)
        self.sliders["H"].disabled = not cfg.keeps_history
        self.sliders["epsilon"].disabled = not cfg.ppo_clip

    def _on_setting(self, change) -> None:
        if change["owner"] is self.method:
            self._enable_for_method()
        with self._cond:
            self._requested += 1
            self._last_change = time.monotonic()
            self._cond.notify_all()

    # --- the background run ---------------------------------------------------------------------
    def _loop(self) -> None:
        one_torch_thread()
        while True:
            with self._cond:
                while self._requested == self._started and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                while True:  # debounce: wait until no change came for `debounce` seconds
                    remaining = self._last_change + self.debounce - time.monotonic()
                    if remaining <= 0 or self._closed:
                        break
                    self._cond.wait(remaining)
                if self._closed:
                    return
                generation = self._requested
                self._started = generation
                self._running = True
            try:
                self._run(generation)
            except BaseException as exc:  # shown to the user; the last good trace stays
                self.last_error = exc
                self._set_status(f"error: {exc}", error=True)
            finally:
                with self._cond:
                    self._running = False
                    self._finished = generation
                    self._cond.notify_all()

    def _superseded(self, generation: int) -> bool:
        with self._cond:
            return self._requested != generation or self._closed

    def _run(self, generation: int) -> None:
        from ppocma.didactic import didactic_agent

        settings = self.settings()
        overrides = self.config_overrides(settings)
        if self._settings_run == {**overrides, "method": settings["method"], "seed": settings["seed"]} \
                and self.trace is not None and len(self.trace) == self.iterations:
            self._set_status(self._done_text())
            return  # an irrelevant setting changed (H for PPO, epsilon for PPO-CMA): nothing to rerun
        self.run_count += 1
        self.last_error = None
        self._follow = True
        self._set_status(f"training {style.method_label(settings['method'])}: iteration 0/{self.iterations}")
        agent = didactic_agent(settings["method"], seed=int(settings["seed"]), record=True, **overrides)
        for i in range(self.iterations):
            if self._superseded(generation):
                return
            agent.iterate()
            self.trace = Trace(agent.trace.kind, agent.trace.meta, list(agent.trace.entries))
            self._settings_run = {**overrides, "method": settings["method"], "seed": settings["seed"]}
            last = i + 1 == self.iterations
            self._set_status(self._done_text() if last else
                             f"training {style.method_label(settings['method'])}: iteration {i + 1}/{self.iterations}")
            now = time.monotonic()
            if last or i == 0 or now - self._last_render >= self.redraw_interval:
                self._show_latest()

    def _done_text(self) -> str:
        n = self.iterations
        plural = "" if n == 1 else "s"
        return f"{style.method_label(self.method.value)}: {n} iteration{plural} done (runs: {self.run_count})"

    def _show_latest(self) -> None:
        """Move the scrubbers to the newest iteration (if following) and redraw once."""
        tr = self.trace
        n = len(tr)
        S = n_steps(tr[n - 1])
        self._suspend += 1
        try:
            self.iteration.max = n
            self.step.max = max(S, 1)
            if self._follow:
                self.iteration.value = n
                self.step.value = S
        finally:
            self._suspend -= 1
        self.redraw()

    def _on_scrub(self, change) -> None:
        if self._suspend:
            return
        if change["owner"] is self.iteration and self.trace is not None:
            self._follow = change["new"] == len(self.trace)
        self.redraw()

    # --- drawing ----------------------------------------------------------------------------------
    def _make_artists(self) -> None:
        """The picture's artists, made once and then updated in place by :meth:`redraw`."""
        with style.apply_style():
            ax, cx = self._ax_policy, self._ax_curve
            self._panel = Panel(ax, (*TEASER_LIMITS, *TEASER_LIMITS), np.zeros(2))
            self._title = ax.set_title(" \n ", fontsize=style.TITLE_SIZE)
            # two legends in one place, with and without mirrored samples: the one for the method
            # shown is visible, so the legend lists only what the panel draws
            kinds = ("positive", "negative", "mean", "reference", "trail", "optimum")
            self._legends = {mirror: self.figure.legend(
                handles=legend_handles(kinds + (("mirrored",) if mirror else ())),
                loc="outside lower center", ncols=4, handlelength=1.6, columnspacing=1.0) for mirror in (True, False)}
            # two quantities of one method: told apart by line style, in the method's colour (set by redraw)
            (self._std_line,) = cx.plot([], [], color=style.method_color(self.method.value), marker="o", ms=2.5,
                                        lw=1.3, ls=style.QUANTITY_LINESTYLES["std"], label="policy std")
            (self._dist_line,) = cx.plot([], [], color=style.method_color(self.method.value), marker="o", ms=2.5,
                                         lw=1.3, ls=style.QUANTITY_LINESTYLES["distance"],
                                         label="distance of the mean to the optimum")
            self._cursor = cx.axvline(0, color=style.TRAIL, lw=0.8, ls=":")
            cx.set_yscale("log")
            cx.set_xlim(0, self.iterations)
            cx.xaxis.set_major_locator(MaxNLocator(integer=True))
            cx.set_ylim(1e-3, 3.0)
            cx.set_xlabel("iteration")
            cx.set_title("the run so far", fontsize=style.TITLE_SIZE)
            cx.legend(loc="lower left")
        self._laid_out = False

    def redraw(self) -> None:
        """Draw the scrubbed iteration and step into :attr:`image` (the samples of that iteration,
        the policy after that many recorded minibatch steps, and the run's std and distance curves)."""
        tr = self.trace
        if tr is None:
            return
        with self._render_lock:
            it = min(max(1, self.iteration.value), len(tr))
            e = tr[it - 1]
            S = n_steps(e)
            s = min(max(0, self.step.value), S)
            self._panel.set_samples(e["actions"], e["advantages_raw"], e["mirrored_actions"])
            view = shared_view([(tr, *panel_content(tr, it, sorted({0, s})))])
            mirror = any(x["mirrored_actions"].shape[0] for x in tr.entries)
            for key, legend in self._legends.items():
                legend.set_visible(key == mirror)
            self._panel.set_view(view)
            self._panel.set_note(draw.off_view_note(view, e["actions"], e["step_mean"][s, 0]))
            means = [tr[j]["step_mean"][0, 0] for j in range(it)]
            if s > 0:
                means.append(e["step_mean"][s, 0])
            self._panel.set_policy(e["step_mean"][s, 0], e["step_cov"][s, 0], trail=np.asarray(means),
                                   reference=(e["step_mean"][0, 0], e["step_cov"][0, 0]) if s > 0 else None)
            self._title.set_text(f"{style.method_label(str(tr.meta['config']['name']))}, iteration {it}\n"
                                 f"{step_label(e['step_phase'], s)}")
            series = variance_series(tr)
            colour = style.method_color(str(tr.meta['config']['name']))
            self._std_line.set_data(series["iteration"], series["std"])
            self._dist_line.set_data(series["iteration"], series["distance"])
            for line in (self._std_line, self._dist_line):
                line.set_color(colour)
            x = it - 1 + s / max(S, 1)
            self._cursor.set_xdata([x, x])
            low = min(series["std"].min(), series["distance"].min())
            high = max(series["std"].max(), series["distance"].max())
            self._ax_curve.set_ylim(min(1e-3, low / 1.5), max(3.0, high * 1.5))
            if not self._laid_out:  # constrained layout once, then fixed: a redraw only draws
                self.figure.canvas.draw()
                self.figure.set_layout_engine("none")
                self._laid_out = True
            canvas = self.figure.canvas
            canvas.draw()  # one Agg draw, then PNG bytes (savefig would draw twice)
            w, h = canvas.get_width_height(physical=True)
            buf = io.BytesIO()
            PIL.Image.frombuffer("RGBA", (w, h), canvas.buffer_rgba(), "raw", "RGBA", 0, 1).convert("RGB") \
                .save(buf, format="PNG", compress_level=1)
            self.image.value = buf.getvalue()
            self._last_render = time.monotonic()

    def _set_status(self, text: str, error: bool = False) -> None:
        color = style.NEGATIVE if error else style.NOTE_TEXT
        self.status.value = f'<span style="color:{color}">{_escape(text)}</span>'

    # --- waiting, closing, display ------------------------------------------------------------------
    def wait(self, timeout: float | None = 120.0) -> bool:
        """Block until the requested run (after debouncing) has finished; True if it did within
        ``timeout`` seconds, False if it is still pending or running."""
        with self._cond:
            return self._cond.wait_for(
                lambda: self._finished == self._requested and not self._running, timeout=timeout)

    def close(self) -> None:
        """Stop the background thread (a running iteration finishes first) and close the widgets."""
        cond = getattr(self, "_cond", None)  # None when __init__ refused its arguments
        if cond is not None:
            with cond:
                self._closed = True
                cond.notify_all()
            for w in [*self.sliders.values(), self.method, self.iteration, self.step, self.image, self.status,
                      *self.children]:
                w.close()
        super().close()


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def explore(method: str = "ppo-cma-m", seed: int = 0, wait: bool = True, timeout: float = 300.0,
            **kw: Any) -> Explorer:
    """The slider explorer of the didactic problem (paper Sec. 4).

    Keyword arguments: ``N`` (actions per iteration, 64), ``H`` (history length, 5), ``epsilon``
    (PPO's clip range, 0.2), ``K`` (minibatch steps, 100), ``lr`` (5e-4), ``iterations`` (20),
    ``debounce`` (seconds without a change before a run starts, 0.15), ``redraw_interval``
    (least seconds between redraws while training, 0.5).  Values outside the
    sliders' bounds (:data:`BOUNDS`) raise ``ValueError``.

    With ``wait`` (the default) this returns once the first run has finished, so the first output
    is the finished picture, which is also what a static page shows; later changes run in the
    background.
    """
    ex = Explorer(method=method, seed=seed, **kw)
    if wait:
        ex.wait(timeout)
    return ex
