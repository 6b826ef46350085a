"""The quadratic's commands: ``ppocma quadratic``, ``compare``, ``study`` and ``es``.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from ppocma.utils import argtypes as T
from ppocma.utils.argtypes import floats as _floats


def parse_ints(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def add_quadratic_args(p: argparse.ArgumentParser) -> None:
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
    from ppocma.didactic import didactic_agent, summary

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
    from ppocma.config import METHODS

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
    """Run a named seed study (``ppocma.analysis.study.STUDIES``) and save it as ``.npz``."""
    from ppocma.analysis.study import run_named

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
    from ppocma.es import minimize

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


_N = T.bounded_int(1, T.MAX_DIDACTIC_N, "every sample of every iteration is recorded")


_K = T.bounded_int(1, T.MAX_DIDACTIC_K, "the records keep the policy after every minibatch step")


_H = T.bounded_int(1, T.MAX_H, "the history buffer keeps H iterations of samples")


_ITERATIONS = T.bounded_int(1, T.MAX_ITERATIONS, "each iteration's records stay in memory")
