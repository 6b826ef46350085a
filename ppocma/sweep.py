"""``ppocma sweep SPEC.toml --out DIR``: many ``ppocma train`` runs at once, on the local cores or a Ray cluster.

    ppocma sweep book/results/specs/fig4-reduced.toml --out runs/fig4            # local Ray, all cores
    ppocma sweep spec.toml --out runs/x --address 10.0.0.1:6379 --json          # join a cluster

The spec (TOML)::

    envs = ["Hopper-v5", "Walker2d-v5"]          # gymnasium ids; ppocma/Quadratic-v0 runs in seconds
    methods = ["ppo", "ppo-cma-m"]               # ppocma.PRESETS
    seeds = 2                                    # a count (0, 1) or a list [0, 3, 7]
    steps = 1e6                                  # simulator steps per run
    [grid]                                       # ppocma train's options, each a value or a list
    N = [2000, 8000, 32000]
    H = [1, 5, 9]                                # not crossed with PPO: it takes no H
    [grid.ppo]                                   # replaces the shared values for ppo
    eps = [0.005, 0.02, 0.2]

Every combination of env, method, the grid values that apply to the method
(:func:`ppocma.train.method_options`) and seed is one run: exactly one ``ppocma train`` run in its
own directory ``DIR/{env}-{method}{-key=value ...}-{seed}`` (``/`` in the env id becomes ``_``,
the keys are the grid keys set for the run, sorted, values in shortest form), e.g.
``Hopper-v5-ppo-cma-m-0`` or ``ppocma_Quadratic-v0-ppo-N=16-eps=0.2-1``.  A directory of that name
made earlier by ``ppocma train`` with the same settings is adopted: finished, it is skipped;
unfinished, it is resumed (``ppocma train --resume``).  A bad spec is refused before anything runs.

Why Ray core tasks and not Ray Tune: a run here is one call with no trial-to-trial logic (no
early stopping, no search algorithm, no reporting inside a run), and ``ppocma train`` already has
the checkpointing and exact resume that Tune would want to own.  A core task per run with
``num_cpus`` (a ``workers`` grid key, where ``ppocma train`` has one, asks for that many),
``max_retries`` (killed workers and crashing runs are retried) and the run's files returned as bytes
is all a sweep needs, and it keeps every run directory a plain ``ppocma train`` directory.

Where runs train:

* Locally (no ``--address``): a Ray started inside this process, bound to 127.0.0.1, with the
  machine's cores; each run trains straight into ``DIR/<name>`` and is resumed from there.
* On a cluster (``--address``): no shared filesystem is assumed.  A run trains in its node's
  scratch folder (``$PPOCMA_SWEEP_SCRATCH``, default ``$TMPDIR/ppocma-sweep``, under a folder per
  DIR), and when it finishes its ``progress.csv``, ``run.json`` and a slim checkpoint
  (:func:`ppocma.train.slim_copy`) come back to the driver, which writes them under DIR, each
  atomically, the checkpoint last.  The full scratch copy stays on the node: a run interrupted there
  resumes from it when it lands on the same node again, and an unfinished copy under DIR is shipped
  to the worker to resume.

A run with no directory of its own whose every setting equals a finished run's under another name
in DIR is not trained again: its row in ``results.csv`` points at that run (``run_dir``).  Specs
overlap so: Fig. 4's PPO cell N 2000, epsilon 0.005 is the suite's PPO, named without grid keys.
"Every setting" is what ``run.json`` records of how a run trains (:func:`planned_identity`): env,
method, seed, steps, workers, threads and the full config with its defaults.

``DIR/results.csv`` has one row per run of the spec; rows of other specs' runs in it (two specs
sharing one DIR, one after the other or at the same time) are kept (:func:`save_results`).

Without Ray (``--serial``) several drivers of one spec into one DIR (a shell per core) share its
runs: each claims a run by its lock and passes over those another holds (:func:`sweep`).

Faults: a run whose worker dies or whose training raises is retried up to ``--retries`` times (it
resumes from its checkpoint) and then recorded as ``failed`` with its error; ``results.csv`` is
rewritten atomically after every finished run, so killing the driver loses no finished run, and
running the same command again trains only what is missing.  A lock per run (``DIR/.locks``, or the
scratch folder's) keeps a leftover worker of a killed driver and its replacement from writing one
run at once, so no iteration is logged twice.
"""

from __future__ import annotations

import argparse
import collections
import csv
import fcntl
import functools
import hashlib
import itertools
import json
import math
import os
import shutil
import socket
import sys
import tempfile
import time
import tomllib
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

from .fileio import atomic_path

RESULTS = "results.csv"
LOCKS = ".locks"
SPEC_KEYS = ("envs", "methods", "seeds", "steps", "grid")
RUN_FILES = ("progress.csv", "run.json", "checkpoint.pt")
FIXED_COLUMNS = ("name", "env", "method", "seed", "status", "error", "score", "steps", "iterations",
                 "wall_time", "cpu_time", "attempts", "run_dir")


class RunBusy(RuntimeError):
    """Another live process holds a run's lock (it is training the run): raised by :func:`run_task`
    with ``claim=True`` instead of waiting, so a serial sweep can take its next run meanwhile."""


