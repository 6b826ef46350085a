"""Data of the kernel-free slider panel: the didactic runs over a grid of settings, precomputed and
quantised into small JavaScript files that a static page loads with plain ``<script>`` tags (so it
also works from ``file://``, with no server and no Python).

    ppocma-viz panel-data --out book/static/panel        # the book's grid (see GRID), 2 processes

Each run is :func:`ppocma.didactic.run_didactic` (the authors' didactic settings with one of N, H or
epsilon changed); what is shipped is read from its records (:mod:`ppocma.records`):

* per iteration, the samples as z-scores of the distribution they were drawn from, quantised to
  int8 (``Z_SCALE``: 1/25.4 of a std, 3% of the 1-std ellipse's radius), ordered positive
  advantages first, then the mirrored negatives, then the other negatives.  A mirrored sample is
  ``2 mu - a`` about that same mean (paper Sec. 5.2), so it is the negated z-score and costs
  nothing to ship;
* the policy mean and log-std (the covariance is diagonal) before the update and after every
  ``step_stride``-th recorded minibatch step, and after the last step of each phase, quantised to
  int16 (``STATE_SCALE``: 1/2000).

The trail of past means is the sequence of the iterations' sampling means, so it needs no field of
its own.  Everything is written in a fixed order with sorted JSON keys, and each run is seeded, so
the same grid and code write the same bytes.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from ppocma.records import PHASE_NAMES, Trace, require_kind
from ppocma.utils import argtypes as T

PANEL_METHODS = ("pg", "pg-pos", "ppo", "ppo-cma", "ppo-cma-m")
"""The methods of the panel, in its menu order."""

METHOD_KEYS: dict[str, tuple[str, ...]] = {
    "pg": ("N", "seed"),
    "pg-pos": ("N", "seed"),
    "ppo": ("N", "epsilon", "seed"),
    "ppo-cma": ("N", "H", "seed"),
    "ppo-cma-m": ("N", "H", "seed"),
}
"""The settings each method is run over: epsilon exists only for PPO, H only for PPO-CMA (a key a
method does not use is not crossed with it)."""

CONFIG_FIELD = {"N": "iteration_budget", "H": "history_len", "epsilon": "clip_eps"}
"""The :class:`ppocma.config.Config` field of each panel key (the paper's names)."""

Z_SCALE = 127 / 5.0
"""int8 units per std of a sample's z-score (|z| up to 5 is kept; beyond is clipped)."""
STATE_SCALE = 2000.0
"""int16 units per unit of the policy mean and of the natural log of its std (|x| up to 16.38)."""
MAX_PROCESSES = 64
"""Runs in parallel: each process is a Python with torch of its own (about 250 MB)."""
LIMITS = {
    "N": (1, T.MAX_DIDACTIC_N, "every sample of every iteration is recorded"),
    "H": (1, T.MAX_H, "the history buffer keeps H iterations of samples"),
    "seed": (0, T.MAX_SEED, "the range NumPy's and torch's generators take"),
    "iterations": (1, T.MAX_ITERATIONS, "each iteration's records stay in memory"),
    "step_stride": (1, 2 * T.MAX_DIDACTIC_K, "a run records at most 2K minibatch steps per iteration"),
    "minibatch_steps": (1, T.MAX_DIDACTIC_K, "the records keep the policy after every minibatch step"),
}
"""The grid's integer settings: (lowest, highest, why the highest), the limits of ``ppocma-viz
figure`` and the viewer (:mod:`ppocma.utils.argtypes`)."""


def _check_int(name: str, value: Any) -> None:
    low, high, why = LIMITS[name]
    if (isinstance(value, bool) or not isinstance(value, (int, float, np.integer)) or not np.isfinite(value)
            or int(value) != value or value < low):
        raise ValueError(f"PanelGrid: {name} must be an integer {low}..{high}, got {value!r}")
    if value > high:
        raise ValueError(f"PanelGrid: {name} = {int(value)} is above its limit {high} ({why})")


@dataclass(frozen=True)
class PanelGrid:
    """The settings the panel offers: every method over N and seed, PPO also over epsilon, PPO-CMA
    also over H; ``iterations`` of each run; every ``step_stride``-th minibatch step is kept."""

    N: tuple[int, ...] = (16, 32, 64, 128, 256)
    H: tuple[int, ...] = (1, 3, 5, 9)
    epsilon: tuple[float, ...] = (0.05, 0.1, 0.2, 0.3)
    seed: tuple[int, ...] = (0, 1, 2)
    methods: tuple[str, ...] = PANEL_METHODS
    iterations: int = 20
    step_stride: int = 5
    overrides: Mapping[str, Any] = field(default_factory=dict)
    """Further :class:`ppocma.config.Config` fields for every run (tests use a smaller K)."""

    def __post_init__(self):
        for name in ("N", "H", "epsilon", "seed"):
            values = getattr(self, name)
            if not values or len(set(values)) != len(values):
                raise ValueError(f"PanelGrid: {name} needs distinct values, got {values!r}")
        unknown = [m for m in self.methods if m not in METHOD_KEYS]
        if unknown or not self.methods:
            raise ValueError(f"PanelGrid: unknown method(s) {unknown or self.methods!r}; "
                             f"choose from {', '.join(PANEL_METHODS)}")
        for name in ("N", "H", "seed"):
            for value in getattr(self, name):
                _check_int(name, value)
        for value in self.epsilon:
            if (isinstance(value, bool) or not isinstance(value, (int, float, np.floating))
                    or not np.isfinite(value) or not 0 < value <= 1):
                raise ValueError(f"PanelGrid: epsilon must be a number > 0 and <= 1 (a clip range), got {value!r}")
        _check_int("iterations", self.iterations)
        _check_int("step_stride", self.step_stride)
        if "minibatch_steps" in self.overrides:
            _check_int("minibatch_steps", self.overrides["minibatch_steps"])
        bad = [k for k in self.overrides if k in CONFIG_FIELD.values()]
        if bad:
            raise ValueError(f"PanelGrid: {bad} are the grid's own keys; set N, H and epsilon instead")

    def settings(self, method: str) -> list[dict[str, Any]]:
        """Every setting ``method`` is run with, as ``{key: value}`` in the keys' order."""
        keys = METHOD_KEYS[method]
        return [dict(zip(keys, combo)) for combo in itertools.product(*(getattr(self, k) for k in keys))]

    def runs(self) -> list[tuple[str, dict[str, Any]]]:
        """Every ``(method, setting)`` of the grid."""
        return [(m, s) for m in self.methods for s in self.settings(m)]


def run_key(setting: Mapping[str, Any]) -> str:
    """The name of a run in the data files, e.g. ``"N=64,H=5,seed=0"`` (epsilon as ``%g``)."""
    return ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in setting.items())


