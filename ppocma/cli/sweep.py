"""``ppocma sweep``: run a spec, or print its status.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from ppocma.sweep.driver import sweep
from ppocma.sweep.results import RESULTS
from ppocma.sweep.spec import load_spec
from ppocma.sweep.status import status, status_text


def cmd_sweep(args) -> int:
    spec = load_spec(args.spec, max_runs=args.max_runs)
    if args.status:
        rows = status(spec, args.out)
        if args.json:
            json.dump(rows, sys.stdout)
            sys.stdout.write("\n")
        else:
            print(status_text(spec, args.out, rows))
        return 0
    try:
        rows = sweep(spec, args.out, address=args.address, retries=args.retries, num_cpus=args.cpus,
                     progress=not args.quiet, serial=args.serial, skip_busy=args.skip_busy)
    except KeyboardInterrupt:
        print(f"ppocma sweep: interrupted; the same command continues (finished runs are kept in {args.out})",
              file=sys.stderr)
        return 130
    except (RuntimeError, ConnectionError) as exc:  # Ray could not start or join its cluster
        raise ValueError(f"Ray: {exc}. Finished runs are kept in {args.out}; the same command continues") from exc
    failed = [r for r in rows if r["status"] == "failed"]
    left = [r for r in rows if r["status"] == "pending"]  # --skip-busy: another process trains them
    if args.json:
        json.dump([{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
                   for r in rows], sys.stdout)
        sys.stdout.write("\n")
    print(f"ppocma sweep: {len(rows) - len(failed) - len(left)} of {len(rows)} runs finished; table "
          f"{Path(args.out) / RESULTS}" + (f"; {len(failed)} failed (see its error column)" if failed else "")
          + (f"; {len(left)} left to the processes that train them (--skip-busy)" if left else ""), file=sys.stderr)
    return 1 if failed else 0


def add_commands(subparsers) -> None:
    """Add ``sweep`` to the ``ppocma`` command line."""
    from ppocma.sweep.spec import MAX_RUNS, MAX_RUNS_LIMIT
    from ppocma.utils.argtypes import nonnegative_int, positive_int

    s = subparsers.add_parser(
        "sweep", help="run a grid of `ppocma train` runs from a TOML spec, on local cores or a Ray cluster",
        description="Run every combination of a TOML spec's envs, methods, [grid] values and seeds as one `ppocma train` run each, on a local Ray (bound to 127.0.0.1) or a cluster (--address); re-running trains only what is missing. See `pydoc ppocma.sweep` for the spec's format.")
    s.add_argument("spec", help="the sweep's TOML spec (envs, methods, seeds, steps, [grid])")
    s.add_argument("--out", required=True, help="folder of the run directories and results.csv")
    s.add_argument("--address", default=None,
                   help="join this Ray cluster (HOST:PORT of `ray start --head`); default: a local Ray on 127.0.0.1")
    s.add_argument("--cpus", type=positive_int, default=None, help="local Ray only: CPUs to use (default: all)")
    s.add_argument("--retries", type=nonnegative_int, default=2,
                   help="retries of a run whose worker dies or whose training fails (default 2)")
    s.add_argument("--serial", action="store_true",
                   help="no Ray: train the missing runs one after another in this process (several such "
                        "sweeps of one spec and --out share its runs, none trained twice)")
    s.add_argument("--skip-busy", action="store_true",
                   help="with --serial: leave a run that another process is training to it instead of waiting "
                        "for it (for a chain of sweeps: the next starts at once)")
    s.add_argument("--status", action="store_true",
                   help="train nothing: print where each run of the spec stands in --out (finished, training now, "
                        "to resume, not started) by env and method, and the share of the steps done")
    s.add_argument("--json", action="store_true",
                   help="print the results table as JSON at the end (with --status: each run's state)")
    s.add_argument("--max-runs", type=max_runs_type(), default=MAX_RUNS,
                   help=f"refuse a spec of more runs than this (default {MAX_RUNS}, at most {MAX_RUNS_LIMIT})")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_sweep)


def max_runs_type():
    """``--max-runs``: how many runs a spec may plan (:data:`ppocma.sweep.spec.MAX_RUNS`)."""
    from ppocma.sweep.spec import MAX_RUNS_LIMIT
    from ppocma.utils.argtypes import bounded_int

    return bounded_int(1, MAX_RUNS_LIMIT, "the plan, the results table and --status hold a row per run")