class SpecError(ValueError):
    """A sweep spec that cannot run; the message names the file, the key and what is allowed."""


# --- the spec -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Run:
    """One ``ppocma train`` run of a sweep."""

    env: str
    method: str
    seed: int
    steps: int
    settings: tuple[tuple[str, Any], ...] = ()
    """The grid keys set for this run and their values, sorted by key."""

    @property
    def name(self) -> str:
        return run_name(self.env, self.method, dict(self.settings), self.seed)

    @property
    def num_cpus(self) -> int:
        """CPUs the run's task asks Ray for: its ``workers`` setting where train has that option."""
        return int(dict(self.settings).get("workers", 1))

    def argv(self, out: str | os.PathLike, resume: bool = False) -> list[str]:
        """The ``ppocma train`` command line of this run (without the ``ppocma``)."""
        options = _grid_options()
        argv = ["train", "--env", self.env, "--method", self.method, "--steps", str(self.steps),
                "--seed", str(self.seed), "--out", str(out), "--quiet"]
        for key, value in self.settings:
            flag = _flag(options[key])
            if isinstance(value, bool):
                argv.append(flag if value else "--no-" + flag[2:])
            else:
                argv += [flag, _fmt(value)]
        return argv + (["--resume"] if resume else [])


@dataclass
class Spec:
    """A parsed, validated sweep spec; :meth:`runs` lists its runs."""

    path: str
    envs: list[str]
    methods: list[str]
    seeds: list[int]
    steps: int
    grid: dict[str, list[Any]] = field(default_factory=dict)
    method_grid: dict[str, dict[str, list[Any]]] = field(default_factory=dict)

    def grid_for(self, method: str) -> dict[str, list[Any]]:
        """The grid crossed with ``method``: the shared keys it takes, then its own table's."""
        from .train import method_options

        takes = method_options(method)
        out = {k: v for k, v in self.grid.items() if k in takes}
        out.update(self.method_grid.get(method, {}))
        return dict(sorted(out.items()))

    def runs(self) -> list[Run]:
        out = []
        for env in self.envs:
            for method in self.methods:
                grid = self.grid_for(method)
                for values in itertools.product(*grid.values()):
                    settings = tuple(zip(grid, values))
                    for seed in self.seeds:
                        out.append(Run(env, method, seed, self.steps, settings))
        return out


def _grid_options() -> dict[str, argparse.Action]:
    from .train import train_options

    return train_options()


def _flag(action: argparse.Action) -> str:
    return next(s for s in action.option_strings if s.startswith("--") and not s.startswith("--no-"))


