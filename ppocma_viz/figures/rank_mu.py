"""Fig. 3, rank-mu versus EMNA: one generation of CMA-ES, the mean and covariance updated jointly
(EMNA) or the covariance first (rank-mu), as a figure (:func:`rank_mu_figure`) and as an animation
(:func:`rank_mu_animation`)."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from matplotlib.animation import FuncAnimation
from matplotlib.figure import Figure

from ppocma.records import Trace, require_kind

from .. import draw, style
from .parts import new_figure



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
        fig = new_figure(style.PANEL_SIZE * 4, style.PANEL_SIZE + 0.45)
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
        fig = new_figure(style.PANEL_SIZE * 2.6, style.PANEL_SIZE * 1.3 + 0.5)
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
