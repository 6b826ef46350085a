"""Long runs on MuJoCo and any other Box-action gymnasium env: ``ppocma train`` and ``evaluate``.

The same :class:`~ppocma.agent.Agent` that draws the quadratic trains Humanoid-v5; this package only
adds what a run of hours needs around :meth:`Agent.iterate`, one module per job:

    ppocma train --env Humanoid-v5 --method ppo-cma-m --steps 5e6 --N 32000 --minibatch 512 --H 9 \\
                 --seed 0 --out runs/humanoid-cma-0
    ppocma train --out runs/humanoid-cma-0 --resume          # after a kill, or with a larger --steps
    ppocma evaluate runs/humanoid-cma-0 --episodes 10         # deterministic (mean-action) returns
    ppocma-viz plot runs/humanoid-cma-* runs/humanoid-ppo-* --out curves.png   # the curves, in ppocma_viz

:mod:`~ppocma.runs.train`
    the training loop of a run (``train_run``), its resume and its Ctrl-C handling;
:mod:`~ppocma.runs.launch`
    one run from ``ppocma train``'s options, our agent's or an outside baseline's;
:mod:`~ppocma.runs.options`
    the paper's settings per method and ``ppocma train``'s options, which the sweep reads too;
:mod:`~ppocma.runs.checkpoint`, :mod:`~ppocma.runs.progress`, :mod:`~ppocma.runs.provenance`
    the files of a run directory (below);
:mod:`~ppocma.runs.rundir`
    the run directory's names, state and lock;
:mod:`~ppocma.runs.evaluation`
    deterministic evaluation episodes.

The names below are re-exported here, so ``from ppocma.runs import train_run, load_agent`` works.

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


from ppocma.runs.checkpoint import RUN_FORMAT, check_finite_weights, load_agent, payload_sha256, read_checkpoint, save_checkpoint, slim_copy
from ppocma.runs.evaluation import deterministic_act, episode_returns, evaluate, evaluation_doc, run_episodes
from ppocma.runs.options import RUN_OPTIONS, given_overrides, method_options, paper_settings, train_options, train_parser, training_config
from ppocma.runs.progress import CSV_COLUMNS, ProgressLog, RunClock, comparison_window, mean_return_at, read_progress, read_run, returns_at, row_at, without_times
from ppocma.runs.provenance import commit, machine
from ppocma.runs.rundir import CHECKPOINT, CheckpointError, PROGRESS, RUN_JSON
from ppocma.runs.train import RunWriteError, train_run

__all__ = [
    "check_finite_weights", "CHECKPOINT", "CheckpointError", "commit", "comparison_window", "CSV_COLUMNS",
    "deterministic_act", "episode_returns", "evaluate", "evaluation_doc", "given_overrides", "load_agent",
    "machine", "mean_return_at", "method_options", "paper_settings", "payload_sha256", "PROGRESS", "ProgressLog",
    "read_checkpoint", "read_progress", "read_run", "returns_at", "row_at", "run_episodes", "RUN_FORMAT",
    "RUN_JSON", "RUN_OPTIONS", "RunClock", "RunWriteError", "save_checkpoint", "slim_copy", "train_options",
    "train_parser", "train_run", "training_config", "without_times",
]