def _fmt(value: Any) -> str:
    """A value in its shortest form: ints as ints, floats by ``repr`` without a trailing ``.0``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if value == int(value) and abs(value) < 1e16:
            return str(int(value))
        return repr(value)
    return str(value)


def run_name(env: str, method: str, settings: dict[str, Any], seed: int) -> str:
    """``{env}-{method}{-key=value for each grid key set, sorted}-{seed}``, ``/`` in env as ``_``."""
    parts = [env.replace("/", "_"), method] + [f"{k}={_fmt(settings[k])}" for k in sorted(settings)]
    return "-".join(parts + [str(int(seed))])


def _where(path: str, key: str) -> str:
    return f"{path}: {key}"


def _str_list(doc: dict, key: str, path: str) -> list[str]:
    value = doc[key]
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SpecError(f"{_where(path, key)}: expected a list of strings, got {value!r}")
    if not value:
        raise SpecError(f"{_where(path, key)}: the list is empty; give at least one")
    if len(set(value)) != len(value):
        raise SpecError(f"{_where(path, key)}: {value!r} repeats an entry")
    return value


def _grid_values(path: str, key: str, action: argparse.Action, raw: Any) -> list[Any]:
    values = raw if isinstance(raw, list) else [raw]
    if not values:
        raise SpecError(f"{_where(path, key)}: the list is empty; give at least one value")
    boolean = isinstance(action, argparse.BooleanOptionalAction)
    out = []
    for v in values:
        if action.choices is not None:
            if v not in action.choices:
                raise SpecError(f"{_where(path, key)}: {v!r} is not allowed; allowed: "
                                f"{', '.join(map(str, action.choices))}")
            out.append(v)
            continue
        if boolean:
            if not isinstance(v, bool):
                raise SpecError(f"{_where(path, key)}: expected true or false, got {v!r}")
            out.append(v)
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SpecError(f"{_where(path, key)}: expected a number or a list of numbers, got {v!r}"
                            + (f" ({action.help})" if action.help else ""))
        try:
            out.append(action.type(_fmt(v)) if action.type else v)
        except (argparse.ArgumentTypeError, ValueError) as exc:
            raise SpecError(f"{_where(path, key)}: {exc}" + (f" ({action.help})" if action.help else "")) from None
    if len(set(map(repr, out))) != len(out):
        raise SpecError(f"{_where(path, key)}: {values!r} repeats a value")
    return out


def parse_spec(doc: dict[str, Any], path: str = "<spec>") -> Spec:
    """Validate a spec's parsed TOML; raise :class:`SpecError` naming ``path``, the key and what is
    allowed.  Also builds every run's config, so a combination ``ppocma train`` would refuse (say
    eps outside (0, 1) for PPO) is refused here, before anything runs."""
    from . import problems  # noqa: F401  (registers ppocma/Quadratic-v0)
    from .config import PRESETS
    from .train import _steps, method_options, training_config, _OVERRIDES

    import gymnasium

    unknown = [k for k in doc if k not in SPEC_KEYS]
    if unknown:
        raise SpecError(f"{path}: unknown key {unknown[0]!r}; allowed: {', '.join(SPEC_KEYS)}")
    for k in ("envs", "methods", "seeds", "steps"):
        if k not in doc:
            raise SpecError(f"{path}: missing key {k!r}; a spec needs envs, methods, seeds and steps "
                            "(and optionally a [grid] table)")
    envs = _str_list(doc, "envs", path)
    for env in envs:
        try:
            gymnasium.spec(env)
        except Exception as exc:  # gymnasium raises several kinds (NameNotFound, VersionNotFound, ...)
            raise SpecError(f"{_where(path, 'envs')}: unknown env {env!r} ({exc}); allowed: a registered "
                            "gymnasium id with a Box action space, e.g. Hopper-v5 or ppocma/Quadratic-v0") from None
    from .baselines import METHODS as BASELINES

    methods = _str_list(doc, "methods", path)
    for m in methods:
        if m not in PRESETS + BASELINES:
            raise SpecError(f"{_where(path, 'methods')}: unknown method {m!r}; allowed: "
                            f"{', '.join(PRESETS + BASELINES)}")

    seeds = doc["seeds"]
    if isinstance(seeds, bool) or not isinstance(seeds, (int, list)):
        raise SpecError(f"{_where(path, 'seeds')}: expected a count (int >= 1) or a list of seeds, got {seeds!r}")
    if isinstance(seeds, int):
        if seeds < 1:
            raise SpecError(f"{_where(path, 'seeds')}: a count of seeds must be >= 1, got {seeds}")
        seeds = list(range(seeds))
    if not seeds:
        raise SpecError(f"{_where(path, 'seeds')}: the list is empty; give at least one seed")
    if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        raise SpecError(f"{_where(path, 'seeds')}: expected integers >= 0, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise SpecError(f"{_where(path, 'seeds')}: {seeds!r} repeats a seed")

    steps = doc["steps"]
    if isinstance(steps, bool) or not isinstance(steps, (int, float)):
        raise SpecError(f"{_where(path, 'steps')}: expected a number of simulator steps like 1e6, got {steps!r}")
    try:
        steps = _steps(_fmt(steps))
    except argparse.ArgumentTypeError as exc:
        raise SpecError(f"{_where(path, 'steps')}: {exc}") from None

    options = _grid_options()
    grid_doc = doc.get("grid", {})
    if not isinstance(grid_doc, dict):
        raise SpecError(f"{_where(path, 'grid')}: expected a table of ppocma train options, got {grid_doc!r}")
    grid: dict[str, list[Any]] = {}
    method_grid: dict[str, dict[str, list[Any]]] = {}
    allowed = ", ".join(sorted(options))
    for key, raw in grid_doc.items():
        if isinstance(raw, dict):
            if key not in methods:
                what = "not one of this spec's methods" if key in PRESETS + BASELINES else "not a method"
                raise SpecError(f"{_where(path, 'grid.' + key)}: {key!r} is {what}; a [grid.<method>] "
                                f"table needs a method of `methods` ({', '.join(methods)})")
            takes = method_options(key)
            table = {}
            for k, v in raw.items():
                if k not in options:
                    raise SpecError(f"{_where(path, f'grid.{key}.{k}')}: unknown ppocma train option {k!r}; "
                                    f"allowed: {allowed}")
                if k not in takes:
                    raise SpecError(f"{_where(path, f'grid.{key}.{k}')}: method {key} does not take {k}; "
                                    f"it takes {', '.join(sorted(takes))}")
                table[k] = _grid_values(path, f"grid.{key}.{k}", options[k], v)
            method_grid[key] = table
            continue
        if key not in options:
            raise SpecError(f"{_where(path, 'grid.' + key)}: unknown ppocma train option {key!r}; allowed: "
                            f"{allowed}, or a [grid.<method>] table")
        if not any(key in method_options(m) for m in methods):
            raise SpecError(f"{_where(path, 'grid.' + key)}: none of the methods ({', '.join(methods)}) takes "
                            f"{key}")
        grid[key] = _grid_values(path, "grid." + key, options[key], raw)

    spec = Spec(path=path, envs=envs, methods=methods, seeds=seeds, steps=steps, grid=grid,
                method_grid=method_grid)
    fields = {o: f for o, f in _OVERRIDES.items()}
    checked = set()
    for run in spec.runs():
        key = (run.method, run.settings)
        if key in checked or run.method in BASELINES:  # a baseline checks its own settings when it starts
            continue
        checked.add(key)
        over = {fields[k]: v for k, v in run.settings if k in fields}
        try:
            training_config(run.method, **over)
        except ValueError as exc:
            raise SpecError(f"{path}: method {run.method} with {', '.join(f'{k}={_fmt(v)}' for k, v in run.settings)}"
                            f": {exc}") from None
    return spec


def load_spec(path: str | os.PathLike) -> Spec:
    """Read and validate a spec file (see :func:`parse_spec`)."""
    path = str(path)
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except OSError as exc:
        raise SpecError(f"{path}: cannot read the spec ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None
    return parse_spec(doc, path)


# --- run directories ----------------------------------------------------------------------------------

def run_state(run_dir: str | os.PathLike, steps: int) -> dict[str, Any]:
    """What a run directory holds: ``{"state": "new" | "stale" | "partial" | "finished", ...}``.

    ``finished``: its checkpoint has reached ``steps``, or, in a shipped copy (``ppocma ship``: the
    log and run.json, no checkpoint, ``"log_only": True``), its log has, in more than one iteration;
    ``partial``: a checkpoint short of it (``slim`` says whether it is a slim copy, which cannot
    resume); ``stale``: a run killed before its first checkpoint (only ``run.json`` and an empty
    log, or a log row past no checkpoint), or a copy of a shorter run's log; ``new``: nothing there.
    """
    import torch

    from .train import read_progress

    run_dir = Path(run_dir)
    ck = run_dir / "checkpoint.pt"
    if not ck.is_file():
        if not run_dir.exists() or not any(run_dir.iterdir()):
            return {"state": "new"}
        log = run_dir / "progress.csv"
        try:
            rows = read_progress(log) if log.is_file() and (run_dir / "run.json").is_file() else []
        except ValueError:
            rows = []
        if len(rows) > 1 and rows[-1]["total_steps"] >= steps:
            return {"state": "finished", "total_steps": int(rows[-1]["total_steps"]), "slim": True,
                    "log_only": True}
        return {"state": "stale"}
    try:  # mmap: only the small meta dict is read, not a Humanoid history of hundreds of MB
        meta = torch.load(ck, weights_only=True, map_location="cpu", mmap=True)["meta"]
        total = int(meta["total_steps"])
    except Exception:
        from .train import read_checkpoint

        read_checkpoint(run_dir)  # raises CheckpointError naming the path
        raise
    return {"state": "finished" if total >= steps else "partial", "total_steps": total,
            "slim": bool(meta.get("slim", False))}


IDENTITY = ("env_id", "method", "seed", "steps", "workers", "threads", "config")
"""The fields of ``run.json`` that say how a run trains; runs equal in all of them are one experiment."""


def _plain(value: Any) -> Any:
    return json.loads(json.dumps(value))


@functools.lru_cache(maxsize=1)
def _parser() -> argparse.ArgumentParser:
    from .cli import build_parser

    return build_parser()  # built once: a paper-scale spec plans 24,500 runs


def planned_identity(run: Run) -> dict[str, Any] | None:
    """How ``run`` will train, as its ``run.json`` will record it (:data:`IDENTITY`: env, method, seed,
    steps, workers, threads and the full config, defaults included), computed without training;
    None for an outside baseline (``sb3-ppo``), whose settings its own module builds.  Two runs with
    equal identities are the same experiment: on one machine they train the same numbers."""
    from . import baselines

    if run.method in baselines.METHODS:
        return None
    from .train import given_overrides, training_config

    args = _parser().parse_args(run.argv("-"))
    config = training_config(run.method, **given_overrides(args))
    return _plain({"env_id": run.env, "method": config.name, "seed": run.seed, "steps": run.steps,
                   "workers": args.workers or 1, "threads": args.threads or 1, "config": config.to_dict()})


def recorded_identity(run_dir: str | os.PathLike) -> dict[str, Any] | None:
    """The :data:`IDENTITY` fields of a run directory's ``run.json``; None if it has none, or if a
    resume changed its step budget (its numbers may then differ from a run started with that budget)."""
    try:
        info = json.loads((Path(run_dir) / "run.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(info, dict):
        return None
    # run.json before format 2 named no workers (there were none: W = 1 trains the same numbers) and
    # kept the torch threads in its machine record, where ppocma train's resume also finds them
    info.setdefault("workers", 1)
    info.setdefault("threads", (info.get("machine") or {}).get("torch_threads", 1))
    if any(k not in info for k in IDENTITY):
        return None
    if any(r.get("steps", info["steps"]) != info["steps"] for r in info.get("resumes") or []):
        return None
    return _plain({k: info[k] for k in IDENTITY})


def same_runs(out: str | os.PathLike, runs: Sequence[Run]) -> dict[str, str]:
    """``{run name: directory}``: for each of ``runs`` that has no directory of its own under ``out``,
    the finished run directory there with its identity (:func:`planned_identity`) under another name,
    if there is one (the first by name)."""
    out = Path(out)
    wanted = {}
    for run in runs:
        if not (out / run.name).exists():
            ident = planned_identity(run)
            if ident is not None:
                wanted[run.name] = (run, json.dumps(ident, sort_keys=True))
    if not wanted:
        return {}
    have: dict[str, list[str]] = {}
    for d in sorted(p for p in out.iterdir() if p.is_dir() and p.name != LOCKS):
        ident = recorded_identity(d)
        if ident is not None:
            have.setdefault(json.dumps(ident, sort_keys=True), []).append(d.name)
    found = {}
    for name, (run, key) in wanted.items():
        for d in have.get(key, []):
            if _finished_here(out / d, run.steps):
                found[name] = d
                break
    return found


def _finished_here(run_dir: Path, steps: int) -> bool:
    """Whether ``run_dir`` holds a finished run of ``steps`` (:func:`run_state`, shipped copies too)."""
    try:
        return run_state(run_dir, steps)["state"] == "finished"
    except Exception:  # a damaged checkpoint is nobody's twin
        return False


def _clear_stale(run_dir: Path) -> None:
    """Remove what a run killed before its first checkpoint left (``ppocma train`` refuses a
    non-empty --out); anything else in the directory is an error, and is kept."""
    from . import rundir
    from .train import CheckpointError, read_progress

    known = {"run.json", "progress.csv", rundir.LOCK}  # a killed run leaves its (unheld) lock file too
    other = [p.name for p in run_dir.iterdir() if p.name not in known and not rundir.is_temporary(p.name)]
    if other:
        raise CheckpointError(f"{run_dir}: holds {', '.join(sorted(other))} but no checkpoint.pt; expected a "
                              "ppocma train run directory. Move it away, or choose another --out")
    log = run_dir / "progress.csv"
    rows = read_progress(log) if log.is_file() and log.stat().st_size else []
    if len(rows) > 1:  # a kill before the first checkpoint leaves at most the first iteration's row
        raise CheckpointError(f"{run_dir}: a log of {len(rows)} iterations but no checkpoint.pt, so it cannot be "
                              "resumed (a copy of logs only, e.g. book/results?); it is left as it is. Move it "
                              "away, or choose another --out")
    for p in run_dir.iterdir():
        p.unlink()


@contextmanager
def _run_lock(lock_dir: Path, name: str, timeout: float = 300.0,
              holder: str = "another process still trains this run") -> Iterator[Path]:
    """An exclusive ``flock`` on ``lock_dir/name.lock`` holding the owner's pid (waits up to
    ``timeout`` s for a leftover writer of a killed driver to die; ``timeout=0``: raises
    :class:`RunBusy` at once, naming the holder, when another process has it)."""
    lock_dir.mkdir(parents=True, exist_ok=True)
    path = lock_dir / f"{name}.lock"
    fh = open(path, "a+")
    deadline = time.monotonic() + timeout
    try:
        while True:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if timeout <= 0:
                    fh.seek(0)
                    owner = fh.read().split()
                    who = f"pid {owner[0]} on {owner[1]}" if len(owner) == 2 else "another process"
                    raise RunBusy(f"{path} is held by {who}") from None
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{path}: {holder} after {timeout:.0f} s")
                time.sleep(0.2)
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()} {socket.gethostname()}\n")
        fh.flush()
        yield path
    finally:
        fh.close()


def _train(run: Run, run_dir: Path) -> bool:
    """Bring ``run_dir`` to ``run.steps`` with ``ppocma train`` (in this process): a new run, or
    ``--resume`` of a partial one (which also checks that its settings are the run's).  False when
    the run was finished already (another driver of the same spec and folder may have finished it
    since this one planned), True when it trained."""
    import torch

    from .cli import build_parser

    state = run_state(run_dir, run.steps)
    if state["state"] == "finished":
        return False
    if state["state"] == "stale":
        _clear_stale(run_dir)
    args = build_parser().parse_args(run.argv(run_dir, resume=state["state"] == "partial"))
    torch.set_num_threads(int(getattr(args, "threads", 1) or 1))
    args.func(args)
    return True


def _summary(run_dir: Path) -> dict[str, Any]:
    from .train import read_progress

    rows = read_progress(run_dir / "progress.csv")
    last = rows[-1] if rows else {}
    return {"score": last.get("mean_return", math.nan), "steps": last.get("total_steps", 0),
            "iterations": last.get("iteration", 0), "wall_time": last.get("wall_time", math.nan),
            "cpu_time": last.get("cpu_time", math.nan)}


def _scratch_root(out_key: str) -> Path:
    base = os.environ.get("PPOCMA_SWEEP_SCRATCH") or os.path.join(tempfile.gettempdir(), "ppocma-sweep")
    return Path(base) / out_key


def run_task(run: Run, out: str, ship: bool, out_key: str, seed_files: dict[str, bytes] | None = None,
             claim: bool = False) -> dict:
    """The body of a sweep's Ray task: train one run and return its summary (and, with ``ship``,
    its files as bytes: progress.csv, run.json and a slim checkpoint).  ``claim`` (without ``ship``):
    raise :class:`RunBusy` at once if another process holds the run's lock, instead of waiting."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if not ship:
        run_dir = Path(out) / run.name
        with _run_lock(Path(out) / LOCKS, run.name, timeout=0 if claim else 300.0):
            trained = _train(run, run_dir)
            return {"summary": _summary(run_dir), "files": None, "node": socket.gethostname(), "trained": trained}
    from .train import slim_copy

    root = _scratch_root(out_key)
    run_dir = root / run.name
    with _run_lock(root / LOCKS, run.name):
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
        return {"summary": _summary(run_dir), "files": files, "node": socket.gethostname(), "trained": trained}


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