def run_setting(method: str, setting: Mapping[str, Any], iterations: int = 20,
                overrides: Mapping[str, Any] | None = None) -> Trace:
    """One didactic run of ``method`` with the panel's ``setting`` (N, H, epsilon, seed)."""
    from ppocma.didactic import run_didactic

    fields = dict(overrides or {})
    for key, value in setting.items():
        if key != "seed":
            fields[CONFIG_FIELD[key]] = value
    return run_didactic(method, seed=int(setting["seed"]), iterations=iterations, **fields)


def kept_states(phases: np.ndarray, stride: int) -> np.ndarray:
    """Indices into ``step_mean`` (S + 1 states) that the panel keeps: the state before the update,
    every ``stride``-th step and the last step of each phase (so PPO-CMA's switch from the variance
    phase to the mean phase is always shown)."""
    S = int(phases.shape[0])
    keep = set(range(0, S + 1, stride)) | {S}
    ends = np.flatnonzero(np.diff(phases) != 0) + 1  # states after a phase's last step
    keep |= set(int(i) for i in ends)
    return np.asarray(sorted(keep), dtype=np.int64)


def _q(x: np.ndarray, scale: float, dtype, what: str) -> np.ndarray:
    info = np.iinfo(dtype)
    q = np.rint(np.asarray(x, dtype=np.float64) * scale)
    if not np.all(np.isfinite(q)):
        raise ValueError(f"panel data: {what} holds a non-finite value")
    return np.clip(q, info.min + 1, info.max).astype(dtype)


