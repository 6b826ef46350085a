"""Figures, animations, slider explorers and the browser viewer for PPO-CMA (Hämäläinen et al. 2020).

Everything here reads the records of :mod:`ppocma` (``ppocma.records``) and draws them; nothing here
re-implements an update.  The names below are imported on first use, so ``import ppocma_viz`` stays
quick (matplotlib, ipywidgets and torch load only when a function needs them).

- :func:`teaser_figure`, :func:`teaser_animation`: Fig. 1, PPO and PPO-CMA over iterations;
- :func:`divergence_figure`, :func:`divergence_animation`: Fig. 2, the minibatch steps of one iteration;
- :func:`rank_mu_figure`, :func:`rank_mu_animation`: Fig. 3, EMNA versus CMA-ES's rank-mu update;
- :func:`variance_figure`: the std and the distance to the optimum per iteration for every method;
- :func:`learning_curves`: learning curves of ``ppocma train`` runs, mean and std over seeds;
- :func:`sensitivity_figure`, :func:`ablation_figure`, :func:`ablation_markdown`, :func:`task_curves_figure`:
  Fig. 4, Table 1 and the Appendix's curves from a ``ppocma sweep`` results table;
- :func:`band_figure`: median and interquartile band over seeds per iteration (``ppocma.analysis.study``);
- :func:`explore`: sliders for N, H, epsilon, K, the learning rate and the seed;
- :class:`SliderPanel`: a chapter's own controls over a picture of their values, with a static fallback;
- :func:`save_figure`, :func:`save_animation`, :func:`jshtml`: files.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "explore": "widgets",
    "Explorer": "widgets",
    "SliderPanel": "sliders",
    "didactic_traces": "figures",
    "teaser_figure": "figures",
    "teaser_animation": "figures",
    "divergence_figure": "figures",
    "divergence_animation": "figures",
    "rank_mu_figure": "figures",
    "rank_mu_animation": "figures",
    "rank_mu_data": "figures",
    "variance_figure": "figures",
    "save_figure": "figures",
    "save_animation": "animate",
    "jshtml": "animate",
    "apply_style": "style",
    "learning_curves": "curves",
    "sensitivity_figure": "sensitivity",
    "ablation_figure": "sensitivity",
    "ablation_markdown": "sensitivity",
    "task_curves_figure": "sensitivity",
    "band_figure": "bands",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'ppocma_viz' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
