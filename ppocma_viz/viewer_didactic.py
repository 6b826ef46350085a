"""Didactic mode of the browser viewer: the quadratic of paper Sec. 4 in viser, trained live.

Three pieces, each usable alone:

* :class:`TrainingWorker` runs :func:`ppocma.didactic.didactic_agent` and ``agent.iterate()`` in one
  background thread.  Every request gets a new *generation*; a request waits ``debounce`` seconds
  for a newer one, and a running training checks its generation between iterations, so a change of
  parameters cancels the old run and only the latest setting is computed.
* :class:`DidacticScene` draws recorded iterations (the fields of a ``"policy"`` entry of
  :mod:`ppocma.records`) into a viser scene: the action plane with the objective's contours (or a
  height surface), the samples coloured by the sign of their advantage, the mirrored samples
  (paper Sec. 5.2) as open green circles, the policy's 1-std ellipse after any minibatch step, the
  trail of means and, optionally, the ellipses of past iterations stacked along z as a tube.
  It only reads records; it computes no update.
* :class:`DidacticViewer` ties them to a viser server and its GUI: method dropdowns (one method or
  two side by side), sliders for N, H, epsilon, K, the learning rate and the seed, play / pause /
  step, scrubbers for the iteration and the minibatch step, and readouts of the mean, the std and
  the objective.

:func:`export_didactic` records the scene of a finished run, frame by frame with sleeps, into a
standalone HTML page (viser's scene serializer) that plays with no server.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ppocma.utils import argtypes
from ppocma.config import PRESETS, preset
from ppocma.didactic import didactic_agent, didactic_config, run_didactic
from ppocma.problems import QuadraticEnv
from ppocma.records import PHASE_NAMES, Trace, require_kind

from . import style
from .draw import ellipse_points, off_view_note, sign_masks
from .figures import run_view
from .threads import one_torch_thread

SIDES = ("A", "B")
"""Panel names: ``A`` is the method, ``B`` the method it is compared with (side-by-side mode)."""
PANEL_GAP = 4.8
"""x offset of panel B from panel A (the action box is 4 wide)."""
TUBE_DZ = 0.2
"""Height between the stacked ellipses of consecutive iterations in the variance tube."""
SURFACE_SCALE = 0.25
"""Height of the objective surface per unit of -||a - a*||^2."""
FRAMES_PER_ITERATION = 25
"""Playback frames per iteration at speed 1 (at :attr:`DidacticViewer.fps` frames a second)."""
NO_COMPARE = "(none)"
CAMERA_FOV = 75.0
"""Vertical field of view of viser's camera, degrees."""
CAMERA_ELEVATION = 68.0
"""Angle of the camera above the action plane, degrees: steep, so the panels read like plots."""
GUI_FRACTION = 0.27
"""Share of a laptop-sized browser window's width that viser's GUI panel covers on the right."""
LEGEND_DEPTH = 1.3
"""Room below the panels for the tick labels and the legend."""
TICK = 0.06
"""Length of a tick mark."""
SPEED_RANGE = (0.25, 4.0)
"""Playback speeds the GUI's slider offers (iterations per second relative to speed 1)."""


def rgb(hex_colour: str) -> tuple[int, int, int]:
    """``"#2ca02c"`` -> ``(44, 160, 44)``."""
    h = hex_colour.lstrip("#")
    if len(h) != 6:
        raise ValueError(f"expected a colour like '#2ca02c', got {hex_colour!r}")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


POSITIVE_RGB = rgb(style.POSITIVE)
NEGATIVE_RGB = rgb(style.NEGATIVE)
MIRRORED_RGB = rgb(style.MIRRORED)
MEAN_RGB = rgb(style.MEAN)
TRAIL_RGB = rgb(style.TRAIL)
CONTOUR_RGB = rgb(style.CONTOUR)
OPTIMUM_RGB = rgb(style.OPTIMUM)


def _label(method: str) -> str:
    return style.method_label(method)


# --- settings -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Settings:
    """What one training run computes; the viewer's GUI is a view of one of these.

    ``N`` (actions per iteration), ``H`` (history length, used only by methods with separate mean
    and variance networks), ``epsilon`` (PPO's clip range), ``K`` (minibatch steps per phase), ``lr``
    (Adam learning rate), ``seed``, ``iterations`` and ``minibatch`` (samples per minibatch), on top
    of the authors' didactic settings (:mod:`ppocma.didactic`).
    """

    method: str = "ppo-cma-m"
    compare: str | None = None
    N: int = 64
    H: int = 5
    epsilon: float = 0.2
    K: int = 100
    lr: float = 5e-4
    seed: int = 0
    iterations: int = 20
    minibatch: int = 64

    def methods(self) -> tuple[str, ...]:
        """The methods of the panels, A first."""
        return (self.method,) if self.compare in (None, "", NO_COMPARE) else (self.method, self.compare)

    def overrides(self, method: str) -> dict[str, Any]:
        """Config fields for ``method`` (H only where the method keeps a history,
        :attr:`ppocma.config.Config.keeps_history`)."""
        return dict(iteration_budget=int(self.N), minibatch_steps=int(self.K), clip_eps=float(self.epsilon),
                    learning_rate=float(self.lr), minibatch_size=int(self.minibatch),
                    history_len=int(self.H) if preset(method).keeps_history else 1)

    def steps(self, method: str) -> int:
        """S: recorded minibatch steps per iteration (K, or 2K with separate networks)."""
        return int(self.K) * (2 if preset(method).separate_networks else 1)

    LIMITS = {
        "N": (1, argtypes.MAX_DIDACTIC_N, "every sample of every iteration is recorded"),
        "H": (1, argtypes.MAX_H, "the history buffer keeps H iterations of samples"),
        "K": (1, argtypes.MAX_DIDACTIC_K, "the records keep the policy after every minibatch step"),
        "seed": (0, argtypes.MAX_SEED, "the range NumPy's and torch's generators take"),
        "iterations": (1, argtypes.MAX_ITERATIONS, "each iteration's records stay in memory"),
        "minibatch": (1, argtypes.MAX_DIDACTIC_N, "at most N samples"),
    }
    """Integer settings: (lowest, highest, why the highest); the command line's limits (:mod:`ppocma.utils.argtypes`)."""
    FLOAT_LIMITS = {"epsilon": (0.0, 1.0), "lr": (0.0, 1.0)}
    """Float settings: open lower and closed upper bound."""

    def validate(self) -> "Settings":
        """Raise ``ValueError`` naming the bad setting and what is allowed; return self.

        Every value is checked against :attr:`LIMITS` and :attr:`FLOAT_LIMITS` before anything is
        allocated, so a GUI message (which a client can send with any value) cannot start a run
        larger than the command line allows.
        """
        for name, (low, high, why) in self.LIMITS.items():
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
                    or int(value) != value or value < low):
                raise ValueError(f"{name} must be an integer {low}..{high}; got {value!r}")
            if value > high:
                raise ValueError(f"{name} = {value:g} is above its limit {high} ({why})")
        for name, (low, high) in self.FLOAT_LIMITS.items():
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
                    or not low < value <= high):
                raise ValueError(f"{name} must be a number > {low:g} and <= {high:g}; got {value!r}")
        for name in ("method", "compare"):
            value = getattr(self, name)
            if name == "compare" and value in (None, "", NO_COMPARE):
                continue
            if value not in PRESETS:
                raise ValueError(f"{name} must be one of {', '.join(PRESETS)}; got {value!r}")
        for name in ("iterations", "seed"):
            value = getattr(self, name)
            low = 1 if name == "iterations" else 0
            if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value or value < low:
                raise ValueError(f"{name} must be an integer >= {low}; got {value!r}")
        for method in self.methods():
            try:
                didactic_config(method, **self.overrides(method))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"settings {self.describe()} are invalid for {method}: {exc}") from None
        return self

    def describe(self) -> str:
        m = " vs ".join(self.methods())
        return f"{m}, N={self.N}, H={self.H}, epsilon={self.epsilon}, K={self.K}, lr={self.lr:g}, seed={self.seed}"


