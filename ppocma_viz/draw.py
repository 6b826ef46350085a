"""Drawing pieces shared by every figure: ellipses, contours, samples, mirrored samples, mean, trail.

Each ``draw_*`` function adds artists to a matplotlib ``Axes``, tags them with a ``gid`` (the names
in :data:`GIDS`) so that tests and callers can find them again, and returns them.  Only
:func:`ellipse_points` is pure NumPy; the viewer uses it too.

Nothing here computes an update: means, covariances, samples and advantages come from the records
(:mod:`ppocma.records`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from . import style

GIDS = {
    "positive": "sample-positive",
    "negative": "sample-negative",
    "mirrored": "sample-mirrored",
    "mean": "policy-mean",
    "ellipse": "policy-ellipse",
    "reference": "reference-ellipse",
    "trail": "mean-trail",
    "contour": "contour",
    "optimum": "optimum",
    "pruned": "sample-pruned",
    "weighted": "sample-weighted",
    "history": "sample-history",
    "note": "off-view-note",
}
"""The ``gid`` of each kind of artist."""


def ellipse_points(mean, cov, n_std: float = 1.0, n: int = 128) -> np.ndarray:
    """Points (n, 2) on the ``n_std``-standard-deviation ellipse of N(mean, cov), closed (the first
    point is repeated last).

    The ellipse is ``{mean + n_std L u : |u| = 1}`` with ``cov = L L^T``; ``L`` comes from the symmetric
    eigendecomposition, so a singular (but positive semi-definite) ``cov`` gives a flat ellipse.
    """
    m = np.asarray(mean, dtype=np.float64)
    c = np.asarray(cov, dtype=np.float64)
    if m.shape != (2,):
        raise ValueError(f"ellipse_points: mean must have shape (2,), got {m.shape}")
    if c.shape != (2, 2):
        raise ValueError(f"ellipse_points: cov must have shape (2, 2), got {c.shape}")
    if not (np.isfinite(m).all() and np.isfinite(c).all()):
        raise ValueError("ellipse_points: mean and cov must be finite")
    if not np.allclose(c, c.T, rtol=1e-9, atol=1e-12):
        raise ValueError(f"ellipse_points: cov must be symmetric, got {c.tolist()}")
    if int(n) != n or n < 3:
        raise ValueError(f"ellipse_points: n must be an integer >= 3, got {n!r}")
    if not np.isfinite(n_std) or n_std <= 0:
        raise ValueError(f"ellipse_points: n_std must be a finite number > 0, got {n_std!r}")
    eigenvalues, vectors = np.linalg.eigh(c)
    if eigenvalues[0] < -1e-12 * max(1.0, abs(eigenvalues[-1])):
        raise ValueError(f"ellipse_points: cov must be positive semi-definite, eigenvalues {eigenvalues.tolist()}")
    root = vectors * np.sqrt(np.maximum(eigenvalues, 0.0))
    t = np.linspace(0.0, 2.0 * np.pi, int(n))
    t[-1] = 0.0  # close exactly
    circle = np.stack([np.cos(t), np.sin(t)])
    return m + n_std * (root @ circle).T


def draw_ellipse(ax, mean, cov, n_std: float = 1.0, **kw):
    """The ``n_std`` ellipse of N(mean, cov) as a closed line (black, tagged ``policy-ellipse``)."""
    pts = ellipse_points(mean, cov, n_std=n_std)
    opts = dict(color=style.MEAN, lw=style.LINE_WIDTH, gid=GIDS["ellipse"], zorder=4)
    opts.update(kw)
    (line,) = ax.plot(pts[:, 0], pts[:, 1], **opts)
    return line


def draw_contours(ax, optimum=(0.0, 0.0), radii: Sequence[float] = (0.5, 1.0, 1.5, 2.0, 2.5), **kw):
    """Contour circles of the quadratic -||a - optimum||^2 at the given radii, and the optimum."""
    o = np.asarray(optimum, dtype=np.float64)
    if o.shape != (2,):
        raise ValueError(f"draw_contours: optimum must have 2 coordinates, got shape {o.shape}")
    t = np.linspace(0.0, 2.0 * np.pi, 181)
    opts = dict(color=style.CONTOUR, lw=style.CONTOUR_WIDTH, gid=GIDS["contour"], zorder=1)
    opts.update(kw)
    lines = []
    for r in radii:
        (line,) = ax.plot(o[0] + r * np.cos(t), o[1] + r * np.sin(t), **opts)
        lines.append(line)
    ax.plot([o[0]], [o[1]], marker="+", ms=6, color=style.OPTIMUM, lw=0, gid=GIDS["optimum"], zorder=2)
    return lines


def _points(actions, what: str) -> np.ndarray:
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{what}: actions must have shape (n, 2), got {a.shape}")
    return a


def sign_masks(advantages) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (positive, negative) of the advantages: A > 0 is positive, A <= 0 negative
    (a zero advantage gets no weight, so it is not drawn as a positive sample)."""
    adv = np.asarray(advantages, dtype=np.float64)
    return adv > 0, ~(adv > 0)


