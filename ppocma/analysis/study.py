"""The didactic claims over many seeds: per-iteration distance, std and jumps per method and seed.

A *study* runs several variants (a preset name, or a preset with overrides such as ``history_len``)
on the quadratic for the same seeds and keeps, per variant, seed and iteration, the policy mean and
std after the update (iteration 0 is the pretrained start), the distance of the mean to the optimum
and the reward at the mean.  Only numbers: ``ppocma_viz.bands`` draws them.

The named studies in :data:`STUDIES` are what the book loads.  They are precomputed, because 10-20
seeds of several methods take minutes, by ``ppocma study NAME --out book/results/didactic``
(see ``book/results/didactic/PROVENANCE.md``), one file per run, and a test recomputes one seed of
one variant and checks that it equals the shipped file bit for bit.

A *jump* is an iteration in which the mean moves more than :data:`JUMP_STD` times the std it
sampled with (the mean over axes of the std before the update): the new mean then lies far outside
the data the update was computed from.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ppocma.utils.fileio import atomic_path

JUMP_STD = 5.0
"""An iteration is a jump when the mean moves more than this many of its sampling std."""

STUDY_FORMAT = 1


def _variants(methods: Sequence[str] | Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """``["ppo", ...]`` or ``{"label": {"method": "ppo", **overrides}}`` as label -> spec."""
    if isinstance(methods, Mapping):
        out = {}
        for label, spec in methods.items():
            spec = dict(spec)
            if "method" not in spec:
                raise ValueError(f"seed_study: variant {label!r} needs a 'method' (a preset name), got {spec}")
            out[str(label)] = spec
        return out
    return {str(m): {"method": str(m)} for m in methods}


def _one_run(spec: Mapping[str, Any], seed: int, iterations: int, problem: Mapping[str, Any]) -> dict[str, np.ndarray]:
    from ppocma.didactic import didactic_agent

    spec = dict(spec)
    method = spec.pop("method")
    agent = didactic_agent(method, seed=seed, record=True, **problem, **spec)
    env = agent.env.unwrapped
    probe = agent.probe_states
    mu0, sd0 = agent.mean_std(probe)
    means, stds, bad_mirror = [mu0[0]], [sd0[0]], [np.nan]
    for _ in range(iterations):
        agent.iterate()
        e = agent.trace.entries[-1]
        means.append(e["step_mean"][-1, 0])
        stds.append(np.sqrt(np.diag(e["step_cov"][-1, 0])))
        # Mirroring assumes a bad sample's mirror image is good (a linear reward near the mean);
        # count how often the mirror is in fact worse than the batch's average reward.
        if e["mirrored_index"].size:
            bad_mirror.append(float(np.mean(env.objective(e["mirrored_actions"]) < np.mean(e["rewards"]))))
        else:
            bad_mirror.append(np.nan)
        agent.trace.entries[-1] = {}  # keep memory flat: the study needs only the numbers above
    means, stds = np.array(means), np.array(stds)
    return {"mean": means, "std": stds, "distance": np.linalg.norm(means - env.optimum, axis=1),
            "f": -env.objective(means), "bad_mirror": np.array(bad_mirror)}


def _floor_axes(floor: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The unit vector along a 2-D valley's ``floor`` and the unit vector across it."""
    u = np.asarray(floor, dtype=float)
    if u.shape != (2,) or not np.linalg.norm(u) > 0:
        raise ValueError(f"floor must be a non-zero 2-D direction such as (1, 1), got {floor!r}")
    u = u / np.linalg.norm(u)
    return u, np.array([u[1], -u[0]])