# --- the training thread ------------------------------------------------------------------------
class TrainingWorker:
    """Trains the latest requested :class:`Settings` in one background thread.

    ``publish(generation, side, entry)`` is called (from the worker thread) after each iteration of
    each panel's agent with the new record; ``status(generation, state, detail)`` with ``state`` in
    ``running``, ``done``, ``cancelled``, ``error``.  A request supersedes any earlier one: a pending
    request is replaced, a running training stops at its next iteration boundary (an iteration of
    the didactic problem takes about 0.2 s), and nothing from an old generation is published.
    """

    def __init__(self, publish: Callable[[int, str, dict], None],
                 status: Callable[[int, str, str], None] | None = None, debounce: float = 0.2):
        if not (isinstance(debounce, (int, float)) and math.isfinite(debounce) and debounce >= 0):
            raise ValueError(f"debounce must be a finite number of seconds >= 0, got {debounce!r}")
        self._publish = publish
        self._status = status or (lambda g, s, d: None)
        self.debounce = float(debounce)
        self._cond = threading.Condition()
        self._generation = 0
        self._pending: Settings | None = None
        self._pending_at = 0.0
        self._active: int | None = None
        self._stopped = False
        self.run_count = 0
        """Training runs started (coalesced requests count once)."""
        self.finished_count = 0
        """Training runs that completed every iteration."""
        self.last_error: BaseException | None = None
        self._thread = threading.Thread(target=self._loop, name="ppocma-viewer-training", daemon=True)
        self._thread.start()

    @property
    def generation(self) -> int:
        """The generation of the latest request."""
        return self._generation

    def is_current(self, generation: int) -> bool:
        return generation == self._generation and not self._stopped

    def request(self, settings: Settings) -> int:
        """Ask for ``settings`` to be trained; returns its generation.  Invalid settings raise
        ``ValueError`` and leave the current training untouched."""
        settings.validate()
        with self._cond:
            if self._stopped:
                raise RuntimeError("the training worker was stopped")
            self._generation += 1
            self._pending = settings
            self._pending_at = time.monotonic()
            self._cond.notify_all()
            return self._generation

    def busy(self) -> bool:
        with self._cond:
            return self._pending is not None or self._active is not None

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until no request is pending or running; False if ``timeout`` passed first."""
        with self._cond:
            return self._cond.wait_for(lambda: self._pending is None and self._active is None, timeout)

    def stop(self, timeout: float = 10.0) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _loop(self) -> None:
        one_torch_thread()
        while True:
            with self._cond:
                while not self._stopped and self._pending is None:
                    self._cond.wait()
                # Debounce: only start once no newer request came for `debounce` seconds.
                while not self._stopped:
                    remaining = self._pending_at + self.debounce - time.monotonic()
                    if remaining <= 0:
                        break
                    self._cond.wait(remaining)
                if self._stopped:
                    return
                settings, generation = self._pending, self._generation
                self._pending, self._active = None, generation
                self.run_count += 1
            try:
                self._train(generation, settings)
            except Exception as exc:  # shown in the GUI; the worker lives on
                self.last_error = exc
                self._status(generation, "error", f"{type(exc).__name__}: {exc}")
            finally:
                with self._cond:
                    self._active = None
                    self._cond.notify_all()

    def _train(self, generation: int, s: Settings) -> None:
        self._status(generation, "running", f"0/{s.iterations}")
        agents = {side: didactic_agent(method, seed=int(s.seed), record=True, **s.overrides(method))
                  for side, method in zip(SIDES, s.methods())}
        for it in range(1, int(s.iterations) + 1):
            for side, agent in agents.items():
                if not self.is_current(generation):
                    self._status(generation, "cancelled", f"{it - 1}/{s.iterations}")
                    return
                agent.iterate()
                if not self.is_current(generation):
                    self._status(generation, "cancelled", f"{it - 1}/{s.iterations}")
                    return
                self._publish(generation, side, agent.trace.entries[-1])
            self._status(generation, "running", f"{it}/{s.iterations}")
        self.finished_count += 1
        self._status(generation, "done", f"{s.iterations}/{s.iterations}")


# --- drawing ------------------------------------------------------------------------------------
def _polyline(points: np.ndarray) -> np.ndarray:
    """(n, 3) points -> (n - 1, 2, 3) segments."""
    return np.stack([points[:-1], points[1:]], axis=1)


def _lift(xy: np.ndarray, z: float | np.ndarray, x0: float = 0.0) -> np.ndarray:
    out = np.zeros((xy.shape[0], 3), dtype=np.float32)
    out[:, 0] = xy[:, 0] + x0
    out[:, 1] = xy[:, 1]
    out[:, 2] = z
    return out


def _rings(centres: np.ndarray, radius: float, n: int = 12) -> np.ndarray:
    """Segments (m * n, 2, 2) of small circles around each centre (open circles)."""
    t = np.linspace(0.0, 2.0 * np.pi, n + 1)
    circle = radius * np.stack([np.cos(t), np.sin(t)], axis=1)
    ring = np.stack([circle[:-1], circle[1:]], axis=1)  # (n, 2, 2)
    return (centres[:, None, None, :] + ring[None]).reshape(-1, 2, 2)


_VIEW_HALVES = (1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)
"""Half-widths of a panel's view, times a power of ten: a run's view snaps to these, so it changes
only when the data outgrow it, not with every new iteration."""


def nice_step(span: float, ticks: int = 5) -> float:
    """A tick step of 1, 2 or 5 times a power of ten giving about ``ticks`` ticks over ``span``."""
    raw = span / ticks
    p = 10.0 ** math.floor(math.log10(raw))
    f = raw / p
    return p * (1.0 if f < 1.5 else 2.0 if f < 3.0 else 5.0 if f < 7.0 else 10.0)


def snap_view(limits: Sequence[float], low: float, high: float) -> tuple[float, float, float, float]:
    """The square view a panel shows for data ``limits`` ``(x0, x1, y0, y1)``: centred on a
    multiple of half its tick step, its half-width one of :data:`_VIEW_HALVES`, at most the action
    box ``[low, high]^2`` (which it then is)."""
    x0, x1, y0, y1 = (float(v) for v in limits)
    box = (float(low), float(high), float(low), float(high))
    need = max(x1 - x0, y1 - y0) / 2
    if not math.isfinite(need) or need <= 0 or 2 * need >= high - low:
        return box
    for _ in range(3):  # rounding the centre can ask for a wider view: settle in a few rounds
        p = 10.0 ** math.floor(math.log10(need))
        half = next(f * p for f in _VIEW_HALVES if f * p >= need * (1 - 1e-9))
        q = nice_step(2 * half) / 2
        cx, cy = round((x0 + x1) / 2 / q) * q, round((y0 + y1) / 2 / q) * q
        wider = max(cx - x0, x1 - cx, cy - y0, y1 - cy)
        if wider <= half * (1 + 1e-9):
            break
        need = wider
    if 2 * half >= high - low:
        return box
    return tuple(float(np.round(v, 12)) + 0.0 for v in (cx - half, cx + half, cy - half, cy + half))


def frame_state(entry: dict, step: int) -> dict[str, np.ndarray]:
    """The policy at minibatch step ``step`` of a recorded iteration: mean (2,), cov (2, 2), std,
    and the name of the phase that step belongs to."""
    means, covs = entry["step_mean"], entry["step_cov"]
    s = int(np.clip(step, 0, means.shape[0] - 1))
    phases = entry["step_phase"]
    phase = "start" if s == 0 else PHASE_NAMES.get(int(phases[s - 1]), "?")
    return {"mean": np.asarray(means[s, 0], dtype=np.float64), "cov": np.asarray(covs[s, 0], dtype=np.float64),
            "std": np.sqrt(np.diag(covs[s, 0])), "step": s, "steps": means.shape[0] - 1, "phase": phase}


class DidacticScene:
    """Draws recorded didactic iterations into a viser scene (``server.scene``); one panel per side.

    ``draw(side, entries, index, step)`` shows iteration ``entries[index]`` at minibatch step
    ``step`` (0 = before the first update, S = after the last), with the trail of means and the
    variance tube built from ``entries[:index]``.  Only the nodes of that side change.

    Each panel is a box of ``[low, high]^2`` in the scene, and the camera frames the boxes; what a
    box shows is :attr:`view`, a square of action space that :meth:`set_view` fits to a run's data
    (:func:`ppocma_viz.figures.run_view`, snapped by :func:`snap_view`), with its ticks, grid of
    contours and surface.  Samples and means outside the view are not drawn; the panel's note says
    how many and where they went.
    """

    def __init__(self, scene: Any, optimum: Sequence[float] = (0.0, 0.0), low: float = -2.0, high: float = 2.0,
                 show_surface: bool = False, show_tube: bool = False, show_contours: bool = True):
        self.scene = scene
        self.optimum = np.asarray(optimum, dtype=np.float64)
        if self.optimum.shape != (2,):
            raise ValueError(f"the viewer draws the 2-D quadratic; optimum must have 2 coordinates, "
                             f"got {self.optimum.shape}")
        self.low, self.high = float(low), float(high)
        self.objective = QuadraticEnv(dim=2, optimum=self.optimum, low=self.low, high=self.high).objective
        self.show_surface = show_surface
        self.show_tube = show_tube
        self.show_contours = show_contours
        self.sides: dict[str, str] = {}
        self._static: dict[str, dict[str, Any]] = {}
        self._titles: dict[str, Any] = {}
        self._names: dict[str, set[str]] = {}
        self.handles: dict[str, dict[str, Any]] = {}
        """The latest scene handles per side: samples, mirrored, ellipse, mean, trail, tube."""
        self._legend_names: set[str] = set()
        self.legend: list[str] = []
        """The kinds the scene's legend lists (:meth:`legend_entries`)."""
        self.view: tuple[float, float, float, float] = (self.low, self.high, self.low, self.high)
        """The square of action space ``(x0, x1, y0, y1)`` each panel's box shows (:meth:`set_view`)."""
        self.notes: dict[str, str] = {}
        """Per side, the off-view note of the last frame drawn ("" when everything was in view)."""

    # -- the view: action space -> the scene's box ---------------------------------------------------
    def to_box(self, xy: np.ndarray) -> np.ndarray:
        """Action-space points (n, 2) in the box's coordinates: :attr:`view` onto ``[low, high]^2``."""
        x0, x1, y0, y1 = self.view
        k = (self.high - self.low) / (x1 - x0)
        mid = 0.5 * (self.low + self.high)
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return (xy - [(x0 + x1) / 2, (y0 + y1) / 2]) * k + mid

    def in_view(self, xy: np.ndarray) -> np.ndarray:
        x0, x1, y0, y1 = self.view
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)

    def fit_view(self, runs: Sequence[Sequence[dict]], grow: bool = False) -> bool:
        """Fit :attr:`view` to whole runs (lists of entries, one per panel); with ``grow`` only
        widen it (a live run whose iterations are still arriving).  True when the view changed
        (the static parts are then rebuilt; redraw the frame)."""
        runs = [r for r in runs if len(r)]
        if not runs:
            return False
        x0, x1, y0, y1 = run_view(runs, optimum=self.optimum)
        if grow:
            v = self.view
            x0, x1, y0, y1 = min(x0, v[0]), max(x1, v[1]), min(y0, v[2]), max(y1, v[3])
        return self.set_view((x0, x1, y0, y1))

    def set_view(self, limits: Sequence[float]) -> bool:
        """Show the square of action space that :func:`snap_view` makes of ``limits`` in every
        panel; True when that changed the view (the boxes' ticks, contours and surface are rebuilt)."""
        view = snap_view(limits, self.low, self.high)
        if np.allclose(view, self.view, rtol=0, atol=1e-12):
            return False
        self.view = view
        for side in list(self._static):
            for key in self._static.pop(side):
                self.scene.remove_by_name(f"/didactic/{side}/{key}")
                self._names.get(side, set()).discard(f"/didactic/{side}/{key}")
            self._build_static(side)
        return True

    def offset(self, side: str) -> float:
        return SIDES.index(side) * PANEL_GAP

    def centre(self) -> np.ndarray:
        """Middle of the panels' action boxes (each [low, high]^2, side by side)."""
        xs = [self.offset(s) for s in self.sides] or [0.0]
        mid = 0.5 * (self.low + self.high)
        return np.array([0.5 * (min(xs) + max(xs)) + mid, mid, 0.0])

    def extent(self) -> tuple[float, float]:
        """Width and depth of what the camera frames: the boxes, their tick labels and titles and
        the legend below them."""
        span = self.high - self.low
        width = span + PANEL_GAP * (len(self.sides) - 1) + 0.6
        return width, span + LEGEND_DEPTH + 0.8

    def camera(self, fov: float = CAMERA_FOV, aspect: float = 1.6, gui_fraction: float = GUI_FRACTION
               ) -> tuple[tuple, tuple]:
        """(position, look_at) of a camera that frames every panel with its ticks and the legend:
        steep (mostly from above, so the axes read like a plot), at the distance at which the
        scene's width fills the part of the browser window left of viser's GUI panel
        (``gui_fraction`` of the width), and looking at a point shifted right by half that panel,
        so no panel hides behind it.  ``fov`` is the vertical field of view (viser's default) and
        ``aspect`` the window's width over its height."""
        width, depth = self.extent()
        visible = 1.0 - gui_fraction
        half_v = math.radians(fov) / 2
        half_h = math.atan(math.tan(half_v) * aspect)
        dist = max(width / 2 / (math.tan(half_h) * visible), depth / 2 / math.tan(half_v)) * 1.4
        look = self.centre() + np.array([0.0, -0.5 * LEGEND_DEPTH, 0.0])
        # the look-at point moves right by half the GUI's share of the view, so the scene sits in the free part
        shift = gui_fraction * math.tan(half_h) * dist
        look = look + np.array([shift, 0.0, 0.0])
        elevation = math.radians(CAMERA_ELEVATION)
        direction = np.array([0.0, -math.cos(elevation), math.sin(elevation)])
        return tuple(look + dist * direction), tuple(look)

    def point_camera(self, camera: Any, gui_fraction: float = GUI_FRACTION) -> None:
        """Set a camera handle (``server.initial_camera`` or a client's ``camera``); an exported
        page has no GUI panel (``gui_fraction=0``)."""
        position, look_at = self.camera(gui_fraction=gui_fraction)
        camera.position = position  # first: a client camera's position setter drags look_at along
        camera.look_at = look_at

    # -- static parts ----------------------------------------------------------------------------
    def layout(self, methods: Sequence[str]) -> None:
        """(Re)build the panels for ``methods`` (one or two): box, contours, optimum, surface."""
        if not 1 <= len(methods) <= len(SIDES):
            raise ValueError(f"the viewer shows one or two methods side by side, got {len(methods)}")
        wanted = dict(zip(SIDES, methods))
        for side in list(self.sides):
            if side not in wanted:
                for name in self._names.pop(side, set()):
                    self.scene.remove_by_name(name)
                self.handles.pop(side, None)
                self._static.pop(side, None)
                self._titles.pop(side, None)
        for side, method in wanted.items():
            if self.sides.get(side) == method and side in self._static:
                continue
            self._build_static(side)
            self._names.setdefault(side, set()).update(
                f"/didactic/{side}/{k}" for k in ("title", "samples", "mirrored", "ellipse", "mean", "trail", "tube", "note"))
            self._titles[side] = self.scene.add_label(
                f"/didactic/{side}/title", _label(method), position=(self.offset(side) + self.low, self.high + 0.15, 0.0),
                anchor="bottom-left", font_screen_scale=0.9)
        self.sides = wanted
        self._build_legend(methods)

    def _build_static(self, side: str) -> None:
        x0, lo, hi = self.offset(side), self.low, self.high
        box = np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi], [lo, lo]])
        nodes = {"box": self.scene.add_line_segments(f"/didactic/{side}/box", _polyline(_lift(box, 0.0, x0)),
                                                     TRAIL_RGB, thickness=1.0, thickness_units="screen")}
        segs = []
        vx0, vx1, vy0, vy1 = self.view
        ring_step = nice_step(vx1 - vx0, ticks=4)  # contours of -||a - a*||^2 at multiples of it
        far = max(math.hypot(x - self.optimum[0], y - self.optimum[1]) for x in (vx0, vx1) for y in (vy0, vy1))
        for r in ring_step * np.arange(1, min(int(far / ring_step) + 1, 40) + 1):
            t = np.linspace(0.0, 2.0 * np.pi, 181)
            pts = self.to_box(self.optimum + r * np.stack([np.cos(t), np.sin(t)], axis=1))
            s = _polyline(_lift(pts, 0.0, x0))
            inside = np.all((s[:, :, 0] - x0 >= lo) & (s[:, :, 0] - x0 <= hi) & (s[:, :, 1] >= lo) & (s[:, :, 1] <= hi), axis=1)
            segs.append(s[inside])
        contours = self.scene.add_line_segments(f"/didactic/{side}/contours", np.concatenate(segs), CONTOUR_RGB,
                                                thickness=1.5, thickness_units="screen", visible=self.show_contours)
        d = 0.06
        o = self.to_box(self.optimum)[0]
        cross = np.array([[[o[0] - d, o[1], 0], [o[0] + d, o[1], 0]], [[o[0], o[1] - d, 0], [o[0], o[1] + d, 0]]],
                         dtype=np.float32)
        cross[:, :, 0] += x0
        optimum = self.scene.add_line_segments(f"/didactic/{side}/optimum", cross, OPTIMUM_RGB, thickness=3.0,
                                               thickness_units="screen", visible=bool(self.in_view(self.optimum)[0]))
        gx, gy = np.meshgrid(np.linspace(vx0, vx1, 41), np.linspace(vy0, vy1, 41))
        xy = np.stack([gx.ravel(), gy.ravel()], axis=1)
        # heights relative to the view's span, so a zoomed-in view keeps a visible bowl
        z = SURFACE_SCALE * self.objective(xy) * ((hi - lo) / (vx1 - vx0)) ** 2 - 0.01
        verts = _lift(self.to_box(xy), z, x0)
        i = np.arange(40)[:, None] * 41 + np.arange(40)[None, :]
        faces = np.concatenate([np.stack([i, i + 1, i + 42], -1).reshape(-1, 3),
                                np.stack([i, i + 42, i + 41], -1).reshape(-1, 3)])
        surface = self.scene.add_mesh_simple(f"/didactic/{side}/surface", verts, faces, color=(120, 160, 220),
                                             opacity=0.55, side="double", cast_shadow=False, receive_shadow=False,
                                             visible=self.show_surface)
        nodes.update(contours=contours, optimum=optimum, surface=surface)
        nodes.update(self._build_axes(side))
        self._static[side] = nodes
        self._names.setdefault(side, set()).update(f"/didactic/{side}/{k}" for k in nodes)

    def ticks(self, axis: int = 0) -> np.ndarray:
        """The tick values of an axis (0: a1, 1: a2) in action space: multiples of
        :func:`nice_step` inside :attr:`view` (the integers for the whole box [-2, 2])."""
        a, b = self.view[2 * axis], self.view[2 * axis + 1]
        step = nice_step(b - a)
        k = np.arange(math.ceil(a / step - 1e-9), math.floor(b / step + 1e-9) + 1)
        return np.round(k * step, 12) + 0.0

    def tick_label(self, v: float) -> str:
        """A tick's text, with as many decimals as the view's tick step needs."""
        step = nice_step(self.view[1] - self.view[0])
        decimals = max(0, -math.floor(math.log10(step) + 1e-9))
        return f"{0.0 if abs(v) < step / 2 else v:.{decimals}f}"

    def _build_axes(self, side: str) -> dict[str, Any]:
        """Tick marks and labels along the bottom (a1) and left (a2) edges of a panel's box."""
        x0, lo = self.offset(side), self.low
        marks, nodes = [], {}
        for axis in (0, 1):
            for v in self.ticks(axis):
                key = self.tick_label(v).replace("-", "m").replace(".", "p")
                if axis == 0:
                    x = float(self.to_box([[v, self.view[2]]])[0, 0])
                    marks.append([[x0 + x, lo, 0.0], [x0 + x, lo - TICK, 0.0]])
                    nodes[f"xtick_{key}"] = self.scene.add_label(
                        f"/didactic/{side}/xtick_{key}", self.tick_label(v), position=(x0 + x, lo - 2.5 * TICK, 0.0),
                        anchor="top-center", font_screen_scale=0.75)
                else:
                    y = float(self.to_box([[self.view[0], v]])[0, 1])
                    marks.append([[x0 + lo, y, 0.0], [x0 + lo - TICK, y, 0.0]])
                    nodes[f"ytick_{key}"] = self.scene.add_label(
                        f"/didactic/{side}/ytick_{key}", self.tick_label(v), position=(x0 + lo - 2.5 * TICK, y, 0.0),
                        anchor="center-right", font_screen_scale=0.75)
        nodes["ticks"] = self.scene.add_line_segments(f"/didactic/{side}/ticks", np.asarray(marks, dtype=np.float32),
                                                      TRAIL_RGB, thickness=1.0, thickness_units="screen")
        nodes["xlabel"] = self.scene.add_label(f"/didactic/{side}/xlabel", "a\u2081",
                                               position=(x0 + self.high + 3 * TICK, lo - 2.5 * TICK, 0.0), anchor="top-left",
                                               font_screen_scale=0.75)
        # above the axis's top tick, clear of tick labels as long as "-0.25"
        nodes["ylabel"] = self.scene.add_label(f"/didactic/{side}/ylabel", "a\u2082",
                                               position=(x0 + lo - 2.5 * TICK, self.high + 2 * TICK, 0.0),
                                               anchor="bottom-right", font_screen_scale=0.75)
        return nodes

    def legend_entries(self, methods: Sequence[str]) -> list[str]:
        """The legend's entries for panels of ``methods``: what they draw, mirrored samples only
        when a method mirrors (paper Sec. 5.2)."""
        entries = ["positive", "negative"]
        if any(preset(m).advantages == "mirror" for m in methods):
            entries.append("mirrored")
        return entries + ["mean", "trail", "optimum"]

    LEGEND_TEXT = {"positive": "sample, A > 0", "negative": "sample, A \u2264 0",
                   "mirrored": "mirrored sample 2\u03bc \u2212 a", "mean": "policy mean and 1-std ellipse",
                   "trail": "path of the mean over iterations", "optimum": "optimum"}

    def _build_legend(self, methods: Sequence[str]) -> None:
        """A legend in the scene below the panels (so an exported page has it too): a marker of
        each kind in its colour and its meaning."""
        for name in self._legend_names:
            self.scene.remove_by_name(name)
        self._legend_names = set()
        entries = self.legend_entries(methods)
        per_row = 3 if len(self.sides) > 1 else 2
        col_w = (self.extent()[0] - 0.6) / per_row
        x_left = self.offset(SIDES[0]) + self.low
        for i, kind in enumerate(entries):
            r, c = divmod(i, per_row)
            x, y = x_left + c * col_w + 0.1, self.low - 0.7 - 0.3 * r
            base = f"/didactic/legend/{kind}"
            p = np.array([[x, y, 0.0]], dtype=np.float32)
            if kind in ("positive", "negative"):
                self.scene.add_point_cloud(f"{base}/marker", p, np.array([POSITIVE_RGB if kind == "positive" else NEGATIVE_RGB], np.uint8),
                                           point_size=0.055, point_shape="circle", point_shading="flat")
            elif kind == "mirrored":
                ring = _rings(p[:, :2].astype(np.float64), 0.035)
                self.scene.add_line_segments(f"{base}/marker", np.concatenate(
                    [_lift(ring[:, 0], 0.0)[:, None], _lift(ring[:, 1], 0.0)[:, None]], axis=1), MIRRORED_RGB,
                    thickness=1.8, thickness_units="screen")
            elif kind == "mean":
                ell = ellipse_points([x, y], np.diag([0.13 ** 2, 0.08 ** 2]), n=33)
                self.scene.add_line_segments(f"{base}/marker", _polyline(_lift(ell, 0.0)), MEAN_RGB, thickness=3.0,
                                             thickness_units="screen")
                self.scene.add_point_cloud(f"{base}/dot", p, np.array([MEAN_RGB], np.uint8), point_size=0.08,
                                           point_shape="circle", point_shading="flat")
                self._legend_names.add(f"{base}/dot")
            elif kind == "trail":
                seg = np.array([[[x - 0.1, y - 0.04, 0.0], [x + 0.1, y + 0.04, 0.0]]], dtype=np.float32)
                self.scene.add_line_segments(f"{base}/marker", seg, TRAIL_RGB, thickness=2.0, thickness_units="screen")
            else:
                d = 0.06
                cross = np.array([[[x - d, y, 0], [x + d, y, 0]], [[x, y - d, 0], [x, y + d, 0]]], dtype=np.float32)
                self.scene.add_line_segments(f"{base}/marker", cross, OPTIMUM_RGB, thickness=3.0, thickness_units="screen")
            self.scene.add_label(f"{base}/label", self.LEGEND_TEXT[kind], position=(x + 0.18, y, 0.0),
                                 anchor="center-left", font_screen_scale=0.8)
            self._legend_names.update({f"{base}/marker", f"{base}/label"})
        self.legend = entries

    def set_visibility(self, surface: bool | None = None, tube: bool | None = None,
                       contours: bool | None = None) -> None:
        if surface is not None:
            self.show_surface = bool(surface)
        if contours is not None:
            self.show_contours = bool(contours)
        if tube is not None:
            self.show_tube = bool(tube)
        for nodes in self._static.values():
            nodes["contours"].visible = self.show_contours
            nodes["surface"].visible = self.show_surface

    # -- dynamic parts -----------------------------------------------------------------------------
    def draw(self, side: str, entries: Sequence[dict], index: int, step: int, title: str | None = None) -> dict:
        """Draw iteration ``entries[index]`` at minibatch ``step``; returns the readout values."""
        if side not in self.sides:
            raise ValueError(f"side {side!r} is not laid out; laid out: {', '.join(self.sides) or 'none'}")
        entry = entries[index]
        x0 = self.offset(side)
        st = frame_state(entry, step)
        base = f"/didactic/{side}"

        actions = np.asarray(entry["actions"], dtype=np.float64)
        pos, _ = sign_masks(entry["advantages_raw"])
        colours = np.where(pos[:, None], np.array(POSITIVE_RGB), np.array(NEGATIVE_RGB)).astype(np.uint8)
        shown = self.in_view(actions)  # what left the view is not drawn over the neighbouring panel
        h = self.handles.setdefault(side, {})
        h["samples"] = self.scene.add_point_cloud(f"{base}/samples", _lift(self.to_box(actions[shown]), 0.004, x0),
                                                  colours[shown].reshape(-1, 3), point_size=0.055, point_shape="circle",
                                                  point_shading="flat", precision="float32")
        mirrored = np.asarray(entry["mirrored_actions"], dtype=np.float64).reshape(-1, 2)
        mirrored = mirrored[self.in_view(mirrored)]
        if mirrored.shape[0]:
            rings = _rings(self.to_box(mirrored), 0.035)
            h["mirrored"] = self.scene.add_line_segments(f"{base}/mirrored", np.concatenate(
                [_lift(rings[:, 0], 0.004, x0)[:, None], _lift(rings[:, 1], 0.004, x0)[:, None]], axis=1),
                MIRRORED_RGB, thickness=1.8, thickness_units="screen")
        else:
            self.scene.remove_by_name(f"{base}/mirrored")
            h.pop("mirrored", None)

        ring = ellipse_points(st["mean"], st["cov"], n_std=1.0, n=129)
        h["ellipse"] = self._segments(f"{base}/ellipse", ring, 0.008, x0, MEAN_RGB, 3.0)
        mean_in = bool(self.in_view(st["mean"])[0])
        h["mean"] = self.scene.add_point_cloud(f"{base}/mean", _lift(self.to_box(st["mean"]), 0.008, x0),
                                               np.array([MEAN_RGB], np.uint8), point_size=0.1, point_shape="circle",
                                               point_shading="flat", precision="float32", visible=mean_in)

        # Trail: the initial mean, the mean after each earlier iteration, the mean now.
        trail = [entries[0]["step_mean"][0, 0]] + [e["step_mean"][-1, 0] for e in entries[:index]] + [st["mean"]]
        trail = np.asarray(trail, dtype=np.float64)
        if trail.shape[0] >= 2:
            h["trail"] = self._segments(f"{base}/trail", trail, 0.006, x0, TRAIL_RGB, 2.0)
        self.notes[side] = off_view_note(self.view, actions, st["mean"]).replace("\n", " ")
        if self.notes[side]:
            h["note"] = self.scene.add_label(f"{base}/note", self.notes[side],
                                             position=(x0 + self.low + 0.05, self.high - 0.05, 0.02),
                                             anchor="top-left", font_screen_scale=0.75)
        else:
            self.scene.remove_by_name(f"{base}/note")
            h.pop("note", None)
        if self.show_tube:
            h["tube"] = self._draw_tube(base, entries, index, st, x0)
        else:
            self.scene.remove_by_name(f"{base}/tube")
            h.pop("tube", None)

        if title is not None and side in self._titles:
            self._titles[side].text = title
        objective_at_mean = float(self.objective(st["mean"]))
        return {"mean": st["mean"], "std": st["std"], "objective": objective_at_mean,
                "mean_reward": float(np.mean(entry["rewards"])), "step": st["step"], "steps": st["steps"],
                "phase": st["phase"], "iteration": int(entry["iteration"])}

    def _segments(self, name: str, points: np.ndarray, z: float, x0: float, colour, thickness: float) -> Any:
        """A polyline through action-space ``points``, drawn only where both ends are in view."""
        segs = _polyline(_lift(self.to_box(points), z, x0))
        inside = self.in_view(points)
        segs = segs[inside[:-1] & inside[1:]]
        if not segs.shape[0]:  # nothing in view: a hidden node, so the handle stays
            return self.scene.add_line_segments(name, np.zeros((1, 2, 3), dtype=np.float32), colour,
                                                thickness=thickness, thickness_units="screen", visible=False)
        return self.scene.add_line_segments(name, segs, colour, thickness=thickness, thickness_units="screen")

    def _draw_tube(self, base: str, entries: Sequence[dict], index: int, st: dict, x0: float) -> Any:
        """The 1-std ellipses after iterations 1..index, and now, stacked along z (TUBE_DZ apart)."""
        rings = [(entries[0]["step_mean"][0, 0], entries[0]["step_cov"][0, 0], 0.0)]
        rings += [(e["step_mean"][-1, 0], e["step_cov"][-1, 0], (i + 1) * TUBE_DZ) for i, e in enumerate(entries[:index])]
        rings.append((st["mean"], st["cov"], (index + st["step"] / max(st["steps"], 1)) * TUBE_DZ))
        segs, cols = [], []
        for k, (m, c, z) in enumerate(rings):
            s = _polyline(_lift(self.to_box(ellipse_points(m, c, n=65)), z, x0))
            shade = int(round(200 * (1.0 - (k + 1) / len(rings))))  # old: light grey, now: black
            segs.append(s)
            cols.append(np.full(s.shape, shade, dtype=np.uint8))
        centres = self.to_box(np.asarray([r[0] for r in rings]))
        axis = np.asarray([[c[0] + x0, c[1], r[2]] for c, r in zip(centres, rings)], dtype=np.float32)
        if axis.shape[0] >= 2:
            s = _polyline(axis)
            segs.append(s)
            cols.append(np.full(s.shape, TRAIL_RGB, dtype=np.uint8))
        return self.scene.add_line_segments(f"{base}/tube", np.concatenate(segs), np.concatenate(cols), thickness=1.5,
                                            thickness_units="screen")


