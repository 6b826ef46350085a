"""Parallel episode collection: W long-lived worker processes, each with its own env and noise stream.

``Agent(..., workers=W)`` and ``ppocma train --workers W`` collect an iteration's N simulator steps
in W processes instead of one.  The rules that make a run deterministic for a given (seed, W):

* worker w has its own env, seeded at its first reset from ``(seed, w)``, and its own action-noise
  stream ``default_rng([seed, 1, 1000 + w])``; no two workers share anything random;
* each worker collects whole episodes until it has at least ``ceil(N / W)`` simulator steps (so an
  iteration has at least N in all), independently of how fast the others run;
* the batches are merged in worker order (worker 0's episodes first).

Each worker runs its BLAS (NumPy's OpenBLAS, MKL, OpenMP) on one thread: W workers on W cores
already fill them, and a BLAS thread pool per worker only oversubscribes them (measured on 2 cores:
two processes running the policy's matrix products each took 1.05-1.13 s with OpenBLAS's default
pool, against 0.71-0.91 s with one thread).  It also makes a worker's arithmetic independent of the
user's ``OMP_NUM_THREADS``.

The workers start once (``spawn`` context: torch is loaded in the parent, and forking a process
with torch's thread pools is unsafe) and live until :meth:`Pool.close`; an iteration sends each of
them the NumPy copy of the policy (:class:`~ppocma.rollouts.NumpyPolicy`, about 1 MB for Humanoid)
together with its RNG states, and receives its batch and its new RNG states.  Everything random a
worker carries from one iteration to the next is in those states (each iteration starts with an env
reset), so they are all a checkpoint needs: a resumed run, or a pool restarted after a failure,
continues exactly.

A worker that dies (killed, out of memory) raises :class:`WorkerError` naming it; the agent has not
been updated, the pool is shut down, and the next collection starts a fresh one from the same states.

W = 1 does not use this module: the agent collects in its own process exactly as before.  More
workers help when env.step dominates an iteration and cores are free: on Humanoid-v5 (env.step
85 % of collection time in issue 14's measurement) with two free cores.  With no free core, or with
the update dominating (small N, cheap envs like the quadratic), they cannot gain and add a process
round trip per iteration.
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing as mp
import os
import pickle
import signal
import sys
import weakref
from multiprocessing.connection import wait

import numpy as np

from .rollouts import Batch, Collector, NonFiniteError


class WorkerError(RuntimeError):
    """A collection worker process died or failed; the message names it."""


def worker_seeds(seed: int, w: int) -> tuple[int, list[int]]:
    """(env seed of worker w's first reset, seed of its noise stream)."""
    env_seed = int(np.random.SeedSequence([int(seed), 3, w]).generate_state(1)[0])
    return env_seed, [int(seed), 1, 1000 + w]


def rng_to_json(rng: np.random.Generator) -> str:
    """A NumPy generator's state as a JSON string (weights_only-safe in a checkpoint)."""
    return json.dumps(rng.bit_generator.state)


def rng_from_json(rng: np.random.Generator, text: str) -> None:
    rng.bit_generator.state = json.loads(text)


def _worker_main(conn, w: int, spec, action_repeat: int, seed: int, init_mean, init_std) -> None:
    """One worker: build the env, then answer ``collect`` commands until ``stop`` or EOF."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    import gymnasium as gym

    from . import problems  # noqa: F401  (registers the quadratic)

    env = gym.make(spec)
    env_seed, noise_seed = worker_seeds(seed, w)
    collector = Collector(env, action_repeat, seed=env_seed)
    noise = np.random.default_rng(noise_seed)
    init_mean, init_std = np.asarray(init_mean), np.asarray(init_std)
    try:
        while True:
            try:
                msg = conn.recv()
            except EOFError:
                return
            if msg[0] == "stop":
                return
            _, policy, n_steps, iteration, states = msg
            if states is not None:
                rng_from_json(noise, states["noise"])
                rng_from_json(env.unwrapped.np_random, states["env"])
                collector._seed = None
            collector.iteration, collector.total_steps = iteration, 0

            def sample(obs):
                if policy is None:  # the first iteration: the initial Gaussian (see Agent._sample)
                    return init_mean + init_std * noise.standard_normal((obs.shape[0], init_mean.size))
                mu, std = policy.mean_std(obs)
                return mu + std * noise.standard_normal(mu.shape)

            try:
                batch = collector.collect(sample, n_steps)
            except NonFiniteError as exc:
                conn.send(("nonfinite", str(exc)))
                continue
            conn.send(("ok", batch, {"noise": rng_to_json(noise), "env": rng_to_json(env.unwrapped.np_random)}))
    finally:
        env.close()


@contextlib.contextmanager
def _main_not_imported():
    """Start spawned workers without re-running the parent's ``__main__`` (they need nothing from
    it), so that ``Agent(..., workers=W)`` works from a script without an ``if __name__ ==
    "__main__"`` guard and from a notebook."""
    main = sys.modules.get("__main__")
    saved = {k: main.__dict__[k] for k in ("__spec__", "__file__") if main is not None and k in main.__dict__}
    try:
        if main is not None:
            main.__spec__ = None
            main.__dict__.pop("__file__", None)
        yield
    finally:
        if main is not None:
            main.__dict__.update(saved)


#: Environment variables that a worker process starts with: one BLAS/OpenMP thread each.
WORKER_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _child_environment(extra: dict[str, str]):
    """Set ``extra`` in ``os.environ`` while workers are spawned (a spawned child copies the parent's
    environment when it starts, before it imports NumPy), then restore the parent's own values."""
    saved = {k: os.environ.get(k) for k in extra}
    os.environ.update(extra)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def merge(batches: list[Batch]) -> Batch:
    """The workers' batches as one, in worker order (each ends with a whole episode)."""
    cat = lambda name: np.concatenate([getattr(b, name) for b in batches])  # noqa: E731
    return Batch(obs=cat("obs"), actions=cat("actions"), rewards=cat("rewards"), next_obs=cat("next_obs"),
                 terminated=cat("terminated"), episode_end=cat("episode_end"), time=cat("time"),
                 episode_returns=cat("episode_returns"), episode_lengths=cat("episode_lengths"),
                 sim_steps=int(sum(b.sim_steps for b in batches)))