def extract_run(trace: Trace, stride: int = 5) -> dict[str, Any]:
    """Quantise one 2-D didactic ``"policy"`` trace for the panel.

    Returns ``{"int8": bytes, "int16": bytes, "states": [recorded step of each kept state],
    "phases": [phase of each kept state's last step], "K": steps per phase}``.  Layout per iteration:
    int16 ``n, n_pos, n_mir`` then ``len(states)`` x (mean x, mean y, log std x, log std y); int8 the
    ``n`` samples' z-scores (x, y), positive samples first, then mirrored negatives, then the rest.
    """
    require_kind(trace, "policy", "extract_run")
    e0 = trace[0]
    if e0["actions"].shape[1] != 2 or e0["step_mean"].shape[1] < 1:
        raise ValueError(f"extract_run draws a 2-D action space; the trace has D = {e0['actions'].shape[1]}")
    phases = e0["step_phase"]
    idx = kept_states(phases, stride)
    ints8, ints16 = [], []
    for e in trace:
        if not np.array_equal(e["step_phase"], phases):
            raise ValueError("extract_run: the iterations record different minibatch steps; "
                             "the panel needs the same K in every iteration")
        mean0 = e["step_mean"][0, 0]
        std0 = np.sqrt(np.diag(e["step_cov"][0, 0]))
        adv = e["advantages_raw"]
        pos = np.flatnonzero(adv > 0)
        mir = np.asarray(e["mirrored_index"], dtype=np.int64)
        if mir.size:
            # The shipped mirrored sample is -z of its source, i.e. 2 mu - a about the sampling mean.
            expected = 2 * mean0 - e["actions"][mir]
            if not np.allclose(e["mirrored_actions"], expected, atol=1e-4):
                raise ValueError("extract_run: the recorded mirrored actions are not 2 mu - a about the "
                                 "iteration's sampling mean; the panel cannot ship them as -z")
        rest = np.setdiff1d(np.flatnonzero(~(adv > 0)), mir)
        order = np.concatenate([pos, mir, rest]).astype(np.int64)
        z = (e["actions"][order] - mean0) / std0
        ints8.append(_q(z, Z_SCALE, np.int8, "a sample's z-score").ravel())
        mean = e["step_mean"][idx, 0]
        logstd = 0.5 * np.log(np.diagonal(e["step_cov"][idx, 0], axis1=-2, axis2=-1))
        states = np.concatenate([mean, logstd], axis=1)
        head = np.array([len(order), len(pos), len(mir)], dtype=np.int16)
        ints16.append(np.concatenate([head, _q(states, STATE_SCALE, np.int16, "the policy mean or log-std").ravel()]))
    K = int(np.sum(phases == phases[-1]))
    return {
        "int8": np.concatenate(ints8).astype("<i1").tobytes(),
        "int16": np.concatenate(ints16).astype("<i2").tobytes(),
        "states": idx.tolist(),
        "phases": [int(phases[max(i - 1, 0)]) if i > 0 else -1 for i in idx],
        "K": K,
    }


def decode_run(blob: Mapping[str, Any], iterations: int) -> list[dict[str, np.ndarray]]:
    """The inverse of :func:`extract_run` (what the JavaScript player computes), for tests:
    per iteration ``actions`` (n, 2) in the shipped order, ``n_pos``, ``n_mir``, ``mirrored`` (m, 2),
    ``mean`` and ``std`` (len(states), 2)."""
    i8 = np.frombuffer(blob["int8"], dtype="<i1").astype(np.float64)
    i16 = np.frombuffer(blob["int16"], dtype="<i2").astype(np.float64)
    n_states = len(blob["states"])
    out, a, b = [], 0, 0
    for _ in range(iterations):
        n, n_pos, n_mir = (int(v) for v in i16[b:b + 3])
        st = i16[b + 3:b + 3 + 4 * n_states].reshape(n_states, 4) / STATE_SCALE
        b += 3 + 4 * n_states
        z = i8[a:a + 2 * n].reshape(n, 2) / Z_SCALE
        a += 2 * n
        mean, std = st[:, :2], np.exp(st[:, 2:])
        actions = mean[0] + z * std[0]
        mirrored = mean[0] - z[n_pos:n_pos + n_mir] * std[0]
        out.append({"actions": actions, "n_pos": n_pos, "n_mir": n_mir, "mirrored": mirrored,
                    "mean": mean, "std": std})
    return out


