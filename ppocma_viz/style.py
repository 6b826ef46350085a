"""One look for every figure, animation, slider panel and the browser viewer.

Colours follow the paper's Fig. 2 caption: positive-advantage actions green, negative red, the
negative-advantage actions converted by mirroring (Sec. 5.2) as *open* green circles, the policy
mean and its 1-std ellipse black.  Colours are hex strings so that the viewer (which draws in the
browser, not with matplotlib) can use the same values.

Use :func:`apply_style` either as a context (``with apply_style(): ...``), which restores the
previous rcParams on exit, or as a plain call, which applies the style for the rest of the session.
"""

from __future__ import annotations

from typing import Any

import matplotlib as mpl

# --- colours ------------------------------------------------------------------------------------
POSITIVE = "#2ca02c"
"""Samples with a positive advantage (green)."""
NEGATIVE = "#d62728"
"""Samples with a negative (or zero) advantage (red)."""
MIRRORED = POSITIVE
"""Mirrored samples a' = 2 mu - a (paper Sec. 5.2): green, drawn as open circles."""
MEAN = "#000000"
"""The policy mean (dot) and its covariance ellipse (black)."""
TRAIL = "#7f7f7f"
"""The trail of past policy means."""
CONTOUR = "#c7c7c7"
"""Contour circles of the objective."""
PRUNED = "#bdbdbd"
"""Samples with zero weight (the pruned worst half of CMA-ES, paper Fig. 3 B)."""
OLD = "#7b3294"
"""A previous distribution shown for reference: the dashed "policy before" ellipse.  Purple, not
grey, and drawn above the samples and the black ellipse (:data:`REFERENCE_ZORDER`), so it stays
visible where the two ellipses overlap."""
HISTORY = "#a1d99b"
"""Positive samples of earlier iterations that PPO-CMA's variance network also trains on (the
history of H iterations): light green."""
OPTIMUM = "#000000"
"""The optimum marker: a black cross (a shape, not a colour: blue is PPO-CMA-m's)."""
NOTE_TEXT = "#333333"
"""Text of the off-view notes and status lines."""
NOTE_EDGE = "#999999"
"""Edge of the off-view note's box."""
PAPER = "#ffffff"
"""The background, and text on a dark cell of a heatmap."""
INK = "#000000"
"""Text on a light cell of a heatmap."""
SURFACE = "#78a0dc"
"""The objective's surface in the browser viewer's 3-D didactic scene."""
FLOOR = "#ebf0eb"
"""The floor plane of the browser viewer's MuJoCo scene."""
NEUTRAL = "#555555"
"""Dots that stand for runs of no one method (the appendix's wall time of each shipped run)."""

# --- methods ------------------------------------------------------------------------------------
# The one table of method colours and names: every figure, animation, slider panel, the kernel-free
# player (book/static/panel/style.js, written by ppocma_viz.style.write_style_js) and the viewer
# take them from here.  No method colour is a sample colour (green, red), the mean's black, the
# greys or the purple of the "policy before" ellipse.  ablation-no-mirror has the same switches as
# ppo-cma (ppocma.config) and so its colour and name.
METHOD_COLORS: dict[str, str] = {
    "pg": "#9467bd",
    "pg-pos": "#8c564b",
    "ppo": "#ff7f0e",
    "ppo-cma": "#17becf",
    "ppo-cma-m": "#1f77b4",
    "ablation-no-mirror": "#17becf",
    "ablation-no-mirror-no-history": "#bcbd22",
    "ablation-no-mirror-no-history-no-rankmu": "#e377c2",
    "sb3-ppo": "#a0522d",
}
"""One colour per method (the Table 1 ablations and Stable-Baselines3's PPO included)."""

METHOD_LABELS: dict[str, str] = {
    "pg": "PG",
    "pg-pos": "PG, positive advantages",
    "ppo": "PPO",
    "ppo-cma": "PPO-CMA, no mirroring",
    "ppo-cma-m": "PPO-CMA-m",
    "ablation-no-mirror": "PPO-CMA, no mirroring",
    "ablation-no-mirror-no-history": "PPO-CMA, no mirroring, no history",
    "ablation-no-mirror-no-history-no-rankmu": "PPO-CMA, no mirroring, no history, no rank-mu",
    "sb3-ppo": "PPO (Stable-Baselines3, rl-zoo3 settings)",
}
"""Display names of the methods, as the book's chapters and captions write them: the full method
(with mirroring, ``ppo-cma-m``) is PPO-CMA-m."""

PARAMETER_SYMBOLS: dict[str, str] = {"clip_eps": "\u03b5", "epsilon": "\u03b5", "history_len": "H",
                                     "iteration_budget": "N", "N": "N", "H": "H"}
"""How a variant's overridden hyperparameter is written in a label."""