def _shutdown(procs: list, conns: list) -> None:
    for conn in conns:
        try:
            conn.send(("stop",))
        except (OSError, ValueError):
            pass
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.terminate()
            p.join(timeout=5)
    for conn in conns:
        conn.close()


def check_rebuildable(spec) -> None:
    """Raise ``ValueError`` unless each worker can rebuild the agent's env with ``gym.make(spec)``.

    A worker makes its own env from the parent env's spec, so it gets every wrapper that the spec
    records: those ``gym.make`` adds, and those added after it that inherit gymnasium's
    ``RecordConstructorArgs`` (gymnasium's own wrappers do), whose arguments must then pickle.  A
    wrapper that does not record its arguments, one defined in ``__main__`` (which a spawned worker
    does not import), or one with arguments that do not pickle (a lambda) would be lost or fail in
    the worker, so it is refused here, before any worker starts.
    """
    if spec is None:
        raise ValueError("workers > 1 needs an env made from a gymnasium id (gym.make), so that each "
                         "worker can make its own; this env has no spec (a plain gym.Env instance, or a "
                         "wrapper whose spec gymnasium could not copy). Pass an env id, gym.make(...) "
                         "output, or use workers=1")
    allowed = ("Allowed with workers > 1: an env id, gym.make(...) output, and wrappers added after it that "
               "inherit gymnasium.utils.RecordConstructorArgs (as gymnasium's own wrappers do), are defined in "
               "an importable module, and take arguments that pickle; otherwise use workers=1, or register "
               "the wrapped env with gymnasium.register and pass its id")
    for w in getattr(spec, "additional_wrappers", ()):
        if w.kwargs is None:
            raise ValueError(f"workers > 1: the wrapper {w.name} ({w.entry_point}) does not record its "
                             "constructor arguments, so a worker could not rebuild it and would collect "
                             f"without it. {allowed}")
        if str(w.entry_point).startswith("__main__:"):
            raise ValueError(f"workers > 1: the wrapper {w.name} is defined in __main__, which a worker process "
                             f"does not import, so it could not rebuild it. {allowed}")
    try:
        pickle.dumps(spec)
    except Exception as exc:  # noqa: BLE001  (any pickling failure means the same)
        names = ", ".join(w.name for w in getattr(spec, "additional_wrappers", ())) or "none"
        raise ValueError(f"workers > 1: the env's spec (wrappers after gym.make: {names}) cannot be sent to a "
                         f"worker process ({type(exc).__name__}: {exc}). {allowed}") from None


