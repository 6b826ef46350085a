"""Hyperparameters of every method, in one validated dataclass, with named presets.

The paper's point is that PG, PPO and PPO-CMA differ by a few switches in one codebase
(Sec. 5, Table 1).  Here each method is a :class:`Config`; :func:`preset` builds the named ones:

================================================  ==========  =========  ========  ====
preset                                            advantages  separate   PPO clip  H
================================================  ==========  =========  ========  ====
``pg``           vanilla policy gradient, Eq. 3   none        no         no        1
``pg-pos``       PG on positive advantages only   clip        no         no        1
``ppo``          PPO's clipped surrogate          none        no         yes       1
``ppo-cma``      PPO-CMA, negatives clipped to 0  clip        yes        no        5
``ppo-cma-m``    PPO-CMA with mirroring           mirror      yes        no        5
================================================  ==========  =========  ========  ====

and the three ablations of Table 1, each named by what it removes from full PPO-CMA (mirroring):

* ``ablation-no-mirror`` -- "No mirroring of negative-advantage actions" (the same switches as
  ``ppo-cma``);
* ``ablation-no-mirror-no-history`` -- "No mirroring, no evolution path heuristic": H = 1;
* ``ablation-no-mirror-no-history-no-rankmu`` -- "No mirroring, no evolution path, no rank-mu":
  one network outputs mean and variance, trained jointly (the same switches as ``pg-pos``).

Defaults are the authors' didactic settings (N = 64, K = 100, minibatch 64, Adam lr 5e-4,
epsilon = 0.2, H = 5, start mean (-1, -1) with std 0.25 is set by the didactic helpers); the
networks are the authors': 2 hidden layers of 128 leaky-ReLU units with dense skips, unit-norm
initialisation and full pretraining (``network="authors"``, see :mod:`ppocma.policy`), and the
authors' observation scaler (``obs_scaler="authors"``, see :mod:`ppocma.scaling`).  The appendix
describes "fully connected" networks; ``network="plain"`` is that, and it is what the project used
before these fields existed (:data:`LEGACY_DEFAULTS`).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from typing import Any

ADVANTAGE_MODES = ("none", "clip", "mirror")
ACTIVATIONS = ("lrelu", "relu", "tanh", "elu")
NETWORKS = ("authors", "plain")
OBS_SCALERS = ("authors", "paper")

LEGACY_DEFAULTS: dict[str, Any] = {"network": "plain", "obs_scaler": "paper"}
"""The value a field had before it existed: a config dict (a checkpoint's, a logged run's) that
lacks one of these fields was made with this value, not with today's default."""


