"""The sweep's driver: :func:`sweep` trains every missing run of a spec, in this process one after
another (``--serial``, several drivers sharing one DIR through the runs' locks) or as Ray tasks,
retrying failures and rewriting ``results.csv`` after every finished run.
"""

from __future__ import annotations

import collections
import hashlib
import math
import os
import shutil
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from ppocma.sweep.ray_backend import is_loopback, quiet_ray_env, start_local_ray, stop_local_ray
from ppocma.sweep.results import mismatch, result_row, run_summary, save_results
from ppocma.sweep.rundirs import LOCKS, RUN_FILES, RunBusy, clear_stale, run_lock, run_state, same_runs
from ppocma.sweep.spec import Run, Spec, SpecError, repeated_names
from ppocma.utils.fileio import atomic_path
from ppocma.utils.lockfile import private_folder


def _train(run: Run, run_dir: Path) -> bool:
    """Bring ``run_dir`` to ``run.steps`` with ``ppocma train`` (in this process): a new run, or
    ``--resume`` of a partial one (which also checks that its settings are the run's).  False when
    the run was finished already (another driver of the same spec and folder may have finished it
    since this one planned), True when it trained."""
    import torch

    from ppocma.runs.launch import train_command
    from ppocma.runs.options import train_parser

    state = run_state(run_dir, run.steps)
    if state["state"] == "finished":
        return False
    if state["state"] == "stale":
        clear_stale(run_dir)
    args = train_parser().parse_args(run.argv(run_dir, resume=state["state"] == "partial")[1:])  # without "train"
    torch.set_num_threads(int(getattr(args, "threads", 1) or 1))
    train_command(args)
    return True


def _scratch_root(out_key: str) -> Path:
    """This DIR's scratch folder on a node, ``$PPOCMA_SWEEP_SCRATCH`` (default ``$TMPDIR/ppocma-sweep``)
    ``/<key>``: both made private (0700) or, when there, checked to be this user's alone, because
    ``$TMPDIR`` is shared with the node's other users, who could plant a folder of links there."""
    base = Path(os.environ.get("PPOCMA_SWEEP_SCRATCH") or os.path.join(tempfile.gettempdir(), "ppocma-sweep"))
    hint = "set PPOCMA_SWEEP_SCRATCH to a folder of your own"
    return private_folder(private_folder(base, hint) / out_key, hint)


def run_task(run: Run, out: str, ship: bool, out_key: str, seed_files: dict[str, bytes] | None = None,
             claim: bool = False) -> dict:
    """The body of a sweep's Ray task: train one run and return its summary (and, with ``ship``,
    its files as bytes: progress.csv, run.json and a slim checkpoint).  ``claim`` (without ``ship``):
    raise :class:`RunBusy` at once if another process holds the run's lock, instead of waiting."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if not ship:
        run_dir = Path(out) / run.name
        with run_lock(Path(out) / LOCKS, run.name, timeout=0 if claim else 300.0):
            trained = _train(run, run_dir)
            return {"summary": run_summary(run_dir), "files": None, "node": socket.gethostname(), "trained": trained}
    from ppocma.runs.checkpoint import slim_copy

    root = _scratch_root(out_key)
    run_dir = root / run.name
    with run_lock(root / LOCKS, run.name):
        if seed_files and run_state(run_dir, run.steps).get("total_steps", -1) < _steps_of(seed_files):
            shutil.rmtree(run_dir, ignore_errors=True)
            run_dir.mkdir(parents=True)
            for fname, data in seed_files.items():
                with atomic_path(run_dir / fname, durable=True) as tmp:
                    tmp.write_bytes(data)
        trained = _train(run, run_dir)
        with tempfile.TemporaryDirectory(dir=root) as tmp:
            slim = slim_copy(run_dir, Path(tmp) / "slim")
            files = {f: (slim / f).read_bytes() for f in RUN_FILES if (slim / f).is_file()}
        return {"summary": run_summary(run_dir), "files": files, "node": socket.gethostname(), "trained": trained}


def _steps_of(files: dict[str, bytes]) -> int:
    import io

    import torch

    return int(torch.load(io.BytesIO(files["checkpoint.pt"]), weights_only=True)["meta"]["total_steps"])


def _write_shipped(run_dir: Path, files: dict[str, bytes]) -> None:
    """Write a run's shipped files under DIR, each atomically, the checkpoint last (a checkpoint
    that says "finished" thus always has its full log beside it)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    for fname in sorted(files, key=lambda f: f == "checkpoint.pt"):
        with atomic_path(run_dir / fname, durable=True) as tmp:
            tmp.write_bytes(files[fname])


