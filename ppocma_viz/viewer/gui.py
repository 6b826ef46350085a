"""The didactic viewer's GUI and its export.

:class:`DidacticViewer` ties the training worker (:mod:`.worker`) and the scene (:mod:`.scene`) to a
viser server (:mod:`.server`) and its GUI: method dropdowns (one method or two side by side),
sliders for N, H, epsilon, K, the learning rate and the seed, play / pause / step, scrubbers for the
iteration and the minibatch step, and readouts of the mean, the std and the objective.  Above the
controls, in screen space, the panel's head holds the caption and the legend (and hides viser's
toasts, :func:`ppocma_viz.viewer.page.live_header_html`); the scene holds no legend object.

:func:`export_didactic` records the scene of a finished run, frame by frame with sleeps, into a
standalone HTML page (viser's scene serializer) that plays with no server.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ppocma.config import PRESETS, preset
from ppocma.didactic import run_didactic
from ppocma.records import Trace, require_kind

from .. import style
from .page import framed_page, live_header_html
from .scene import DidacticScene, frame_state
from .server import ServedViewer, make_server, markdown_text, server_url, stop_server
from .worker import NO_COMPARE, SIDES, Settings, TrainingWorker

FRAMES_PER_ITERATION = 25
"""Playback frames per iteration at speed 1 (at :attr:`DidacticViewer.fps` frames a second)."""
SPEED_RANGE = (0.25, 4.0)
"""Playback speeds the GUI's slider offers (iterations per second relative to speed 1)."""


