"""Command line: ``ppocma quadratic``, ``ppocma es`` and the long-run commands.

    ppocma quadratic --method ppo-cma-m --N 64 --H 5 --eps 0.2 --K 100 --iterations 20 --seed 0
    ppocma compare --iterations 20 --seed 0
    ppocma study methods --out book/results/didactic
    ppocma es --method cma-es --function ellipsoid --dim 10 --x0 3 --sigma0 1 --target 1e-8 --seed 0

``--json`` prints one JSON document on stdout instead of the table.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

import numpy as np

from . import argtypes as T
from .argtypes import floats as _floats
from .fileio import describe_os_error, reader_gone

_N = T.bounded_int(1, T.MAX_DIDACTIC_N, "every sample of every iteration is recorded")
_K = T.bounded_int(1, T.MAX_DIDACTIC_K, "the records keep the policy after every minibatch step")
_H = T.bounded_int(1, T.MAX_H, "the history buffer keeps H iterations of samples")
_ITERATIONS = T.bounded_int(1, T.MAX_ITERATIONS, "each iteration's records stay in memory")


def _ints(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _add_quadratic_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--N", type=_N, default=64,
                   help=f"N: actions sampled per iteration (default 64, at most {T.MAX_DIDACTIC_N})")
    p.add_argument("--K", type=_K, default=100, help="K: minibatch steps per phase (default 100)")
    p.add_argument("--H", type=_H, default=None,
                   help="H: history length for the variance network (default: the preset's, 5 for PPO-CMA)")
    p.add_argument("--eps", type=T.finite_float, default=0.2, help="epsilon: PPO's clip range (default 0.2)")
    p.add_argument("--lr", type=T.positive_float, default=5e-4, help="Adam learning rate (default 5e-4)")
    p.add_argument("--minibatch", type=_N, default=64, help="minibatch size (default 64)")
    p.add_argument("--iterations", type=_ITERATIONS, default=20, help="iterations (default 20)")
    p.add_argument("--seed", type=T.seed, default=0, help=f"seed, 0..{T.MAX_SEED} (default 0)")
    p.add_argument("--dim", type=T.bounded_int(1, T.MAX_DIDACTIC_DIM, "the records keep the D x D covariance "
                                                "after every minibatch step"), default=2,
                   help=f"action dimension D (default 2, at most {T.MAX_DIDACTIC_DIM})")
    p.add_argument("--optimum", type=_floats, default=None, help="optimum location x1,...,xD (default origin)")
    p.add_argument("--condition", type=float, default=1.0,
                   help="condition number of the quadratic, eigenvalues 1 to this (default 1, the paper's)")
    p.add_argument("--rotation", type=float, default=0.0,
                   help="rotation of the quadratic's first two axes in degrees (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON document instead of a table")


def _quadratic_overrides(args) -> dict:
    over = dict(iteration_budget=args.N, minibatch_steps=args.K, clip_eps=args.eps,
                learning_rate=args.lr, minibatch_size=args.minibatch)
    if args.H is not None:
        over["history_len"] = args.H
    return over


def _run_quadratic(method: str, args) -> list[dict]:
    from .didactic import didactic_agent, summary

    agent = didactic_agent(method, seed=args.seed, dim=args.dim, optimum=args.optimum, record=True,
                           condition=args.condition, rotation=args.rotation, **_quadratic_overrides(args))
    rows = []
    for _ in range(args.iterations):
        agent.iterate()
        rows.append(summary(agent.trace)[-1])
        if not args.json:
            r = rows[-1]
            print(f"{method:>10} {r['iteration']:>4}  mean {_fmt(r['mean'])}  std {_fmt(r['std'])}  "
                  f"objective {r['objective']:10.4f}", flush=True)
    return rows


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"


def cmd_quadratic(args) -> int:
    rows = _run_quadratic(args.method, args)
    if args.json:
        json.dump({"method": args.method, "seed": args.seed, "iterations": rows}, sys.stdout)
        sys.stdout.write("\n")
    return 0


def cmd_compare(args) -> int:
    """The didactic comparison of every method from one seed (the teaser in numbers)."""
    from .config import METHODS

    results = {}
    for method in METHODS:
        results[method] = _run_quadratic(method, args)
    if args.json:
        json.dump({"seed": args.seed, "methods": results}, sys.stdout)
        sys.stdout.write("\n")
        return 0
    optimum = np.zeros(args.dim) if args.optimum is None else np.asarray(args.optimum)
    print(f"\nAfter {args.iterations} iterations (seed {args.seed}):")
    print(f"{'method':>10}  {'distance to optimum':>20}  {'mean std':>9}")
    for method, rows in results.items():
        last = rows[-1]
        dist = float(np.linalg.norm(np.asarray(last["mean"]) - optimum))
        print(f"{method:>10}  {dist:20.4f}  {np.mean(last['std']):9.4f}")
    return 0


def cmd_study(args) -> int:
    """Run a named seed study (``ppocma.study.STUDIES``) and save it as ``.npz``."""
    from .study import run_named

    study = run_named(args.name, seeds=args.seeds, variants=args.variant, progress=not args.json, folder=args.out)
    path = args.out
    summary = study.summary()
    if args.json:
        json.dump({"study": args.name, "out": str(path), "final_distance": summary}, sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(f"study {args.name}: {study.iterations} iterations -> {path}")
    print(f"{'variant':>36}  {'median':>8}  {'q1':>8}  {'q3':>8}  runs with jumps")
    for v, r in summary.items():
        print(f"{v:>36}  {r['median']:8.4f}  {r['q1']:8.4f}  {r['q3']:8.4f}  {r['runs_with_jumps']} of {r['seeds']}")
    return 0


def cmd_es(args) -> int:
    from .es import minimize

    result = minimize(args.method, args.function, dim=args.dim, x0=args.x0, sigma0=args.sigma0,
                      target=args.target, seed=args.seed, max_evals=args.max_evals)
    if args.json:
        json.dump(_finite_json(result.to_json()), sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(f"{args.method} on {args.function} (D={args.dim}): {result.evaluations} evaluations, "
              f"final f = {result.f:.3e}")
    return 0


def _finite_json(obj):
    """``obj`` with every non-finite float written as the string ``"inf"``, ``"-inf"`` or ``"nan"``
    (JSON has no such numbers; ``json.dump`` would write the invalid ``Infinity``)."""
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    return obj


def build_parser() -> argparse.ArgumentParser:
    from .config import PRESETS

    parser = T.Parser(prog="ppocma", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    q = sub.add_parser("quadratic", help="run one method on the stateless quadratic (paper Sec. 4)")
    q.add_argument("--method", default="ppo-cma-m", type=T.nonempty,
                   help=f"one of {', '.join(PRESETS)}")
    _add_quadratic_args(q)
    q.set_defaults(func=cmd_quadratic)

    c = sub.add_parser("compare", help="run PG, PG-pos, PPO, PPO-CMA and PPO-CMA-m on the quadratic")
    _add_quadratic_args(c)
    c.set_defaults(func=cmd_compare)

    from .study import STUDIES

    st = sub.add_parser("study", help="run a named multi-seed study of the quadratic, one .npz per run")
    st.add_argument("name", help=f"one of {', '.join(STUDIES)}")
    st.add_argument("--out", required=True,
                    help="folder for the runs (OUT/NAME/VARIANT/seed-K.npz); runs already there are kept")
    st.add_argument("--seeds", type=_ints, default=None, help="only these seeds, e.g. 0,1 (default: the study's)")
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

    try:  # import_module: ``from . import train`` would find ppocma.train, the function, instead
        import importlib

        train_mod = importlib.import_module(".train", __package__)
    except ImportError:  # pragma: no cover - the MuJoCo commands are optional
        train_mod = None
    if train_mod is not None and hasattr(train_mod, "add_commands"):
        train_mod.add_commands(sub)
        importlib.import_module(".sweep", __package__).add_commands(sub)
        importlib.import_module(".ship", __package__).add_commands(sub)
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
        from .workers import WorkerError

        if not isinstance(exc, WorkerError):
            raise
        print(f"ppocma {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
