"""A sweep's TOML spec: parse and validate it (every key, value and method against ``ppocma
train``'s own options, :mod:`ppocma.runs.options`), and list its runs with their names and
``ppocma train`` command lines.  The format is in :mod:`ppocma.sweep`.
"""

from __future__ import annotations

import argparse
import collections
import functools
import itertools
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from typing import Any

SPEC_KEYS = ("envs", "methods", "seeds", "steps", "grid")

MAX_RUNS = 100_000
"""The most runs a spec may plan unless ``--max-runs`` says more (the paper's largest sweep, Fig. 4's
full PPO grid, is 8,575): a typo such as ``seeds = 1000000000`` is refused before it takes the memory."""

MAX_RUNS_LIMIT = 10_000_000
"""The most ``--max-runs`` allows: the plan, the results table and ``--status`` hold a row per run."""


class SpecError(ValueError):
    """A sweep spec that cannot run; the message names the file, the key and what is allowed."""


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
        options = grid_options()
        argv = ["train", "--env", self.env, "--method", self.method, "--steps", str(self.steps),
                "--seed", str(self.seed), "--out", str(out), "--quiet"]
        for key, value in self.settings:
            flag = _flag(options[key])
            if isinstance(value, bool):
                argv.append(flag if value else "--no-" + flag[2:])
            else:
                argv += [flag, format_value(value)]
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
        from ppocma.runs.options import method_options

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


def grid_options() -> dict[str, argparse.Action]:
    from ppocma.runs.options import train_options

    return train_options()


def _flag(action: argparse.Action) -> str:
    return next(s for s in action.option_strings if s.startswith("--") and not s.startswith("--no-"))


def format_value(value: Any) -> str:
    """A value in its shortest form: ints as ints, floats by ``repr`` without a trailing ``.0``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isfinite(value) and value == int(value) and abs(value) < 1e16:
            return str(int(value))
        return repr(value)
    return str(value)


def run_name(env: str, method: str, settings: dict[str, Any], seed: int) -> str:
    """``{env}-{method}{-key=value for each grid key set, sorted}-{seed}``, ``/`` in env as ``_``."""
    parts = [env.replace("/", "_"), method] + [f"{k}={format_value(settings[k])}" for k in sorted(settings)]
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
        _finite(path, key, v)
        try:
            out.append(action.type(format_value(v)) if action.type else v)
        except (argparse.ArgumentTypeError, ValueError) as exc:
            raise SpecError(f"{_where(path, key)}: {exc}" + (f" ({action.help})" if action.help else "")) from None
    if len(set(map(repr, out))) != len(out):
        raise SpecError(f"{_where(path, key)}: {values!r} repeats a value")
    return out


def _finite(path: str, key: str, value: Any) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise SpecError(f"{_where(path, key)}: {value!r} is not a finite number (TOML's inf and nan, and a "
                        "number too large for a double such as 1e400, are not allowed)")


def _check_env(path: str, env: str) -> None:
    """Refuse an env whose action space ppocma's agents cannot act in (a Discrete one), as ``ppocma
    train`` would at each run's start."""
    import gymnasium

    from ppocma.rollouts import check_env

    entry = str(gymnasium.spec(env).entry_point)
    if entry.startswith("gymnasium.envs.mujoco."):
        # every MuJoCo task acts in a bounded Box; making the suite's seven only to see so made MuJoCo
        # write its MUJOCO_LOG.TXT (Ant-v5's deprecated settotalmass) into the working folder, which
        # --status, being read only, must not
        return
    try:
        made = gymnasium.make(env)
    except Exception as exc:  # a registered id whose module is missing (mujoco), bad kwargs, ...
        raise SpecError(f"{_where(path, 'envs')}: {env!r} cannot be made ({type(exc).__name__}: "
                        f"{str(exc).strip().splitlines()[0] if str(exc).strip() else ''})") from None
    try:
        check_env(made)
    except ValueError as exc:
        raise SpecError(f"{_where(path, 'envs')}: {env!r}: {exc}; allowed: an env with a bounded Box "
                        "action space, e.g. Hopper-v5") from None
    finally:
        made.close()


def _count_runs(envs: list[str], methods: list[str], seeds: int, grid_for) -> int:
    """How many runs a spec plans, without listing them."""
    return len(envs) * seeds * sum(math.prod(len(v) for v in grid_for(m).values()) for m in methods)


def _past_the_cap(count: int) -> str:
    if count <= MAX_RUNS_LIMIT:
        return f"pass --max-runs {count} to go past it, or split the spec"
    return f"--max-runs allows at most {MAX_RUNS_LIMIT}, so split the spec"


def repeated_names(names) -> list[str]:
    """The names that occur more than once in ``names``, in one pass (a spec plans up to
    :data:`MAX_RUNS_LIMIT` runs)."""
    return sorted(n for n, k in collections.Counter(names).items() if k > 1)