def draw_samples(ax, actions, advantages, size: float | None = None):
    """Samples coloured by the sign of their advantage: green A > 0, red A <= 0 (paper Fig. 2).

    Returns the two scatter collections ``(positive, negative)``.
    """
    a = _points(actions, "draw_samples")
    adv = np.asarray(advantages, dtype=np.float64)
    if adv.shape != (a.shape[0],):
        raise ValueError(f"draw_samples: advantages must have shape ({a.shape[0]},) to match the actions, "
                         f"got {adv.shape}")
    pos, neg = sign_masks(adv)
    s = style.SAMPLE_SIZE if size is None else size
    common = dict(s=s, linewidths=0, zorder=3)
    p = ax.scatter(a[pos, 0], a[pos, 1], color=style.POSITIVE, gid=GIDS["positive"], **common)
    n = ax.scatter(a[neg, 0], a[neg, 1], color=style.NEGATIVE, gid=GIDS["negative"], **common)
    return p, n


def draw_mirrored(ax, mirrored_actions, size: float | None = None):
    """Mirrored samples a' = 2 mu - a (paper Sec. 5.2) as open green circles."""
    a = np.asarray(mirrored_actions, dtype=np.float64).reshape(-1, 2)
    s = style.MIRRORED_SIZE if size is None else size
    return ax.scatter(a[:, 0], a[:, 1], s=s, facecolors="none", edgecolors=style.MIRRORED,
                      linewidths=0.9, gid=GIDS["mirrored"], zorder=3)


def draw_reference(ax, mean, cov, n_std: float = 1.0, **kw):
    """The distribution before an update as a dashed purple ellipse, drawn above the samples and the
    policy ellipse so that it stays visible where the two overlap (tagged ``reference-ellipse``)."""
    opts = dict(color=style.OLD, lw=style.REFERENCE_WIDTH, ls=(0, style.REFERENCE_DASHES),
                gid=GIDS["reference"], zorder=style.REFERENCE_ZORDER)
    opts.update(kw)
    return draw_ellipse(ax, mean, cov, n_std=n_std, **opts)


def draw_history(ax, actions, size: float | None = None):
    """Positive samples of earlier iterations (PPO-CMA's history) as small light-green dots under
    this iteration's samples."""
    a = np.asarray(actions, dtype=np.float64).reshape(-1, 2)
    s = style.SAMPLE_SIZE * 0.6 if size is None else size
    return ax.scatter(a[:, 0], a[:, 1], s=s, color=style.HISTORY, linewidths=0, gid=GIDS["history"], zorder=2.5)


def draw_policy(ax, mean, cov, n_std: float = 1.0, **kw):
    """The policy: its mean as a black dot and its ``n_std`` ellipse in black.

    Returns ``(dot, ellipse)``.
    """
    m = np.asarray(mean, dtype=np.float64)
    line = draw_ellipse(ax, m, cov, n_std=n_std, **kw)
    dot = ax.scatter([m[0]], [m[1]], s=style.MEAN_SIZE, color=kw.get("color", style.MEAN),
                     gid=GIDS["mean"], zorder=5, linewidths=0)
    return dot, line


def draw_trail(ax, means, **kw):
    """The path of past means (n, 2), oldest first, as a thin grey line with small dots."""
    m = _points(means, "draw_trail")
    opts = dict(color=style.TRAIL, lw=style.TRAIL_WIDTH, marker="o", ms=2.0, gid=GIDS["trail"], zorder=2)
    opts.update(kw)
    (line,) = ax.plot(m[:, 0], m[:, 1], **opts)
    return line