# --- results ---------------------------------------------------------------------------------------

def _setting_columns() -> list[str]:
    return sorted(_grid_options())


def _settings_of(run: Run, run_dir: Path) -> dict[str, Any]:
    """Every setting of a run: its run.json config's value for each train option the method takes
    (defaults included), else the grid's; empty for options the method does not take."""
    from .train import _OVERRIDES, method_options

    takes = method_options(run.method)
    config = {}
    try:
        config = json.loads((run_dir / "run.json").read_text()).get("config", {})
    except (OSError, ValueError):
        pass
    grid = dict(run.settings)
    out = {}
    for opt in _setting_columns():
        if opt not in takes:
            out[opt] = ""
        elif opt in grid:
            out[opt] = grid[opt]
        else:
            out[opt] = config.get(_OVERRIDES.get(opt, opt), "")
    return out


def _mismatch(run: Run, run_dir: Path) -> str | None:
    """Why an existing finished run directory is not this run (different env, method, seed or a
    grid setting), or None."""
    from .train import _OVERRIDES

    try:
        info = json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError) as exc:
        return f"{run_dir / 'run.json'}: not readable ({exc})"
    diffs = []
    for what, want, got in (("env", run.env, info.get("env_id")), ("method", run.method, info.get("method")),
                            ("seed", run.seed, info.get("seed"))):
        if want != got:
            diffs.append(f"{what} {got!r} (the spec's: {want!r})")
    config = info.get("config", {})
    for key, value in run.settings:
        fieldname = _OVERRIDES.get(key)
        if fieldname and fieldname in config and config[fieldname] != value:
            diffs.append(f"{key} {config[fieldname]!r} (the spec's: {value!r})")
    if diffs:
        return (f"{run_dir} exists with other settings: {'; '.join(diffs)}. Move it away, or rename it")
    return None