def parse_spec(doc: dict[str, Any], path: str = "<spec>", max_runs: int = MAX_RUNS) -> Spec:
    """Validate a spec's parsed TOML; raise :class:`SpecError` naming ``path``, the key and what is
    allowed.  Also builds every run's config, so a combination ``ppocma train`` would refuse (say
    eps outside (0, 1) for PPO) is refused here, before anything runs.  A spec of more than
    ``max_runs`` runs (default :data:`MAX_RUNS`; ``--max-runs``) is refused before they are listed."""
    import gymnasium

    from ppocma import problems  # noqa: F401  (registers ppocma/Quadratic-v0)
    from ppocma.config import PRESETS
    from ppocma.runs.options import (
        OVERRIDES,
        method_options,
        parse_steps,
        training_config,
    )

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
        _check_env(path, env)
    from ppocma.baselines import METHODS as BASELINES

    methods = _str_list(doc, "methods", path)
    for m in methods:
        if m not in PRESETS + BASELINES:
            raise SpecError(f"{_where(path, 'methods')}: unknown method {m!r}; allowed: "
                            f"{', '.join(PRESETS + BASELINES)}")

    seeds = doc["seeds"]
    if isinstance(seeds, bool) or not isinstance(seeds, (int, list)):
        raise SpecError(f"{_where(path, 'seeds')}: expected a count (int >= 1) or a list of seeds, got {seeds!r}")
    from ppocma.utils.argtypes import MAX_SEED

    if isinstance(seeds, int):
        if seeds < 1:
            raise SpecError(f"{_where(path, 'seeds')}: a count of seeds must be >= 1, got {seeds}")
        if seeds > max_runs:  # before range() lists them
            raise SpecError(f"{_where(path, 'seeds')}: {seeds} seeds exceed the cap of {max_runs} runs a spec may "
                            f"plan; {_past_the_cap(seeds)}")
        seeds = list(range(seeds))
    if not seeds:
        raise SpecError(f"{_where(path, 'seeds')}: the list is empty; give at least one seed")
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise SpecError(f"{_where(path, 'seeds')}: expected integers 0..{MAX_SEED}, got {_short(seeds)}")
    out_of_range = next((s for s in seeds if not 0 <= s <= MAX_SEED), None)
    if out_of_range is not None:
        raise SpecError(f"{_where(path, 'seeds')}: seed {out_of_range} is out of range; allowed: 0..{MAX_SEED} "
                        "(2^32 - 1, the range NumPy's and torch's generators take)")
    if len(set(seeds)) != len(seeds):
        raise SpecError(f"{_where(path, 'seeds')}: {_short(seeds)} repeats a seed")

    steps = doc["steps"]
    if isinstance(steps, bool) or not isinstance(steps, (int, float)):
        raise SpecError(f"{_where(path, 'steps')}: expected a number of simulator steps like 1e6, got {steps!r}")
    _finite(path, "steps", steps)
    try:
        steps = parse_steps(format_value(steps))
    except argparse.ArgumentTypeError as exc:
        raise SpecError(f"{_where(path, 'steps')}: {exc}") from None

    options = grid_options()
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
    count = _count_runs(envs, methods, len(seeds), spec.grid_for)
    if count > max_runs:
        raise SpecError(f"{path}: {count} runs ({len(envs)} envs x {len(methods)} methods with their grids x "
                        f"{len(seeds)} seeds) exceed the cap of {max_runs} runs a spec may plan; {_past_the_cap(count)}")
    repeated = repeated_names(r.name for r in spec.runs())
    if repeated:
        raise SpecError(f"{path}: {len(repeated)} run name(s) are planned twice, e.g. {repeated[0]} (two envs "
                        "or values that write the same name); each run needs a directory of its own")
    fields = {o: f for o, f in OVERRIDES.items()}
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
            raise SpecError(f"{path}: method {run.method} with {', '.join(f'{k}={format_value(v)}' for k, v in run.settings)}"
                            f": {exc}") from None
    return spec


def _short(values: list, n: int = 8) -> str:
    return repr(values) if len(values) <= n else f"[{', '.join(map(repr, values[:n]))}, ...] ({len(values)} values)"


MAX_SPEC_BYTES = 10_000_000
"""A spec is a page of TOML; the paper's largest is under 1 kB."""


def load_spec(path: str | os.PathLike, max_runs: int = MAX_RUNS) -> Spec:
    """Read and validate a spec file (see :func:`parse_spec`)."""
    path = str(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_SPEC_BYTES + 1)
    except OSError as exc:
        raise SpecError(f"{path}: cannot read the spec ({exc.strerror or exc})") from None
    if len(data) > MAX_SPEC_BYTES:
        raise SpecError(f"{path}: larger than {MAX_SPEC_BYTES // 1_000_000} MB (ppocma.sweep.spec.MAX_SPEC_BYTES); a "
                        "spec is a short TOML file: split it into several specs, which may share one --out")
    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise SpecError(f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); a spec "
                        "is a TOML file, which is UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:
        raise SpecError(f"{path}: not valid TOML (nested too deeply)") from None
    return parse_spec(doc, path, max_runs=max_runs)


IDENTITY = ("env_id", "method", "seed", "steps", "workers", "threads", "config")
"""The fields of ``run.json`` that say how a run trains; runs equal in all of them are one experiment."""


def plain_json(value: Any) -> Any:
    return json.loads(json.dumps(value))


@functools.lru_cache(maxsize=1)
def _parser() -> argparse.ArgumentParser:
    from ppocma.runs.options import train_parser

    return train_parser()  # built once: a paper-scale spec plans 24,500 runs


def planned_identity(run: Run) -> dict[str, Any] | None:
    """How ``run`` will train, as its ``run.json`` will record it (:data:`IDENTITY`: env, method, seed,
    steps, workers, threads and the full config, defaults included), computed without training;
    None for an outside baseline (``sb3-ppo``), whose settings its own module builds.  Two runs with
    equal identities are the same experiment: on one machine they train the same numbers."""
    from ppocma import baselines

    if run.method in baselines.METHODS:
        return None
    from ppocma.runs.options import given_overrides, training_config

    args = _parser().parse_args(run.argv("-")[1:])  # without "train"
    config = training_config(run.method, **given_overrides(args))
    return plain_json({"env_id": run.env, "method": config.name, "seed": run.seed, "steps": run.steps,
                   "workers": args.workers or 1, "threads": args.threads or 1, "config": config.to_dict()})
