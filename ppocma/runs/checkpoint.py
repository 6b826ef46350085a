"""A run's ``checkpoint.pt``: write it atomically, read and verify it (run id, checksum, finite
weights), rebuild the agent from it, and make the slim copy that is shipped.

See :mod:`ppocma.runs` for the run directory's files.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from ppocma.runs.progress import CSV_COLUMNS, format_row, read_progress
from ppocma.runs.rundir import CHECKPOINT, PROGRESS, RUN_JSON, CheckpointError, refuse_existing
from ppocma.utils.fileio import atomic_path, atomic_write

RUN_FORMAT = 2
"""Format of ``run.json`` and ``checkpoint.pt`` (2: with run id, threads and the payload's SHA-256)."""


LEGACY_FORMATS = (1,)
"""Older checkpoint formats that still load (no checksum to verify)."""


def jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": obj.tolist(), "dtype": str(obj.dtype)}
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def unjson(obj: Any) -> Any:
    if isinstance(obj, dict):
        if "__ndarray__" in obj:
            return np.asarray(obj["__ndarray__"], dtype=obj["dtype"])
        return {k: unjson(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [unjson(v) for v in obj]
    return obj


def env_rng_state(env) -> str:
    """The env's NumPy RNG state (``env.unwrapped.np_random``) as a JSON string (weights_only-safe)."""
    return json.dumps(jsonable(env.unwrapped.np_random.bit_generator.state))


def set_env_rng_state(env, state: str) -> None:
    """Restore :func:`env_rng_state` output."""
    s = unjson(json.loads(state))
    rng = env.unwrapped.np_random
    if rng.bit_generator.state["bit_generator"] != s.get("bit_generator"):
        raise ValueError(f"the env's RNG is a {rng.bit_generator.state['bit_generator']}, "
                         f"the checkpoint's a {s.get('bit_generator')}")
    rng.bit_generator.state = s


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
        try:
            torch.save(payload, tmp)  # straight to the file: Humanoid's H = 9 history is hundreds of MB
        except RuntimeError as exc:
            raise write_failure(path, exc) from exc
    return path


def write_failure(path: Path, exc: RuntimeError) -> OSError:
    """torch.save's zip writer reports a failed write (a full disk, a quota) as ``RuntimeError``
    ("[enforce fail at inline_container.cc:...] unexpected pos ..."): the ``OSError`` it stands for,
    naming ``path``; ENOSPC when the disk is (nearly) full now, while the partial file is still there."""
    import errno

    first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
    try:
        st = os.statvfs(path.parent)
        full = st.f_bavail * st.f_frsize < 1 << 20
    except OSError:
        full = False
    if full:
        return OSError(errno.ENOSPC, f"torch.save: {first}", str(path))
    return OSError(errno.EIO, f"the write failed (torch.save: {first})", str(path))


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
    verify_checksum(ck, path)
    return ck


def verify_checksum(ck: dict[str, Any], path: Path) -> None:
    """Raise :class:`CheckpointError` when a loaded checkpoint of format 2 does not match its stored
    SHA-256 (:func:`payload_sha256`); format 1 has none to check."""
    if ck["meta"].get("format") != RUN_FORMAT:
        return
    stored = ck.get("sha256")
    actual = payload_sha256({k: v for k, v in ck.items() if k != "sha256"})
    if stored != actual:
        raise CheckpointError(
            f"{path}: checksum mismatch, the file is damaged (stored SHA-256 {str(stored)[:16]}..., "
            f"contents {actual[:16]}...); nothing was changed. Restore it from a copy, or start a new run")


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


def load_agent(run_dir: str | os.PathLike, record: bool = False, threads: int | None = 1):
    """Rebuild the :class:`~ppocma.agent.Agent` of a run directory at its last checkpoint.

    The agent continues exactly as the run would have (networks, optimisers, scaler, history and
    RNG states, the env's included).  A missing, corrupt or incompatible directory, a checksum
    mismatch, and NaN or inf in a network's or the scaler's tensors (:func:`check_finite_weights`)
    raise :class:`CheckpointError` naming the path (and the tensor) and what was expected; the
    directory is never modified.  ``evaluate``, the viewer's playback and ``--resume`` all load here.
    The networks are built without pretraining (the checkpoint replaces their weights), and torch
    runs on ``threads`` intra-op threads (:class:`~ppocma.agent.Agent`'s ``threads``).
    """
    from ppocma.agent import Agent
    from ppocma.baselines import METHODS
    from ppocma.config import Config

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
        agent = Agent(str(ck["env_id"]), config, seed=seed, record=record, workers=int(state.get("workers", 1)),
                      pretrain=False, threads=threads)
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
    refuse_existing(dest)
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
    atomic_write(dest / CHECKPOINT, buf.getvalue())
    atomic_write(dest / PROGRESS, ("".join([",".join(CSV_COLUMNS) + "\n"] + [format_row(r) for r in rows])).encode())
    if (src / RUN_JSON).is_file():
        atomic_write(dest / RUN_JSON, (src / RUN_JSON).read_bytes())
    return dest