# --- the interactive viewer ---------------------------------------------------------------------
@contextlib.contextmanager
def _quiet_stdout():
    """viser prints a banner on construction and "Server stopped" when it stops, through rich's
    global console (which in a Jupyter kernel displays HTML instead of writing to stdout, so a
    redirect of stdout alone does not catch it); the viewer prints its own line with the real port.
    Silences both for the duration of the block."""
    import rich

    console = rich.get_console()
    was = console.quiet
    console.quiet = True
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        console.quiet = was


def stop_server(server) -> None:
    """Stop a viser server quietly: its last message comes from its own thread, so wait for that
    thread (up to 5 s) before the console speaks again."""
    with _quiet_stdout():
        server.stop()
        thread = getattr(getattr(server, "_websock_server", None), "_server_thread", None)
        if thread is not None:
            thread.join(timeout=5.0)


HOST_TIMEOUT = 5.0
"""Seconds to resolve ``--host`` before it is refused (viser itself would retry an unbindable host forever)."""
WILDCARD_HOSTS = ("0.0.0.0", "::", "")
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")


def check_host(host: str, timeout: float = HOST_TIMEOUT) -> None:
    """Raise ``ValueError`` naming ``host`` unless it resolves within ``timeout`` seconds to an address
    this machine can bind (an address of one of its interfaces, or a wildcard)."""
    import socket

    if not isinstance(host, str) or not host.strip():
        raise ValueError(f"host must be an address such as 127.0.0.1, got {host!r}")
    found: dict[str, Any] = {}

    def resolve() -> None:
        try:
            found["infos"] = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        except (OSError, UnicodeError) as exc:
            found["error"] = exc

    t = threading.Thread(target=resolve, name="ppocma-viewer-resolve", daemon=True)
    t.start()
    t.join(timeout)
    if t.is_alive():
        raise ValueError(f"--host {host}: did not resolve within {timeout:g} s; give an address of this machine "
                         "such as 127.0.0.1")
    if "error" in found:
        raise ValueError(f"--host {host}: cannot be resolved ({found['error']}); give an address of this machine "
                         "such as 127.0.0.1")
    errors = []
    for family, kind, proto, _, addr in found["infos"]:
        with socket.socket(family, kind, proto) as sock:
            try:
                sock.bind(addr[:1] + (0,) + tuple(addr[2:]))
                return
            except OSError as exc:
                errors.append(f"{addr[0]}: {exc.strerror or exc}")
    raise ValueError(f"--host {host}: cannot listen there ({'; '.join(errors)}); it is not an address of this "
                     "machine. Give one of its addresses, such as 127.0.0.1 (this machine only)")