def find(ax, kind: str) -> list:
    """The artists of ``kind`` (a key of :data:`GIDS`) in ``ax``, in drawing order."""
    if kind not in GIDS:
        raise ValueError(f"find: unknown kind {kind!r}; known: {', '.join(GIDS)}")
    gid = GIDS[kind]
    return [a for a in ax.get_children() if a.get_gid() == gid]


def setup_axes(ax, xlim=(-2.0, 1.0), ylim=(-2.0, 1.0), ticks: bool = True) -> None:
    """Square axes with the given limits and about four ticks per axis (wherever the view is)."""
    from matplotlib.ticker import MaxNLocator

    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    for spine in ax.spines.values():
        spine.set_visible(True)
    if ticks:
        ax.xaxis.set_major_locator(MaxNLocator(nbins=4, steps=[1, 2, 2.5, 5, 10]))
        ax.yaxis.set_major_locator(MaxNLocator(nbins=4, steps=[1, 2, 2.5, 5, 10]))
    else:
        ax.set_xticks([])
        ax.set_yticks([])


# --- the view ---------------------------------------------------------------------------------------

VIEW_PAD = 0.08
"""Margin of :func:`view_limits` around what it frames, as a fraction of the half-width."""
MIN_HALF_WIDTH = 0.05
"""Smallest half-width of a view, so a collapsed policy is still shown with some context."""


def view_limits(parts, pad: float = VIEW_PAD, min_half: float = MIN_HALF_WIDTH) -> tuple[float, float, float, float]:
    """The square view ``(x0, x1, y0, y1)`` that frames every point of ``parts`` (arrays (n, 2):
    samples, ellipse points, the optimum) with a margin of ``pad`` times its half-width."""
    pts = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in parts]
    pts = [p[np.isfinite(p).all(axis=1)] for p in pts]
    pts = np.concatenate([p for p in pts if p.size] or [np.zeros((1, 2))])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c = (lo + hi) / 2
    half = max(float(np.max(hi - lo)) / 2, min_half) * (1 + pad)
    return float(c[0] - half), float(c[0] + half), float(c[1] - half), float(c[1] + half)


def inside(points, limits) -> np.ndarray:
    """Boolean mask of the points (n, 2) that lie inside ``limits`` ``(x0, x1, y0, y1)``."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    x0, x1, y0, y1 = limits
    return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)


_ARROWS = "\u2192\u2197\u2191\u2196\u2190\u2199\u2193\u2198"  # east, north-east, ... counter-clockwise


def _arrow(target, limits) -> str:
    x0, x1, y0, y1 = limits
    d = np.asarray(target, dtype=np.float64) - [(x0 + x1) / 2, (y0 + y1) / 2]
    return _ARROWS[int(np.round(np.arctan2(d[1], d[0]) / (np.pi / 4))) % 8]


def off_view_note(limits, samples=None, mean=None) -> str:
    """The text a panel shows when its samples or its policy mean lie outside its view ("" when
    everything is in view): how many samples are out and where they are, with an arrow pointing
    that way, or where the mean went."""
    lines = []
    if samples is not None:
        s = np.asarray(samples, dtype=np.float64).reshape(-1, 2)
        out = ~inside(s, limits)
        if out.any():
            c = s[out].mean(axis=0)
            what = "all samples" if out.all() else f"{int(out.sum())} of {len(s)} samples"
            lines.append(f"{what} off view {_arrow(c, limits)}\nnear ({c[0]:.2f}, {c[1]:.2f})")
    if mean is not None:
        m = np.asarray(mean, dtype=np.float64).reshape(2)
        if not inside(m, limits)[0]:
            lines.append(f"mean off view {_arrow(m, limits)}\nat ({m[0]:.2f}, {m[1]:.2f})")
    return "\n".join(lines)


def draw_note(ax, text: str = ""):
    """The off-view note of a panel, in its upper left corner on a white box (tagged
    ``off-view-note``); update it with ``set_text``."""
    return ax.text(0.03, 0.97, text, transform=ax.transAxes, ha="left", va="top", fontsize=style.FONT_SIZE - 1,
                   color=style.NOTE_TEXT, gid=GIDS["note"], zorder=8,
                   bbox=dict(boxstyle="round,pad=0.25", fc=style.PAPER, ec=style.NOTE_EDGE, lw=0.5, alpha=0.9))
