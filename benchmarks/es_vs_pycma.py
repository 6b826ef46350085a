"""Benchmark: ppocma's CMA-ES against pycma's, evaluations and wall time to f < 1e-8.

For sphere, ellipsoid (condition 1e6) and Rosenbrock at n = 2 and 10, from x0 = 3 (0 for
Rosenbrock) with sigma0 = 1, each
optimiser runs once per seed until its best f first drops below 1e-8.  The table gives the median
evaluations (counted as pycma counts them: every evaluation up to and including the generation that
reached the target), the median wall time per run, and the ratios ours / pycma.  Goal: evaluations
ratio <= 1.1 and wall-time ratio < 1.  A run that misses the target within --max-evals counts as
infinitely many evaluations (so the median says so when half the runs fail).

    python benchmarks/es_vs_pycma.py --seeds 10
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import cma
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout, uninstalled
from ppocma.es import minimize
from ppocma.problems import get_test_function

TARGET = 1e-8
CASES = [("sphere", 3.0), ("ellipsoid", 3.0), ("rosenbrock", 0.0)]
DIMS = (2, 10)


def run_ours(function: str, dim: int, x0: float, seed: int, max_evals: int) -> tuple[float, float]:
    """(evaluations to f < TARGET or inf, wall seconds) for ppocma's CMA-ES."""
    start = time.perf_counter()
    result = minimize("cma-es", function, dim, x0=x0, sigma0=1.0, target=TARGET, seed=seed,
                      max_evals=max_evals)
    seconds = time.perf_counter() - start
    return (result.evaluations if result.f < TARGET else math.inf), seconds


def run_pycma(function: str, dim: int, x0: float, seed: int, max_evals: int) -> tuple[float, float]:
    """(evaluations to f < TARGET or inf, wall seconds) for pycma; its seed 0 means random, so
    seed + 1."""
    f = get_test_function(function)
    start = time.perf_counter()
    es = cma.CMAEvolutionStrategy(dim * [x0], 1.0, {"seed": seed + 1, "verbose": -9,
                                                     "ftarget": TARGET, "maxfevals": max_evals})
    evaluations = math.inf
    while not es.stop():
        X = es.ask()
        F = f(np.array(X))
        es.tell(X, F.tolist())
        if F.min() < TARGET:
            evaluations = es.countevals
            break
    return evaluations, time.perf_counter() - start


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=10, help="runs per function and dimension")
    parser.add_argument("--max-evals", type=int, default=100_000, help="evaluation budget per run")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")

    header = (f"{'function':<11}{'n':>3} | {'evals ours':>10} {'pycma':>8} {'ratio':>6} | "
              f"{'ms ours':>8} {'pycma':>8} {'ratio':>6} | {'hits ours/pycma':>15}")
    print(f"median over {args.seeds} seeds, f < {TARGET:g}, sigma0 = 1")
    print(header)
    print("-" * len(header))
    for function, x0 in CASES:
        for dim in DIMS:
            ours = np.array([run_ours(function, dim, x0, s, args.max_evals) for s in range(args.seeds)])
            ref = np.array([run_pycma(function, dim, x0, s, args.max_evals) for s in range(args.seeds)])
            e_ours, e_ref = np.median(ours[:, 0]), np.median(ref[:, 0])
            t_ours, t_ref = 1e3 * np.median(ours[:, 1]), 1e3 * np.median(ref[:, 1])
            hits = f"{int(np.isfinite(ours[:, 0]).sum())}/{int(np.isfinite(ref[:, 0]).sum())}"
            print(f"{function:<11}{dim:>3} | {e_ours:>10.0f} {e_ref:>8.0f} {e_ours / e_ref:>6.2f} | "
                  f"{t_ours:>8.1f} {t_ref:>8.1f} {t_ours / t_ref:>6.2f} | {hits:>15}")


if __name__ == "__main__":
    main()