def exposure_warning(host: str) -> str | None:
    """The warning for a host that other machines can reach, or None for a loopback address."""
    if host in WILDCARD_HOSTS:
        return (f"warning: --host {host} listens on every network interface: anyone who can reach this machine "
                "(its local network, or more) can open the viewer and start training runs in it; use "
                "127.0.0.1 to keep it to this machine")
    if _is_loopback(host):
        return None
    return (f"warning: --host {host} can be reached from other machines that reach that address; use 127.0.0.1 "
            "to keep the viewer to this machine")


def _is_loopback(host: str) -> bool:
    import ipaddress

    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def server_url(server: Any) -> str:
    """``http://HOST:PORT`` of a viser server, IPv6 hosts in brackets (``http://[::]:8080``)."""
    host = str(server.get_host())
    return f"http://[{host}]:{server.get_port()}" if ":" in host else f"http://{host}:{server.get_port()}"


def _origin_allowed(origin: str, host: str, port: int) -> bool:
    """Whether a websocket ``Origin`` is a page of this viewer: http(s), this port, and a loopback
    name, the host the viewer was bound to, or (bound to a wildcard) this machine's name or an IP."""
    import ipaddress
    import socket
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(origin)
        o_host, o_port = (parts.hostname or ""), parts.port
    except ValueError:
        return False
    if parts.scheme not in ("http", "https") or not o_host:
        return False
    if (o_port or (443 if parts.scheme == "https" else 80)) != port:
        return False
    if _is_loopback(o_host) or o_host == host.strip("[]").lower():
        return True
    if host in WILDCARD_HOSTS:
        try:
            ipaddress.ip_address(o_host)
            return True
        except ValueError:
            return o_host in {socket.gethostname().lower(), socket.getfqdn().lower()}
    return False


