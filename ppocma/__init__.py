"""PPO-CMA: Proximal Policy Optimization with Covariance Matrix Adaptation (Hämäläinen et al. 2020).

A minimal, faithful implementation of policy gradient, PPO and PPO-CMA (with every ablation switch)
as configurations of one agent, plus CMA-ES and EMNA.  No plotting lives here: see ``ppocma_viz``.

Where to start reading: :meth:`ppocma.agent.Agent._update` is Algorithm 2 (lines 6-10), one call per
phase; then each phase, in the paper's order: ``_train_critic`` (line 6), ``_advantages`` (lines 7-8,
:mod:`ppocma.advantages`), ``_train_variance`` (line 9, on the H-iteration :mod:`ppocma.history`),
``_train_mean`` with mirroring (line 10), or ``_train_joint`` (PG's Eq. 3 or PPO's clipped surrogate).
The losses are in :mod:`ppocma.losses`, the Gaussian policy, the authors' networks and their
pretraining in :mod:`ppocma.policy`, the configurations of every method in :mod:`ppocma.config`.
"""

from .agent import Agent, make_env, run_iterations
from .config import ABLATIONS, METHODS, PRESETS, Config, preset
from .didactic import didactic_agent, didactic_config, run_didactic
from .problems import QUADRATIC_ENV_ID, QuadraticEnv, TEST_FUNCTIONS
from .records import Trace
from .rollouts import NonFiniteError
from .workers import WorkerError

__version__ = "0.1.0"

__all__ = [
    "ABLATIONS", "Agent", "Config", "METHODS", "NonFiniteError", "PRESETS", "QUADRATIC_ENV_ID",
    "QuadraticEnv", "TEST_FUNCTIONS", "Trace", "WorkerError", "didactic_agent", "didactic_config",
    "make_env", "preset", "run_didactic", "run_iterations",
]