def _error_text(exc: BaseException) -> str:
    cause = getattr(exc, "cause", None)
    if cause is not None and not isinstance(cause, type(exc)):
        exc = cause
    text = str(exc).strip().splitlines()
    lines = [ln for ln in text if ln.strip()]
    msg = lines[-1] if lines else ""
    return f"{type(exc).__name__}: {msg}"[:500]


def sweep(spec: Spec, out: str | os.PathLike, address: str | None = None, retries: int = 2,
          num_cpus: int | None = None, progress: bool = True, log=None, serial: bool = False,
          busy_poll: float = 10.0, skip_busy: bool = False) -> list[dict[str, Any]]:
    """Run every missing run of ``spec`` under ``out`` on Ray and return the results table's rows.

    With Ray already initialised in this process it is used (and left running); else ``address``
    joins a cluster, or a local Ray is started (bound to 127.0.0.1) and stopped at the end.
    ``retries``: how often a run whose worker dies or whose training raises is tried again.
    ``log`` receives one line per finished run (default: ``tqdm.write`` to stderr).
    ``serial``: no Ray; the missing runs train one after another in this process, with the same run
    directories, locks, retries and results table (for a machine where Ray cannot start, see
    :func:`start_local_ray`, and for sweeps too small to pay for Ray's start-up).  Several serial
    drivers may sweep one spec into one DIR at once and share its runs: each claims a run by its
    lock, passes over a run another process holds (and comes back to it, every ``busy_poll``
    seconds once only such runs are left) and records it as finished when the other is done.
    ``skip_busy`` (``--skip-busy``): leave such a run to the process that holds it, without waiting;
    its row stays ``pending`` (that process writes it), so a chain of sweeps moves on to the next.
    """
    from tqdm.auto import tqdm

    if skip_busy and not serial:
        raise ValueError("sweep: --skip-busy is for --serial sweeps (a Ray sweep's tasks wait for a held run)")
    out = Path(out)
    runs = spec.runs()
    names = [r.name for r in runs]
    dup = repeated_names(names)  # parse_spec refuses them too; a Spec may also be built in code
    if dup:
        raise SpecError(f"{spec.path}: runs share the directory name {dup[0]}")
    out.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict[str, Any]] = {}
    todo: list[Run] = []
    resume = 0
    twins = same_runs(out, runs)
    say = log or (lambda s: tqdm.write(s, file=sys.stderr))
    for run in runs:
        try:
            state = run_state(out / run.name, run.steps)
        except Exception:  # a damaged checkpoint: its task fails with the error and records it
            state = {"state": "damaged"}
        if state["state"] == "finished":
            why = mismatch(run, out / run.name, state.get("budget"))
            rows[run.name] = result_row(run, out, "failed" if why else "finished", why or "")
        elif run.name in twins:
            rows[run.name] = result_row(run, out, "finished", run_dir=twins[run.name])
            say(f"{run.name}: the same run as {twins[run.name]} (every setting equal), finished in {out}; "
                "not trained again")
        else:
            todo.append(run)
            resume += state["state"] == "partial"
            rows[run.name] = result_row(run, out, "pending")

    budget = {r.name: r.steps for r in runs}

    def save() -> None:
        for r in save_results(out, [rows[n] for n in names], steps=budget):
            rows[r["name"]] = r

    save()
    done_before = len(runs) - len(todo)
    if not todo:
        say(f"ppocma sweep: all {len(runs)} runs of {spec.path} are finished in {out}")
        return [rows[n] for n in names]
    say(f"ppocma sweep: {len(runs)} runs in {spec.path}: {done_before - len(twins)} finished in {out}, "
        f"{len(twins)} the same as finished runs there under other names, {resume} to resume, "
        f"{len(todo) - resume} to start")

    def record(run: Run, result: dict | None, exc: BaseException | None) -> None:
        if exc is not None:
            rows[run.name] = result_row(run, out, "failed", _error_text(exc), attempts=retries + 1)
            say(f"{run.name}: FAILED after {retries + 1} attempts: {rows[run.name]['error']}")
        else:
            if result["files"] is not None:
                _write_shipped(out / run.name, result["files"])
            rows[run.name] = result_row(run, out, "finished")
            r = rows[run.name]
            if result.get("trained", True):
                say(f"{run.name}: score {r['score']:.4g} (mean return of the last iteration), "
                    f"{r['steps']} steps, {r['wall_time']:.1f} s" + (
                        f" ({r['cpu_time']:.1f} CPU s)" if math.isfinite(r["cpu_time"]) else ""))
            else:  # finished by another driver after this one planned: nothing trained here
                say(f"{run.name}: finished by another process since this sweep began (score {r['score']:.4g}); "
                    "not trained again")
        save()

    def progress_bar():
        return tqdm(total=len(runs), initial=done_before, unit="run", desc="sweep", disable=not progress,
                    dynamic_ncols=True, file=sys.stderr)

    if serial:
        if address is not None:
            raise ValueError("sweep: serial runs in this process; it cannot join a cluster (--address)")
        queue, told, idle = collections.deque(todo), set(), 0
        with progress_bar() as bar:
            while queue:
                run = queue.popleft()
                error = busy = None
                for _ in range(retries + 1):  # a crashing run resumes from its checkpoint, as on Ray
                    try:
                        result, error = run_task(run, str(out), False, "", claim=True), None
                        break
                    except RunBusy as exc:  # another driver trains it: take the next run, come back
                        busy = exc
                        break
                    except Exception as exc:
                        error = exc
                if busy is not None:
                    if skip_busy:
                        say(f"{run.name}: another process trains it ({busy}); left to it (--skip-busy)")
                        bar.update(1)
                        continue
                    if run.name not in told:
                        told.add(run.name)
                        say(f"{run.name}: another process trains it ({busy}); this sweep takes the next "
                            "run and comes back to it")
                    queue.append(run)
                    idle += 1
                    if idle >= len(queue):  # every run left is another's: wait for one to be let go
                        time.sleep(busy_poll)
                        idle = 0
                    continue
                idle = 0
                record(run, None if error else result, error)
                bar.update(1)
        return [rows[n] for n in names]

    quiet_ray_env(loopback=is_loopback(address))
    import ray

    started = joined = None
    if not ray.is_initialized():
        if address is None:
            started = start_local_ray(num_cpus)
        else:
            ray.init(address=address, log_to_driver=False, logging_level="ERROR", configure_logging=True)
            joined = True
    try:
        ship = address is not None or len([n for n in ray.nodes() if n.get("Alive")]) > 1
        out_key = hashlib.sha1(str(out.resolve()).encode()).hexdigest()[:12]
        remote = ray.remote(run_task)
        pending: dict[Any, Run] = {}
        for run in todo:
            seed_files = None
            if ship:
                try:
                    state = run_state(out / run.name, run.steps)
                except Exception:
                    state = {"state": "damaged"}
                if state["state"] == "partial" and not state["slim"]:
                    seed_files = {f: (out / run.name / f).read_bytes() for f in RUN_FILES
                                  if (out / run.name / f).is_file()}
            ref = remote.options(num_cpus=run.num_cpus, max_retries=retries, retry_exceptions=True,
                                 name=run.name).remote(run, str(out), ship, out_key,
                                                       ray.put(seed_files) if seed_files else None)
            pending[ref] = run
        with progress_bar() as bar:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                run = pending.pop(ready[0])
                try:
                    result, error = ray.get(ready[0]), None
                except Exception as exc:  # RayTaskError (the run raised), WorkerCrashedError, ...
                    result, error = None, exc
                record(run, result, error)
                bar.update(1)
    finally:
        if started is not None:
            stop_local_ray(started)
        elif joined:
            ray.shutdown()  # leaves the cluster and its nodes running
    return [rows[n] for n in names]
