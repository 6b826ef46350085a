"""The didactic viewer's scene: :class:`DidacticScene` draws recorded iterations of the quadratic
of paper Sec. 4 (the fields of a ``"policy"`` entry of :mod:`ppocma.records`) into a viser scene.

The action plane with the objective's contours (or a height surface), the samples coloured by the
sign of their advantage, the mirrored samples (paper Sec. 5.2) as open green circles, the policy's
1-std ellipse after any minibatch step, the trail of means and, optionally, the ellipses of past
iterations stacked along z as a tube.  It only reads records; it computes no update.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from ppocma.config import preset
from ppocma.problems import QuadraticEnv
from ppocma.records import PHASE_NAMES

from .. import style
from ..draw import ellipse_points, off_view_note, sign_masks
from ..figures.parts import run_view
from .worker import SIDES

PANEL_GAP = 4.8
"""x offset of panel B from panel A (the action box is 4 wide)."""
TUBE_DZ = 0.2
"""Height between the stacked ellipses of consecutive iterations in the variance tube."""
SURFACE_SCALE = 0.25
"""Height of the objective surface per unit of -||a - a*||^2."""
CAMERA_FOV = 75.0
"""Vertical field of view of viser's camera, degrees."""
CAMERA_ELEVATION = 68.0
"""Angle of the camera above the action plane, degrees: steep, so the panels read like plots."""
GUI_FRACTION = 0.27
"""Share of a laptop-sized browser window's width that viser's GUI panel covers on the right."""
LEGEND_DEPTH = 1.3
"""Room below the panels for the tick labels and the legend."""
TICK_DEPTH = 0.5
"""Room below the panels for the tick labels alone (the legend in screen space)."""
TICK = 0.06
"""Length of a tick mark."""


def rgb(hex_colour: str) -> tuple[int, int, int]:
    """A ``#rrggbb`` colour of :mod:`ppocma_viz.style` as ``(r, g, b)``, 0..255 each."""
    h = hex_colour.lstrip("#")
    if len(h) != 6:
        raise ValueError(f"expected a colour #rrggbb (six hex digits), got {hex_colour!r}")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


POSITIVE_RGB = rgb(style.POSITIVE)
NEGATIVE_RGB = rgb(style.NEGATIVE)
MIRRORED_RGB = rgb(style.MIRRORED)
MEAN_RGB = rgb(style.MEAN)
TRAIL_RGB = rgb(style.TRAIL)
CONTOUR_RGB = rgb(style.CONTOUR)
OPTIMUM_RGB = rgb(style.OPTIMUM)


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
                 show_surface: bool = False, show_tube: bool = False, show_contours: bool = True,
                 scene_legend: bool = True):
        self.scene = scene
        self.scene_legend = bool(scene_legend)
        """Draw the legend in the scene below the panels; False when the page shows it in screen
        space (:meth:`legend_html`: the live viewer's GUI panel, an exported page's frame)."""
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
        return width, span + self.legend_depth() + 0.8

    def legend_depth(self) -> float:
        """Room below the panels: the tick labels and, when it is in the scene, the legend."""
        return LEGEND_DEPTH if self.scene_legend else TICK_DEPTH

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
        look = self.centre() + np.array([0.0, -0.5 * self.legend_depth(), 0.0])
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
                f"/didactic/{side}/title", style.method_label(method), position=(self.offset(side) + self.low, self.high + 0.15, 0.0),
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
        surface = self.scene.add_mesh_simple(f"/didactic/{side}/surface", verts, faces, color=rgb(style.SURFACE),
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

    LEGEND_KEYS = {"positive": ("dot", style.POSITIVE), "negative": ("dot", style.NEGATIVE),
                   "mirrored": ("ring", style.MIRRORED), "mean": ("line", style.MEAN),
                   "trail": ("line", style.TRAIL), "optimum": ("cross", style.OPTIMUM)}
    """The marker and colour of each legend entry in the screen-space legend (:meth:`legend_html`)."""

    def legend_html(self, methods: Sequence[str] | None = None) -> str:
        """The legend of panels of ``methods`` (default the scene's) as HTML, for screen space."""
        from .page import legend_html

        kinds = self.legend_entries(list(self.sides.values()) if methods is None else methods)
        return legend_html([(*self.LEGEND_KEYS[k], self.LEGEND_TEXT[k]) for k in kinds])

    def _build_legend(self, methods: Sequence[str]) -> None:
        """A legend in the scene below the panels, unless :attr:`scene_legend` is off (then only
        :attr:`legend` is set): a marker of each kind in its colour and its meaning."""
        for name in self._legend_names:
            self.scene.remove_by_name(name)
        self._legend_names = set()
        entries = self.legend_entries(methods)
        if not self.scene_legend:
            self.legend = entries
            return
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

    def show_titles(self, visible: bool) -> None:
        """Show or hide the panels' titles (method, iteration, step)."""
        for label in self._titles.values():
            label.visible = bool(visible)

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