def _row(run: Run, out: Path, status: str, error: str = "", attempts: int = 0,
         run_dir: str | None = None) -> dict[str, Any]:
    """A results row of ``run``; ``run_dir``: the directory under ``out`` that holds it, when that is
    not its own (a finished run with the same settings under another name, :func:`same_runs`)."""
    row = {"name": run.name, "env": run.env, "method": run.method, "seed": run.seed, "status": status,
           "error": error, "score": math.nan, "steps": 0, "iterations": 0, "wall_time": math.nan,
           "cpu_time": math.nan, "attempts": attempts, "run_dir": run_dir or run.name}
    run_dir = out / row["run_dir"]
    if (run_dir / "progress.csv").is_file():
        try:
            row.update(_summary(run_dir))
        except ValueError:
            pass
    row.update(_settings_of(run, run_dir))
    return row


def row_dir(row: dict[str, Any]) -> str:
    """The directory (under the table's DIR) that holds a results row's run: its ``run_dir``, which for a
    run made once for two names (:func:`same_runs`) is the other name's; a row without one, its name."""
    return row.get("run_dir") or row["name"]


def write_results(path: str | os.PathLike, rows: Sequence[dict[str, Any]]) -> None:
    """Write the results table (one row per run) atomically."""
    columns = list(FIXED_COLUMNS[:4]) + _setting_columns() + list(FIXED_COLUMNS[4:])
    with atomic_path(path, durable=True) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({k: _fmt(v) if isinstance(v, (bool, float)) and not (isinstance(v, float) and
                            math.isnan(v)) else ("" if isinstance(v, float) else v) for k, v in r.items()})