@dataclass
class SeedStudy:
    """Per variant arrays over (seed, iteration 0..T): ``mean`` and ``std`` (..., D), ``distance``,
    ``f`` (the quadratic's value at the mean, ``-r(mu)``) and ``bad_mirror`` (the fraction of
    mirrored samples whose reward is below the batch average; NaN without mirroring).
    ``seeds[variant]`` lists the seeds of each variant's rows."""

    variants: dict[str, dict[str, Any]]
    seeds: dict[str, list[int]]
    iterations: int
    problem: dict[str, Any]
    data: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    # -- derived numbers ------------------------------------------------------------------------
    def distance(self, variant: str) -> np.ndarray:
        """(seeds, T + 1) distance of the mean to the optimum."""
        return self.data[variant]["distance"]

    def std(self, variant: str) -> np.ndarray:
        """(seeds, T + 1) mean over axes of the policy std."""
        return self.data[variant]["std"].mean(axis=-1)

    def aspect(self, variant: str) -> np.ndarray:
        """(seeds, T + 1) the policy's std along the first axis over its std along the last: how
        elongated its (axis-aligned) ellipse is.  On ``QuadraticEnv(condition=...)`` the first axis
        is the valley's floor and the last its steepest direction."""
        sd = self.data[variant]["std"]
        return sd[..., 0] / sd[..., -1]

    def early_aspect(self, variant: str, iterations: int = 5) -> np.ndarray:
        """(seeds,) the lowest :meth:`aspect` in iterations 1..``iterations``: in a valley along the
        axes, how far the ellipse first stretches down the wall (a ratio below 1) before the floor."""
        return self.aspect(variant)[:, 1:iterations + 1].min(axis=1)

    def zigzag(self, variant: str, floor: Sequence[float] = (1.0, 1.0)) -> np.ndarray:
        """(seeds, T) each of the mean's steps across a 2-D valley over its step along the floor,
        ``|step . v| / |step . u|``, with ``u`` the unit vector along ``floor`` (a line through the
        optimum at the origin) and ``v`` perpendicular to it.  Below 1 the mean walks along the floor;
        above 1 it zig-zags from wall to wall."""
        u, v = _floor_axes(floor)
        steps = np.diff(self.data[variant]["mean"], axis=1)
        return np.abs(steps @ v) / np.abs(steps @ u)

    def offset(self, variant: str, floor: Sequence[float] = (1.0, 1.0)) -> np.ndarray:
        """(seeds, T) the mean's distance from the valley's floor (the line through the origin along
        ``floor``) after each iteration."""
        _, v = _floor_axes(floor)
        return np.abs(self.data[variant]["mean"][:, 1:] @ v)

    def moves(self, variant: str) -> np.ndarray:
        """(seeds, T) how far the mean moved in each iteration, in units of the std it sampled with."""
        m, s = self.data[variant]["mean"], self.std(variant)
        return np.linalg.norm(np.diff(m, axis=1), axis=-1) / s[:, :-1]

    def jumps(self, variant: str, threshold: float = JUMP_STD) -> np.ndarray:
        """(seeds,) number of iterations in which the mean moved more than ``threshold`` std."""
        return np.sum(self.moves(variant) > threshold, axis=1)

    def final(self, variant: str, what: str = "distance") -> np.ndarray:
        """(seeds,) the last iteration's ``distance``, ``std`` or ``f``."""
        return self.std(variant)[:, -1] if what == "std" else self.data[variant][what][:, -1]

    def collapsed(self, variant: str, fraction: float = 0.5, away: float = 0.1) -> np.ndarray:
        """(seeds,) True where the std fell below ``fraction`` of its start in an iteration whose
        mean was still more than ``away`` from the optimum: exploration stopped before the optimum."""
        sd, d = self.std(variant), self.distance(variant)
        return np.any((sd < fraction * sd[:, :1]) & (d > away), axis=1)

    def summary(self, what: str = "distance") -> dict[str, dict[str, float]]:
        """Per variant: median, quartiles of the final ``what``, the runs with a jump and the seeds."""
        out = {}
        for v in self.variants:
            x = self.final(v, what)
            q1, med, q3 = np.percentile(x, [25, 50, 75])
            out[v] = {"median": float(med), "q1": float(q1), "q3": float(q3),
                      "runs_with_jumps": int(np.sum(self.jumps(v) > 0)), "seeds": len(self.seeds[v])}
        return out


def _slug(variant: str) -> str:
    return "".join(c if c.isalnum() or c in "-." else "_" for c in variant)


