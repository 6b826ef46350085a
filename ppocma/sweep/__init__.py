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
(:func:`ppocma.runs.method_options`) and seed is one run: exactly one ``ppocma train`` run in its
own directory ``DIR/{env}-{method}{-key=value ...}-{seed}`` (``/`` in the env id becomes ``_``,
the keys are the grid keys set for the run, sorted, values in shortest form), e.g.
``Hopper-v5-ppo-cma-m-0`` or ``ppocma_Quadratic-v0-ppo-N=16-eps=0.2-1``.  A directory of that name
made earlier by ``ppocma train`` with the same settings is adopted: finished, it is skipped;
unfinished, it is resumed (``ppocma train --resume``).  A bad spec is refused before anything runs.

The package, one module per job: :mod:`~ppocma.sweep.spec` (the spec and its runs),
:mod:`~ppocma.sweep.driver` (:func:`sweep`, serial or on Ray), :mod:`~ppocma.sweep.ray_backend`,
:mod:`~ppocma.sweep.rundirs` (the run directories in DIR and their locks), :mod:`~ppocma.sweep.results`
(``results.csv``), :mod:`~ppocma.sweep.status` (``--status``), :mod:`~ppocma.sweep.ship`
(``ppocma ship``) and :mod:`~ppocma.sweep.estimate` (the core-hours of a spec).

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
  (:func:`ppocma.runs.slim_copy`) come back to the driver, which writes them under DIR, each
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


from ppocma.sweep.spec import IDENTITY, Run, Spec, SpecError, load_spec, parse_spec, planned_identity, run_name
from ppocma.sweep.rundirs import RunBusy, recorded_identity, run_state, same_runs
from ppocma.sweep.results import RESULTS, coverage, read_results, row_dir, save_results, write_results
from ppocma.sweep.ray_backend import start_local_ray, stop_local_ray
from ppocma.sweep.status import STATES, status, status_text
from ppocma.sweep.driver import sweep

__all__ = [
    "coverage", "IDENTITY", "load_spec", "parse_spec", "planned_identity", "read_results", "recorded_identity",
    "RESULTS", "row_dir", "Run", "run_name", "run_state", "RunBusy", "same_runs", "save_results", "Spec",
    "SpecError", "start_local_ray", "STATES", "status", "status_text", "stop_local_ray", "sweep", "write_results",
]
