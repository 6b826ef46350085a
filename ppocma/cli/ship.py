"""``ppocma ship``: copy a sweep's finished runs into the book with their provenance.
"""

from __future__ import annotations

import argparse

from ppocma.cli.sweep import max_runs_type
from ppocma.sweep.ship import ship
from ppocma.sweep.spec import MAX_RUNS


def cmd_ship(args: argparse.Namespace) -> int:
    ship(args.sweep_dir, args.dest, args.spec, args.checkpoint or (), max_runs=args.max_runs)
    return 0


def add_commands(sub) -> None:
    s = sub.add_parser("ship", help="copy a sweep's finished runs (logs, run.json, slim checkpoints) with provenance",
                       description=__doc__.split("\n\n")[0])
    s.add_argument("sweep_dir", help="the folder `ppocma sweep --out` wrote")
    s.add_argument("dest", help="where to put the shipped runs, results.csv and PROVENANCE.md")
    s.add_argument("--spec", action="append", required=True, help="a spec whose runs to ship (repeatable)")
    s.add_argument("--checkpoint", action="append", default=None,
                   help="also ship a slim checkpoint of this run (repeatable)")
    s.add_argument("--max-runs", type=max_runs_type(), default=MAX_RUNS,
                   help=f"refuse a spec of more runs than this (default {MAX_RUNS}, as `ppocma sweep`)")
    s.set_defaults(func=cmd_ship)