_SERVE_LOCK = threading.Lock()


def _log(text: str) -> None:
    import sys

    print(f"ppocma-viz viewer: {text}", file=sys.stderr, flush=True)


def _guarded_serve(original: Callable, host: str) -> Callable:
    """``websockets.asyncio.server.serve`` with two guards around viser's handlers: a websocket whose
    ``Origin`` is not a page of this viewer is refused in the handshake (403, with a log line), and a
    client whose message cannot be decoded is dropped with one log line instead of a traceback."""
    import http

    def serve(handler, *args, process_request=None, **kwargs):
        def check(connection, request):
            if request.headers.get("Upgrade", "").lower() == "websocket":
                origin = request.headers.get("Origin")
                port = connection.local_address[1]
                if origin is not None and not _origin_allowed(origin, host, port):
                    _log(f"refused a websocket from Origin {origin!r}: only pages served by this viewer "
                         f"(port {port}) may connect")
                    return connection.respond(http.HTTPStatus.FORBIDDEN, "Forbidden: foreign Origin\n")
            return process_request(connection, request) if process_request is not None else None

        async def guarded(connection):
            try:
                await handler(connection)
            except Exception as exc:  # a malformed message from the client: drop that client, keep serving
                _log(f"dropped a client after a malformed message ({type(exc).__name__}: "
                     f"{str(exc).splitlines()[0][:200] if str(exc) else ''})")

        return original(guarded, *args, process_request=check, **kwargs)

    return serve