def _cache_file(cache: Path, method: str, setting: Mapping[str, Any], iterations: int, stride: int,
                overrides: Mapping[str, Any]) -> Path:
    import hashlib

    from ppocma import __version__ as version
    from ppocma.didactic import didactic_config

    fields = dict(overrides)
    fields.update({CONFIG_FIELD[k]: v for k, v in setting.items() if k != "seed"})
    cfg = json.dumps([version, method, dict(setting), iterations, stride,
                      repr(didactic_config(method, **fields))], sort_keys=True, default=str)
    return cache / f"{method}-{run_key(setting)}-{hashlib.sha1(cfg.encode()).hexdigest()[:12]}.npz"


def _run_one(job: tuple) -> tuple[str, str, dict[str, Any], dict]:
    method, setting, iterations, stride, overrides, cache = job
    path = None
    if cache is not None:
        path = _cache_file(Path(cache), method, setting, iterations, stride, overrides)
        if path.exists():
            with np.load(path, allow_pickle=False) as f:
                blob = json.loads(str(f["blob"]))
                blob["int8"], blob["int16"] = f["int8"].tobytes(), f["int16"].tobytes()
                return method, run_key(setting), blob, json.loads(str(f["meta"]))
    import torch

    torch.set_num_threads(1)  # the same bytes on every machine, and no oversubscription
    trace = run_setting(method, setting, iterations=iterations, overrides=overrides)
    blob, meta = extract_run(trace, stride), json.loads(json.dumps(trace.meta, default=_plain))
    if path is not None:
        from ppocma.utils.fileio import atomic_path

        path.parent.mkdir(parents=True, exist_ok=True)
        small = {k: v for k, v in blob.items() if k not in ("int8", "int16")}
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, blob=np.array(json.dumps(small)), meta=np.array(json.dumps(meta)),
                     int8=np.frombuffer(blob["int8"], dtype=np.int8), int16=np.frombuffer(blob["int16"], dtype="<i2"))
    return method, run_key(setting), blob, meta