def run_path(folder: str | Path, spec: Mapping[str, Any], problem: Mapping[str, Any], iterations: int,
             seed: int) -> Path:
    """Where ``ppocma study`` keeps one run, named by what was run, so that studies share runs:
    ``FOLDER/METHOD[,FIELD=VALUE...]/quadratic[-cCOND][-rDEG]-TITER/seed-K.npz``."""
    spec = dict(spec)
    method = spec.pop("method")
    fields = ",".join(f"{k}={_slug(str(list(v) if isinstance(v, tuple) else v))}" for k, v in sorted(spec.items()))
    prob = "quadratic"
    for key, tag in (("condition", "c"), ("rotation", "r")):
        default = 1.0 if key == "condition" else 0.0
        if float(problem.get(key, default)) != default:
            prob += f"-{tag}{float(problem[key]):g}"
    for key in ("dim", "optimum"):
        if key in problem:
            prob += f"-{key}{_slug(str(problem[key]))}"
    return Path(folder) / (method + ("," + fields if fields else "")) / f"{prob}-T{int(iterations)}" / f"seed-{int(seed)}.npz"


def save_run(path: str | Path, header: dict[str, Any], run: Mapping[str, np.ndarray]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, __header__=np.array(json.dumps(dict(header, format=STUDY_FORMAT))), **run)
    return path


def load_run(path: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["__header__"]))
            run = {k: z[k] for k in z.files if k != "__header__"}
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: not a study run written by ppocma.analysis.study ({exc})") from None
    if header.get("format") != STUDY_FORMAT:
        raise ValueError(f"{path}: study format {header.get('format')!r}, expected {STUDY_FORMAT}")
    return header, run


def seed_study(methods: Sequence[str] | Mapping[str, Mapping[str, Any]], seeds: Iterable[int],
               iterations: int = 20, progress: bool = False, condition: float = 1.0, rotation: float = 0.0,
               save: Callable[[str, int, dict, dict], None] | None = None, **overrides: Any) -> SeedStudy:
    """Run every variant on the didactic quadratic for every seed and keep the per-iteration numbers.

    ``methods`` is a list of presets or a dict ``label -> {"method": preset, **overrides}``;
    ``overrides`` (Config fields, or ``dim``/``optimum``) apply to all of them, and ``condition``
    and ``rotation`` shape the quadratic (:class:`~ppocma.problems.QuadraticEnv`).  ``save`` is
    called after every run with (variant, seed, header, run), so that a long study keeps what it did.

    >>> s = seed_study(["ppo"], seeds=[0], iterations=2)
    >>> s.distance("ppo").shape        # one seed, iterations 0, 1, 2
    (1, 3)
    """
    if int(iterations) != iterations or iterations < 1:
        raise ValueError(f"seed_study: iterations must be a positive integer, got {iterations!r}")
    variants = _variants(methods)
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seed_study: give at least one seed")
    problem = {"condition": float(condition), "rotation": float(rotation)}
    for key in ("dim", "optimum"):
        if key in overrides:
            problem[key] = overrides.pop(key)
    for spec in variants.values():
        for k, v in overrides.items():
            spec.setdefault(k, v)
    jobs = [(v, s) for v in variants for s in seeds]
    if progress:
        from tqdm.auto import tqdm

        jobs = tqdm(jobs, desc="seed study", unit="run")
    runs: dict[str, list[dict[str, np.ndarray]]] = {v: [] for v in variants}
    for v, s in jobs:
        run = _one_run(variants[v], s, int(iterations), problem)
        runs[v].append(run)
        if save is not None:
            save(v, s, {"variant": v, "spec": variants[v], "seed": s, "iterations": int(iterations),
                        "problem": problem}, run)
    data = {v: {k: np.stack([r[k] for r in rs]) for k in rs[0]} for v, rs in runs.items()}
    return SeedStudy(variants, {v: list(seeds) for v in variants}, int(iterations), problem, data)


def _seeds(n: int) -> list[int]:
    return list(range(n))


