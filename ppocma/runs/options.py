"""What a training run takes: the paper's settings per method, the hyperparameter options of
``ppocma train`` (N, minibatch, H, K, epsilon, ...) and which methods take which, and the parser
that defines them.  The command line (:mod:`ppocma.cli.train`) and the sweep's spec check
(:mod:`ppocma.sweep.spec`) both read the options from here, so they cannot drift apart.
"""

from __future__ import annotations

import argparse
import math
from typing import Any, Callable

from ppocma.utils import argtypes as T


def paper_settings(method: str) -> dict[str, Any]:
    """The paper's settings for a method on the control suite (Sec. 6, appendix, Fig. 4's best cells).

    PPO-CMA (and the other separate-network presets): N = 8000, minibatch 512, H = 9 where the
    preset keeps a history at all (``ablation-no-mirror-no-history`` is H = 1 by definition).
    PPO: N = 2000, minibatch 128, epsilon = 0.005, and mean-centred advantages (the paper does not
    say; the authors' code does not centre, but uncentred PPO's variance runs away on tasks with
    skewed returns, see :attr:`ppocma.config.Config.center_advantages`).  Every method: K = 100,
    action repeat 2, Adam lr 3e-4 (the paper's table; the authors' code uses 5e-4).
    """
    from ppocma.config import preset

    base = preset(method)  # validates the name
    out: dict[str, Any] = dict(minibatch_steps=100, action_repeat=2, learning_rate=3e-4)
    if base.ppo_clip:
        out.update(iteration_budget=2000, minibatch_size=128, clip_eps=0.005, center_advantages=True)
    else:
        out.update(iteration_budget=8000, minibatch_size=512)
        if base.keeps_history:  # Table 1's "no evolution path" stays H = 1
            out["history_len"] = 9
    return out


# ``ppocma train`` options that name the run or drive the process rather than set a hyperparameter
RUN_OPTIONS = frozenset({"help", "env", "method", "steps", "seed", "out", "resume", "quiet", "threads"})


# options that only some methods take, with the test on the method's preset that says which
_METHOD_SPECIFIC: dict[str, Callable[[Any], bool]] = {
    "H": lambda c: c.keeps_history,                            # only a separate variance net keeps history;
                                                               # the "no history" ablation is H = 1 by name
    "eps": lambda c: c.ppo_clip,                               # PPO's clip range
    "center_advantages": lambda c: c.advantages == "none",     # signed advantages only (Config's check)
}


TRAIN_DESCRIPTION = ("Train one method on one env, checkpointing every iteration.  Unset options take the paper's "
                     "settings for the method (PPO-CMA: N 8000, minibatch 512, H 9; PPO: N 2000, minibatch 128, "
                     "eps 0.005, centred advantages; K 100, lr 3e-4, action repeat 2).")


def add_train_arguments(t: argparse.ArgumentParser) -> None:
    """Define ``ppocma train``'s options on ``t``: the one table of them, which the command line,
    :func:`train_parser` and the sweep's spec check all read."""
    from ppocma.config import NETWORKS, OBS_SCALERS, PRESETS

    t.add_argument("--env", default=None, help="gymnasium id with a Box action space, e.g. Humanoid-v5")
    t.add_argument("--method", default=None, type=T.nonempty,
                   help=f"one of {', '.join(PRESETS)} (default ppo-cma-m), or "
                   "sb3-ppo: Stable-Baselines3's PPO with rl-zoo3's settings (the optional extra `baselines`; "
                   "it maps --N, --minibatch, --eps, --lr, --entropy, --gamma, --gae-lambda and refuses "
                   "our agent's other options: --H, --K, --action-repeat, --center-advantages, --network, --obs-scaler)")
    t.add_argument("--steps", type=parse_steps, default=None,
                   help="simulator steps in all, e.g. 5e6 (default 1e6; with --resume: the run's budget)")
    big_n = T.bounded_int(1, T.MAX_TRAIN_N, "an iteration's rollout, and each of the H stored ones, holds N "
                          "observations")
    t.add_argument("--N", type=big_n, default=None, help="N: simulator steps per iteration")
    t.add_argument("--minibatch", type=big_n, default=None, help="minibatch size M")
    t.add_argument("--H", type=T.bounded_int(1, T.MAX_H, "the history buffer keeps H iterations of samples"),
                   default=None, help="H: iterations of history for the variance network")
    t.add_argument("--K", type=T.bounded_int(1, 100_000, "K minibatch steps a phase; more would not finish"),
                   default=None, help="K: minibatch steps per phase (default 100)")
    t.add_argument("--eps", type=parse_finite, default=None, help="epsilon: PPO's clip range (PPO only)")
    t.add_argument("--lr", type=T.positive_float, default=None, help="Adam learning rate (default 3e-4)")
    t.add_argument("--entropy", type=parse_finite, default=None, help="entropy bonus weight w (default 0)")
    t.add_argument("--center-advantages", dest="center_advantages", action=argparse.BooleanOptionalAction,
                   default=None, help="mean-centre the advantages (signed-advantage methods; default: on "
                   "for ppo, off otherwise)")
    t.add_argument("--action-repeat", dest="action_repeat", type=T.bounded_int(1, 1000, "a decision would last "
                   "longer than an episode"), default=None,
                   help="simulator steps per decision (default 2)")
    t.add_argument("--gamma", type=parse_finite, default=None, help="discount (default 0.99)")
    t.add_argument("--gae-lambda", dest="gae_lambda", type=parse_finite, default=None, help="GAE lambda (default 0.95)")
    t.add_argument("--network", default=None, choices=NETWORKS,
                   help="authors: dense skips, unit-norm init, full pretraining (the authors' code, default); "
                        "plain: the fully connected MLP the paper's text describes")
    t.add_argument("--obs-scaler", dest="obs_scaler", default=None, choices=OBS_SCALERS,
                   help="authors: k <= 1, min(k, 1/(2 rho + 0.001)) (default); paper: min(k, 1/(rho + 0.001)) "
                        "from k = 1/(rho + 0.001)")
    t.add_argument("--seed", type=T.seed, default=None, help=f"seed, 0..{T.MAX_SEED} (default 0)")
    t.add_argument("--out", required=True, help="run directory (must be new or empty unless --resume)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("--threads", type=T.bounded_int(1, T.MAX_THREADS, "torch threads"), default=None,
                   help="torch threads (default 1; part of the run: --resume uses the run's and refuses another)")
    t.add_argument("--workers", type=T.bounded_int(1, T.MAX_THREADS, "collection worker processes"), default=None,
                   help="W processes collecting episodes, each with its own env (default 1; with --resume: the "
                        "run's W). Helps when env.step dominates and cores are free, e.g. Humanoid-v5 with 2 "
                        "free cores; results are deterministic for a given (seed, W)")


