"""The training loop of one run: :func:`train_run` builds the agent (or resumes it from its
checkpoint, refusing one that is not the run's own), then iterates, logging each iteration's row
before its checkpoint is renamed into place, so that a kill loses nothing and a resume repeats the
uninterrupted run row for row.  Ctrl-C ends a run at an iteration's end (:class:`RememberCtrlC`).
The run directory's files are described in :mod:`ppocma.runs`.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from ppocma.runs import rundir
from ppocma.runs.checkpoint import RUN_FORMAT, load_agent, read_checkpoint, save_checkpoint
from ppocma.runs.progress import ProgressLog, RunClock, check_log_digest, read_progress
from ppocma.runs.provenance import commit, machine, now
from ppocma.runs.rundir import CHECKPOINT, PROGRESS, RUN_JSON, CheckpointError, refuse_existing
from ppocma.utils.fileio import atomic_write, describe_os_error


class RunWriteError(CheckpointError):
    """Writing the run directory failed (a full disk, a read-only folder); the message says what was kept."""


def say(text: str) -> None:
    print(f"ppocma train: {text}", file=sys.stderr, flush=True)


def _read_info(out: Path, required: bool) -> dict[str, Any]:
    path = out / RUN_JSON
    if not path.is_file():
        if required:
            raise CheckpointError(f"{path}: missing; a run directory written by `ppocma train` holds "
                                  f"{CHECKPOINT}, {PROGRESS} and {RUN_JSON}, and --resume needs {RUN_JSON} to "
                                  "check that the checkpoint belongs to the run")
        return {}
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: not readable JSON ({exc}); expected the run's provenance written by "
                              "`ppocma train`") from exc
    if not isinstance(info, dict):
        raise CheckpointError(f"{path}: expected a JSON object written by `ppocma train`")
    return info


def _check_belongs(out: Path, ck: dict[str, Any], info: dict[str, Any]) -> None:
    """Refuse a checkpoint that is not the run's own (copied from another run), saying what differs."""
    meta = ck["meta"]
    method = meta.get("method", (ck["agent"].get("config") or {}).get("name"))
    differ = []
    if meta.get("run_id") != info.get("run_id"):
        differ.append(f"run id {meta.get('run_id')} ({RUN_JSON}: {info.get('run_id')})")
    if ck["env_id"] != info.get("env_id"):
        differ.append(f"env {ck['env_id']} ({RUN_JSON}: {info.get('env_id')})")
    if method != info.get("method"):
        differ.append(f"method {method} ({RUN_JSON}: {info.get('method')})")
    if differ:
        raise CheckpointError(f"{out / CHECKPOINT}: belongs to another run; its " + ", its ".join(differ)
                              + ". Nothing was changed; put the run's own checkpoint back, or start a new run")


def _check_provenance(out: Path, info: dict[str, Any], agent, meta: dict[str, Any]) -> None:
    """Refuse a run.json whose record of how the run trains (seed, W, threads, config) is not the
    checkpoint's: a resume would continue under a false provenance, which the sweep and ship read."""
    from ppocma.config import Config

    differ = []
    if info.get("seed") != agent.seed:
        differ.append(f"seed {info.get('seed')!r} (the checkpoint's: {agent.seed})")
    if info.get("workers", 1) != agent.workers:
        differ.append(f"workers {info.get('workers')!r} (the checkpoint's: {agent.workers})")
    if "threads" in info and "threads" in meta and info["threads"] != meta["threads"]:
        differ.append(f"threads {info['threads']!r} (the checkpoint's: {meta['threads']})")
    try:
        config = Config.from_dict(info["config"])
    except (KeyError, TypeError, ValueError) as exc:
        differ.append(f"a config that does not load ({type(exc).__name__}: {exc})")
    else:
        if config != agent.config:
            mine, theirs = config.to_dict(), agent.config.to_dict()
            differ += [f"{k} {mine[k]!r} (the checkpoint's: {theirs[k]!r})" for k in mine if mine[k] != theirs.get(k)]
    if differ:
        raise CheckpointError(f"{out / RUN_JSON}: does not describe the checkpoint's run; its " + ", its ".join(differ)
                              + ". Nothing was changed; put the run's own run.json back, or start a new run")