def make_server(host: str = "127.0.0.1", port: int = 8080, label: str | None = None):
    """A viser server on ``host`` (loopback unless asked otherwise) and the first free port from
    ``port`` (viser moves on silently when a port is busy; ``server.get_port()`` is the real one).

    ``host`` is checked first (:func:`check_host`): one that does not resolve, or is not an
    address of this machine, raises ``ValueError`` within :data:`HOST_TIMEOUT` seconds.  Browsers
    send an ``Origin`` with every websocket; one that is not a page of this viewer is refused, so
    another page open in the browser cannot drive it (viser 1.1 has no hook for its handshake, so
    the guard wraps ``websockets.asyncio.server.serve`` while the server starts).
    """
    import viser
    import websockets.asyncio.server as ws_server

    if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
        raise ValueError(f"port must be an integer in 0..65535 (0 picks a free one), got {port!r}")
    if not isinstance(host, str) or not host:
        raise ValueError(f"host must be an address such as 127.0.0.1, got {host!r}")
    check_host(host)
    with _SERVE_LOCK:
        original = ws_server.serve
        ws_server.serve = _guarded_serve(original, host)
        try:
            with _quiet_stdout():
                server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
        finally:
            ws_server.serve = original
    loop = getattr(getattr(server, "_websock_server", None), "_background_event_loop", None)
    if loop is not None:  # a GUI value viser cannot cast (a string for a slider): one line, not a traceback
        loop.call_soon_threadsafe(loop.set_exception_handler, _one_line_handler)
    return server