class DidacticViewer(ServedViewer):
    """The didactic problem in the browser, trained live in a background thread.

    Parameters are the initial GUI values (see :class:`Settings`); ``server`` reuses a viser server,
    otherwise one is started on ``host``/``port``.  ``autoplay`` starts playback at once;
    ``debounce`` is how long a parameter change waits for a newer one before training starts.

    Handles for scripts and tests: :attr:`sliders` (``N``, ``H``, ``epsilon``, ``K``, ``lr``,
    ``seed``), :attr:`method` and :attr:`compare` dropdowns, :attr:`iteration` and :attr:`step`
    scrubbers, :attr:`buttons` (``play``, ``pause``, ``step``), :attr:`toggles` (``surface``,
    ``tube``, ``contours``); :meth:`records`, :meth:`wait`, :meth:`wait_for_records`,
    :attr:`run_count`, :attr:`draw_count`.
    """

    fps = 20.0

    def __init__(self, server: Any = None, *, method: str = "ppo-cma-m", compare: str | None = None, N: int = 64,
                 H: int = 5, epsilon: float = 0.2, K: int = 100, lr: float = 5e-4, seed: int = 0,
                 iterations: int = 20, host: str = "127.0.0.1", port: int = 8080, autoplay: bool = True,
                 debounce: float = 0.2):
        initial = Settings(method=method, compare=compare, N=N, H=H, epsilon=epsilon, K=K, lr=lr, seed=seed,
                           iterations=iterations).validate()
        self._own_server = server is None
        self.server = make_server(host, port, label="PPO-CMA viewer") if server is None else server
        self._lock = threading.RLock()
        self._local = threading.local()
        self._stopped = False
        self._settings = initial
        self._records: dict[str, list[dict]] = {}
        self._view_stale = False   # new iterations arrived: fit the view before the next frame
        self._view_new_run = True  # ... to a new run alone (else only widen it)
        self._view_index: int | None = None  # the iteration a zoomed view frames
        self._generation = 0
        self._follow = True
        self._frame = (0, 0)
        self.playing = bool(autoplay)
        self.autoplay = bool(autoplay)
        self._user_stopped = False
        self.speed = 1.0
        self.draw_count = 0
        self.last_draw: tuple[int, float] = (0, 0.0)
        """(generation, time.perf_counter()) of the latest redraw."""
        self.status_text = ""
        self.refused_count = 0
        """GUI values refused as outside the limits or not numbers (the GUI was set back)."""

        self.scene = DidacticScene(self.server.scene, scene_legend=False)  # the legend is in the GUI panel
        self._build_gui(initial)
        self.scene.layout(initial.methods())
        self._set_camera()
        self.server.on_client_connect(self._on_connect)

        self.worker = TrainingWorker(self._publish, self._on_status, debounce=debounce)
        self._player = threading.Thread(target=self._play_loop, name="ppocma-viewer-playback", daemon=True)
        self._player.start()
        self._request(initial)

    # -- public API ------------------------------------------------------------------------------
    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        return server_url(self.server)

    @property
    def run_count(self) -> int:
        """Training runs started so far (a burst of changes within the debounce counts once)."""
        return self.worker.run_count

    @property
    def generation(self) -> int:
        return self._generation

    def settings(self) -> Settings:
        """The settings of the latest accepted request."""
        return self._settings

    def records(self, side: str = "A") -> list[dict]:
        """The records of the current run for panel ``side``, oldest first."""
        with self._lock:
            return list(self._records.get(side, []))

    def trace(self, side: str = "A") -> Trace:
        """The current run of panel ``side`` as a :class:`ppocma.records.Trace`."""
        s = self._settings
        methods = s.methods()
        if side not in SIDES[:len(methods)]:
            raise ValueError(f"no panel {side!r}; panels: {', '.join(SIDES[:len(methods)])}")
        return Trace("policy", meta={"method": methods[SIDES.index(side)], "seed": s.seed}, entries=self.records(side))

    def wait(self, timeout: float | None = 60.0) -> bool:
        """Wait for the latest request's training to finish (or be superseded); False on timeout."""
        return self.worker.wait(timeout)

    def wait_for_records(self, n: int = 1, timeout: float = 60.0, side: str | None = None) -> bool:
        """Wait until the current run has at least ``n`` records on ``side`` (every panel if None)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                sides = [side] if side else list(self._sides())
                if all(len(self._records.get(s, [])) >= n for s in sides):
                    return True
            if self.worker.last_error is not None and not self.worker.busy():
                return False
            time.sleep(0.02)
        return False

    def update(self, **changes: Any) -> int:
        """Change settings as the GUI would (``update(N=32, method="ppo")``); returns the generation."""
        fields = {f.name for f in dataclasses.fields(Settings)}
        unknown = set(changes) - fields
        if unknown:
            raise ValueError(f"unknown setting(s) {sorted(unknown)}; known: {', '.join(sorted(fields))}")
        new = dataclasses.replace(self._settings, **changes).validate()
        with self._quiet():
            self._write_gui(new)
        return self._request(new)

    def show(self, iteration: int, step: int | None = None) -> None:
        """Show 1-based ``iteration`` at minibatch ``step`` (default: the last) and stop following."""
        with self._lock:
            self._follow = False
            self._frame = (int(iteration) - 1, self._steps_max() if step is None else int(step))
        self._render()

    def play(self) -> None:
        self._user_stopped = False
        with self._lock:
            n = self._available()
            index, step = self._frame
            if n and index >= n - 1 and step >= self._steps_max() and not self.worker.busy():
                self._frame = (0, 0)  # at the end: play again from the start
            self.playing = True
            self._follow = False

    def pause(self) -> None:
        self.playing = False
        self._user_stopped = True

    def step_forward(self) -> None:
        """Pause and advance one minibatch step (into the next iteration after the last step)."""
        self.playing = False
        self._user_stopped = True
        with self._lock:
            self._follow = False
            self._advance(1)
        self._render()

    def stop_work(self) -> None:
        """Stop training and playback."""
        self._stopped = True
        self.worker.stop()
        self._player.join(5)

    # -- GUI -------------------------------------------------------------------------------------
    def _build_gui(self, s: Settings) -> None:
        gui = self.server.gui
        # first, above the controls and in screen space: the caption, the legend, no toasts
        self.header = gui.add_html(self._header(s.methods()))
        with gui.add_folder("Method"):
            self.method = gui.add_dropdown("method", PRESETS, initial_value=s.method,
                                           hint="the preset (Config) trained in panel A")
            self.compare = gui.add_dropdown("side by side", (NO_COMPARE,) + PRESETS,
                                            initial_value=s.compare or NO_COMPARE,
                                            hint="a second method trained with the same seed, shown in panel B")
        with gui.add_folder("Parameters"):
            def slider(label, low, high, step, value, hint):
                # the range widens to take an initial value given outside it (--seed 1000, --N 2000)
                return gui.add_slider(label, min=min(low, value), max=max(high, value), step=step,
                                      initial_value=value, hint=hint)

            self.sliders = {
                "N": slider("N", 4, 512, 1, int(s.N), "N: actions sampled per iteration"),
                "H": slider("H", 1, 20, 1, int(s.H), "H: iterations of history for the variance network (PPO-CMA only)"),
                "epsilon": slider("epsilon", 0.01, 1.0, 0.01, float(s.epsilon), "epsilon: PPO's clip range (PPO only)"),
                "K": slider("K", 1, 300, 1, int(s.K), "K: minibatch steps per phase"),
                "lr": slider("learning rate", 1e-4, 1e-2, 1e-4, float(s.lr), "Adam learning rate"),
                "seed": slider("seed", 0, 99, 1, int(s.seed), "seeds the networks, the samples and the minibatches"),
            }
        with gui.add_folder("Playback"):
            self.buttons = {"play": gui.add_button("Play"), "pause": gui.add_button("Pause"),
                            "step": gui.add_button("Step")}
            self.iteration = gui.add_slider("iteration", min=1, max=int(s.iterations), step=1, initial_value=1)
            self.step = gui.add_slider("minibatch step", min=0, max=self._steps_max(s), step=1, initial_value=0)
            self.speed_slider = gui.add_slider("speed", min=SPEED_RANGE[0], max=SPEED_RANGE[1], step=0.25,
                                               initial_value=1.0)
        with gui.add_folder("Scene"):
            self.toggles = {
                "contours": gui.add_checkbox("contours", initial_value=True),
                "surface": gui.add_checkbox("height surface", initial_value=False),
                "tube": gui.add_checkbox("variance tube", initial_value=False,
                                         hint="the 1-std ellipses of past iterations stacked along z"),
                "zoom": gui.add_checkbox("zoom to the iteration", initial_value=False,
                                         hint="axes framing the shown iteration (they change once per iteration), "
                                              "instead of the whole run"),
            }
        with gui.add_folder("Readout"):
            self.readout = gui.add_markdown("")
            self.status = gui.add_markdown("")
            self.progress = gui.add_progress_bar(0.0, animated=False)

        for handle in list(self.sliders.values()) + [self.method, self.compare]:
            handle.on_update(self._on_setting)
        self.iteration.on_update(self._on_scrub)
        self.step.on_update(self._on_scrub)
        self.speed_slider.on_update(self._on_speed)
        self.buttons["play"].on_click(lambda e: self.play())
        self.buttons["pause"].on_click(lambda e: self.pause())
        self.buttons["step"].on_click(lambda e: self.step_forward())
        for t in self.toggles.values():
            t.on_update(self._on_toggle)
        self._sync_h_slider(s)

    def _header(self, methods: Sequence[str]) -> str:
        """The GUI panel's head for panels of ``methods``: :func:`live_caption` and the legend."""
        return live_header_html(live_caption(methods), self.scene.legend_html(methods))

    @contextlib.contextmanager
    def _quiet(self):
        """Set GUI values from code without treating them as the user's changes."""
        previous = getattr(self._local, "quiet", False)
        self._local.quiet = True
        try:
            yield
        finally:
            self._local.quiet = previous

    def _is_quiet(self) -> bool:
        return getattr(self._local, "quiet", False)

    def _gui_settings(self) -> Settings:
        """The settings the GUI shows; a value a client sent outside the limits raises ``ValueError``."""
        sl = self.sliders

        def number(name: str) -> float:
            value = sl[name].value
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number; got {value!r}")
            return value

        def whole(name: str) -> int | float:
            value = number(name)
            return int(value) if value == int(value) else value  # a fraction is refused by validate()

        compare = self.compare.value
        return Settings(method=self.method.value, compare=None if compare == NO_COMPARE else compare,
                        N=whole("N"), H=whole("H"), epsilon=round(float(number("epsilon")), 6),
                        K=whole("K"), lr=round(float(number("lr")), 8), seed=whole("seed"),
                        iterations=self._settings.iterations, minibatch=self._settings.minibatch).validate()

    def _write_gui(self, s: Settings) -> None:
        self.method.value = s.method
        self.compare.value = s.compare or NO_COMPARE
        for name, value in (("N", s.N), ("H", s.H), ("epsilon", s.epsilon), ("K", s.K), ("lr", s.lr), ("seed", s.seed)):
            handle = self.sliders[name]
            handle.min, handle.max = min(handle.min, value), max(handle.max, value)  # a browser would clamp it
            handle.value = value

    def _sync_h_slider(self, s: Settings) -> None:
        history = any(preset(m).keeps_history for m in s.methods())
        ppo = any(preset(m).ppo_clip for m in s.methods())
        self.sliders["H"].disabled = not history
        self.sliders["epsilon"].disabled = not ppo

    def _on_setting(self, event: Any) -> None:
        if self._is_quiet() or self._stopped:
            return
        try:
            self._request(self._gui_settings())
        except ValueError as exc:
            with self._quiet():  # show the setting still in force, not the refused value
                self._write_gui(self._settings)
            self._set_status(f"{exc}; still showing {self._settings.describe()}", lead="not started")
            self.refused_count += 1

    def _on_scrub(self, event: Any) -> None:
        if self._is_quiet():
            return
        values = (self.iteration.value, self.step.value)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
            self.refused_count += 1
            self._render()  # puts the scrubbers back on the frame shown
            return
        with self._lock:
            self._follow = False
            self.playing = False
            self._user_stopped = True
            self._frame = (int(np.clip(values[0], 1, 10**9)) - 1, int(np.clip(values[1], 0, 10**9)))
        self._render()

    def _on_speed(self, event: Any) -> None:
        value = self.speed_slider.value
        if (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                and SPEED_RANGE[0] <= value <= SPEED_RANGE[1]):
            self.speed = float(value)
            return
        with self._quiet():
            self.speed_slider.value = self.speed
        self._set_status(f"speed must be {SPEED_RANGE[0]:g}..{SPEED_RANGE[1]:g}; got {value!r}", lead="refused")
        self.refused_count += 1

    def _on_toggle(self, event: Any) -> None:
        self.scene.set_visibility(surface=self.toggles["surface"].value, tube=self.toggles["tube"].value,
                                  contours=self.toggles["contours"].value)
        with self._lock:
            self._view_stale = True
            self._view_new_run = True  # refit from scratch: the whole run, or the shown iteration
        self._render()

    def _on_connect(self, client: Any) -> None:
        """A (re)connecting client gets the scene from viser's message buffer; point its camera.
        With autoplay, a client that arrives after playback has reached the end sees the run play
        again from iteration 1 rather than its final frame (unless someone paused or scrubbed)."""
        try:
            self.scene.point_camera(client.camera)
        except Exception:  # a client that left again at once
            pass
        with self._lock:
            replay = (self.autoplay and not self.playing and not self._user_stopped and self._available() >= 1
                      and self._frame == (self._available() - 1, self._steps_max()))
        if replay:
            self.play()

    def _set_camera(self) -> None:
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self.scene.point_camera(self.server.initial_camera)
        for client in self.server.get_clients().values():
            self._on_connect(client)

    def _set_status(self, text: str, lead: str | None = None) -> None:
        """Show ``text`` (plain text, which may hold a client's value) in the status line, escaped;
        ``lead`` is a bold word of the viewer's own before it."""
        self.status_text = text if lead is None else f"{lead}: {text}"
        self.status.content = markdown_text(text) if lead is None else f"**{lead}:** {markdown_text(text)}"

    # -- training ---------------------------------------------------------------------------------
    def _request(self, s: Settings) -> int:
        s.validate()
        with self._lock:
            old_methods = self._settings.methods()
            self._settings = s
            self._records = {side: [] for side in SIDES[:len(s.methods())]}
            self._view_new_run = True  # the next frame fits the view to this run alone
            self._follow = True
            self._frame = (0, 0)
            self._generation = self.worker.request(s)
            generation = self._generation
        with self._quiet():
            self._sync_h_slider(s)
            smax = self._steps_max(s)
            self.step.value = min(int(self.step.value), smax)
            self.step.max = smax
            self.iteration.value = 1
            self.iteration.max = int(s.iterations)
        if s.methods() != old_methods:
            self.scene.layout(s.methods())
            self.header.content = self._header(s.methods())
            self._set_camera()
        self._set_status(f"training {s.describe()} ...")
        self.progress.value = 0.0
        return generation

    def _publish(self, generation: int, side: str, entry: dict) -> None:
        with self._lock:
            if generation != self._generation:
                return  # a stale run: never shown
            self._records[side].append(entry)
            self._view_stale = True
            n = self._available()
            follow = self._follow and not self.playing
            if follow and n >= 1:
                self._frame = (n - 1, self._steps_max())
        if follow:
            self._render(generation)

    def _on_status(self, generation: int, state: str, detail: str) -> None:
        if generation != self._generation:
            return
        s = self._settings
        if state == "running":
            done = int(detail.split("/")[0])
            self.progress.value = 100.0 * done / max(1, s.iterations)
            self._set_status(f"training {s.describe()}: iteration {detail}")
        elif state == "done":
            self.progress.value = 100.0
            self._set_status(f"done: {s.describe()}, {detail} iterations")
        elif state == "error":
            self._set_status(detail, lead="training failed")

    # -- frames -----------------------------------------------------------------------------------
    def _sides(self) -> tuple[str, ...]:
        return SIDES[:len(self._settings.methods())]

    def _available(self) -> int:
        """Iterations recorded in every panel."""
        return min((len(self._records.get(s, [])) for s in self._sides()), default=0)

    def _steps_max(self, s: Settings | None = None) -> int:
        s = s or self._settings
        return max(s.steps(m) for m in s.methods())

    def _advance(self, steps: int) -> bool:
        """Move the frame ``steps`` minibatch steps on; False when no more data is recorded yet."""
        n = self._available()
        if n == 0:
            return False
        index, step = self._frame
        smax = self._steps_max()
        step += steps
        while step > smax:
            if index + 1 >= n:
                self._frame = (n - 1, smax)
                return False
            index, step = index + 1, step - smax
        self._frame = (min(index, n - 1), step)
        return True

    def _play_loop(self) -> None:
        carry = 0.0
        while not self._stopped:
            time.sleep(1.0 / self.fps)
            if not self.playing:
                continue
            with self._lock:
                carry += self.speed * self._steps_max() / FRAMES_PER_ITERATION
                whole = int(carry)
                if whole < 1:
                    continue
                carry -= whole
                moved = self._advance(whole)
                at_end = (not moved and self._available() >= self._settings.iterations and not self.worker.busy())
            self._render()
            if at_end:
                self.playing = False

    def _render(self, generation: int | None = None) -> None:
        with self._lock:
            n = self._available()
            if n == 0:
                return
            s = self._settings
            index, step = self._frame
            index = int(np.clip(index, 0, n - 1))
            smax = self._steps_max()
            step = int(np.clip(step, 0, smax))
            self._frame = (index, step)
            readouts = []
            with self.server.atomic():
                if self.toggles["zoom"].value:
                    # zoomed: the view frames the shown iteration, so it changes when the
                    # iteration does, never between its minibatch steps
                    if self._view_stale or self._view_index != index:
                        self.scene.fit_view([self._records[sd][index:index + 1] for sd in self._sides()])
                        self._view_index = index
                        self._view_stale = self._view_new_run = False
                elif self._view_stale:
                    # the view fits the whole run so far and only widens while its iterations
                    # arrive: it changes per run, not per frame
                    self.scene.fit_view([self._records[sd] for sd in self._sides()],
                                        grow=not self._view_new_run)
                    self._view_stale = self._view_new_run = False
                    self._view_index = None
                for side, method in zip(self._sides(), s.methods()):
                    entries = self._records[side]
                    s_side = int(round(step * s.steps(method) / smax))
                    st = frame_state(entries[index], s_side)
                    title = panel_title(method, index + 1, s.iterations, st)
                    values = self.scene.draw(side, entries, index, s_side, title=title)
                    readouts.append((method, values))
            with self._quiet():
                self.iteration.value = index + 1
                self.step.value = step
            self.readout.content = _readout_markdown(readouts)
            self.draw_count += 1
            self.last_draw = (self._generation if generation is None else generation, time.perf_counter())


