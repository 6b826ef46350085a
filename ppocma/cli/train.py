"""``ppocma train`` and ``ppocma evaluate``: parse, hand an outside baseline to its module
(:mod:`ppocma.baselines`), run, and report.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ppocma.runs import rundir
from ppocma.runs.launch import evaluation_command, train_command
from ppocma.runs.options import TRAIN_DESCRIPTION, add_train_arguments
from ppocma.runs.train import RememberCtrlC
from ppocma.utils import argtypes as T


def cmd_train(args) -> int:
    try:
        with RememberCtrlC():
            return train_command(args)
    except KeyboardInterrupt:
        if args.out is not None and rundir.state(Path(args.out)) == "run":
            print(f"ppocma train: interrupted; `ppocma train --out {args.out} --resume` continues from the last "
                  "checkpoint", file=sys.stderr)
        else:
            print("ppocma train: interrupted before the run's first checkpoint; nothing was kept (the same "
                  "command starts it again)", file=sys.stderr)
        return 130


def cmd_evaluate(args) -> int:
    doc = evaluation_command(args)
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"{doc['env_id']} {doc['method']} at iteration {doc['iteration']} ({doc['total_steps']} steps), "
              f"{doc['episodes']} deterministic episodes:")
        for k, (r, n, d) in enumerate(zip(doc["returns"], doc["lengths"], doc["distances"])):
            print(f"  episode {k + 1:3d}  return {r:10.2f}  length {n:5d}"
                  + (f"  moved {d:7.2f} m forward" if d is not None else ""))
        print(f"mean {doc['mean']:.2f}  std {doc['std']:.2f}")
    return 0


def add_commands(subparsers) -> None:
    """Add ``train`` and ``evaluate`` to the ``ppocma`` command line."""
    t = subparsers.add_parser("train", help="train on a gymnasium env (MuJoCo v5 ...), with a CSV log, checkpoints "
                              "and --resume", description=TRAIN_DESCRIPTION)
    add_train_arguments(t)
    t.set_defaults(func=cmd_train)

    e = subparsers.add_parser("evaluate", help="deterministic returns of a run's latest checkpoint")
    e.add_argument("run_dir")
    e.add_argument("--episodes", type=T.bounded_int(1, 100_000, "more would not finish"), default=10)
    e.add_argument("--seed", type=T.seed, default=1000,
                   help=f"episode k starts from reset(seed + k), 0..{T.MAX_SEED} (default 1000)")
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=cmd_evaluate)