class Pool:
    """W collection workers for one env spec; started on the first :meth:`collect`."""

    def __init__(self, spec, workers: int, action_repeat: int, seed: int, init_mean, init_std):
        if workers < 2:
            raise ValueError(f"a worker pool needs W >= 2, got {workers}")
        check_rebuildable(spec)
        self.spec, self.workers, self.action_repeat, self.seed = spec, int(workers), int(action_repeat), int(seed)
        self.init_mean, self.init_std = np.asarray(init_mean).tolist(), np.asarray(init_std).tolist()
        self.procs: list = []
        self.conns: list = []
        self._finalizer = None

    @property
    def pids(self) -> list[int]:
        """The worker processes' ids, in worker order (empty before the first collection)."""
        return [p.pid for p in self.procs]

    def start(self) -> None:
        ctx = mp.get_context("spawn")
        with _main_not_imported(), _child_environment(WORKER_THREAD_ENV):
            self._start(ctx)
        self._finalizer = weakref.finalize(self, _shutdown, self.procs, self.conns)

    def _start(self, ctx) -> None:
        for w in range(self.workers):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker_main, name=f"ppocma-collector-{w}", daemon=True,
                            args=(child, w, self.spec, self.action_repeat, self.seed, self.init_mean,
                                  self.init_std))
            p.start()
            child.close()
            self.procs.append(p)
            self.conns.append(parent)

    def close(self) -> None:
        """Stop the workers (a later :meth:`collect` starts new ones)."""
        if self._finalizer is not None:
            self._finalizer()
        self.procs, self.conns, self._finalizer = [], [], None

    def collect(self, policy, n_steps: int, iteration: int, states: list | None) -> tuple[Batch, list]:
        """Each worker collects ``ceil(n_steps / W)`` steps with ``policy`` (None: the initial
        Gaussian) from its RNG ``states`` (None: its seeds); returns the merged batch and the new states."""
        if not self.procs:
            self.start()
        share = math.ceil(n_steps / self.workers)
        try:
            for w, conn in enumerate(self.conns):
                try:
                    conn.send(("collect", policy, share, iteration, None if states is None else states[w]))
                except (BrokenPipeError, ConnectionResetError, EOFError):
                    self._died(w, iteration)
            results: list = [None] * self.workers
            pending = set(range(self.workers))
            while pending:
                ready = wait([self.conns[w] for w in pending] + [self.procs[w].sentinel for w in pending])
                for w in sorted(pending):
                    if self.conns[w] in ready or self.conns[w].poll():
                        try:
                            results[w] = self.conns[w].recv()
                        except (EOFError, ConnectionResetError, OSError):
                            self._died(w, iteration)
                        pending.discard(w)
                    elif self.procs[w].sentinel in ready:
                        self._died(w, iteration)
        except BaseException:
            self.close()  # a half-answered pool is never reused
            raise
        for w, r in enumerate(results):
            if r[0] == "nonfinite":
                raise NonFiniteError(f"collection worker {w}: {r[1]}")
        return merge([r[1] for r in results]), [r[2] for r in results]

    def _died(self, w: int, iteration: int) -> None:
        p = self.procs[w]
        p.join(timeout=1)
        code = p.exitcode
        how = (f"was killed by signal {-code}" if code is not None and code < 0 else
               f"exited with code {code}" if code is not None else "stopped answering")
        raise WorkerError(
            f"collection worker {w} of {self.workers} (pid {p.pid}) {how} during iteration {iteration + 1}; "
            "the agent was not updated, and a run directory keeps its last checkpoint: "
            "`ppocma train --out RUN --resume` continues it exactly")