def live_caption(methods: Sequence[str]) -> str:
    """What the live didactic viewer shows and how to use it, for panels of ``methods``."""
    names = " and ".join(style.method_label(m) for m in methods)
    return (f"{names} on the quadratic r(a) = \u2212||a||\u00b2, trained live by the viewer: each "
            "iteration's samples coloured by the sign of their advantage, and the policy they were drawn from. "
            "Move a slider to train again; Play, Step and the scrubbers go through the iterations and the "
            "minibatch steps. Drag to turn the view, scroll to zoom.")


def panel_title(method: str, iteration: int, iterations: int, st: dict) -> str:
    """``PPO-CMA: iteration 9/20, step 120/200 (mean)``; ``st`` from :func:`frame_state`."""
    return f"{style.method_label(method)}: iteration {iteration}/{iterations}, step {st['step']}/{st['steps']} ({st['phase']})"


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:+.3f}" for x in np.asarray(v).ravel()) + ")"


def _readout_markdown(readouts: list[tuple[str, dict]]) -> str:
    """The readout of each panel; only numbers formatted here and escaped text reach the markdown."""
    lines = []
    for method, v in readouts:
        lines.append(f"**{markdown_text(style.method_label(method))}**, iteration {v['iteration']}, "
                     f"step {v['step']}/{v['steps']} ({markdown_text(v['phase'])})  \nmean {_fmt(v['mean'])}  \nstd {_fmt(v['std'])}  \n"
                     f"objective at the mean {v['objective']:+.4f}; mean reward of the samples "
                     f"{v['mean_reward']:+.4f}")
    return "\n\n".join(lines)


