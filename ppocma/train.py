"""Long runs on MuJoCo and any other Box-action gymnasium env: ``ppocma train`` and ``evaluate``.

The same :class:`~ppocma.agent.Agent` that draws the quadratic trains Humanoid-v5; this module only
adds what a run of hours needs around :meth:`Agent.iterate`:

    ppocma train --env Humanoid-v5 --method ppo-cma-m --steps 5e6 --N 32000 --minibatch 512 --H 9 \\
                 --seed 0 --out runs/humanoid-cma-0
    ppocma train --out runs/humanoid-cma-0 --resume          # after a kill, or with a larger --steps
    ppocma evaluate runs/humanoid-cma-0 --episodes 10         # deterministic (mean-action) returns
    ppocma-viz plot runs/humanoid-cma-* runs/humanoid-ppo-* --out curves.png   # the curves, in ppocma_viz

A run directory holds

``checkpoint.pt``
    ``torch.save`` of ``{"agent": agent.state_dict(), "env_id": id, "meta": {...}, "sha256": hex}``:
    the networks, optimisers, observation scaler, history buffer (the last H iterations), the
    agent's RNG states, the config, and in ``meta`` the run id, method and thread count, the env's
    RNG state and the accumulated wall time; ``sha256`` is :func:`payload_sha256` of the rest,
    verified on every load.  It is written after every iteration atomically (a temporary file, then
    a rename) and reads back with ``torch.load(..., weights_only=True)``.  Checkpoints of format 1
    (before run ids and checksums) still load and resume, unverified.
``progress.csv``
    One row per iteration: iteration, total_steps, mean_return, median_return, policy_std,
    critic_loss, wall_time (seconds of training, summed over resumed segments) and cpu_time (CPU
    seconds of the training process's threads and of its collection workers, summed the same way;
    NaN in a run begun before this column existed).  Logs without cpu_time still read.
``run.json``
    The run id, command, config, env id, seed, thread count, commit, date and machine; resumes are
    appended to it.
``train.lock``
    While a run trains: the ``flock`` that keeps a second writer out (:mod:`ppocma.rundir`).

A resume refuses a checkpoint whose run id, env or method differ from ``run.json``'s (one copied
from another run), one whose checksum does not match, and one with NaN or inf weights, naming what
is wrong and changing nothing.

Resume after a kill loses no iteration and logs none twice: each iteration's row is appended (and
fsync'ed) *before* its checkpoint is renamed into place, so after a kill the log holds at most one
row past the checkpoint (or a torn last line); ``--resume`` drops exactly those and continues from
the checkpoint.  The agent is deterministic on the CPU for a given torch thread count and RNG
states, and every iteration starts from a reset of the env, whose RNG state is saved too; so a
resumed run repeats the uninterrupted run's log row for row (tested).  The thread count is part of
the run: a resume uses the run's, and refuses ``--threads`` with another (with another count the
floating-point sums, and so the rows, differ).

Without ``--N``/``--minibatch``/``--H``/``--eps`` a run uses the paper's best settings for the
Roboschool suite (PPO-CMA: N = 8000, minibatch 512, H = 9; PPO: N = 2000, minibatch 128,
epsilon = 0.005), with K = 100, Adam lr 3e-4 (paper's table) and action repeat 2 (appendix).
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import platform
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from . import argtypes as T
from . import rundir
from .fileio import atomic_path, check_writable, describe_os_error

CHECKPOINT = rundir.CHECKPOINT
PROGRESS = rundir.PROGRESS
RUN_JSON = rundir.RUN_JSON
RUN_FORMAT = 2
"""Format of ``run.json`` and ``checkpoint.pt`` (2: with run id, threads and the payload's SHA-256)."""
LEGACY_FORMATS = (1,)
"""Older checkpoint formats that still load (no checksum to verify)."""
CSV_COLUMNS = ("iteration", "total_steps", "mean_return", "median_return", "policy_std", "critic_loss",
               "wall_time", "cpu_time")
LEGACY_CSV_COLUMNS = CSV_COLUMNS[:-1]
"""The header of logs written before ``cpu_time``: they read with ``cpu_time`` NaN, and a resume
rewrites them with the full header."""
TIME_COLUMNS = ("wall_time", "cpu_time")
"""The columns that depend on the machine and its load, not on what was trained."""


class CheckpointError(ValueError):
    """A run directory is missing, corrupt or incompatible; the message names the path."""


# --- settings -------------------------------------------------------------------------------------

def paper_settings(method: str) -> dict[str, Any]:
    """The paper's settings for a method on the control suite (Sec. 6, appendix, Fig. 4's best cells).

    PPO-CMA (and the other separate-network presets): N = 8000, minibatch 512, H = 9 where the
    preset keeps a history at all (``ablation-no-mirror-no-history`` is H = 1 by definition).
    PPO: N = 2000, minibatch 128, epsilon = 0.005, and mean-centred advantages (the paper does not
    say; the authors' code does not centre, but uncentred PPO's variance runs away on tasks with
    skewed returns, see :attr:`ppocma.config.Config.center_advantages`).  Every method: K = 100,
    action repeat 2, Adam lr 3e-4 (the paper's table; the authors' code uses 5e-4).
    """
    from .config import preset

    base = preset(method)  # validates the name
    out: dict[str, Any] = dict(minibatch_steps=100, action_repeat=2, learning_rate=3e-4)
    if base.ppo_clip:
        out.update(iteration_budget=2000, minibatch_size=128, clip_eps=0.005, center_advantages=True)
    else:
        out.update(iteration_budget=8000, minibatch_size=512)
        if base.keeps_history:  # Table 1's "no evolution path" stays H = 1
            out["history_len"] = 9
    return out


# ``ppocma train`` options that name the run or drive the process rather than set a hyperparameter
RUN_OPTIONS = frozenset({"help", "env", "method", "steps", "seed", "out", "resume", "quiet", "threads"})

# options that only some methods take, with the test on the method's preset that says which
_METHOD_SPECIFIC: dict[str, Callable[[Any], bool]] = {
    "H": lambda c: c.keeps_history,                            # only a separate variance net keeps history;
                                                               # the "no history" ablation is H = 1 by name
    "eps": lambda c: c.ppo_clip,                               # PPO's clip range
    "center_advantages": lambda c: c.advantages == "none",     # signed advantages only (Config's check)
}


def train_options() -> dict[str, argparse.Action]:
    """The hyperparameter options of ``ppocma train`` (N, minibatch, H, K, eps, lr, ...), by dest,
    read from its argparse parser; everything but :data:`RUN_OPTIONS`."""
    parser = argparse.ArgumentParser(add_help=False)
    add_commands(parser.add_subparsers())
    train = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices["train"]
    return {a.dest: a for a in train._actions if a.dest not in RUN_OPTIONS}


def method_options(method: str) -> frozenset[str]:
    """The ``ppocma train`` options that apply to ``method``, the one place that says so.

    Every hyperparameter option of :func:`train_options` applies to every method except H (methods
    with a separate variance network and history, so not PPO, PG or the no-history ablations), eps
    (PPO only) and center_advantages (signed-advantage methods, PG and PPO); an outside baseline
    (``sb3-ppo``) takes the options :mod:`ppocma.baselines` maps for it.  ``ppocma sweep``
    crosses a grid key only with the methods it applies to.  Unknown methods raise ``ValueError``.
    """
    from . import baselines
    from .config import preset

    if method in baselines.METHODS:  # an outside baseline takes the options it maps (ppocma.baselines)
        return baselines.method_options(method) & frozenset(train_options())
    base = preset(method)  # validates the name
    return frozenset(o for o in train_options() if o not in _METHOD_SPECIFIC or _METHOD_SPECIFIC[o](base))


def training_config(method: str, **overrides: Any):
    """:func:`~ppocma.config.preset` with :func:`paper_settings` under the given overrides."""
    from .config import preset

    return preset(method, **{**paper_settings(method), **overrides})


# --- small file helpers ---------------------------------------------------------------------------

def _atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename it over ``path``."""
    with atomic_path(path, durable=True) as tmp:
        tmp.write_bytes(data)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": obj.tolist(), "dtype": str(obj.dtype)}
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _unjson(obj: Any) -> Any:
    if isinstance(obj, dict):
        if "__ndarray__" in obj:
            return np.asarray(obj["__ndarray__"], dtype=obj["dtype"])
        return {k: _unjson(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_unjson(v) for v in obj]
    return obj


def env_rng_state(env) -> str:
    """The env's NumPy RNG state (``env.unwrapped.np_random``) as a JSON string (weights_only-safe)."""
    return json.dumps(_jsonable(env.unwrapped.np_random.bit_generator.state))


def set_env_rng_state(env, state: str) -> None:
    """Restore :func:`env_rng_state` output."""
    s = _unjson(json.loads(state))
    rng = env.unwrapped.np_random
    if rng.bit_generator.state["bit_generator"] != s.get("bit_generator"):
        raise ValueError(f"the env's RNG is a {rng.bit_generator.state['bit_generator']}, "
                         f"the checkpoint's a {s.get('bit_generator')}")
    rng.bit_generator.state = s


def _commit() -> str:
    """``git rev-parse HEAD`` of the checkout ppocma runs from (with ``-dirty`` if it has changes)."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10).stdout.strip()
        if not head:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def machine() -> dict[str, Any]:
    """What ran it: ``uname -a``'s fields, cores, the CPU's model, PyTorch's CPU capability and
    :func:`ppocma.numerics.fingerprint` (which floating-point kernels ran: a run repeats bit for
    bit only where it is the same), and library versions."""
    import gymnasium
    import torch

    from .numerics import cpu_model, fingerprint

    u = platform.uname()
    info = {"uname": " ".join([u.system, u.node, u.release, u.version, u.machine]), "cores": os.cpu_count(),
            "cpu": cpu_model(), "cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
            "numerics": fingerprint(),
            "python": platform.python_version(), "torch": str(torch.__version__),
            "gymnasium": str(gymnasium.__version__),
            "torch_threads": torch.get_num_threads()}
    try:
        import mujoco

        info["mujoco"] = mujoco.__version__
    except ImportError:  # pragma: no cover
        pass
    return info


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


# --- the progress log -------------------------------------------------------------------------------

def read_progress(path: str | os.PathLike, strict: bool = False) -> list[dict[str, float]]:
    """Rows of a ``progress.csv`` as dicts of floats (``iteration``/``total_steps`` as ints).

    A torn last line (a kill while it was written) is skipped unless ``strict``; any other
    malformed row raises :class:`CheckpointError` naming the file and the line.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read the progress log ({exc}); expected a CSV written by "
                              "`ppocma train`") from exc
    lines = text.splitlines(keepends=True)
    header = lines[0].strip().split(",") if lines else []
    if header not in (list(CSV_COLUMNS), list(LEGACY_CSV_COLUMNS)):
        raise CheckpointError(f"{path}: not a ppocma progress log; expected the header {','.join(CSV_COLUMNS)}")
    columns = tuple(header)
    rows = []
    for k, line in enumerate(lines[1:], start=2):
        torn = not line.endswith("\n")
        parts = line.strip().split(",")
        try:
            if len(parts) != len(columns):
                raise ValueError(f"{len(parts)} fields")
            row = {c: float(v) for c, v in zip(columns, parts)}
        except ValueError as exc:
            if torn and k == len(lines) and not strict:
                break
            raise CheckpointError(f"{path}, line {k}: malformed row {line.strip()!r} ({exc}); expected "
                                  f"{len(columns)} numbers") from None
        if torn and k == len(lines) and not strict:
            break  # complete-looking but unterminated: the write may have been cut inside a number
        row["iteration"], row["total_steps"] = int(row["iteration"]), int(row["total_steps"])
        row.setdefault("cpu_time", math.nan)
        rows.append(row)
    return rows