def save_results(out: str | os.PathLike, rows: Sequence[dict[str, Any]],
                 steps: dict[str, int] | None = None) -> list[dict[str, Any]]:
    """Put one sweep's ``rows`` into ``out/results.csv`` and keep every other row there as it is now;
    return the rows as saved.

    Sweeps of several specs may share one DIR (the Humanoid specs do), at the same time too, so the
    other rows are re-read at every save, under an exclusive lock on ``out/.locks/results.csv.lock``:
    a sweep that kept the table it read when it started would write its stale copy back over the
    rows that the others finished since.  (The lock is named after the table, which no run can be.)

    Two drivers may also sweep the same spec at once (``--serial`` in two shells), each training the
    runs the other has not claimed.  ``steps`` (run name -> its step budget): a ``pending`` row of
    ours then gives way to the table's ``finished`` row of that name when the run's directory holds
    a finished run of that budget (the other driver trained it since this one started)."""
    out = Path(out)
    names = {r["name"] for r in rows}
    with _run_lock(out / LOCKS, RESULTS, timeout=120.0, holder="another sweep still writes the results table"):
        table = []
        if (out / RESULTS).is_file():
            try:
                table = read_results(out / RESULTS)
            except ValueError:
                table = []
        theirs = {r["name"]: r for r in table if r["name"] in names}
        mine = []
        for r in rows:
            t = theirs.get(r["name"])
            if (steps and r["status"] == "pending" and t is not None and t["status"] == "finished"
                    and r["name"] in steps and _finished_here(out / row_dir(t), steps[r["name"]])):
                r = t
            mine.append(r)
        write_results(out / RESULTS, [r for r in table if r["name"] not in names] + mine)
    return mine