# --- export ----------------------------------------------------------------------------------------
def _poster(traces: dict[str, Trace], methods: Sequence[str]) -> bytes:
    """A PNG of iteration 1 of ``methods``, as the figures draw it: the exported page's poster."""
    import io

    from ..figures import teaser_figure

    fig = teaser_figure({m: traces[m] for m in methods}, iterations=(1,))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    return buf.getvalue()


def export_didactic(path: str | Path, methods: Sequence[str] = ("ppo", "ppo-cma-m"), seed: int = 0,
                    iterations: int = 20, traces: dict[str, Trace] | None = None, frames_per_iteration: int = 10,
                    seconds_per_iteration: float = 1.0, tube: bool = False, titles: bool = True,
                    caption: str | None = None, **overrides: Any) -> Path:
    """Record the didactic scene of ``methods`` (side by side) into a standalone HTML page.

    Each iteration plays as ``frames_per_iteration`` frames over ``seconds_per_iteration`` (the
    minibatch steps are subsampled; the last frame is the policy after the iteration).  ``traces``
    (method -> Trace) reuses finished runs; otherwise :func:`ppocma.didactic.run_didactic` makes
    them with ``seed`` and ``overrides``.  ``titles=False`` leaves out the text labels (method,
    iteration, step).  The page loads no server and nothing from the network; it carries
    ``caption`` (default: what it shows and how to use it) and the legend in the page, in screen
    space, and, until the scene has drawn, a poster of iteration 1
    (:func:`ppocma_viz.viewer.page.framed_page`).
    """
    path = Path(path)
    if path.suffix.lower() != ".html":
        raise ValueError(f"export path must end in .html, got {str(path)!r}")
    methods = tuple(methods)
    if not 1 <= len(methods) <= 2:
        raise ValueError(f"export shows one or two methods side by side, got {len(methods)}")
    if int(frames_per_iteration) != frames_per_iteration or frames_per_iteration < 1:
        raise ValueError(f"frames_per_iteration must be a positive integer, got {frames_per_iteration!r}")
    if not (math.isfinite(seconds_per_iteration) and seconds_per_iteration > 0):
        raise ValueError(f"seconds_per_iteration must be > 0, got {seconds_per_iteration!r}")
    if traces is None:
        traces = {m: run_didactic(m, seed=seed, iterations=iterations, **overrides) for m in methods}
    for m in methods:
        if m not in traces:
            raise ValueError(f"traces has no run of {m!r}; it has {', '.join(traces)}")
        require_kind(traces[m], "policy", "export_didactic")
    n = min(len(traces[m]) for m in methods)
    optimum = traces[methods[0]].meta.get("optimum", (0.0, 0.0))

    server = make_server("127.0.0.1", 0)
    try:
        scene = DidacticScene(server.scene, optimum=optimum, show_tube=tube, scene_legend=False)  # legend: the frame's
        scene.layout(methods)
        scene.show_titles(bool(titles))
        server.initial_camera.up = (0.0, 0.0, 1.0)
        scene.point_camera(server.initial_camera, gui_fraction=0.0)  # the exported page has no GUI panel
        scene.fit_view([traces[m].entries[:n] for m in methods])  # one view for the whole run
        serializer = server.get_scene_serializer()
        for index in range(n):
            for f in range(1, int(frames_per_iteration) + 1):
                for side, m in zip(SIDES, methods):
                    entries = traces[m].entries
                    steps = entries[index]["step_mean"].shape[0] - 1
                    step = int(round(f * steps / frames_per_iteration))
                    st = frame_state(entries[index], step)
                    title = panel_title(m, index + 1, n, st)
                    scene.draw(side, entries, index, step, title=title if titles else None)
                serializer.insert_sleep(seconds_per_iteration / frames_per_iteration)
        serializer.insert_sleep(2.0)  # rest on the last frame before the player loops
        html = serializer.as_html()
    finally:
        stop_server(server)
    names = " and ".join(style.method_label(m) for m in methods)
    text = caption or (f"{names} on the quadratic, {n} iterations of seed {seed}, one iteration per "
                       f"{seconds_per_iteration:g} s. Drag to turn the view, scroll to zoom; the bar at the "
                       "bottom pauses and scrubs.")
    html = framed_page(html, text, keys_html=scene.legend_html(methods), poster_png=_poster(traces, methods))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(html, encoding="utf-8")
    tmp.replace(path)
    return path