def without_times(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rows`` of a progress log without :data:`TIME_COLUMNS`: what two runs of the same settings on
    the same machine share to the bit, whatever the load (a resumed run and an uninterrupted one, a
    retrained run and the one it replaces)."""
    return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in rows]


def _format_row(row: dict[str, Any]) -> str:
    return ",".join(repr(int(row[c])) if c in ("iteration", "total_steps") else repr(float(row[c]))
                    for c in CSV_COLUMNS) + "\n"


class RunClock:
    """The two times a run's ``progress.csv`` adds up over its segments: ``wall_time`` (seconds) and
    ``cpu_time`` (CPU seconds of this process's threads and of the child processes passed to
    :meth:`read`, the collection workers; a worker that has exited keeps its last reading).  CPU time
    does not grow while a run waits for a core, so it prices a run on a loaded machine where the wall
    time does not.  ``wall0``/``cpu0`` are what earlier segments took (``cpu0`` NaN: unknown, for a
    run begun before ``cpu_time`` was logged, and then every reading is NaN)."""

    def __init__(self, wall0: float = 0.0, cpu0: float = 0.0):
        self.wall0, self.cpu0 = float(wall0), float(cpu0)
        self._wall, self._cpu = time.perf_counter(), time.process_time()
        self._children: dict[int, float] = {}

    def read(self, pids: Sequence[int] = ()) -> tuple[float, float]:
        """``(wall_time, cpu_time)`` now, each summed over the run's segments."""
        import psutil

        for pid in pids:
            try:
                t = psutil.Process(pid).cpu_times()
            except psutil.Error:  # exited: its last reading stays counted
                continue
            self._children[pid] = t.user + t.system
        cpu = time.process_time() - self._cpu + sum(self._children.values())
        return self.wall0 + (time.perf_counter() - self._wall), self.cpu0 + cpu


class ProgressLog:
    """``progress.csv``: appended and fsync'ed once per iteration.

    ``keep`` are the rows a resumed run keeps; if the file holds anything else (a row past the
    checkpoint, a torn line), the first :meth:`append` rewrites it atomically, so that nothing is
    changed on disk before the first resumed iteration has finished.
    """

    def __init__(self, path: Path, keep: list[dict[str, Any]] | None = None, fresh: bool = False):
        self.path = path
        self.keep = list(keep or [])
        if fresh:
            self._rewrite = True
        else:
            expected = "".join([",".join(CSV_COLUMNS) + "\n"] + [_format_row(r) for r in self.keep])
            self._rewrite = path.read_text() != expected

    def append(self, row: dict[str, Any]) -> None:
        if self._rewrite:
            text = ",".join(CSV_COLUMNS) + "\n" + "".join(_format_row(r) for r in self.keep) + _format_row(row)
            _atomic_write(self.path, text.encode())
            self._rewrite = False
        else:
            with open(self.path, "a") as fh:
                fh.write(_format_row(row))
                fh.flush()
                os.fsync(fh.fileno())
        self.keep.append(row)


# --- checkpoints ------------------------------------------------------------------------------------

def payload_sha256(payload: Any) -> str:
    """SHA-256 of a checkpoint's payload (``{"agent", "env_id", "meta"}``), independent of pickling.

    It hashes the nested structure itself: dict keys in sorted order, every value's type, and each
    tensor's dtype, shape and raw bytes; so it is the same for the object written and the object read
    back, and a flipped byte anywhere in the file's tensors or metadata changes it (or the file no
    longer loads at all).
    """
    import hashlib

    h = hashlib.sha256()
    _feed(h, payload)
    return h.hexdigest()


def _feed(h, obj: Any) -> None:
    import torch

    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        if t.numel():
            h.update(t.reshape(-1).view(torch.uint8).numpy().data)
    elif isinstance(obj, dict):
        h.update(f"D{len(obj)}".encode())
        for k in sorted(obj, key=lambda k: (type(k).__name__, repr(k))):
            _feed(h, k)
            _feed(h, obj[k])
    elif isinstance(obj, (list, tuple)):
        h.update(f"{type(obj).__name__[0]}{len(obj)}".encode())
        for v in obj:
            _feed(h, v)
    elif isinstance(obj, str):
        b = obj.encode("utf-8", "surrogatepass")
        h.update(f"S{len(b)}:".encode() + b)
    elif isinstance(obj, bool) or obj is None:
        h.update(f"B{obj!r}".encode())
    elif isinstance(obj, int):
        h.update(f"I{obj}".encode())
    elif isinstance(obj, float):
        h.update(f"F{obj.hex()}".encode())
    else:
        h.update(f"O{type(obj).__module__}.{type(obj).__qualname__}{obj!r}".encode())


def save_checkpoint(agent, run_dir: str | os.PathLike, meta: dict[str, Any]) -> Path:
    """Write ``RUN_DIR/checkpoint.pt`` atomically: ``{"agent", "env_id", "meta", "sha256"}``.

    ``meta`` names the run (``run_id``, ``method``, the ``threads`` it trains with, ...); the
    file's ``meta`` adds the format, the env's RNG state, the iteration and the step count, and
    ``sha256`` is :func:`payload_sha256` of the rest, verified by :func:`read_checkpoint`.
    """
    import torch

    run_dir = Path(run_dir)
    env_id = agent.env.spec.id
    payload = {"agent": agent.state_dict(), "env_id": env_id,
               "meta": {"method": agent.config.name, **meta, "format": RUN_FORMAT, "env_rng": env_rng_state(agent.env),
                        "iteration": agent.iteration, "total_steps": agent.total_steps}}
    payload["sha256"] = payload_sha256(payload)
    path = run_dir / CHECKPOINT
    with atomic_path(path, durable=True) as tmp:
        torch.save(payload, tmp)  # straight to the file: Humanoid's H = 9 history is hundreds of MB
    return path


def read_checkpoint(run_dir: str | os.PathLike) -> dict[str, Any]:
    """Load ``RUN_DIR/checkpoint.pt`` with ``weights_only=True``, check its shape and its checksum.

    A checkpoint of format 2 (this version) carries the SHA-256 of its payload, and a mismatch is a
    :class:`CheckpointError`.  A checkpoint of format 1 (before checksums, like the slim Humanoid
    copy shipped in ``book/results/``) still loads, but has no checksum to verify: damage to it
    shows only if it breaks the file's structure.  Raises :class:`CheckpointError` naming the path
    and what was expected; never writes.
    """
    import torch

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise CheckpointError(f"{run_dir}: no such run directory; expected a directory written by "
                              "`ppocma train --out`")
    path = run_dir / CHECKPOINT
    if not path.is_file():
        raise CheckpointError(f"{path}: missing; a run directory written by `ppocma train` holds "
                              f"{CHECKPOINT}, {PROGRESS} and {RUN_JSON}")
    try:
        ck = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # torch raises many kinds for a damaged file
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''}); expected a torch.save file "
                              "written by `ppocma train`") from exc
    if (not isinstance(ck, dict) or not {"agent", "env_id", "meta"} <= set(ck)
            or not isinstance(ck["meta"], dict) or not isinstance(ck["agent"], dict)):
        raise CheckpointError(f"{path}: incompatible checkpoint; expected a dict with 'agent', 'env_id' and "
                              f"'meta' written by `ppocma train` (format {RUN_FORMAT})")
    fmt = ck["meta"].get("format")
    if fmt not in (RUN_FORMAT, *LEGACY_FORMATS):
        raise CheckpointError(f"{path}: checkpoint format {fmt!r} is not a supported format "
                              f"({', '.join(map(str, (*LEGACY_FORMATS, RUN_FORMAT)))})")
    if fmt == RUN_FORMAT:
        stored = ck.get("sha256")
        actual = payload_sha256({k: v for k, v in ck.items() if k != "sha256"})
        if stored != actual:
            raise CheckpointError(
                f"{path}: checksum mismatch, the file is damaged (stored SHA-256 {str(stored)[:16]}..., "
                f"contents {actual[:16]}...); nothing was changed. Restore it from a copy, or start a new run")
    return ck


