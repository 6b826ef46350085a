"""The paper's figures (Fig. 1 teaser, Fig. 2 divergence, Fig. 3 rank-mu, and the variance over
iterations), each as a function returning a matplotlib ``Figure`` and a companion returning an
animation, one module per figure:

* :mod:`.teaser` (Fig. 1), :mod:`.divergence` (Fig. 2), :mod:`.rank_mu` (Fig. 3) and
  :mod:`.variance` (the std and the distance to the optimum per iteration);
* :mod:`.parts`, what they share: the runs, the input checks, the view and the legend;
* :mod:`.save`, :func:`save_figure`.

Every function reads records and draws them; nothing here computes an update.  The inputs are

* ``traces``: a dict ``{method: Trace}`` of ``"policy"`` traces recorded by
  :func:`ppocma.didactic.run_didactic` (fields in :mod:`ppocma.records`), or
* ``data``: the dict of :func:`ppocma.es.rank_mu_vs_emna` (Fig. 3),

and when they are ``None`` the function makes them from a real run with ``seed``.  Figures are
built on ``matplotlib.figure.Figure`` with an Agg canvas (no pyplot state, safe in a thread);
:func:`save_figure` writes PNG, SVG or PDF with the timestamps removed, so the same seed writes
the same bytes.

The paper's settings are the defaults (those of ``DidacticExample.py`` in the authors'
``ppocma/ppocma`` repository): N = 64 actions per iteration, K = 100 minibatch steps, minibatch
64, Adam lr 5e-4, epsilon = 0.2, H = 5, start mean (-1, -1) with std 0.25, the same seed for every
method, panels at iterations 1, 5, 9 and 20, and contour circles of radius 0.5, 1, ..., 2.5.

This package's names are those of its modules, gathered here so that ``ppocma_viz.figures.X``
keeps working; :data:`FIGURES` and :data:`ANIMATIONS` name the figures as the command line does.
"""

from __future__ import annotations

from .divergence import (DIVERGENCE_METHODS, divergence_animation, divergence_figure, divergence_frames,
                         divergence_rows)
from .parts import (CONTOUR_RADII, LEGEND_ORDER, TEASER_LIMITS, TEASER_METHODS, WALK_OFF_MARGIN, Panel,
                    didactic_traces, drawn_kinds, history_samples, legend_handles, n_steps, phase_states, run_view,
                    scaled_step, walk_off_iteration)
from .rank_mu import (RANK_MU_MEAN, RANK_MU_POPSIZE, RANK_MU_SIGMA, RANK_MU_TITLES, rank_mu_animation, rank_mu_data,
                      rank_mu_figure, weight_sizes)
from .save import SAVE_SUFFIXES, save_figure
from .teaser import (TEASER_ITERATIONS, draw_iteration, draw_ratio, ratio_bands, ratio_series, ratio_summary, shipped_study,
                     teaser_animation, teaser_figure, teaser_frames)
from .variance import variance_figure, variance_series

__all__ = ["ANIMATIONS", "CONTOUR_RADII", "DIVERGENCE_METHODS", "FIGURES", "LEGEND_ORDER", "Panel", "RANK_MU_MEAN",
           "RANK_MU_POPSIZE", "RANK_MU_SIGMA", "RANK_MU_TITLES", "SAVE_SUFFIXES", "TEASER_ITERATIONS", "TEASER_LIMITS",
           "TEASER_METHODS", "WALK_OFF_MARGIN", "didactic_traces", "divergence_animation", "divergence_figure",
           "divergence_frames", "divergence_rows", "draw_iteration", "drawn_kinds", "history_samples",
           "legend_handles", "n_steps", "phase_states", "rank_mu_animation", "rank_mu_data", "rank_mu_figure",
           "run_view", "save_figure", "scaled_step", "teaser_animation", "teaser_figure", "teaser_frames",
           "draw_ratio", "ratio_bands", "ratio_series", "ratio_summary", "shipped_study",
           "variance_figure", "variance_series", "walk_off_iteration", "weight_sizes"]

FIGURES = {
    "teaser": teaser_figure,
    "divergence": divergence_figure,
    "rank-mu": rank_mu_figure,
    "variance": variance_figure,
}
"""Figure functions by their command-line name."""

ANIMATIONS = {
    "teaser": teaser_animation,
    "divergence": divergence_animation,
    "rank-mu": rank_mu_animation,
}
"""Animation functions by their command-line name."""