VALUE_CMAP = "viridis"
"""The sequential colour map of values: hyperparameter values (epsilon, H, N) drawn side by side,
the sensitivity heatmaps and the viewer's std colour bar.  It is sampled in :data:`VALUE_RANGE`, and
none of its colours there is a method colour."""
VALUE_RANGE = (0.0, 0.85)
"""The part of :data:`VALUE_CMAP` used for lines (its yellow end is too pale on white)."""

QUANTITY_LINESTYLES: dict[str, str] = {"distance": "-", "std": "--", "ratio": "-", "f": "-", "aspect": ":"}
"""Quantities of one method drawn on one axes are told apart by line style, never by a method's
colour: the distance of the mean to the optimum solid, the policy std dashed."""


def method_label(method: str) -> str:
    """The display name of ``method`` (the name itself when unknown)."""
    return METHOD_LABELS.get(method, method)


def method_color(method: str) -> str:
    """The curve colour of ``method`` (grey when unknown)."""
    return METHOD_COLORS.get(method, TRAIL)


def value_colors(n: int, lo: float | None = None, hi: float | None = None) -> list[str]:
    """``n`` colours of :data:`VALUE_CMAP`, from low to high value, as hex strings, evenly spaced
    from ``lo`` to ``hi`` of the map (default :data:`VALUE_RANGE`; the viewer's colour bar uses
    0 to 1)."""
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"value_colors: n must be a positive integer, got {n!r}")
    lo = VALUE_RANGE[0] if lo is None else lo
    hi = VALUE_RANGE[1] if hi is None else hi
    cmap = colormaps[VALUE_CMAP]
    return [to_hex(cmap(lo + (hi - lo) * (i / (n - 1) if n > 1 else 0.5))) for i in range(int(n))]


def variant_label(spec: dict) -> str:
    """The name of a study variant ``{"method": ..., **overrides}``: the method's name from the
    table, then each override as ``symbol = value`` ("PPO, \u03b5 = 0.05", "PPO-CMA-m, H = 1")."""
    spec = dict(spec)
    method = str(spec.pop("method"))
    parts = [method_label(method)]
    for k, v in sorted(spec.items()):
        if isinstance(v, (list, tuple)):
            v = "(" + ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v) + ")"
        parts.append(f"{PARAMETER_SYMBOLS.get(k, k.replace('_', ' '))} = {v:g}" if isinstance(v, float)
                     else f"{PARAMETER_SYMBOLS.get(k, k.replace('_', ' '))} = {v}")
    return ", ".join(parts)


def _parameter(spec: dict, key: str):
    """The value of ``key`` in a variant: its override, else the preset's didactic default."""
    if key in spec:
        return spec[key]
    from ppocma.didactic import didactic_config

    return getattr(didactic_config(spec["method"]), key)


def variant_styles(specs: dict) -> dict[str, dict[str, str]]:
    """Colour and line style of each study variant (label -> ``{"method": ..., **overrides}``) drawn
    together: when the variants are one method at several values of one hyperparameter (the
    epsilon study), the values take :func:`value_colors` in increasing order; otherwise each
    variant takes its method's colour, a solid line, and a variant with overrides beside its own
    method a dashed one ("PPO-CMA-m, H = 1" beside PPO-CMA-m)."""
    specs = {k: dict(v) for k, v in specs.items()}
    methods = {s["method"] for s in specs.values()}
    overridden = [sorted(set(s) - {"method"}) for s in specs.values()]
    keys = {tuple(o) for o in overridden if o}
    out: dict[str, dict[str, str]] = {}
    if len(specs) > 1 and len(methods) == 1 and len(keys) == 1 and len(next(iter(keys))) == 1:
        (key,) = next(iter(keys))
        value = {label: _parameter(s, key) for label, s in specs.items()}
        order = sorted(set(value.values()), key=float)
        colours = dict(zip(order, value_colors(len(order))))
        for label, s in specs.items():
            out[label] = {"color": colours[value[label]], "linestyle": "-"}
        return out
    seen: dict[str, int] = {}
    for label, s in specs.items():
        plain = len(s) == 1
        n = seen.get(s["method"], 0)
        seen[s["method"]] = n + 1
        out[label] = {"color": method_color(s["method"]), "linestyle": "-" if plain and n == 0 else ("--", ":", "-.")[max(n - 1, 0) % 3]}
    return out