def train_parser() -> argparse.ArgumentParser:
    """A parser of ``ppocma train``'s options alone (``ppocma train ARGS`` without ``train``)."""
    parser = T.Parser(prog="ppocma train", description=TRAIN_DESCRIPTION)
    add_train_arguments(parser)
    return parser


def train_options() -> dict[str, argparse.Action]:
    """The hyperparameter options of ``ppocma train`` (N, minibatch, H, K, eps, lr, ...), by dest,
    read from its argparse parser; everything but :data:`RUN_OPTIONS`."""
    return {a.dest: a for a in train_parser()._actions if a.dest not in RUN_OPTIONS}


def method_options(method: str) -> frozenset[str]:
    """The ``ppocma train`` options that apply to ``method``, the one place that says so.

    Every hyperparameter option of :func:`train_options` applies to every method except H (methods
    with a separate variance network and history, so not PPO, PG or the no-history ablations), eps
    (PPO only) and center_advantages (signed-advantage methods, PG and PPO); an outside baseline
    (``sb3-ppo``) takes the options :mod:`ppocma.baselines` maps for it.  ``ppocma sweep``
    crosses a grid key only with the methods it applies to.  Unknown methods raise ``ValueError``.
    """
    from ppocma import baselines
    from ppocma.config import preset

    if method in baselines.METHODS:  # an outside baseline takes the options it maps (ppocma.baselines)
        return baselines.method_options(method) & frozenset(train_options())
    base = preset(method)  # validates the name
    return frozenset(o for o in train_options() if o not in _METHOD_SPECIFIC or _METHOD_SPECIFIC[o](base))


def training_config(method: str, **overrides: Any):
    """:func:`~ppocma.config.preset` with :func:`paper_settings` under the given overrides."""
    from ppocma.config import preset

    return preset(method, **{**paper_settings(method), **overrides})


def parse_steps(text: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of steps like 1e6 or 250000, got {text!r}") from None
    if not math.isfinite(value) or value < 1 or value != int(value):
        raise argparse.ArgumentTypeError(f"expected a positive whole number of steps, got {text!r}")
    if value > 1e12:
        raise argparse.ArgumentTypeError(f"expected at most 1e12 steps, got {text!r} (more would not finish: "
                                         "the simulator runs thousands of steps a second)")
    return int(value)


def parse_finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


OVERRIDES = {  # CLI option -> Config field
    "N": "iteration_budget", "minibatch": "minibatch_size", "H": "history_len", "K": "minibatch_steps",
    "eps": "clip_eps", "lr": "learning_rate", "entropy": "entropy_weight", "action_repeat": "action_repeat",
    "gamma": "gamma", "gae_lambda": "gae_lambda", "center_advantages": "center_advantages",
    "network": "network", "obs_scaler": "obs_scaler",
}


def given_overrides(args) -> dict[str, Any]:
    """The :class:`~ppocma.config.Config` fields that ``ppocma train``'s parsed ``args`` set (the rest keep
    :func:`paper_settings`); a new run's config is ``training_config(method, **given_overrides(args))``."""
    return {field: getattr(args, opt) for opt, field in OVERRIDES.items() if getattr(args, opt) is not None}


def command_line(args) -> list[str]:
    """The ``ppocma train`` command line equivalent to the parsed ``args`` (for run.json)."""
    cmd = ["ppocma", "train"]
    for opt in ("env", "method", "steps", *OVERRIDES, "seed", "workers"):
        value = getattr(args, opt)
        if isinstance(value, bool):
            cmd.append(("--" if value else "--no-") + opt.replace("_", "-"))
        elif value is not None:
            cmd += ["--" + opt.replace("_", "-"), str(value)]
    cmd += ["--out", str(args.out)] + (["--resume"] if args.resume else [])
    return cmd