def _one_line_handler(loop: Any, context: dict) -> None:
    exc = context.get("exception")
    what = f"{type(exc).__name__}: {exc}" if exc is not None else context.get("message", "?")
    _log(f"ignored a client message that could not be applied ({' '.join(str(what).split())[:200]})")


class DidacticViewer:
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

        self.scene = DidacticScene(self.server.scene)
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

    def stop(self) -> None:
        """Stop training, playback and (if this viewer started it) the server."""
        self._stopped = True
        self.worker.stop()
        self._player.join(5)
        if self._own_server:
            with _quiet_stdout():
                self.server.stop()

    def __enter__(self) -> "DidacticViewer":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- GUI -------------------------------------------------------------------------------------
    def _build_gui(self, s: Settings) -> None:
        gui = self.server.gui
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
            self._set_status(f"**not started:** {exc}; still showing {self._settings.describe()}")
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
        self._set_status(f"**refused:** speed must be {SPEED_RANGE[0]:g}..{SPEED_RANGE[1]:g}; got {value!r}")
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

    def _set_status(self, text: str) -> None:
        self.status_text = text
        self.status.content = text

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
            self._set_status(f"**training failed:** {detail}")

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


def panel_title(method: str, iteration: int, iterations: int, st: dict) -> str:
    """``PPO-CMA: iteration 9/20, step 120/200 (mean)``; ``st`` from :func:`frame_state`."""
    return f"{_label(method)}: iteration {iteration}/{iterations}, step {st['step']}/{st['steps']} ({st['phase']})"


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:+.3f}" for x in np.asarray(v).ravel()) + ")"