@dataclass(frozen=True)
class Config:
    """Every hyperparameter of the agent.  Invalid values raise ``ValueError`` on construction.

    Derive variants with :meth:`replace` (``cfg.replace(history_len=9)``), which validates again.
    """

    name: str = "ppo-cma-m"
    """Display name of the method (the preset it came from)."""

    # --- iteration structure ---------------------------------------------------------------
    iteration_budget: int = 64
    """N: simulator steps collected per iteration (episodes run to completion, so a little more)."""
    minibatch_steps: int = 100
    """K: minibatch gradient steps per iteration for the critic, the variance and the mean."""
    minibatch_size: int = 64
    """M: samples per minibatch, drawn with replacement."""
    history_len: int = 5
    """H: iterations of data the variance network trains on (Sec. 5.1); 1 means this one only."""

    # --- losses ------------------------------------------------------------------------------
    advantages: str = "mirror"
    """How negative advantages are handled: ``none`` (kept, vanilla PG/PPO), ``clip``
    (set to 0, Alg. 2 line 8) or ``mirror`` (a' = 2 mu - a with weight -A psi, Sec. 5.2)."""
    separate_networks: bool = True
    """Rank-mu (Sec. 4.3.2): separate mean and variance networks, variance trained first."""
    ppo_clip: bool = False
    """Use PPO's clipped surrogate instead of the policy-gradient loss Eq. 3."""
    clip_eps: float = 0.2
    """epsilon: PPO's clip range for the probability ratio."""
    entropy_weight: float = 0.0
    """w: weight of the entropy bonus on the loss that trains the variance (0 = off)."""
    normalize_advantages: bool = True
    """Divide advantages by their standard deviation (not mean-centred), as the authors do."""
    center_advantages: bool = False
    """Subtract the advantages' mean first (signed advantages only, ``advantages="none"``).  Off
    in the authors' code and in every preset; :func:`ppocma.runs.paper_settings` turns it on for
    PPO on control tasks.  Measured reason: the critic's L1 loss makes V about the median return,
    so on a skewed return distribution (Reacher-v5, HalfCheetah-v5, Ant-v5) the advantages have a
    negative mean.  Stored actions are clipped to the limits, so their squared z-scores average
    below 1.  The likelihood gradient then raises the variance, which clips more actions: PPO's
    std rose to the soft clip's ceiling (2.0 of a range of 2) on Reacher-v5 in 50 iterations and
    stayed there (return -83 at 300k steps); centred, it fell to 0.71 (return -43).  Centring does
    not remove the smaller push from clipped actions with negative advantages: over 1M steps one
    of two centred seeds fell to 0.28 and then climbed back to 1.46 (the book's MuJoCo chapter)."""

    # --- optimisation --------------------------------------------------------------------------
    learning_rate: float = 5e-4
    """Adam learning rate for every network (authors' code 5e-4; the paper's table 3e-4)."""
    gamma: float = 0.99
    """gamma: discount factor.  One-step episodes (the quadratic) never bootstrap."""
    gae_lambda: float = 0.95
    """lambda of Generalized Advantage Estimation."""

    # --- networks --------------------------------------------------------------------------------
    hidden_width: int = 128
    """Units per hidden layer (appendix: 128)."""
    hidden_layers: int = 2
    """Number of hidden layers (appendix: 2)."""
    activation: str = "lrelu"
    """Hidden activation: ``lrelu`` (leaky ReLU, slope 0.1 as in the authors' code), ``relu``,
    ``tanh`` or ``elu``."""
    network: str = "authors"
    """``authors``: the networks the paper's results came from (the authors' ``MLP.py``): dense skip
    connections (each hidden layer outputs its input concatenated with its activations), unit-norm
    weight rows, data-dependent biases, and pretraining for all ``pretrain_steps``.  The paper's
    text says "fully connected"; the code it ran was not.  ``plain``: a fully connected MLP with
    PyTorch's initialisation and the output layer set to the initial distribution, pretrained only
    until its loss is small (the project's earlier networks).  Every network (mean, variance,
    critic) is of this kind."""

    # --- initial policy ----------------------------------------------------------------------------
    initial_mean: tuple[float, ...] | None = None
    """Mean the policy is pretrained to; ``None`` is the middle of the action range (appendix)."""
    initial_std: tuple[float, ...] | float | None = None
    """Std the policy is pretrained to; ``None`` is half the action range (appendix)."""
    std_min: float = 0.01
    """Lower limit of the policy std, sets v_min = 2 log(std_min) of the log-variance soft clip."""
    pretrain_steps: int = 2000
    """Maximum supervised pretraining steps towards the initial distribution (authors: 2000)."""
    pretrain_batch: int = 256
    """Random N(0, 1) states per pretraining step (authors: 256)."""

    # --- environment interface -----------------------------------------------------------------------
    action_repeat: int = 1
    """Simulator steps per policy decision; the paper's MuJoCo runs use 2."""
    obs_scaling: bool = True
    """Scale observations by the shrink-only scaler of the appendix (:mod:`ppocma.scaling`)."""
    obs_scaler: str = "authors"
    """``authors``: k starts at 1, k <- min(k, 1 / (2 rho + 0.001)), so k <= 1 (the authors' code);
    ``paper``: k <- min(k, 1 / (rho + 0.001)) from k = 1 / (rho + 0.001) on the first update (the
    appendix's formula, the project's earlier scaler, which can scale inputs up 200-fold)."""
    critic_time_scale: float = 0.001
    """Episode time (in decisions) times this is an extra critic input; 0 turns it off."""

    def __post_init__(self) -> None:
        _validate(self)

    @property
    def keeps_history(self) -> bool:
        """Whether the method trains its variance network on a history of H iterations, so that H is
        its to set: a separate variance network, unless its preset's own H is 1 (Table 1's
        no-evolution-path version, for which H = 1 is what the method is)."""
        return self.separate_networks and _SWITCHES.get(self.name, {}).get("history_len", 2) > 1

    def replace(self, **changes: Any) -> "Config":
        """A copy with some fields changed (validated).  Unknown names suggest close ones."""
        known = {f.name for f in dataclasses.fields(self)}
        for key in changes:
            if key not in known:
                raise ValueError(f"Config has no field {key!r}{_suggest(key, known)}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every field (JSON-able)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Config":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``.

        A dict without a field of :data:`LEGACY_DEFAULTS` was written before that field existed and
        gets its legacy value, so an old checkpoint rebuilds the networks it was trained with.
        """
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown Config fields {sorted(unknown)}")
        kwargs = {**LEGACY_DEFAULTS, **{k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()}}
        return cls(**kwargs)


def _suggest(word: str, choices) -> str:
    close = difflib.get_close_matches(word, list(choices), n=3, cutoff=0.5)
    return f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""


def _bad(field_name: str, value: Any, allowed: str) -> ValueError:
    return ValueError(f"Config.{field_name} = {value!r} is invalid: {allowed}")


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_real(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _validate(c: Config) -> None:
    for name, low in (
        ("iteration_budget", 1),
        ("minibatch_steps", 1),
        ("minibatch_size", 1),
        ("history_len", 1),
        ("hidden_width", 1),
        ("hidden_layers", 1),
        ("action_repeat", 1),
        ("pretrain_batch", 1),
    ):
        value = getattr(c, name)
        if not _is_int(value) or value < low:
            raise _bad(name, value, f"must be an integer >= {low}")
    if not _is_int(c.pretrain_steps) or c.pretrain_steps < 0:
        raise _bad("pretrain_steps", c.pretrain_steps, "must be an integer >= 0")

    if not _is_real(c.learning_rate) or not math.isfinite(c.learning_rate) or c.learning_rate <= 0:
        raise _bad("learning_rate", c.learning_rate, "must be a finite number > 0")
    for name in ("gamma", "gae_lambda"):
        value = getattr(c, name)
        if not _is_real(value) or not math.isfinite(value) or not 0.0 <= value <= 1.0:
            raise _bad(name, value, "must be a finite number in [0, 1]")
    if not _is_real(c.entropy_weight) or not math.isfinite(c.entropy_weight) or c.entropy_weight < 0:
        raise _bad("entropy_weight", c.entropy_weight, "must be a finite number >= 0")
    if not _is_real(c.clip_eps) or not math.isfinite(c.clip_eps):
        raise _bad("clip_eps", c.clip_eps, "must be a finite number")
    if c.ppo_clip and not (0.0 < c.clip_eps < 1.0):
        raise _bad("clip_eps", c.clip_eps, "must be in (0, 1) when ppo_clip is on")
    if not _is_real(c.std_min) or not math.isfinite(c.std_min) or c.std_min <= 0:
        raise _bad("std_min", c.std_min, "must be a finite number > 0")
    if not _is_real(c.critic_time_scale) or not math.isfinite(c.critic_time_scale) or c.critic_time_scale < 0:
        raise _bad("critic_time_scale", c.critic_time_scale, "must be a finite number >= 0")

    if c.advantages not in ADVANTAGE_MODES:
        raise _bad("advantages", c.advantages, f"must be one of {', '.join(ADVANTAGE_MODES)}")
    if c.activation not in ACTIVATIONS:
        raise _bad("activation", c.activation, f"must be one of {', '.join(ACTIVATIONS)}")
    if c.network not in NETWORKS:
        raise _bad("network", c.network, f"must be one of {', '.join(NETWORKS)}")
    if c.obs_scaler not in OBS_SCALERS:
        raise _bad("obs_scaler", c.obs_scaler, f"must be one of {', '.join(OBS_SCALERS)}")
    for name in ("separate_networks", "ppo_clip", "normalize_advantages", "center_advantages", "obs_scaling"):
        if not isinstance(getattr(c, name), bool):
            raise _bad(name, getattr(c, name), "must be True or False")
    if not isinstance(c.name, str) or not c.name:
        raise _bad("name", c.name, "must be a non-empty string")

    # Combinations.
    if c.advantages == "mirror" and not c.separate_networks:
        raise _bad(
            "advantages", c.advantages,
            "mirroring needs separate_networks=True (the mirrored samples train only the mean, "
            "with the variance network held fixed)",
        )
    if c.center_advantages and c.advantages != "none":
        raise _bad(
            "center_advantages", c.center_advantages,
            f"centring applies to signed advantages only (advantages='none'); with advantages="
            f"{c.advantages!r} it would change which actions count as positive",
        )
    if c.history_len > 1 and not c.separate_networks:
        raise _bad(
            "history_len", c.history_len,
            "H > 1 needs separate_networks=True (only a separate variance network trains on history)",
        )
    if c.separate_networks and not c.keeps_history and c.history_len != 1:
        raise _bad(
            "history_len", c.history_len,
            f"{c.name} is Table 1's version without the evolution path heuristic, so H = 1 "
            "by definition; with H > 1 it is ablation-no-mirror",
        )
    if c.ppo_clip and c.separate_networks:
        raise _bad(
            "ppo_clip", c.ppo_clip,
            "PPO's clipped surrogate trains one joint network; set separate_networks=False",
        )

    _validate_vector("initial_mean", c.initial_mean, positive=False)
    if c.initial_std is not None and _is_real(c.initial_std):
        if not math.isfinite(c.initial_std) or c.initial_std <= 0:
            raise _bad("initial_std", c.initial_std, "must be finite and > 0")
    else:
        _validate_vector("initial_std", c.initial_std, positive=True)
    if c.initial_std is not None and _is_real(c.initial_std) and c.initial_std < c.std_min:
        raise _bad("initial_std", c.initial_std, f"must be >= std_min = {c.std_min}")


def _validate_vector(name: str, value: Any, positive: bool) -> None:
    if value is None:
        return
    if not isinstance(value, tuple) or not value or not all(_is_real(v) for v in value):
        raise _bad(name, value, "must be None or a non-empty tuple of numbers")
    if not all(math.isfinite(v) for v in value):
        raise _bad(name, value, "must contain only finite numbers")
    if positive and not all(v > 0 for v in value):
        raise _bad(name, value, "must contain only numbers > 0")


# --- presets ------------------------------------------------------------------------------------

_SWITCHES: dict[str, dict[str, Any]] = {
    "pg": dict(advantages="none", separate_networks=False, ppo_clip=False, history_len=1),
    "pg-pos": dict(advantages="clip", separate_networks=False, ppo_clip=False, history_len=1),
    "ppo": dict(advantages="none", separate_networks=False, ppo_clip=True, history_len=1),
    "ppo-cma": dict(advantages="clip", separate_networks=True, ppo_clip=False, history_len=5),
    "ppo-cma-m": dict(advantages="mirror", separate_networks=True, ppo_clip=False, history_len=5),
    "ablation-no-mirror": dict(advantages="clip", separate_networks=True, ppo_clip=False, history_len=5),
    "ablation-no-mirror-no-history": dict(
        advantages="clip", separate_networks=True, ppo_clip=False, history_len=1
    ),
    "ablation-no-mirror-no-history-no-rankmu": dict(
        advantages="clip", separate_networks=False, ppo_clip=False, history_len=1
    ),
}

PRESETS: tuple[str, ...] = tuple(_SWITCHES)
"""Names accepted by :func:`preset`."""

METHODS: tuple[str, ...] = ("pg", "pg-pos", "ppo", "ppo-cma", "ppo-cma-m")
"""The five methods of the paper's figures."""

ABLATIONS: tuple[str, ...] = (
    "ablation-no-mirror-no-history-no-rankmu",
    "ablation-no-mirror-no-history",
    "ablation-no-mirror",
    "ppo-cma-m",
)
"""Table 1's rows from everything off to full PPO-CMA."""


def preset(method: str, /, **overrides: Any) -> Config:
    """The :class:`Config` of a named method, with fields overridden.

    >>> preset("ppo", clip_eps=0.1).ppo_clip
    True
    """
    if method not in _SWITCHES:
        raise ValueError(f"unknown preset {method!r}{_suggest(method, PRESETS)} (known: {', '.join(PRESETS)})")
    fields = dict(name=method, **_SWITCHES[method])
    fields.update(overrides)
    known = {f.name for f in dataclasses.fields(Config)}
    for key in overrides:
        if key not in known:
            raise ValueError(f"Config has no field {key!r}{_suggest(key, known)}")
    return Config(**fields)