# --- sizes (points; scatter sizes are points^2) ----------------------------------------------------
SAMPLE_SIZE = 14.0
"""Scatter size of a sample."""
MIRRORED_SIZE = 18.0
"""Scatter size of a mirrored sample (open circle)."""
MEAN_SIZE = 28.0
"""Scatter size of the mean dot."""
LINE_WIDTH = 1.4
"""Width of the policy ellipse."""
REFERENCE_WIDTH = 1.3
"""Width of the dashed reference ("policy before") ellipse."""
REFERENCE_DASHES = (3.0, 1.6)
"""Dash pattern (points on, points off) of the reference ellipse."""
REFERENCE_ZORDER = 6
"""The reference ellipse is drawn over the samples (3) and the policy ellipse (4)."""
TRAIL_WIDTH = 1.0
"""Width of the trail of means."""
CONTOUR_WIDTH = 0.7
"""Width of the contour circles."""
PANEL_SIZE = 2.2
"""Width and height of one square panel, inches."""
DPI = 150
"""Resolution of raster output (figures and animation frames): 150 dots per inch, so a figure that
the page scales to its column stays sharp on a laptop screen."""

COLUMN_PX = 672
"""Width in CSS pixels of a picture in the book's text column (a cell output in sphinx-book-theme
with a 1280 px wide window, measured in Chromium; 774 px from 1440 px up).  A wider PNG is scaled
down to it."""
CONTENT_WIDTH = 7.0
"""Width in inches of a figure that fills the text column: 1050 px at :data:`DPI`, shown at 672 px
(1.56 device pixels per CSS pixel, sharp on a laptop screen), where 8 pt text shows at about 11 px.
Grids of small multiples (one panel per task or per seed) are this wide and pick their number of
columns with :func:`grid_shape`; a grid wider than this would be scaled down until its text is
unreadable (a 12-inch, four-column grid showed 8 pt text at 6 px)."""
MIN_PANEL_WIDTH = 2.2
"""Narrowest panel of a small-multiples grid, inches: three columns in :data:`CONTENT_WIDTH`."""

FONT_FAMILY = "DejaVu Sans"
FONT_SIZE = 8.0
TITLE_SIZE = 9.0

RC: dict[str, Any] = {
    "font.family": FONT_FAMILY,
    "font.size": FONT_SIZE,
    "axes.titlesize": TITLE_SIZE,
    "axes.labelsize": FONT_SIZE,
    "xtick.labelsize": FONT_SIZE - 1,
    "ytick.labelsize": FONT_SIZE - 1,
    "legend.fontsize": FONT_SIZE - 1,
    "legend.frameon": False,
    "axes.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "xtick.major.size": 2.5,
    "ytick.major.size": 2.5,
    "figure.dpi": DPI,
    "savefig.dpi": DPI,
    "figure.facecolor": "white",
    "savefig.facecolor": "white",
    "svg.hashsalt": "ppocma",
    "svg.fonttype": "path",
    "pdf.fonttype": 42,
    "path.simplify": False,
}
"""The rcParams of the house style."""


def grid_shape(n: int, min_width: float = MIN_PANEL_WIDTH, width: float = CONTENT_WIDTH,
               max_cols: int | None = None) -> tuple[int, int]:
    """``(rows, cols)`` of a grid of ``n`` panels ``width`` inches wide in which no panel is
    narrower than ``min_width``, the rows as full as possible (7 panels: 3 rows of 3, 3, 1)."""
    if n < 1:
        raise ValueError(f"a grid needs at least one panel, got {n}")
    cols = max(1, min(n, int(width // min_width), max_cols or n))
    return -(-n // cols), cols


def check_dpi(dpi: float, who: str) -> float:
    """``dpi`` if it is a resolution the figures can be drawn at (the command line's range,
    :data:`ppocma.utils.argtypes.MIN_DPI` to ``MAX_DPI``); otherwise ``ValueError`` naming ``who``."""
    from ppocma.utils.argtypes import MAX_DPI, MIN_DPI

    if isinstance(dpi, bool) or not isinstance(dpi, (int, float)) or not MIN_DPI <= dpi <= MAX_DPI:
        raise ValueError(f"{who}: dpi must be a number {MIN_DPI}..{MAX_DPI}, got {dpi!r} (below {MIN_DPI} dpi the "
                         "smallest text is too small to draw; above, the image alone would be hundreds of MB)")
    return float(dpi)


def shown_px(points: float, fig_width: float, dpi: float = DPI, column_px: float = COLUMN_PX) -> float:
    """The CSS pixels at which ``points`` of text show in the book's column, for a PNG of a figure
    ``fig_width`` inches wide at ``dpi`` (scaled down to the column when wider, never up)."""
    natural = fig_width * dpi
    return points / 72 * dpi * min(1.0, column_px / natural)


class _Style:
    """Applies :data:`RC` on construction; as a context it restores the previous rcParams."""

    def __init__(self) -> None:
        self._saved = {k: mpl.rcParams[k] for k in RC}
        mpl.rcParams.update(RC)

    def __enter__(self) -> "_Style":
        return self

    def __exit__(self, *exc) -> None:
        mpl.rcParams.update(self._saved)


def apply_style() -> _Style:
    """Apply the house style to matplotlib's rcParams.

    ``apply_style()`` alone keeps it for the session; ``with apply_style(): ...`` restores the
    previous settings on leaving the block.
    """
    return _Style()