def read_results(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Rows of a ``results.csv``, numbers as numbers (settings a method does not take stay ``""``;
    ``cpu_time`` is NaN where unknown: a run begun before it was logged, or a table from before)."""
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the results table ({exc.strerror or exc}); expected the "
                         f"{RESULTS} written by `ppocma sweep`") from None
    if rows and not {"env", "method", "seed", "status", "score"} <= set(rows[0]):
        raise ValueError(f"{path}: not a ppocma sweep results table; expected the columns env, method, seed, "
                         "status, score, ...")
    text = {"name", "env", "method", "status", "error", "run_dir"}
    for r in rows:
        if r.get("cpu_time", "") == "":
            r["cpu_time"] = math.nan
        for k, v in r.items():
            if k in text or v == "":
                continue
            if v in ("true", "false"):
                r[k] = v == "true"
                continue
            try:
                f = float(v)
                r[k] = int(f) if f == int(f) and "." not in v and "e" not in v.lower() else f
            except ValueError:
                pass
    return rows


def coverage(spec: Spec, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """How much of ``spec`` a results table holds (one table may hold the runs of several specs that
    share a DIR, and a sweep still under way leaves ``pending`` rows).

    Returns ``{"runs": how many runs the spec has, "finished", "pending", "failed", "missing": the
    names of its runs in each state, in the spec's order ("missing": not in the table at all),
    "rows": the table's finished rows of this spec, "complete": every run finished, "envs": the
    spec's envs on which every cell (a method with its grid settings) has at least one finished
    seed, "envs_rows": the finished rows of those envs}``.  A row counts as this spec's run by its
    name (the run directory's name, :func:`run_name`).  Scores normalised per task (the Appendix's)
    compare like with like only over ``envs``: a task where one method has no finished run yet would
    normalise the other method's seeds against each other alone."""
    by_name = {r.get("name"): r for r in rows}
    out: dict[str, Any] = {"runs": 0, "finished": [], "pending": [], "failed": [], "missing": [], "rows": []}
    cells: dict[str, dict[tuple, bool]] = {}
    for run in spec.runs():
        out["runs"] += 1
        row = by_name.get(run.name)
        state = "missing" if row is None else row.get("status", "")
        state = state if state in ("finished", "failed", "missing") else "pending"
        out[state].append(run.name)
        cell = cells.setdefault(run.env, {})
        key = (run.method, run.settings)
        cell[key] = cell.get(key, False) or state == "finished"
        if state == "finished":
            out["rows"].append(row)
    out["complete"] = len(out["finished"]) == out["runs"]
    out["envs"] = [env for env in spec.envs if all(cells[env].values())]
    done = set(out["finished"])
    out["envs_rows"] = [by_name[run.name] for run in spec.runs() if run.env in out["envs"] and run.name in done]
    return out


# --- Ray -------------------------------------------------------------------------------------------

def _loopback(address: str | None) -> bool:
    if address is None:
        return True
    host = address.rsplit(":", 1)[0]
    return host in ("localhost", "::1") or host.startswith("127.")


def _quiet_ray_env(loopback: bool) -> None:
    """Environment for Ray before it is imported: no usage stats; for a machine-local Ray also the
    switch that makes Ray take 127.0.0.1 as the node's address (by default it picks the machine's
    outward address and listens on every interface)."""
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    if loopback:
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
        if "ray" in sys.modules:
            from ray._private import ray_constants

            ray_constants.ENABLE_RAY_CLUSTER = False


def start_local_ray(num_cpus: int | None = None, attempts: int = 3) -> dict[str, Any]:
    """Start Ray inside this process, bound to 127.0.0.1, with ``num_cpus`` (default: every core),
    no dashboard, no usage stats, logs in a temporary folder.  Returns ``{"temp_dir", "seconds",
    "address"}``; stop it with :func:`stop_local_ray`.

    Ray's raylet gives its agent processes a fixed 15 s to come up (compiled in; no setting changes
    it).  On this shared 2-core machine at a load average of 20-30 they took longer and every start
    failed; at lighter loads a start takes 10-40 s.  A failed start is tried again, ``attempts`` times
    in all, then raises ``RuntimeError``.
    """
    _quiet_ray_env(loopback=True)
    import ray

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    t0 = time.perf_counter()
    for attempt in range(1, attempts + 1):
        tmp = tempfile.mkdtemp(prefix="ppocma-ray-")  # short: Ray's socket paths must stay under 108 bytes
        os.environ["RAY_TMPDIR"] = tmp
        try:
            ray.init(num_cpus=num_cpus or cores, include_dashboard=False, _temp_dir=os.path.join(tmp, "ray"),
                     log_to_driver=False, logging_level="ERROR", configure_logging=True)
            break
        except Exception as exc:  # Ray raises a bare Exception when its node times out at start-up
            ray.shutdown()
            shutil.rmtree(tmp, ignore_errors=True)
            if attempt == attempts:
                raise RuntimeError(f"could not start a local Ray in {attempts} attempts ({exc}); the machine "
                                   f"may be too loaded (load average {os.getloadavg()[0]:.1f})") from exc
    return {"temp_dir": tmp, "seconds": time.perf_counter() - t0,
            "address": ray.get_runtime_context().gcs_address}


def stop_local_ray(info: dict[str, Any]) -> None:
    import ray

    ray.shutdown()
    shutil.rmtree(info["temp_dir"], ignore_errors=True)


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
    out.mkdir(parents=True, exist_ok=True)
    runs = spec.runs()
    names = [r.name for r in runs]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise SpecError(f"{spec.path}: runs share the directory name {sorted(dup)[0]}")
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
            why = _mismatch(run, out / run.name)
            rows[run.name] = _row(run, out, "failed" if why else "finished", why or "")
        elif run.name in twins:
            rows[run.name] = _row(run, out, "finished", run_dir=twins[run.name])
            say(f"{run.name}: the same run as {twins[run.name]} (every setting equal), finished in {out}; "
                "not trained again")
        else:
            todo.append(run)
            resume += state["state"] == "partial"
            rows[run.name] = _row(run, out, "pending")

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
            rows[run.name] = _row(run, out, "failed", _error_text(exc), attempts=retries + 1)
            say(f"{run.name}: FAILED after {retries + 1} attempts: {rows[run.name]['error']}")
        else:
            if result["files"] is not None:
                _write_shipped(out / run.name, result["files"])
            rows[run.name] = _row(run, out, "finished")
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

    _quiet_ray_env(loopback=_loopback(address))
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


# --- the command line -------------------------------------------------------------------------------

STATES = ("finished", "same", "training", "partial", "new", "stale", "damaged", "mismatch")
"""Where a run of a spec can stand in a sweep's DIR (:func:`status`)."""


def status(spec: Spec, out: str | os.PathLike) -> list[dict[str, Any]]:
    """Where each run of ``spec`` stands in ``out``, read only: nothing is written, locked or started.

    Returns ``[{"name", "env", "method", "state", "steps_done", "steps", "pid"}]`` in the spec's order.
    ``state`` (:data:`STATES`): ``finished``; ``same``, finished under another name with every setting
    equal (:func:`same_runs`); ``training``, a live process holds the run directory's lock (``pid``);
    ``partial``, a checkpoint short of the steps that the same command resumes; ``new``, nothing yet;
    ``stale``, killed before its first checkpoint (started anew); ``damaged``, an unreadable checkpoint;
    ``mismatch``, a finished run whose settings are not the spec's (a sweep records it as failed).
    On a cluster without a shared filesystem a run that trains on another node shows as it was
    when it last came back (a run's files come back under DIR when it finishes)."""
    from . import rundir

    out = Path(out)
    runs = spec.runs()
    twins = same_runs(out, runs) if out.is_dir() else {}
    rows = []
    for run in runs:
        run_dir = out / run.name
        try:
            st = run_state(run_dir, run.steps)
        except Exception:
            st = {"state": "damaged"}
        state = st["state"]
        pid = rundir.holder(run_dir) if run_dir.is_dir() else None
        if state == "finished" and _mismatch(run, run_dir):
            state = "mismatch"
        elif state == "new" and run.name in twins:
            state = "same"
        elif pid is not None and state != "finished":
            state = "training"
        done = int(st.get("total_steps", 0))
        if state == "same":
            done = run.steps
        rows.append({"name": run.name, "env": run.env, "method": run.method, "state": state,
                     "steps_done": min(done, run.steps), "steps": run.steps, "pid": pid})
    return rows


def _tally(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """How many of ``rows`` (:func:`status`'s) are in each of :data:`STATES`, and the share of their
    steps done (``"done"``, 0 to 1)."""
    count: dict[str, Any] = {s: sum(r["state"] == s for r in rows) for s in STATES}
    count["done"] = sum(r["steps_done"] for r in rows) / max(1, sum(r["steps"] for r in rows))
    return count


def status_text(spec: Spec, out: str | os.PathLike, rows: Sequence[dict[str, Any]]) -> str:
    """:func:`status`'s rows as a line of totals and a table by env and method."""
    count = _tally(rows)
    head = (f"ppocma sweep --status: {len(rows)} runs in {spec.path}, in {out}: "
            f"{count['finished'] + count['same']} finished ({count['same']} of them under other names), "
            f"{count['training']} training now, {count['partial']} to resume, "
            f"{count['new'] + count['stale']} not started"
            + "".join(f", {count[s]} {s}" for s in ("damaged", "mismatch") if count[s])
            + f"; {100 * count['done']:.0f}% of the steps done")
    lines = [head, "", "| env | method | runs | finished | training | partial | not started | steps done |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["env"], r["method"]), []).append(r)
    for (env, method), rs in groups.items():
        n = _tally(rs)
        cells = (n["finished"] + n["same"], n["training"], n["partial"], n["new"] + n["stale"])
        lines.append(f"| {env} | {method} | {len(rs)} | " + " | ".join(map(str, cells))
                     + f" | {100 * n['done']:.0f}% |")
    bad = [r for r in rows if r["state"] in ("damaged", "mismatch")]
    lines += [f"{r['name']}: {r['state']}" for r in bad]
    return "\n".join(lines)


def cmd_sweep(args) -> int:
    spec = load_spec(args.spec)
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
    from .argtypes import nonnegative_int, positive_int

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
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_sweep)


__all__ = ["IDENTITY", "Run", "Spec", "SpecError", "add_commands", "coverage", "load_spec", "parse_spec",
           "planned_identity", "read_results", "recorded_identity", "row_dir", "same_runs", "save_results",
           "run_name", "run_state", "start_local_ray", "status", "status_text", "stop_local_ray", "sweep",
           "write_results"]