TABLE1_VARIANTS: dict[str, dict[str, Any]] = {
    "no mirror, no history, no rank-mu": {"method": "ablation-no-mirror-no-history-no-rankmu"},
    "no mirror, no history": {"method": "ablation-no-mirror-no-history"},
    "no mirror": {"method": "ablation-no-mirror"},
    "full PPO-CMA-m": {"method": "ppo-cma-m"},
}
"""The paper's Table 1 ablations, from everything off to full PPO-CMA-m."""

_TABLE1_PLUS_H1 = {**TABLE1_VARIANTS, "full PPO-CMA-m, H=1": {"method": "ppo-cma-m", "history_len": 1}}

STUDIES: dict[str, dict[str, Any]] = {
    "methods": dict(methods=["pg", "pg-pos", "ppo", "ppo-cma", "ppo-cma-m"], seeds=_seeds(10), iterations=20),
    "table1": dict(methods=TABLE1_VARIANTS, seeds=_seeds(20), iterations=20),
    # Table 1 on two other quadratics, to see whether the paper's order appears where the path is long
    # (an optimum far from the start) or the problem ill-conditioned (a valley along the first axis)
    "table1-far": dict(methods=_TABLE1_PLUS_H1, seeds=_seeds(10), iterations=20, optimum=(1.5, 1.5)),
    "table1-ill": dict(methods=_TABLE1_PLUS_H1, seeds=_seeds(10), iterations=20, condition=100.0),
    "history": dict(methods={
        "PPO-CMA-m, H=1": {"method": "ppo-cma-m", "history_len": 1},
    }, seeds=_seeds(20), iterations=20),
    "stretch": dict(methods={
        "PPO-CMA-m from (-1, 0)": {"method": "ppo-cma-m", "initial_mean": (-1.0, 0.0)},
    }, seeds=_seeds(10), iterations=3),
    "eps": dict(methods={
        f"epsilon={e}": {"method": "ppo", "clip_eps": e} for e in (0.05, 0.1, 0.3)
    }, seeds=_seeds(10), iterations=20),
    # the valley of condition number 100 along the axes (what a diagonal covariance can follow) and
    # turned by 45 degrees (what it cannot)
    "ill": dict(methods=["ppo", "ppo-cma", "ppo-cma-m"], seeds=_seeds(10), iterations=30, condition=100.0),
    "rotated": dict(methods=["ppo", "ppo-cma", "ppo-cma-m"], seeds=_seeds(10), iterations=30, condition=100.0,
                    rotation=45.0),
}
"""The studies the book loads; ``ppocma study NAME --out FOLDER`` runs one (``--variant`` and
``--seeds`` a part of it), one file per run.  PPO-CMA-m with H = 5 is in
``table1`` (seeds 0-19) and PPO with epsilon = 0.2 in ``methods`` (seeds 0-9)."""


def _named_spec(name: str) -> dict[str, Any]:
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; the named studies are {', '.join(STUDIES)}")
    spec = dict(STUDIES[name])
    spec["methods"] = _variants(spec["methods"])
    return spec


def _problem(spec: Mapping[str, Any]) -> dict[str, Any]:
    """The quadratic a named study runs on, as :func:`seed_study` records it (and :func:`run_path` names it)."""
    problem: dict[str, Any] = {"condition": float(spec.get("condition", 1.0)), "rotation": float(spec.get("rotation", 0.0))}
    problem.update({k: spec[k] for k in ("dim", "optimum") if k in spec})
    return problem