def _plain(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return str(obj)


def _b64(chunks: Iterable[bytes]) -> str:
    return base64.b64encode(b"".join(chunks)).decode("ascii")


def shipped_runs(folder: str | os.PathLike, grid: PanelGrid) -> dict[tuple[str, str], tuple[dict[str, Any], dict]]:
    """The runs of ``grid`` already in a panel folder's data files, as :func:`extract_run` blobs:
    ``{(method, run key): (blob, meta)}``.  Only files written with the grid's iterations, minibatch
    stride and quantisation are read (anything else gives ``{}``); ``meta`` holds the optimum and
    the action box, which is all the index needs of a run."""
    folder = Path(folder)
    if not (folder / "data-index.js").exists():
        return {}
    index = _call_payload((folder / "data-index.js").read_text(), "setIndex")
    same = (index.get("iterations") == grid.iterations and index.get("step_stride") == grid.step_stride
            and index.get("z_scale") == Z_SCALE and index.get("state_scale") == STATE_SCALE)
    if not same:
        return {}
    found: dict[tuple[str, str], tuple[dict[str, Any], dict]] = {}
    wanted = {m: {run_key(s) for s in grid.settings(m)} for m in grid.methods}
    for method, info in index.get("methods", {}).items():
        if method not in wanted or not (folder / info["file"]).exists():
            continue
        d = _call_payload((folder / info["file"]).read_text(), "add")
        i8, i16 = base64.b64decode(d["int8"]), base64.b64decode(d["int16"])
        per_iteration = 3 + 4 * len(info["states"])
        meta = {"optimum": info["optimum"], "action_low": info["action_low"], "action_high": info["action_high"]}
        for key, (o8, o16) in d["runs"].items():
            if key not in wanted[method]:
                continue
            head = np.frombuffer(i16, dtype="<i2", count=grid.iterations * per_iteration, offset=2 * o16)
            n8 = 2 * int(head[0::per_iteration].astype(np.int64).sum())
            blob = {"int8": i8[o8:o8 + n8], "int16": head.tobytes(), "states": list(info["states"]),
                    "phases": list(info["phases"]), "K": info["K"]}
            found[(method, key)] = (blob, meta)
    return found


def build_panel_data(out: str | os.PathLike, grid: PanelGrid | None = None, processes: int = 2,
                     progress: bool = True, cache: str | os.PathLike | None = None,
                     reuse: bool = False) -> dict[str, Any]:
    """Run the grid and write ``data-index.js`` and one ``data-<method>.js`` per method into ``out``.

    Returns the index (also written), which names each file and its size in bytes.  ``processes``
    runs in parallel, each on one torch thread; the files do not depend on it.  With ``cache``, each
    finished run is kept there (named by its method, setting and a hash of its config and of the
    ppocma version), so an interrupted build loses no run and a rebuild skips the finished ones.
    With ``reuse``, the runs already in ``out``'s data files (:func:`shipped_runs`) are kept as they
    are and only the others are run: for adding seeds to shipped data without re-running the old
    ones, when the code still computes the same bytes for them (the caller's to check).
    """
    grid = grid or PanelGrid()
    out = Path(out)
    if isinstance(processes, bool) or not isinstance(processes, int) or not 1 <= processes <= MAX_PROCESSES:
        raise ValueError(f"build_panel_data: processes must be an integer 1..{MAX_PROCESSES} (each is a Python "
                         f"with torch of its own), got {processes!r}")
    cache = None if cache is None else str(cache)
    results: dict[tuple[str, str], tuple[dict[str, Any], dict]] = shipped_runs(out, grid) if reuse else {}
    reused = len(results)
    # seed-major order: an interrupted build (with ``cache``) has whole seeds of every method done
    order = sorted((r for r in grid.runs() if (r[0], run_key(r[1])) not in results),
                   key=lambda run: grid.seed.index(run[1]["seed"]))
    jobs = [(m, s, grid.iterations, grid.step_stride, dict(grid.overrides), cache) for m, s in order]
    from tqdm.auto import tqdm

    bar = tqdm(total=len(jobs), desc="panel runs", unit="run", disable=not progress)
    if processes == 1:
        for job in jobs:
            m, k, blob, meta = _run_one(job)
            results[(m, k)] = (blob, meta)
            bar.update()
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(int(processes)) as pool:
            for m, k, blob, meta in pool.imap_unordered(_run_one, jobs):
                results[(m, k)] = (blob, meta)
                bar.update()
    bar.close()

    out.mkdir(parents=True, exist_ok=True)
    index: dict[str, Any] = {
        "grid": {"N": list(grid.N), "H": list(grid.H), "epsilon": list(grid.epsilon), "seed": list(grid.seed)},
        "iterations": grid.iterations, "step_stride": grid.step_stride,
        "z_scale": Z_SCALE, "state_scale": STATE_SCALE, "methods": {},
    }
    for method in grid.methods:
        keys = [run_key(s) for s in grid.settings(method)]
        runs, o8, o16, c8, c16 = {}, 0, 0, [], []
        first, meta = results[(method, keys[0])]
        for key in keys:
            blob, _ = results[(method, key)]
            if blob["states"] != first["states"]:
                raise ValueError(f"panel data: {method} runs keep different minibatch steps")
            runs[key] = [o8, o16 // 2]
            c8.append(blob["int8"])
            c16.append(blob["int16"])
            o8 += len(blob["int8"])
            o16 += len(blob["int16"])
        payload = {"method": method, "runs": runs, "int8": _b64(c8), "int16": _b64(c16)}
        name = f"data-{method}.js"
        text = "PPOCMA_PANEL.add(" + json.dumps(payload, sort_keys=True, separators=(",", ":")) + ");\n"
        (out / name).write_text(text, encoding="ascii")
        index["methods"][method] = {
            "file": name, "bytes": len(text), "keys": list(METHOD_KEYS[method]),
            "states": first["states"], "phases": first["phases"], "K": first["K"],
            "phase_names": {str(p): PHASE_NAMES[p] for p in sorted(set(first["phases"])) if p >= 0},
            "optimum": list(meta.get("optimum") or [0.0, 0.0]),
            "action_low": list(meta["action_low"]), "action_high": list(meta["action_high"]),
        }
    index["bytes"] = sum(m["bytes"] for m in index["methods"].values())
    text = "PPOCMA_PANEL.setIndex(" + json.dumps(index, sort_keys=True, separators=(",", ":")) + ");\n"
    (out / "data-index.js").write_text(text, encoding="ascii")
    index["bytes"] += len(text)
    index["reused"] = reused  # not in the file: a reusing build writes the same bytes as a full one
    return index


def panel_data_bytes(folder: str | os.PathLike) -> int:
    """Bytes of the panel's data files (``data-*.js``) in ``folder``."""
    return sum(p.stat().st_size for p in Path(folder).glob("data-*.js"))


__all__ = ["PANEL_METHODS", "METHOD_KEYS", "PanelGrid", "run_key", "run_setting", "kept_states",
           "extract_run", "decode_run", "build_panel_data", "shipped_runs", "panel_data_bytes", "read_panel_data",
           "final_state_figure"]


# --- reading the shipped files back (the book page's summary figure, tests) -----------------------

def _call_payload(text: str, call: str) -> dict:
    head = f"PPOCMA_PANEL.{call}("
    if not text.startswith(head) or not text.rstrip().endswith(");"):
        raise ValueError(f"panel data: expected one {head}...) call")
    return json.loads(text[len(head):text.rstrip().rindex(")")])


def read_panel_data(folder: str | os.PathLike) -> tuple[dict[str, Any], dict[str, dict[str, list]]]:
    """The index and every run of a panel folder, decoded as :func:`decode_run` does:
    ``(index, {method: {run key: [per-iteration dicts]}})``."""
    folder = Path(folder)
    if not (folder / "data-index.js").exists():
        raise ValueError(f"{folder}: no data-index.js; build it with `ppocma-viz panel-data --out {folder}`")
    index = _call_payload((folder / "data-index.js").read_text(), "setIndex")
    runs: dict[str, dict[str, list]] = {}
    for method, info in index["methods"].items():
        d = _call_payload((folder / info["file"]).read_text(), "add")
        i8, i16 = base64.b64decode(d["int8"]), base64.b64decode(d["int16"])
        runs[method] = {}
        for key, (o8, o16) in d["runs"].items():
            blob = {"int8": i8[o8:], "int16": i16[2 * o16:], "states": info["states"]}
            runs[method][key] = decode_run(blob, index["iterations"])
    return index, runs


def final_state_figure(folder: str | os.PathLike, H: int = 5, epsilon: float = 0.2):
    """The whole grid at a glance, from the shipped files: per method, the policy's std (geometric
    mean of the two axes) and its distance to the optimum after the last iteration, against N
    (PPO at ``epsilon``, PPO-CMA at ``H``); a line is the median over the seeds, the band their range."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import FormatStrFormatter, NullFormatter

    from . import style

    index, runs = read_panel_data(folder)
    fig = Figure(figsize=(7.2, 3.1), layout="constrained")
    FigureCanvasAgg(fig)
    ax_std, ax_dist = fig.subplots(1, 2)
    Ns = index["grid"]["N"]
    for method, info in index["methods"].items():
        fixed = {"H": H, "epsilon": epsilon}
        std = np.empty((len(Ns), len(index["grid"]["seed"])))
        dist = np.empty_like(std)
        opt = np.asarray(info["optimum"], dtype=np.float64)
        for i, N in enumerate(Ns):
            for j, seed in enumerate(index["grid"]["seed"]):
                setting = {k: (N if k == "N" else seed if k == "seed" else fixed[k]) for k in info["keys"]}
                last = runs[method][run_key(setting)][-1]
                std[i, j] = float(np.exp(np.mean(np.log(last["std"][-1]))))
                dist[i, j] = float(np.linalg.norm(last["mean"][-1] - opt))
        color = style.method_color(method)
        for ax, values in ((ax_std, std), (ax_dist, dist)):
            ax.plot(Ns, np.median(values, axis=1), marker="o", ms=3, color=color, label=style.method_label(method))
            ax.fill_between(Ns, values.min(axis=1), values.max(axis=1), color=color, alpha=0.15, lw=0)
    for ax, label in ((ax_std, "std after the last iteration"), (ax_dist, "distance to the optimum")):
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
        ax.tick_params(axis="y", which="minor", labelsize=6)
        ax.set_xticks(Ns, [str(n) for n in Ns])
        ax.set_xlabel("N (actions per iteration)")
        ax.set_title(label)
        lo, hi = ax.get_ylim()
        if hi / lo > 10:  # minor labels only where the axis spans less than a decade
            ax.yaxis.set_minor_formatter(NullFormatter())
    fig.legend(*ax_dist.get_legend_handles_labels(), loc="outside lower center", ncols=5, fontsize=7, frameon=False)
    return fig
