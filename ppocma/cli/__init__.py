"""Command line: ``ppocma quadratic``, ``ppocma es`` and the long-run commands.

    ppocma quadratic --method ppo-cma-m --N 64 --H 5 --eps 0.2 --K 100 --iterations 20 --seed 0
    ppocma compare --iterations 20 --seed 0
    ppocma study methods --out book/results/didactic
    ppocma es --method cma-es --function ellipsoid --dim 10 --x0 3 --sigma0 1 --target 1e-8 --seed 0

``--json`` prints one JSON document on stdout instead of the table.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ppocma.cli.quadratic import add_quadratic_args, cmd_compare, cmd_es, cmd_quadratic, cmd_study, parse_ints
from ppocma.utils import argtypes as T
from ppocma.utils.fileio import describe_os_error, reader_gone


def build_parser() -> argparse.ArgumentParser:
    from ppocma.config import PRESETS

    parser = T.Parser(prog="ppocma", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    q = sub.add_parser("quadratic", help="run one method on the stateless quadratic (paper Sec. 4)")
    q.add_argument("--method", default="ppo-cma-m", type=T.nonempty,
                   help=f"one of {', '.join(PRESETS)}")
    add_quadratic_args(q)
    q.set_defaults(func=cmd_quadratic)

    c = sub.add_parser("compare", help="run PG, PG-pos, PPO, PPO-CMA and PPO-CMA-m on the quadratic")
    add_quadratic_args(c)
    c.set_defaults(func=cmd_compare)

    from ppocma.analysis.study import STUDIES

    st = sub.add_parser("study", help="run a named multi-seed study of the quadratic, one .npz per run")
    st.add_argument("name", help=f"one of {', '.join(STUDIES)}")
    st.add_argument("--out", required=True,
                    help="folder for the runs (OUT/NAME/VARIANT/seed-K.npz); runs already there are kept")
    st.add_argument("--seeds", type=parse_ints, default=None, help="only these seeds, e.g. 0,1 (default: the study's)")
    st.add_argument("--variant", action="append", default=None, help="only this variant (repeatable)")
    st.add_argument("--json", action="store_true", help="print the summary as JSON, no progress bar")
    st.set_defaults(func=cmd_study)

    e = sub.add_parser("es", help="minimise a test function with CMA-ES or EMNA")
    e.add_argument("--method", default="cma-es", help="cma-es or emna")
    e.add_argument("--function", default="sphere", help="sphere, ellipsoid, rosenbrock or rastrigin")
    e.add_argument("--dim", type=T.bounded_int(1, T.MAX_ES_DIM, "CMA-ES keeps a D x D covariance and "
                                                "decomposes it, O(D^3) work"), default=10,
                   help=f"dimension D (default 10, at most {T.MAX_ES_DIM})")
    x_reason = "the test functions, up to x^4 for rosenbrock, must stay finite in double precision"
    e.add_argument("--x0", type=T.symmetric_float(T.MAX_ES_X, x_reason), default=3.0,
                   help="start value of every coordinate (default 3)")
    e.add_argument("--sigma0", type=T.bounded_float(0.0, T.MAX_ES_X, x_reason, open_low=True), default=1.0,
                   help="initial step size (default 1)")
    e.add_argument("--target", type=T.finite_float, default=1e-8, help="stop when f < target (default 1e-8)")
    e.add_argument("--max-evals", type=T.bounded_int(1, 10**9, "a longer run would not finish"), default=None)
    e.add_argument("--seed", type=T.seed, default=0)
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=cmd_es)

    from ppocma.cli import ship, sweep, train

    for commands in (train, sweep, ship):  # the long-run commands: MuJoCo runs, sweeps, shipping
        commands.add_commands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; bad input, and files that cannot be written, end with one line and exit 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        import torch

        torch.set_num_threads(getattr(args, "threads", None) or 1)
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # here, so that a reader gone by now is met below, not at exit
        return status
    except BrokenPipeError:  # the reader went away (`ppocma ... | head`)
        return reader_gone()
    except ValueError as exc:
        return T.fail(f"ppocma {args.command}", exc)
    except OSError as exc:
        return T.fail(f"ppocma {args.command}", describe_os_error(exc))
    except RuntimeError as exc:
        from ppocma.workers import WorkerError

        if not isinstance(exc, WorkerError):
            raise
        print(f"ppocma {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
