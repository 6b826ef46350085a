"""Start, resume or evaluate one run from ``ppocma train``'s parsed options, our agent's or an outside
baseline's (:mod:`ppocma.baselines`): what the command line and the sweep's driver both call.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

from ppocma.runs.checkpoint import load_agent, read_checkpoint
from ppocma.runs.evaluation import deterministic_act, evaluation_doc, run_episodes
from ppocma.runs.options import command_line, given_overrides, training_config
from ppocma.runs.progress import read_progress
from ppocma.runs.rundir import PROGRESS, RUN_JSON, refuse_existing
from ppocma.runs.train import say, train_run


def _run_method(run_dir: str | os.PathLike) -> str | None:
    """The ``method`` in a run directory's run.json (None if unreadable), without loading anything."""
    try:
        return json.loads((Path(run_dir) / RUN_JSON).read_text()).get("method")
    except (OSError, ValueError, AttributeError):
        return None


def _baseline(args) -> bool:
    """Whether this ``ppocma train`` is for an outside baseline (``ppocma.baselines``: ``sb3-ppo``)."""
    from ppocma.baselines import METHODS

    run_method = _run_method(args.out) if args.resume else None
    if run_method is not None and args.method is not None and args.method != run_method:
        raise ValueError(f"{args.out}: --resume continues the run as it was started; --method {args.method} "
                         f"differs from the run's {run_method}")
    return (args.method or run_method) in METHODS


def _sb3():
    """:mod:`ppocma.baselines.sb3`, the one place ppocma imports Stable-Baselines3."""
    try:
        from ppocma.baselines import sb3
    except ModuleNotFoundError as exc:
        if exc.name != "stable_baselines3":
            raise
        raise ValueError("method sb3-ppo needs Stable-Baselines3, the optional extra `baselines`: "
                         "pip install 'ppocma[baselines]' (stable-baselines3==2.9.2)") from None
    return sb3


def train_command(args) -> int:
    """Train (or ``--resume``) the run that ``ppocma train``'s parsed ``args`` describe; 0 when done."""
    if _baseline(args):
        return _sb3().cmd_train(args)
    given = given_overrides(args)
    out = Path(args.out)
    if args.resume:
        from ppocma.config import Config

        config = None
        if given or args.method is not None:
            ck = read_checkpoint(out)
            base = Config.from_dict(ck["agent"]["config"])
            if args.method is not None and args.method != base.name:
                raise ValueError(f"{out}: --resume continues the run as it was started; --method "
                                 f"{args.method} differs from the run's {base.name}")
            config = base.replace(**given)
        train_run(out, env_id=args.env, config=config, seed=args.seed, steps=args.steps, resume=True,
                  progress=not args.quiet, command=command_line(args), threads=args.threads,
                  workers=args.workers)
    else:
        refuse_existing(out)  # before building anything
        if args.env is None:
            raise ValueError("a new run needs --env (a gymnasium id with a Box action space, e.g. Humanoid-v5)")
        config = training_config(args.method or "ppo-cma-m", **given)
        _warn_ignored(config, given)
        train_run(out, env_id=args.env, config=config, seed=0 if args.seed is None else args.seed,
                  steps=args.steps or 1_000_000, progress=not args.quiet, command=command_line(args),
                  threads=args.threads or 1, workers=args.workers)
    rows = read_progress(out / PROGRESS)
    last = rows[-1] if rows else None
    if last is not None and not args.quiet:
        print(f"{out}: iteration {last['iteration']}, {last['total_steps']} steps, mean return "
              f"{last['mean_return']:.2f}, wall time {last['wall_time']:.1f} s", file=sys.stderr)
    return 0


def _warn_ignored(config, given: dict[str, Any]) -> None:
    """Say so when an option is accepted but has no effect on the method (``--eps`` without clipping)."""
    if "clip_eps" in given and not config.ppo_clip:
        say(f"warning: --eps {given['clip_eps']} has no effect: {config.name} does not clip (epsilon is PPO's "
              "clip range)")
    if "history_len" in given and not config.separate_networks and given["history_len"] != 1:
        say(f"warning: --H {given['history_len']} has no effect: {config.name} has no separate variance network")


def evaluation_command(args) -> dict[str, Any]:
    """The deterministic evaluation that ``ppocma evaluate``'s parsed ``args`` ask for, as a JSON-ready
    document (:func:`ppocma.runs.evaluation.evaluation_doc`)."""
    from ppocma.baselines import METHODS

    if _run_method(args.run_dir) in METHODS:
        return _sb3().evaluate_doc(args.run_dir, episodes=args.episodes, seed=args.seed)
    agent = load_agent(args.run_dir)
    stats = run_episodes(agent.env.spec.id, deterministic_act(agent), args.episodes, args.seed,
                         agent.config.action_repeat)
    return evaluation_doc(args.run_dir, agent.env.spec.id, agent.config.name, agent.iteration,
                          agent.total_steps, stats)
