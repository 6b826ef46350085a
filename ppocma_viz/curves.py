"""Learning curves of ``ppocma train`` runs, in the style of the paper's Fig. 5 (and its appendix).

Each run directory holds ``progress.csv`` (one row per iteration) and ``run.json`` (env id,
method, seed); :func:`ppocma.runs.read_run` reads both.  Runs are grouped by environment (one panel
each) and method (one curve each).  A curve is the mean over seeds of the episode return against
simulator steps, with a band of one standard deviation over seeds, as in the paper's Humanoid
figure ("means and standard deviations of training curves from 3 runs").  Seeds log at different
step counts (episodes run to completion, so an iteration is a little over N steps): each seed's
curve is linearly interpolated onto a common grid over the steps that every seed of the group has
reached.

Only runs that differ in nothing but the seed are averaged.  Runs of one method with different
settings (say N = 8000 and N = 32000) are separate curves, labelled by the settings that differ.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from typing import Sequence

import numpy as np

from ppocma.config import Config
from ppocma.runs import read_run

from . import style


def curve_groups(run_dirs: Sequence[str | os.PathLike], y: str = "mean_return",
                 points: int = 200) -> "OrderedDict[str, OrderedDict[str, dict]]":
    """``{env_id: {name: {"method", "steps", "mean", "std", "seeds", "runs"}}}`` in the order the runs come.

    ``name`` is the method, or the method and the settings that differ when runs of one method have
    different configs (see :func:`_variant_name`).

    ``steps`` is the common grid (simulator steps), ``mean``/``std`` the mean and standard deviation
    over seeds of ``y`` interpolated onto it.  Raises ``ValueError`` for a directory without a
    progress log, an unknown column, or a run with no iteration yet.
    """
    if isinstance(run_dirs, (str, os.PathLike)):
        run_dirs = [run_dirs]
    if not run_dirs:
        raise ValueError("learning_curves needs at least one run directory")
    runs: "OrderedDict[str, OrderedDict[tuple, list]]" = OrderedDict()
    for d in run_dirs:
        run = read_run(d)
        if y not in run["columns"]:
            raise ValueError(f"unknown column {y!r}; allowed: {', '.join(run['columns'])}")
        if not run["rows"]:
            raise ValueError(f"{d}: its progress log has no iteration yet")
        info = run["run"]
        env_id = info.get("env_id", "?")
        method = info.get("method", info.get("config", {}).get("name", "?"))
        # a run logged before a field existed ran with that field's default
        info["config"] = {**_DEFAULTS, **info.get("config", {})}
        settings = tuple(sorted((k, repr(v)) for k, v in info["config"].items()))
        runs.setdefault(env_id, OrderedDict()).setdefault((method, settings), []).append(run)
    out: "OrderedDict[str, OrderedDict[str, dict]]" = OrderedDict()
    for env_id, variants in runs.items():
        out[env_id] = OrderedDict()
        for (method, _), group in variants.items():
            name = _variant_name(method, group[0]["run"].get("config", {}),
                                 [g[0]["run"].get("config", {}) for (m, _), g in variants.items() if m == method])
            xs = [r["columns"]["total_steps"] for r in group]
            ys = [r["columns"][y] for r in group]
            lo = max(x[0] for x in xs)
            hi = min(x[-1] for x in xs)
            if len(group) == 1 or hi <= lo:
                steps = xs[0] if len(group) == 1 else np.array([hi])
                curves = [np.interp(steps, x, v) for x, v in zip(xs, ys)]
            else:
                steps = np.linspace(lo, hi, points)
                curves = [np.interp(steps, x, v) for x, v in zip(xs, ys)]
            stack = np.vstack(curves)
            out[env_id][name] = {
                "method": method, "steps": np.asarray(steps, dtype=np.float64), "mean": stack.mean(axis=0),
                "std": stack.std(axis=0), "seeds": [r["run"].get("seed") for r in group],
                "runs": [r["path"] for r in group],
            }
    return out


_DEFAULTS = {k: v for k, v in Config().to_dict().items() if k != "name"}

# the paper's symbols for the settings a curve label may have to name
_SYMBOLS = {"iteration_budget": "N", "history_len": "H", "clip_eps": "eps", "minibatch_steps": "K",
            "minibatch_size": "minibatch", "learning_rate": "lr", "entropy_weight": "w"}


def _variant_name(method: str, config: dict, same_method: list[dict]) -> str:
    """``method`` when it has one set of settings among the runs; else ``method`` and the settings
    that tell its variants apart, e.g. ``"ppo-cma-m (N 8000)"``."""
    if len(same_method) < 2:
        return method
    keys = sorted({k for c in same_method for k in c}, key=lambda k: (k not in _SYMBOLS, k))
    differ = [k for k in keys if len({repr(c.get(k)) for c in same_method}) > 1]
    return f"{method} ({', '.join(f'{_SYMBOLS.get(k, k)} {config.get(k)}' for k in differ)})"


def learning_curves(run_dirs: Sequence[str | os.PathLike], y: str = "mean_return", title: str | None = None,
                    axes=None, ncols: int | None = None, points: int = 200):
    """A figure of learning curves, one panel per environment, mean and std band over seeds.

    Parameters
    ----------
    run_dirs:
        Run directories written by ``ppocma train``.
    y:
        The ``progress.csv`` column to plot (default ``mean_return``, the mean undiscounted episode
        return of each iteration's episodes).
    title:
        Figure title; panels are titled with the env id.
    axes:
        Optional sequence of matplotlib axes, one per environment, to draw into; each panel then
        has its own legend.
    ncols:
        Panels per row (default: as many as fit :data:`ppocma_viz.style.CONTENT_WIDTH` with no panel
        narrower than :data:`~ppocma_viz.style.MIN_PANEL_WIDTH`, i.e. up to 3).

    A grid of several panels is as wide as the book's text column, so its text stays readable there,
    and has one legend below the panels (a curve's label gives the range of its run counts over the
    panels); the y label is on the left column and the x label on the bottom row.
    """
    import matplotlib.pyplot as plt

    groups = curve_groups(run_dirs, y=y, points=points)
    n = len(groups)
    shared = axes is None and n > 1
    with style.apply_style():
        if axes is None:
            nrows, ncols = style.grid_shape(n, max_cols=ncols)
            width = style.CONTENT_WIDTH if n > 1 else 3.0
            fig, ax_grid = plt.subplots(nrows, ncols, figsize=(width, 2.0 * nrows + (0.5 if shared else 0.0)),
                                        squeeze=False, constrained_layout=True)
            axes_list = list(ax_grid.ravel())
            for ax in axes_list[n:]:
                ax.set_visible(False)
        else:
            axes_list = list(np.atleast_1d(axes))
            if len(axes_list) < n:
                raise ValueError(f"{n} environments need {n} axes, got {len(axes_list)}")
            fig = axes_list[0].figure
        scale = 1e6 if max(g["steps"].max() for m in groups.values() for g in m.values()) >= 2e5 else 1e3
        unit = "M" if scale == 1e6 else "k"
        counts: dict[str, list[int]] = {}   # runs per curve name over the panels, for a shared legend
        for name in (nm for methods in groups.values() for nm in methods):
            counts[name] = sorted({len(m[name]["runs"]) for m in groups.values() if name in m})
        handles: dict[str, object] = {}
        for k, (ax, (env_id, methods)) in enumerate(zip(axes_list, groups.items())):
            shown: dict[str, int] = {}
            for name, g in methods.items():
                method = g["method"]
                color = style.method_color(method)
                dashes = ("-", "--", ":", "-.")[shown.get(method, 0) % 4]  # variants of one method
                shown[method] = shown.get(method, 0) + 1
                x = g["steps"] / scale
                seeds = len(g["runs"])
                variant = name[len(method):].strip(" ()")
                span = counts[name] if shared else [seeds]
                runs = f"{span[0]}" if len(span) == 1 else f"{span[0]}-{span[-1]}"
                label = (f"{style.method_label(method)} ({variant + ', ' if variant else ''}"
                         f"{runs} run{'s' if span[-1] != 1 else ''})")
                (line,) = ax.plot(x, g["mean"], color=color, lw=style.LINE_WIDTH, ls=dashes, label=label)
                handles.setdefault(label, line)
                if seeds > 1:
                    ax.fill_between(x, g["mean"] - g["std"], g["mean"] + g["std"], color=color, alpha=0.2,
                                    lw=0)
            ax.set_title(env_id)
            if not shared or k >= n - ncols:   # the bottom panel of each column
                ax.set_xlabel(f"simulation steps ({unit})")
            if not shared or k % ncols == 0:
                ax.set_ylabel(y.replace("_", " "))
            if not shared:
                ax.legend(loc="best")
        if shared:
            fig.legend(list(handles.values()), list(handles), loc="outside lower center",
                       ncols=min(len(handles), 3))
        if title:
            fig.suptitle(title)
    return fig


__all__ = ["curve_groups", "learning_curves"]