def run_named(name: str, seeds: Sequence[int] | None = None, variants: Sequence[str] | None = None,
              progress: bool = False, folder: str | Path | None = None) -> SeedStudy:
    """Run the study ``name`` of :data:`STUDIES`, optionally only some of its seeds or variants.

    With ``folder``, every run is saved as it finishes (:func:`run_path`) and runs already there
    are not repeated, so an interrupted study resumes."""
    spec = _named_spec(name)
    methods = spec.pop("methods")
    problem = _problem(spec)
    if variants is not None:
        unknown = [v for v in variants if v not in methods]
        if unknown:
            raise ValueError(f"study {name!r} has no variant {unknown[0]!r}; it has {', '.join(methods)}")
        methods = {v: methods[v] for v in variants}
    all_seeds = spec.pop("seeds")
    seeds = all_seeds if seeds is None else list(seeds)
    if folder is None:
        study = seed_study(methods, seeds, progress=progress, **spec)
    else:
        for v in methods:
            path = functools.partial(run_path, folder, methods[v], problem, spec["iterations"])
            todo = [s for s in seeds if not path(seed=s).exists()]
            if todo:
                seed_study({v: methods[v]}, todo, progress=progress,
                           save=lambda v, s, h, r: save_run(path(seed=s), h, r), **spec)
        study = load_study(name, folder, variants=list(methods), seeds=seeds)
    study.meta["name"] = name
    return study


def load_study(name: str, folder: str | Path, variants: Sequence[str] | None = None,
               seeds: Sequence[int] | None = None) -> SeedStudy:
    """The runs of study ``name`` saved in ``folder`` (every seed found, or only ``seeds``), in the
    order of :data:`STUDIES`; a variant with no run is left out."""
    spec = _named_spec(name)
    folder = Path(folder)
    problem = _problem(spec)
    out_variants, out_seeds, data = {}, {}, {}
    for v, vspec in spec["methods"].items():
        if variants is not None and v not in variants:
            continue
        where = run_path(folder, vspec, problem, spec["iterations"], 0).parent
        paths = sorted(where.glob("seed-*.npz"), key=lambda p: int(p.stem.split("-")[1]))
        runs = []
        for p in paths:
            header, run = load_run(p)
            if seeds is None or header["seed"] in seeds:
                runs.append((header["seed"], run))
        if not runs:
            continue
        out_variants[v] = vspec
        out_seeds[v] = [s for s, _ in runs]
        data[v] = {k: np.stack([r[k] for _, r in runs]) for k in runs[0][1]}
    if not data:
        raise ValueError(f"no runs of study {name!r} in {folder}")
    return SeedStudy(out_variants, out_seeds, int(spec["iterations"]), problem, data, {"name": name})


def normalised_scores(returns: Mapping[str, np.ndarray]) -> dict[str, float]:
    """The paper's Table 1 scoring: each run's return normalised by the minimum and maximum over
    all runs, averaged per variant, then scaled so that the best variant scores one."""
    allr = np.concatenate([np.asarray(r, dtype=np.float64) for r in returns.values()])
    lo, hi = allr.min(), allr.max()
    norm = {v: float(np.mean((np.asarray(r) - lo) / (hi - lo))) if hi > lo else 1.0 for v, r in returns.items()}
    best = max(norm.values())
    return {v: n / best for v, n in norm.items()}


def bootstrap_scores(returns: Mapping[str, np.ndarray], n: int = 2000, level: float = 0.95,
                     seed: int = 0) -> dict[str, tuple[float, float]]:
    """Percentile bootstrap intervals of :func:`normalised_scores`, resampling each variant's runs."""
    rng = np.random.default_rng(seed)
    boots = {v: [] for v in returns}
    for _ in range(n):
        sample = {v: np.asarray(r)[rng.integers(0, len(r), len(r))] for v, r in returns.items()}
        for v, sc in normalised_scores(sample).items():
            boots[v].append(sc)
    return {v: tuple(float(x) for x in np.percentile(b, [50 * (1 - level), 50 * (1 + level)])) for v, b in boots.items()}


def bootstrap_ci(x: np.ndarray, stat=np.median, n: int = 2000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of ``stat`` over the runs in ``x`` (a fixed resampling seed)."""
    x = np.asarray(x, dtype=np.float64)
    rng = np.random.default_rng(seed)
    boots = np.array([stat(x[rng.integers(0, x.size, x.size)]) for _ in range(n)])
    lo, hi = np.percentile(boots, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


__all__ = ["JUMP_STD", "STUDIES", "TABLE1_VARIANTS", "SeedStudy", "bootstrap_ci", "bootstrap_scores", "load_run", "load_study", "normalised_scores", "run_named", "run_path", "seed_study"]