def _check_log(out: Path, keep: list[dict[str, Any]], agent, meta: dict[str, Any]) -> None:
    """Refuse a log whose rows up to the checkpoint are not the ones it was written after (another
    run's log, or edited rows): checked against the digest the checkpoint records (``meta["log"]``,
    :func:`ppocma.runs.progress.log_digest`); a checkpoint from before it (or whose digest an older
    version carried over from an earlier iteration) is checked by its last row's step count."""
    if check_log_digest(out / PROGRESS, keep, agent.iteration, meta.get("log")):
        return
    if keep and keep[-1]["total_steps"] != agent.total_steps:
        raise CheckpointError(
            f"{out / PROGRESS}: its row of iteration {agent.iteration} is at {keep[-1]['total_steps']} steps, the "
            f"checkpoint at {agent.total_steps}: another run's log. Nothing was changed; put the run's own log "
            "back, or start a new run")


def _run_threads(info: dict[str, Any], meta: dict[str, Any]) -> int:
    """The torch thread count a run trains with (runs of format 1 recorded it under ``machine``)."""
    value = meta.get("threads", info.get("threads", (info.get("machine") or {}).get("torch_threads", 1)))
    return int(value) if isinstance(value, int) and value >= 1 else 1


def train_run(
    out: str | os.PathLike,
    env_id: str | None = None,
    config=None,
    seed: int | None = None,
    steps: int | None = None,
    resume: bool = False,
    progress: bool = True,
    command: Sequence[str] | None = None,
    callback: Callable[[Any, dict[str, Any]], None] | None = None,
    threads: int | None = None,
    workers: int | None = None,
):
    """Train until ``steps`` simulator steps in all, logging and checkpointing every iteration.

    A new run needs ``env_id``, ``config`` and ``steps``, and ``out`` must not already hold a run.
    ``resume=True`` continues the run in ``out`` from its checkpoint (``steps`` may raise its budget;
    ``env_id``/``config``/``seed``/``threads`` must then be None or equal the run's).  Everything
    is checked before anything is written; bad input raises ``ValueError`` (:class:`CheckpointError`
    for the run directory) and leaves an existing run directory as it was.  Returns the agent.

    The process holds the directory's lock (:class:`ppocma.runs.rundir.RunLock`) throughout, so a second
    writer, new or resuming, fails at once naming this one's PID.  A directory that a kill left
    without its first checkpoint (``run.json``, maybe ``progress.csv``) is started over, with a
    message: by a new run in it, or by ``resume`` from its ``run.json``.  Leftover ``*.tmp`` files
    of a killed write are removed.

    ``threads`` (default: ``torch.get_num_threads()``) is part of the run: the sums of a network's
    forward and backward pass depend on it, so a run resumed with another count would drift from
    the uninterrupted one.  It is recorded in ``run.json`` and the checkpoint, a resume sets it back
    for its duration, and a resume given a different count is refused.  With the run's count a
    resumed run repeats the uninterrupted run's log row for row.

    ``workers`` is W, the episode collection processes (:mod:`ppocma.workers`; default 1, or the
    run's own W on resume, which must not change).  Returns the agent (its workers stopped).
    """
    import torch

    out = Path(out)
    if resume and not out.is_dir():
        raise CheckpointError(f"{out}: no run to resume (no such directory); start one without --resume")
    if resume:
        rundir.refuse_if_busy(out)
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"threads must be a positive integer, got {threads!r}")
    if not resume:
        if rundir.state(out) not in ("none", "stuck"):
            refuse_existing(out)
        if env_id is None or config is None or steps is None:
            raise ValueError("a new run needs env_id, config and steps")
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    saved_threads = torch.get_num_threads()
    try:
        lock = rundir.RunLock(out)
        try:
            lock.__enter__()
        except OSError as exc:  # a full disk: the lock's PID line does not fit
            raise RunWriteError(f"{describe_os_error(exc)}; " + (
                "the run is unchanged" if resume else "nothing was kept: the new run had not begun")) from exc
        try:
            return _train_locked(out, env_id, config, seed, steps, resume, progress, command, callback, threads,
                                 workers)
        finally:
            lock.__exit__(None, None, None)
    finally:
        torch.set_num_threads(saved_threads)
        if created and not any(out.iterdir()):
            out.rmdir()