def _readout_markdown(readouts: list[tuple[str, dict]]) -> str:
    lines = []
    for method, v in readouts:
        lines.append(f"**{_label(method)}**, iteration {v['iteration']}, step {v['step']}/{v['steps']} "
                     f"({v['phase']})  \nmean {_fmt(v['mean'])}  \nstd {_fmt(v['std'])}  \n"
                     f"objective at the mean {v['objective']:+.4f}; mean reward of the samples "
                     f"{v['mean_reward']:+.4f}")
    return "\n\n".join(lines)


# --- export ----------------------------------------------------------------------------------------
def export_didactic(path: str | Path, methods: Sequence[str] = ("ppo", "ppo-cma-m"), seed: int = 0,
                    iterations: int = 20, traces: dict[str, Trace] | None = None, frames_per_iteration: int = 10,
                    seconds_per_iteration: float = 1.0, tube: bool = False, titles: bool = True,
                    **overrides: Any) -> Path:
    """Record the didactic scene of ``methods`` (side by side) into a standalone HTML page.

    Each iteration plays as ``frames_per_iteration`` frames over ``seconds_per_iteration`` (the
    minibatch steps are subsampled; the last frame is the policy after the iteration).  ``traces``
    (method -> Trace) reuses finished runs; otherwise :func:`ppocma.didactic.run_didactic` makes
    them with ``seed`` and ``overrides``.  ``titles=False`` leaves out the text labels (method,
    iteration, step).  The page loads no server and nothing from the network.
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
        scene = DidacticScene(server.scene, optimum=optimum, show_tube=tube)
        scene.layout(methods)
        for label in scene._titles.values():
            label.visible = bool(titles)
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
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(html, encoding="utf-8")
    tmp.replace(path)
    return path
