"""Benchmark: runs per hour of ``ppocma sweep`` on the local Ray against the same runs one after another.

Goal (issue 12): sweep runs/hour / serial runs/hour >= 1.7 with 2 workers on 2 cores.

A fixed batch of short runs (default: 8 runs of PPO-CMA-m on ``ppocma/Quadratic-v0``, N 64, K 100,
1280 steps, about 20 iterations, several seconds each) is trained twice, from scratch each time:

1. **serial**: in this process, one after another, through the same function a sweep's worker calls
   (``ppocma.sweep._train``: the ``ppocma train`` command line, in-process);
2. **sweep**: :func:`ppocma.sweep.sweep` on a local Ray started with ``--workers`` CPUs, one task per run;
3. **cooperating serial drivers**: ``--workers`` processes of ``ppocma sweep SPEC --out DIR --serial
   --skip-busy`` started together on one spec and folder, without Ray (each claims a run with its
   lock and goes on to the next; what the book's long sweeps were trained with).  Timed from their
   start to the last one's exit, so each process's start-up (imports) is in it;
4. **the machine's ceiling**: the same runs split over ``--workers`` plain processes (no Ray, no sweep,
   no locks), each training its share through ``_train`` after its imports, timed from a barrier they
   all pass to the last one's end.  Its ratio to serial is what this machine's cores give at most to
   any scheduler: on a VM whose two vCPUs share a physical core or memory bandwidth it is well below 2.

It prints the rates and their ratios (with and without Ray's start-up, which a long sweep pays once),
Ray's start-up in seconds, and the per-run overhead: the worker-seconds each run costs in the sweep
beyond its serial time, ``(workers x sweep time - serial time) / runs``.  The machine is shared, so
the load average is printed before and after.

    python benchmarks/sweep.py                         # about 2 minutes on an idle machine
    python benchmarks/sweep.py --runs 4 --steps 640    # a quick look
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("OMP_NUM_THREADS", "1")


def cooperating_drivers(args, tmp: Path, n_runs: int) -> tuple[float, int]:
    """Seconds from starting ``args.workers`` ``ppocma sweep --serial --skip-busy`` processes on one
    spec and folder to the last one's exit, and how many trainings they started in all (the results'
    ``attempts``: one per run when no run was trained twice)."""
    import subprocess

    spec = tmp / "coop.toml"
    spec.write_text(f'envs = ["{args.env}"]\nmethods = ["{args.method}"]\nseeds = {args.runs}\nsteps = {args.steps}\n'
                    f"[grid]\nN = {args.N}\nK = {args.K}\n")
    out = tmp / "coop"
    cmd = [sys.executable, "-m", "ppocma", "sweep", str(spec), "--out", str(out), "--serial", "--skip-busy", "--quiet"]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    t0 = time.perf_counter()
    procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for _ in range(args.workers)]
    errors = [p.communicate()[1] for p in procs]
    elapsed = time.perf_counter() - t0
    failed = [e for p, e in zip(procs, errors) if p.returncode != 0]
    if failed:
        raise SystemExit(f"a cooperating driver failed:\n{failed[0]}")
    from ppocma import sweep as S

    rows = S.read_results(out / S.RESULTS)
    if sum(r["status"] == "finished" for r in rows) != n_runs:
        raise SystemExit(f"the cooperating drivers finished {sum(r['status'] == 'finished' for r in rows)} of {n_runs} runs")
    return elapsed, sum(int(float(r["attempts"] or 1)) for r in rows)  # trainings started, over all runs


def _ceiling_worker(runs, root, barrier, times):
    """One plain process of the ceiling measurement: import, wait at the barrier, train ``runs``."""
    import torch

    from ppocma.sweep import driver as D

    torch.set_num_threads(1)
    barrier.wait()
    t0 = time.time()
    for run in runs:
        D._train(run, Path(root) / run.name)
    times.put((t0, time.time()))


def ceiling(runs, root: Path, workers: int) -> float:
    """Seconds for ``workers`` plain processes to train ``runs`` between them (round-robin), from the
    barrier all of them pass once imported to the last one's end: the machine's parallel ceiling."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    barrier, times = ctx.Barrier(workers), ctx.Queue()
    procs = [ctx.Process(target=_ceiling_worker, args=(runs[i::workers], str(root), barrier, times))
             for i in range(workers)]
    for proc in procs:
        proc.start()
    spans = [times.get() for _ in procs]
    for proc in procs:
        proc.join()
        if proc.exitcode != 0:
            raise SystemExit(f"a ceiling process failed (exit code {proc.exitcode})")
    return max(end for _, end in spans) - min(start for start, _ in spans)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="ppocma/Quadratic-v0")
    p.add_argument("--method", default="ppo-cma-m")
    p.add_argument("--runs", type=int, default=8, help="runs in the batch (seeds 0..runs-1)")
    p.add_argument("--steps", type=int, default=1280, help="simulator steps per run")
    p.add_argument("--N", type=int, default=64, help="N: steps per iteration")
    p.add_argument("--K", type=int, default=100, help="K: minibatch steps per phase")
    p.add_argument("--workers", type=int, default=2, help="CPUs of the local Ray")
    args = p.parse_args(argv)

    import torch

    from ppocma import sweep as S
    from ppocma.sweep import driver as D

    torch.set_num_threads(1)
    spec = S.parse_spec({"envs": [args.env], "methods": [args.method], "seeds": args.runs, "steps": args.steps,
                         "grid": {"N": args.N, "K": args.K}}, "<benchmark>")
    runs = spec.runs()
    print(f"load average before: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} "
          f"({os.cpu_count()} cores)")
    print(f"batch: {len(runs)} runs of {args.method} on {args.env}, N {args.N}, K {args.K}, {args.steps} steps")
    with tempfile.TemporaryDirectory() as tmp:
        serial_dir = Path(tmp) / "serial"
        t0 = time.perf_counter()
        per_run = []
        for run in runs:
            t = time.perf_counter()
            D._train(run, serial_dir / run.name)
            per_run.append(time.perf_counter() - t)
        serial = time.perf_counter() - t0
        print(f"serial: {serial:.1f} s, {len(runs) / serial * 3600:.0f} runs/hour "
              f"({min(per_run):.1f}-{max(per_run):.1f} s per run)")

        t0 = time.perf_counter()
        info = S.start_local_ray(num_cpus=args.workers)
        startup = time.perf_counter() - t0
        try:
            t1 = time.perf_counter()
            rows = S.sweep(spec, Path(tmp) / "sweep", progress=False, log=lambda s: None)
            swept = time.perf_counter() - t1
        finally:
            S.stop_local_ray(info)
        bad = [r for r in rows if r["status"] != "finished"]
        if bad:
            print(f"sweep: {len(bad)} runs failed: {bad[0]['error']}")
            return 1
        coop, trained = cooperating_drivers(args, Path(tmp), len(runs))
        top = ceiling(runs, Path(tmp) / "ceiling", args.workers)
    rate_serial = len(runs) / serial * 3600
    rate_sweep = len(runs) / swept * 3600
    rate_total = len(runs) / (swept + startup) * 3600
    print(f"sweep on {args.workers} workers: {swept:.1f} s, {rate_sweep:.0f} runs/hour; "
          f"with Ray's start-up {swept + startup:.1f} s, {rate_total:.0f} runs/hour")
    print(f"ratio sweep / serial: {rate_sweep / rate_serial:.2f} (goal >= 1.7); "
          f"with start-up: {rate_total / rate_serial:.2f}")
    print(f"Ray start-up: {startup:.1f} s; per-run overhead: "
          f"{(args.workers * swept - serial) / len(runs):.2f} worker-seconds")
    print(f"{args.workers} cooperating --serial drivers: {coop:.1f} s, {len(runs) / coop * 3600:.0f} runs/hour; "
          f"ratio to serial: {serial / coop:.2f}; trainings started: {trained} for {len(runs)} runs")
    print(f"the machine's ceiling, {args.workers} plain processes: {top:.1f} s; ratio to serial: {serial / top:.2f}; "
          f"the sweep reaches {(rate_sweep / rate_serial) / (serial / top):.0%} of it, "
          f"the cooperating drivers {(serial / coop) / (serial / top):.0%}")
    print(f"load average after: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