def _train_locked(out, env_id, config, seed, steps, resume, progress, command, callback, threads, workers):
    import torch
    from tqdm.auto import tqdm

    from ppocma.agent import Agent
    from ppocma.config import Config
    from ppocma.rollouts import NonFiniteError

    command = list(command) if command is not None else None
    run_id = None
    info: dict[str, Any] = {}
    restarted = resume and rundir.state(out) == "stuck"
    if restarted:
        info = _read_info(out, required=True)
        try:
            env_id, config = str(info["env_id"]), Config.from_dict(info["config"])
            seed, steps = int(info["seed"]), int(steps if steps is not None else info["steps"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"{out / RUN_JSON}: cannot start the run over from it ({type(exc).__name__}: "
                                  f"{exc}); expected one written by `ppocma train`") from exc
        run_threads = _run_threads(info, {})
        if threads is not None and threads != run_threads:
            raise ValueError(f"{out}: --threads {threads} differs from the run's {run_threads}; the thread count "
                             "is part of the run. Leave --threads out")
        threads, run_id, command = run_threads, info.get("run_id"), info.get("command", command)
        say(f"{out} has no checkpoint yet (the run stopped in its first iteration, so nothing was lost); "
              "starting it over from its run.json")
        resume = False
    if resume:
        ck = read_checkpoint(out)
        if ck["meta"].get("slim"):
            raise CheckpointError(f"{out / CHECKPOINT}: a slim copy without the history buffer (ppocma.runs."
                                  "slim_copy) cannot be resumed; resume the original run directory")
        info = _read_info(out, required=True)
        _check_belongs(out, ck, info)
        run_threads = _run_threads(info, ck["meta"])
        if threads is not None and threads != run_threads:
            raise ValueError(f"{out}: --threads {threads} differs from the run's {run_threads}; the thread count "
                             "is part of the run (another count changes the floating-point sums, and the log "
                             "would no longer repeat the uninterrupted run's). Leave --threads out")
        torch.set_num_threads(run_threads)
        agent = load_agent(out, threads=run_threads)
        _check_provenance(out, info, agent, ck["meta"])
        if ck["meta"].get("run_id") is None and info.get("run_id") is None:
            say(f"{out}: a run of format {ck['meta'].get('format')} without a run id; only its env and method "
                  "could be checked against run.json")
        mismatch = []
        if env_id is not None and env_id != ck["env_id"]:
            mismatch.append(f"env {env_id!r} (the run's is {ck['env_id']!r})")
        if config is not None and config != agent.config:
            diff = {k: (v, agent.config.to_dict()[k]) for k, v in config.to_dict().items()
                    if agent.config.to_dict()[k] != v}
            mismatch.append("config " + ", ".join(f"{k}={a!r} (the run's: {b!r})" for k, (a, b) in diff.items()))
        if seed is not None and int(seed) != agent.seed:
            mismatch.append(f"seed {seed} (the run's is {agent.seed})")
        if workers is not None and int(workers) != agent.workers:
            mismatch.append(f"workers {workers} (the run's is {agent.workers}; each worker has its own env and "
                            "noise stream, so only the run's W continues it exactly)")
        if mismatch:
            raise ValueError(f"{out}: --resume continues the run as it was started; these differ: "
                             + "; ".join(mismatch) + ". Leave them out, or start a new run with another --out")
        meta = dict(ck["meta"])
        if steps is None:
            steps = int(meta.get("steps", agent.total_steps))
        if int(steps) < 1:
            raise ValueError(f"steps must be a positive number of simulator steps, got {steps!r}")
        rows = read_progress(out / PROGRESS)
        keep = [r for r in rows if r["iteration"] <= agent.iteration]
        if [r["iteration"] for r in keep] != list(range(1, agent.iteration + 1)):
            raise CheckpointError(
                f"{out / PROGRESS}: holds iterations {[r['iteration'] for r in rows][:5]}... but the checkpoint "
                f"is at iteration {agent.iteration}; expected exactly one row for each of 1..{agent.iteration}")
        _check_log(out, keep, agent, meta)
        _remove_temporaries(out)
        log = ProgressLog(out / PROGRESS, keep=keep)
        wall0 = float(meta.get("wall_time", keep[-1]["wall_time"] if keep else 0.0))
        cpu0 = float(meta.get("cpu_time", keep[-1]["cpu_time"] if keep else math.nan))  # NaN: begun before it
        # This resume's provenance rides in each checkpoint's meta until run.json holds it, so a kill
        # between the two writes (or during run.json's) loses nothing: the next resume adds it.
        logged = info.setdefault("resumes", [])
        pending = [n for n in meta.get("resume_notes", []) if n not in logged]
        note = {"command": command, "date": now(), "from_iteration": agent.iteration, "steps": int(steps),
                "threads": run_threads, "commit": commit(), "machine": machine()}
        meta["resume_notes"] = pending + [json.loads(json.dumps(note))]  # plain types: weights_only reads them
        meta["threads"] = run_threads
    else:
        if int(steps) < 1:
            raise ValueError(f"steps must be a positive number of simulator steps, got {steps!r}")
        threads = torch.get_num_threads() if threads is None else threads
        torch.set_num_threads(threads)
        seed = 0 if seed is None else int(seed)
        agent = Agent(env_id, config, seed=seed, workers=1 if workers is None else workers, threads=threads)  # raises for
        # unknown ids, non-Box action spaces and a bad W
        if getattr(agent.env, "spec", None) is None:
            raise ValueError(f"env {env_id!r} has no registered spec; train runs need a gymnasium id")
        state = rundir.state(out)
        if state == "stuck":
            removed = rundir.remove_stuck(out)
            if removed and run_id is None:
                say(f"{out} held a run stopped before its first checkpoint ({', '.join(removed)}); removed, "
                      "starting anew")
        elif state != "none":
            refuse_existing(out)
        _remove_temporaries(out)
        run_id = run_id or rundir.new_run_id()
        info = {"format": RUN_FORMAT, "run_id": run_id, "command": command, "env_id": agent.env.spec.id,
                "method": config.name, "seed": int(seed), "workers": agent.workers, "steps": int(steps),
                "threads": int(threads),
                "config": config.to_dict(), "commit": commit(), "date": now(), "machine": machine(),
                "resumes": []}
        try:
            atomic_write(out / RUN_JSON, (json.dumps(info, indent=2) + "\n").encode())
        except OSError as exc:
            raise RunWriteError(f"{describe_os_error(exc)}; nothing was kept: the new run had not begun") from exc
        log = ProgressLog(out / PROGRESS, fresh=True)
        meta = {"run_id": run_id, "threads": int(threads)}
        wall0 = cpu0 = 0.0
    steps = int(steps)
    meta.update(steps=steps, method=agent.config.name, seed=agent.seed)

    label = f"{agent.env.spec.id} {agent.config.name} seed {agent.seed}"
    bar = tqdm(total=steps, initial=min(agent.total_steps, steps), unit="step", unit_scale=True,
               disable=not progress, desc=label, dynamic_ncols=True, file=sys.stderr)
    start = time.perf_counter()
    clock = RunClock(wall0, cpu0)
    done = 0
    try:
        while agent.total_steps < steps:
            try:
                stats = agent.iterate()
            except NonFiniteError as exc:
                raise NonFiniteError(f"{exc} The run in {out} is unchanged at iteration {agent.iteration}.") from exc
            wall, cpu = clock.read(agent.worker_pids)
            row = {"iteration": stats["iteration"], "total_steps": stats["total_steps"],
                   "mean_return": stats["mean_return"], "median_return": stats["median_return"],
                   "policy_std": stats["policy_std"], "critic_loss": stats["critic_loss"], "wall_time": wall,
                   "cpu_time": cpu}
            try:
                log.append(row)  # first the row, then the checkpoint (see the module docstring)
                meta["wall_time"], meta["cpu_time"] = wall, cpu
                meta["log"] = {"iteration": agent.iteration, "sha256": log.digest()}  # _check_log's
                save_checkpoint(agent, out, meta)
                if meta.get("resume_notes"):
                    info["resumes"].extend(meta["resume_notes"])
                    atomic_write(out / RUN_JSON, (json.dumps(info, indent=2) + "\n").encode())
                    meta["resume_notes"] = []
            except OSError as exc:
                kept = (f"the run is kept at iteration {agent.iteration - 1}, its last checkpoint; free space and "
                        f"`ppocma train --out {out} --resume` continues it" if resume or done else
                        "nothing was kept: the new run had not finished its first iteration")
                raise RunWriteError(f"{describe_os_error(exc)}; {kept}") from exc
            done += 1
            bar.update(min(agent.total_steps, steps) - bar.n)
            bar.set_postfix_str(f"{done / (time.perf_counter() - start):.3g} it/s, "
                                f"return {stats['mean_return']:.1f}")
            if callback is not None:
                callback(agent, stats)
            raise_swallowed_interrupt()
    except BaseException:
        # a new run that failed before its first checkpoint leaves nothing behind; one whose checkpoint
        # is on disk (an interrupt can land between the write and the bookkeeping after it) is a run
        if not resume and rundir.state(out) == "stuck":
            if restarted:  # ... except the run.json it was started over from
                (out / PROGRESS).unlink(missing_ok=True)
            else:
                rundir.remove_stuck(out)
            _remove_temporaries(out, quiet=True)
        raise
    finally:
        bar.close()
        agent.close()
    return agent


def _remove_temporaries(out: Path, quiet: bool = False) -> None:
    count, size = rundir.remove_temporaries(out)
    if count and not quiet:
        say(f"removed {count} temporary file(s) ({size / 1e6:.1f} MB) left in {out} by an interrupted write")


# Ctrl-C.  Python's own SIGINT handler raises KeyboardInterrupt wherever the main thread is, and one
# raised inside a finalizer (a __del__, a weakref callback, the garbage collector) is printed as
# "Exception ignored in ..." and dropped: the run went on to its end as if Ctrl-C had not been pressed
# (seen in CI).  While `ppocma train` runs, the handler also remembers the Ctrl-C, and the training
# loop raises it again at the end of the iteration if it was swallowed.
_interrupt_pending = False


def _on_sigint(signum, frame):
    global _interrupt_pending
    _interrupt_pending = True
    raise KeyboardInterrupt


def raise_swallowed_interrupt() -> None:
    """At a safe point of the training loop: re-raise a Ctrl-C that a finalizer swallowed."""
    if _interrupt_pending:
        raise KeyboardInterrupt


class RememberCtrlC:
    """Install :func:`_on_sigint` for the duration (in the main thread, over Python's default
    handler only), and forget any Ctrl-C on the way out."""

    def __enter__(self):
        global _interrupt_pending
        import signal
        import threading

        _interrupt_pending = False
        self.previous = None
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self.previous = signal.signal(signal.SIGINT, _on_sigint)
        return self

    def __exit__(self, *exc):
        global _interrupt_pending
        import signal

        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
        _interrupt_pending = False
        return False