def check_finite_weights(ck: dict[str, Any], path: Path) -> None:
    """Refuse a checkpoint whose networks or observation scaler hold NaN or inf, naming the tensor."""
    import torch

    state = ck["agent"]
    parts = [(f"policy.{k}", v) for k, v in (state.get("policy") or {}).items()]
    parts += [(f"critic.{k}", v) for k, v in (state.get("critic") or {}).items()]
    parts += [(f"scaler.{k}", v) for k, v in (state.get("scaler") or {}).items()]
    for name, v in parts:
        if isinstance(v, torch.Tensor) and v.is_floating_point() and not bool(torch.isfinite(v).all()):
            bad = int((~torch.isfinite(v)).sum())
            raise CheckpointError(f"{path}: tensor {name} holds {bad} non-finite value(s) (NaN or inf) of "
                                  f"{v.numel()}; a policy with such weights cannot act. Resume from an earlier "
                                  "copy, or start a new run")


def load_agent(run_dir: str | os.PathLike, record: bool = False):
    """Rebuild the :class:`~ppocma.agent.Agent` of a run directory at its last checkpoint.

    The agent continues exactly as the run would have (networks, optimisers, scaler, history and
    RNG states, the env's included).  A missing, corrupt or incompatible directory, a checksum
    mismatch, and NaN or inf in a network's or the scaler's tensors (:func:`check_finite_weights`)
    raise :class:`CheckpointError` naming the path (and the tensor) and what was expected; the
    directory is never modified.  ``evaluate``, the viewer's playback and ``--resume`` all load here.
    """
    from .agent import Agent
    from .config import Config

    from .baselines import METHODS

    path = Path(run_dir) / CHECKPOINT
    ck = read_checkpoint(run_dir)
    if ck["meta"].get("method") in METHODS:
        raise CheckpointError(f"{path}: an {ck['meta']['method']} run, not one of ppocma's agents; "
                              "`ppocma evaluate` reads it, and ppocma.baselines.sb3.load_model loads it")
    check_finite_weights(ck, path)
    state = ck["agent"]
    try:
        config = Config.from_dict(state["config"])
        seed = int(state["seed"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: incompatible checkpoint, its agent config does not load ({exc}); "
                              "expected one written by this version of `ppocma train`") from exc
    try:
        agent = Agent(str(ck["env_id"]), config, seed=seed, record=record, workers=int(state.get("workers", 1)))
    except ValueError as exc:
        raise CheckpointError(f"{path}: cannot rebuild its environment {ck['env_id']!r}: {exc}") from exc
    try:
        agent.load_state_dict(state)
        set_env_rng_state(agent.env, ck["meta"]["env_rng"])
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
        raise CheckpointError(f"{path}: incompatible checkpoint ({type(exc).__name__}: {exc}); expected "
                              "one written by this version of `ppocma train`") from exc
    return agent


def _tensor_bytes(obj) -> int:
    """Bytes of the tensors and arrays in a nest of dicts, lists and tuples."""
    if isinstance(obj, dict):
        return sum(_tensor_bytes(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(_tensor_bytes(v) for v in obj)
    return int(getattr(obj, "nbytes", 0) or 0)


def slim_copy(run_dir: str | os.PathLike, dest: str | os.PathLike) -> Path:
    """Copy a run directory without the history buffer in its checkpoint, for shipping with the book.

    The H stored iterations of observations are most of a checkpoint (about 110 MB for Humanoid-v5
    at N = 32000, H = 9, with the lean history's positive-weight rows); without them it is a few MB
    (the meta records ``history_dropped``, the iterations, and ``history_dropped_bytes``, their
    tensors' size) and still plays, evaluates and loads with
    :func:`load_agent`.  It cannot be resumed (``--resume`` refuses it): the variance network's next
    iterations would train on less history than the original run's.  ``dest`` must be new or empty.
    """
    import torch

    src, dest = Path(run_dir), Path(dest)
    ck = read_checkpoint(src)
    rows = read_progress(src / PROGRESS)
    _refuse_existing(dest)
    history = ck["agent"].get("history", [])
    ck["agent"] = {**ck["agent"], "history": []}
    before = ck["meta"] if ck["meta"].get("slim") else {}  # a slim copy of a slim copy keeps what was dropped
    ck["meta"] = {**ck["meta"], "slim": True, "history_dropped": before.get("history_dropped", 0) + len(history),
                  "history_dropped_bytes": before.get("history_dropped_bytes", 0) + _tensor_bytes(history),
                  "format": ck["meta"].get("format", RUN_FORMAT) if before else RUN_FORMAT}
    ck.pop("sha256", None)
    ck["sha256"] = payload_sha256(ck)
    dest.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save(ck, buf)
    _atomic_write(dest / CHECKPOINT, buf.getvalue())
    _atomic_write(dest / PROGRESS, ("".join([",".join(CSV_COLUMNS) + "\n"] + [_format_row(r) for r in rows])).encode())
    if (src / RUN_JSON).is_file():
        _atomic_write(dest / RUN_JSON, (src / RUN_JSON).read_bytes())
    return dest


def read_run(run_dir: str | os.PathLike) -> dict[str, Any]:
    """``run.json`` and ``progress.csv`` of a run as ``{"run": dict, "rows": list, "columns": {name: array}}``.

    What :func:`ppocma_viz.curves.learning_curves` reads; it needs no checkpoint.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise CheckpointError(f"{run_dir}: no such run directory; expected one written by `ppocma train --out`")
    rows = read_progress(run_dir / PROGRESS)
    info: dict[str, Any] = {}
    if (run_dir / RUN_JSON).is_file():
        try:
            info = json.loads((run_dir / RUN_JSON).read_text())
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"{run_dir / RUN_JSON}: not readable JSON ({exc})") from exc
    columns = {c: np.array([r[c] for r in rows], dtype=np.float64) for c in CSV_COLUMNS}
    return {"run": info, "rows": rows, "columns": columns, "path": str(run_dir)}


def row_at(rows: list[dict[str, float]], steps: float) -> dict[str, float] | None:
    """The logged row of the iteration in which a run reached ``steps`` simulator steps (the first
    whose ``total_steps`` is at least ``steps``), or None if the run has not got there.

    "The mean return at 1M steps" in the benchmarks and the book is ``row_at(rows, 1e6)["mean_return"]``.
    """
    return next((r for r in rows if r["total_steps"] >= steps), None)


def comparison_window(run_dirs: Sequence[str | os.PathLike]) -> int:
    """The window of :func:`mean_return_at` for comparing these runs: the largest N (``iteration_budget``)
    among those of ours (an outside baseline's rollout is not an N of ours); 0 if there are none."""
    from .baselines import METHODS

    infos = [read_run(p)["run"] for p in run_dirs]
    return max((int(i["config"]["iteration_budget"]) for i in infos if i.get("method") not in METHODS), default=0)


def mean_return_at(rows: list[dict[str, float]], steps: float, window: float = 0) -> float | None:
    """A run's mean return at ``steps`` simulator steps, over a window of ``window`` steps: the mean of
    ``mean_return`` over the rows logged in the last ``window`` steps up to and including the row of
    the iteration that reached ``steps`` (:func:`row_at`); ``window=0`` is that row alone.  None if
    the run has not got there.

    Methods log rows over different spans: an iteration of N steps for ours (PPO at N 2000, PPO-CMA-m
    at 8000 on the suite), a 512-step rollout for SB3's PPO on Humanoid.  One row of a short span
    holds few episodes, so its return is noisier than a long one's.  Comparing methods at the same
    ``window`` (the largest N among them) gives each about as many simulator steps of episodes.  The
    rows are weighted alike, not by their episodes (the log does not count them).
    """
    last = row_at(rows, steps)
    if last is None:
        return None
    lo = last["total_steps"] - window
    return float(np.mean([r["mean_return"] for r in rows
                          if r is last or lo < r["total_steps"] <= last["total_steps"]]))


def returns_at(run_dirs: Sequence[str | os.PathLike], steps: float, window: float = 0) -> np.ndarray:
    """Each run's :func:`mean_return_at` ``steps`` over ``window`` steps, for the runs that got there."""
    vals = [mean_return_at(read_run(p)["rows"], steps, window) for p in run_dirs]
    return np.array([v for v in vals if v is not None])


# --- the training loop ------------------------------------------------------------------------------

def _existing_run(out: Path) -> bool:
    """True when ``out`` holds something a new run must not overwrite (a run stopped before its
    first checkpoint, a stale lock and leftover temporaries do not count; see :mod:`ppocma.rundir`)."""
    return rundir.state(out) not in ("none", "stuck")


class RunWriteError(CheckpointError):
    """Writing the run directory failed (a full disk, a read-only folder); the message says what was kept."""


def _note(text: str) -> None:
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

    The process holds the directory's lock (:class:`ppocma.rundir.RunLock`) throughout, so a second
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
            _refuse_existing(out)
        if env_id is None or config is None or steps is None:
            raise ValueError("a new run needs env_id, config and steps")
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    saved_threads = torch.get_num_threads()
    try:
        with rundir.RunLock(out):
            return _train_locked(out, env_id, config, seed, steps, resume, progress, command, callback, threads,
                                 workers)
    finally:
        torch.set_num_threads(saved_threads)
        if created and not any(out.iterdir()):
            out.rmdir()


def _train_locked(out, env_id, config, seed, steps, resume, progress, command, callback, threads, workers):
    import torch
    from tqdm.auto import tqdm

    from .agent import Agent
    from .config import Config
    from .rollouts import NonFiniteError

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
        _note(f"{out} has no checkpoint yet (the run stopped in its first iteration, so nothing was lost); "
              "starting it over from its run.json")
        resume = False
    if resume:
        ck = read_checkpoint(out)
        if ck["meta"].get("slim"):
            raise CheckpointError(f"{out / CHECKPOINT}: a slim copy without the history buffer (ppocma.train."
                                  "slim_copy) cannot be resumed; resume the original run directory")
        info = _read_info(out, required=True)
        _check_belongs(out, ck, info)
        run_threads = _run_threads(info, ck["meta"])
        if threads is not None and threads != run_threads:
            raise ValueError(f"{out}: --threads {threads} differs from the run's {run_threads}; the thread count "
                             "is part of the run (another count changes the floating-point sums, and the log "
                             "would no longer repeat the uninterrupted run's). Leave --threads out")
        torch.set_num_threads(run_threads)
        agent = load_agent(out)
        if ck["meta"].get("run_id") is None and info.get("run_id") is None:
            _note(f"{out}: a run of format {ck['meta'].get('format')} without a run id; only its env and method "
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
        _remove_temporaries(out)
        log = ProgressLog(out / PROGRESS, keep=keep)
        wall0 = float(meta.get("wall_time", keep[-1]["wall_time"] if keep else 0.0))
        cpu0 = float(meta.get("cpu_time", keep[-1]["cpu_time"] if keep else math.nan))  # NaN: begun before it
        # This resume's provenance rides in each checkpoint's meta until run.json holds it, so a kill
        # between the two writes (or during run.json's) loses nothing: the next resume adds it.
        logged = info.setdefault("resumes", [])
        pending = [n for n in meta.get("resume_notes", []) if n not in logged]
        note = {"command": command, "date": _now(), "from_iteration": agent.iteration, "steps": int(steps),
                "threads": run_threads, "commit": _commit(), "machine": machine()}
        meta["resume_notes"] = pending + [json.loads(json.dumps(note))]  # plain types: weights_only reads them
        meta["threads"] = run_threads
    else:
        if int(steps) < 1:
            raise ValueError(f"steps must be a positive number of simulator steps, got {steps!r}")
        threads = torch.get_num_threads() if threads is None else threads
        torch.set_num_threads(threads)
        seed = 0 if seed is None else int(seed)
        agent = Agent(env_id, config, seed=seed, workers=1 if workers is None else workers)  # raises for
        # unknown ids, non-Box action spaces and a bad W
        if getattr(agent.env, "spec", None) is None:
            raise ValueError(f"env {env_id!r} has no registered spec; train runs need a gymnasium id")
        state = rundir.state(out)
        if state == "stuck":
            removed = rundir.remove_stuck(out)
            if removed and run_id is None:
                _note(f"{out} held a run stopped before its first checkpoint ({', '.join(removed)}); removed, "
                      "starting anew")
        elif state != "none":
            _refuse_existing(out)
        _remove_temporaries(out)
        run_id = run_id or rundir.new_run_id()
        info = {"format": RUN_FORMAT, "run_id": run_id, "command": command, "env_id": agent.env.spec.id,
                "method": config.name, "seed": int(seed), "workers": agent.workers, "steps": int(steps),
                "threads": int(threads),
                "config": config.to_dict(), "commit": _commit(), "date": _now(), "machine": machine(),
                "resumes": []}
        _atomic_write(out / RUN_JSON, (json.dumps(info, indent=2) + "\n").encode())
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
                save_checkpoint(agent, out, meta)
                if meta.get("resume_notes"):
                    info["resumes"].extend(meta["resume_notes"])
                    _atomic_write(out / RUN_JSON, (json.dumps(info, indent=2) + "\n").encode())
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
            _raise_swallowed_interrupt()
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
        _note(f"removed {count} temporary file(s) ({size / 1e6:.1f} MB) left in {out} by an interrupted write")


def run_episodes(env_id: str, act: Callable[[np.ndarray], np.ndarray], episodes: int = 10, seed: int = 1000,
                 action_repeat: int = 1) -> dict[str, np.ndarray]:
    """``episodes`` episodes of ``act(obs) -> action`` in a fresh env of ``env_id``, per episode:
    ``{"returns": undiscounted return, "lengths": simulator steps, "distance": metres the body moved
    forward}``.

    ``distance`` is the env's ``info["x_position"]`` at the episode's end less at its reset (the
    MuJoCo locomotion tasks report it: Hopper, Walker2d, HalfCheetah, Ant, Humanoid...); NaN for an
    env that does not (the pendulums, Reacher).  It tells a hopper that hops from one that stands:
    both can return about 1000 on Hopper-v5.  Episode k starts from ``reset(seed=seed + k)``; each
    action is repeated ``action_repeat`` times (as in training).  The one evaluation loop of our
    agents and of the outside baselines.
    """
    from .agent import make_env

    if int(episodes) < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    env = make_env(env_id)
    returns, lengths, distance = [], [], []
    try:
        for k in range(int(episodes)):
            obs, info = env.reset(seed=int(seed) + k)
            start = info.get("x_position")
            total, steps, done = 0.0, 0, False
            while not done:
                action = act(obs)
                for _ in range(int(action_repeat)):
                    obs, r, terminated, truncated, info = env.step(action)
                    total += float(r)
                    steps += 1
                    done = bool(terminated or truncated)
                    if done:
                        break
            returns.append(total)
            lengths.append(steps)
            end = info.get("x_position")
            distance.append(float(end) - float(start) if start is not None and end is not None else math.nan)
    finally:
        env.close()
    return {"returns": np.asarray(returns), "lengths": np.asarray(lengths), "distance": np.asarray(distance)}


def episode_returns(env_id: str, act: Callable[[np.ndarray], np.ndarray], episodes: int = 10, seed: int = 1000,
                    action_repeat: int = 1) -> np.ndarray:
    """Undiscounted returns of ``episodes`` episodes of ``act(obs) -> action`` (:func:`run_episodes`)."""
    return run_episodes(env_id, act, episodes, seed, action_repeat)["returns"]


def evaluation_doc(run_dir, env_id: str, method: str, iteration: int, total_steps: int,
                   stats: dict[str, np.ndarray]) -> dict[str, Any]:
    """What ``ppocma evaluate`` prints (``--json``): the run, and per episode its return, length and
    distance (None where the env reports no x position)."""
    returns = stats["returns"]
    return {"run_dir": str(run_dir), "env_id": env_id, "method": method, "iteration": int(iteration),
            "total_steps": int(total_steps), "episodes": int(returns.size), "returns": returns.tolist(),
            "lengths": [int(n) for n in stats["lengths"]],
            "distances": [None if math.isnan(d) else float(d) for d in stats["distance"]],
            "mean": float(returns.mean()), "std": float(returns.std())}


def evaluate(agent, episodes: int = 10, seed: int = 1000) -> np.ndarray:
    """Undiscounted returns of ``episodes`` deterministic episodes (the policy mean, clipped).

    A fresh env of the agent's id (the agent's own env and its RNG are untouched); episode k starts
    from ``reset(seed=seed + k)``; actions repeat ``config.action_repeat`` times as in training.
    """
    return episode_returns(agent.env.spec.id, deterministic_act(agent), episodes, seed, agent.config.action_repeat)


def deterministic_act(agent) -> Callable[[np.ndarray], np.ndarray]:
    """``obs -> action`` of the policy mean (clipped), for :func:`run_episodes`: what ``ppocma evaluate`` plays."""
    return lambda obs: agent.act(np.asarray(obs, dtype=np.float64), deterministic=True)


# --- the command line -------------------------------------------------------------------------------

def _steps(text: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of steps like 1e6 or 250000, got {text!r}") from None
    if not math.isfinite(value) or value < 1 or value != int(value):
        raise argparse.ArgumentTypeError(f"expected a positive whole number of steps, got {text!r}")
    if value > 1e12:
        raise argparse.ArgumentTypeError(f"expected at most 1e12 steps, got {text!r} (more would not finish: "
                                         "the simulator runs thousands of steps a second)")
    return int(value)


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


_OVERRIDES = {  # CLI option -> Config field
    "N": "iteration_budget", "minibatch": "minibatch_size", "H": "history_len", "K": "minibatch_steps",
    "eps": "clip_eps", "lr": "learning_rate", "entropy": "entropy_weight", "action_repeat": "action_repeat",
    "gamma": "gamma", "gae_lambda": "gae_lambda", "center_advantages": "center_advantages",
    "network": "network", "obs_scaler": "obs_scaler",
}


def given_overrides(args) -> dict[str, Any]:
    """The :class:`~ppocma.config.Config` fields that ``ppocma train``'s parsed ``args`` set (the rest keep
    :func:`paper_settings`); a new run's config is ``training_config(method, **given_overrides(args))``."""
    return {field: getattr(args, opt) for opt, field in _OVERRIDES.items() if getattr(args, opt) is not None}


def _command(args) -> list[str]:
    """The ``ppocma train`` command line equivalent to the parsed ``args`` (for run.json)."""
    cmd = ["ppocma", "train"]
    for opt in ("env", "method", "steps", *_OVERRIDES, "seed", "workers"):
        value = getattr(args, opt)
        if isinstance(value, bool):
            cmd.append(("--" if value else "--no-") + opt.replace("_", "-"))
        elif value is not None:
            cmd += ["--" + opt.replace("_", "-"), str(value)]
    cmd += ["--out", str(args.out)] + (["--resume"] if args.resume else [])
    return cmd


def _refuse_existing(out: Path) -> None:
    rundir.refuse_if_busy(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; expected a new or empty directory")
    if _existing_run(out):
        what = "a run" if (out / CHECKPOINT).exists() or (out / PROGRESS).exists() else "files"
        raise ValueError(f"--out {out} already holds {what}; pass --resume to continue it, or choose a new "
                         "or empty directory")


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


def _raise_swallowed_interrupt() -> None:
    """At a safe point of the training loop: re-raise a Ctrl-C that a finalizer swallowed."""
    if _interrupt_pending:
        raise KeyboardInterrupt


class _RememberCtrlC:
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


def cmd_train(args) -> int:
    try:
        with _RememberCtrlC():
            return _cmd_train(args)
    except KeyboardInterrupt:
        if args.out is not None and rundir.state(Path(args.out)) == "run":
            print(f"ppocma train: interrupted; `ppocma train --out {args.out} --resume` continues from the last "
                  "checkpoint", file=sys.stderr)
        else:
            print("ppocma train: interrupted before the run's first checkpoint; nothing was kept (the same "
                  "command starts it again)", file=sys.stderr)
        return 130


def _run_method(run_dir: str | os.PathLike) -> str | None:
    """The ``method`` in a run directory's run.json (None if unreadable), without loading anything."""
    try:
        return json.loads((Path(run_dir) / RUN_JSON).read_text()).get("method")
    except (OSError, ValueError, AttributeError):
        return None


def _baseline(args) -> bool:
    """Whether this ``ppocma train`` is for an outside baseline (``ppocma.baselines``: ``sb3-ppo``)."""
    from .baselines import METHODS

    run_method = _run_method(args.out) if args.resume else None
    if run_method is not None and args.method is not None and args.method != run_method:
        raise ValueError(f"{args.out}: --resume continues the run as it was started; --method {args.method} "
                         f"differs from the run's {run_method}")
    return (args.method or run_method) in METHODS


def _sb3():
    """:mod:`ppocma.baselines.sb3`, the one place ppocma imports Stable-Baselines3."""
    try:
        from .baselines import sb3
    except ModuleNotFoundError as exc:
        if exc.name != "stable_baselines3":
            raise
        raise ValueError("method sb3-ppo needs Stable-Baselines3, the optional extra `baselines`: "
                         "pip install 'ppocma[baselines]' (stable-baselines3==2.9.2)") from None
    return sb3


def _cmd_train(args) -> int:
    if _baseline(args):
        return _sb3().cmd_train(args)
    given = given_overrides(args)
    out = Path(args.out)
    if args.resume:
        from .config import Config

        config = None
        if given or args.method is not None:
            ck = read_checkpoint(out)
            base = Config.from_dict(ck["agent"]["config"])
            if args.method is not None and args.method != base.name:
                raise ValueError(f"{out}: --resume continues the run as it was started; --method "
                                 f"{args.method} differs from the run's {base.name}")
            config = base.replace(**given)
        train_run(out, env_id=args.env, config=config, seed=args.seed, steps=args.steps, resume=True,
                  progress=not args.quiet, command=_command(args), threads=args.threads,
                  workers=args.workers)
    else:
        _refuse_existing(out)  # before building anything
        if args.env is None:
            raise ValueError("a new run needs --env (a gymnasium id with a Box action space, e.g. Humanoid-v5)")
        config = training_config(args.method or "ppo-cma-m", **given)
        _warn_ignored(config, given)
        train_run(out, env_id=args.env, config=config, seed=0 if args.seed is None else args.seed,
                  steps=args.steps or 1_000_000, progress=not args.quiet, command=_command(args),
                  threads=args.threads or 1, workers=args.workers)
    rows = read_progress(out / PROGRESS)
    last = rows[-1] if rows else None
    if last is not None and not args.quiet:
        print(f"{out}: iteration {last['iteration']}, {last['total_steps']} steps, mean return "
              f"{last['mean_return']:.2f}, wall time {last['wall_time']:.1f} s", file=sys.stderr)
    return 0


def _warn_ignored(config, given: dict[str, Any]) -> None:
    """Say so when an option is accepted but has no effect on the method (``--eps`` without clipping)."""
    if "clip_eps" in given and not config.ppo_clip:
        _note(f"warning: --eps {given['clip_eps']} has no effect: {config.name} does not clip (epsilon is PPO's "
              "clip range)")
    if "history_len" in given and not config.separate_networks and given["history_len"] != 1:
        _note(f"warning: --H {given['history_len']} has no effect: {config.name} has no separate variance network")


def cmd_evaluate(args) -> int:
    from .baselines import METHODS

    if _run_method(args.run_dir) in METHODS:
        doc = _sb3().evaluate_doc(args.run_dir, episodes=args.episodes, seed=args.seed)
    else:
        agent = load_agent(args.run_dir)
        stats = run_episodes(agent.env.spec.id, deterministic_act(agent), args.episodes, args.seed,
                             agent.config.action_repeat)
        doc = evaluation_doc(args.run_dir, agent.env.spec.id, agent.config.name, agent.iteration,
                             agent.total_steps, stats)
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"{doc['env_id']} {doc['method']} at iteration {doc['iteration']} ({doc['total_steps']} steps), "
              f"{doc['episodes']} deterministic episodes:")
        for k, (r, n, d) in enumerate(zip(doc["returns"], doc["lengths"], doc["distances"])):
            print(f"  episode {k + 1:3d}  return {r:10.2f}  length {n:5d}"
                  + (f"  moved {d:7.2f} m forward" if d is not None else ""))
        print(f"mean {doc['mean']:.2f}  std {doc['std']:.2f}")
    return 0


def add_commands(subparsers) -> None:
    """Add ``train`` and ``evaluate`` to the ``ppocma`` command line."""
    from .config import NETWORKS, OBS_SCALERS, PRESETS

    t = subparsers.add_parser(
        "train", help="train on a gymnasium env (MuJoCo v5 ...), with a CSV log, checkpoints and --resume",
        description="Train one method on one env, checkpointing every iteration.  Unset options take the "
                    "paper's settings for the method (PPO-CMA: N 8000, minibatch 512, H 9; PPO: N 2000, "
                    "minibatch 128, eps 0.005, centred advantages; K 100, lr 3e-4, action repeat 2).")
    t.add_argument("--env", default=None, help="gymnasium id with a Box action space, e.g. Humanoid-v5")
    t.add_argument("--method", default=None, type=T.nonempty,
                   help=f"one of {', '.join(PRESETS)} (default ppo-cma-m), or "
                   "sb3-ppo: Stable-Baselines3's PPO with rl-zoo3's settings (the optional extra `baselines`; "
                   "it maps --N, --minibatch, --eps, --lr, --entropy, --gamma, --gae-lambda and refuses "
                   "our agent's other options: --H, --K, --action-repeat, --center-advantages, --network, --obs-scaler)")
    t.add_argument("--steps", type=_steps, default=None,
                   help="simulator steps in all, e.g. 5e6 (default 1e6; with --resume: the run's budget)")
    big_n = T.bounded_int(1, T.MAX_TRAIN_N, "an iteration's rollout, and each of the H stored ones, holds N "
                          "observations")
    t.add_argument("--N", type=big_n, default=None, help="N: simulator steps per iteration")
    t.add_argument("--minibatch", type=big_n, default=None, help="minibatch size M")
    t.add_argument("--H", type=T.bounded_int(1, T.MAX_H, "the history buffer keeps H iterations of samples"),
                   default=None, help="H: iterations of history for the variance network")
    t.add_argument("--K", type=T.bounded_int(1, 100_000, "K minibatch steps a phase; more would not finish"),
                   default=None, help="K: minibatch steps per phase (default 100)")
    t.add_argument("--eps", type=_finite, default=None, help="epsilon: PPO's clip range (PPO only)")
    t.add_argument("--lr", type=T.positive_float, default=None, help="Adam learning rate (default 3e-4)")
    t.add_argument("--entropy", type=_finite, default=None, help="entropy bonus weight w (default 0)")
    t.add_argument("--center-advantages", dest="center_advantages", action=argparse.BooleanOptionalAction,
                   default=None, help="mean-centre the advantages (signed-advantage methods; default: on "
                   "for ppo, off otherwise)")
    t.add_argument("--action-repeat", dest="action_repeat", type=T.bounded_int(1, 1000, "a decision would last "
                   "longer than an episode"), default=None,
                   help="simulator steps per decision (default 2)")
    t.add_argument("--gamma", type=_finite, default=None, help="discount (default 0.99)")
    t.add_argument("--gae-lambda", dest="gae_lambda", type=_finite, default=None, help="GAE lambda (default 0.95)")
    t.add_argument("--network", default=None, choices=NETWORKS,
                   help="authors: dense skips, unit-norm init, full pretraining (the authors' code, default); "
                        "plain: the fully connected MLP the paper's text describes")
    t.add_argument("--obs-scaler", dest="obs_scaler", default=None, choices=OBS_SCALERS,
                   help="authors: k <= 1, min(k, 1/(2 rho + 0.001)) (default); paper: min(k, 1/(rho + 0.001)) "
                        "from k = 1/(rho + 0.001)")
    t.add_argument("--seed", type=T.seed, default=None, help=f"seed, 0..{T.MAX_SEED} (default 0)")
    t.add_argument("--out", required=True, help="run directory (must be new or empty unless --resume)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("--threads", type=T.bounded_int(1, T.MAX_THREADS, "torch threads"), default=None,
                   help="torch threads (default 1; part of the run: --resume uses the run's and refuses another)")
    t.add_argument("--workers", type=T.bounded_int(1, T.MAX_THREADS, "collection worker processes"), default=None,
                   help="W processes collecting episodes, each with its own env (default 1; with --resume: the "
                        "run's W). Helps when env.step dominates and cores are free, e.g. Humanoid-v5 with 2 "
                        "free cores; results are deterministic for a given (seed, W)")
    t.set_defaults(func=cmd_train)

    e = subparsers.add_parser("evaluate", help="deterministic returns of a run's latest checkpoint")
    e.add_argument("run_dir")
    e.add_argument("--episodes", type=T.bounded_int(1, 100_000, "more would not finish"), default=10)
    e.add_argument("--seed", type=T.seed, default=1000,
                   help=f"episode k starts from reset(seed + k), 0..{T.MAX_SEED} (default 1000)")
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=cmd_evaluate)


__all__ = ["CheckpointError", "CSV_COLUMNS", "ProgressLog", "RUN_OPTIONS", "RunWriteError", "add_commands",
           "check_finite_weights", "deterministic_act", "evaluate", "load_agent", "method_options", "paper_settings", "payload_sha256",
           "comparison_window", "mean_return_at", "read_checkpoint", "read_progress", "read_run", "returns_at", "row_at", "run_episodes", "save_checkpoint", "slim_copy", "train_options",
           "train_run", "training_config"]
