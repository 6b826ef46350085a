#!/usr/bin/env bash
# SUPERSEDED by ../reproduce.sh (sweeps from specs); kept as the record of how the legacy runs were made.
# Re-make the learning-curve logs of book/08_humanoid.md with the project's own `ppocma train`.
# Each run writes RUN_DIR/{progress.csv,run.json,checkpoint.pt} under $RUNS (default /tmp/ppocma-book-runs);
# progress.csv and run.json (command, config, commit, date, machine) are copied to book/results/NAME/.
# One run at a time (the machine has 2 cores).  Unset options take the paper's settings
# (ppocma.runs.paper_settings): PPO-CMA N 8000, minibatch 512, H 9; PPO N 2000, minibatch 128, eps 0.005, centred advantages.
set -euo pipefail
cd "$(dirname "$0")/../.."
RUNS=${RUNS:-/tmp/ppocma-book-runs}
PPOCMA=${PPOCMA:-.venv/bin/ppocma}
mkdir -p "$RUNS"

run() {  # NAME STEPS ARGS...: a new run, or the existing one resumed up to STEPS
  local name=$1 steps=$2; shift 2
  if [ ! -f "$RUNS/$name/checkpoint.pt" ]; then
    "$PPOCMA" train "$@" --steps "$steps" --out "$RUNS/$name" --quiet
  else
    "$PPOCMA" train --out "$RUNS/$name" --resume --steps "$steps" --quiet
  fi
  mkdir -p "book/results/$name"
  cp "$RUNS/$name/progress.csv" "$RUNS/$name/run.json" "book/results/$name/"
}

# The suite at the paper's 1M steps, two seeds.  (Every shipped seed-0 run, and the InvertedPendulum and
# InvertedDoublePendulum seed-1 runs, ran to 5e5 first and were resumed to 1e6 by this same function;
# PROVENANCE.md lists each resume.)
for seed in 0 1; do
  for env in InvertedPendulum-v5 InvertedDoublePendulum-v5 Reacher-v5 Hopper-v5 Walker2d-v5 HalfCheetah-v5 Ant-v5; do
    run "$env-ppo-cma-m-$seed" 1e6 --env $env --method ppo-cma-m --seed $seed
    run "$env-ppo-$seed"       1e6 --env $env --method ppo       --seed $seed
  done
done
# PPO without centred advantages, for the chapter's note on PPO's variance.  (The shipped run was made
# before paper_settings centred PPO's advantages, by `ppocma train --env Reacher-v5 --method ppo --seed 1`.)
run "Reacher-v5-ppo-uncentred-1" 1e6 --env Reacher-v5 --method ppo --no-center-advantages --seed 1
# Humanoid at the paper's Humanoid settings (Sec. 6.2): N 32000 for both, PPO minibatch 128 and eps 0.0025.
# (The shipped ones ran to 3.2e5 steps here, then were resumed by benchmarks/humanoid.py, which uses the
# same run names and settings: to 1e6 with --steps 1e6 --out $RUNS, then to 5e6 with --steps 5e6.)
run "Humanoid-v5-ppo-cma-m-0" 5e6 --env Humanoid-v5 --method ppo-cma-m --N 32000 --minibatch 512 --H 9 --seed 0
run "Humanoid-v5-ppo-0"       5e6 --env Humanoid-v5 --method ppo --N 32000 --minibatch 128 --eps 0.0025 --seed 0
# The chapter's two checks on the 1M-step figure: N 8000 (the suite's best N), and the authors' lr 5e-4.
# (The shipped lr 5e-4 run was started with --steps 5e6 and stopped by hand once it had passed 1e6.)
run "Humanoid-v5-ppo-cma-m-8k-0"     1e6 --env Humanoid-v5 --method ppo-cma-m --N 8000 --minibatch 512 --H 9 --seed 0
run "Humanoid-v5-ppo-cma-m-lr5e-4-0" 1e6 --env Humanoid-v5 --method ppo-cma-m --N 32000 --minibatch 512 --H 9 --lr 5e-4 --seed 0

# The chapter plays the PPO-CMA-m humanoid: ship its checkpoint without the H = 9 history (2.3 MB, not 216).
rm -f "book/results/Humanoid-v5-ppo-cma-m-0/checkpoint.pt"
.venv/bin/python - <<'PY'
import shutil, tempfile
from pathlib import Path
from ppocma.runs import slim_copy
import os
runs = Path(os.environ.get("RUNS", "/tmp/ppocma-book-runs"))
tmp = Path(tempfile.mkdtemp()) / "slim"
slim_copy(runs / "Humanoid-v5-ppo-cma-m-0", tmp)
shutil.copy(tmp / "checkpoint.pt", "book/results/Humanoid-v5-ppo-cma-m-0/checkpoint.pt")
PY

# PROVENANCE.md: command, commit, date and machine of every run, from its run.json.
.venv/bin/python - <<'PY'
import json
from pathlib import Path
res = Path("book/results")
lines = ["# Provenance of the learning-curve logs", "",
         "Made by `book/results/reproduce.sh` with the project's own `ppocma train`; one directory per run with",
         "its `progress.csv` (one row per iteration) and `run.json` (the full config too).",
         "`Humanoid-v5-ppo-cma-m-0/checkpoint.pt` is a slim copy (`ppocma.runs.slim_copy`: no history buffer).",
         "Commits marked `-dirty` ran with the training command (`ppocma/train.py`) not yet committed; it landed,",
         "with the agent's float32 history, in commit ac7d1e9 (the float32 history from the Humanoid resumes at",
         "iteration 32 on). `Humanoid-v5-ppo-cma-m-lr5e-4-0` was started with `--steps 5e6` and stopped by hand",
         "once it had passed 1M steps; the chapter reads it only at 1M. `Reacher-v5-ppo-uncentred-1` ran before",
         "`paper_settings` turned on `center_advantages` for PPO (its config has no such field: it was off).", ""]
for d in sorted(p for p in res.iterdir() if (p / "run.json").is_file()):
    run = json.loads((d / "run.json").read_text())
    rows = (d / "progress.csv").read_text().strip().splitlines()[1:]
    last = dict(zip(["iteration", "total_steps", "mean_return", "median_return", "policy_std", "critic_loss",
                     "wall_time"], rows[-1].split(",")))
    m = run["machine"]
    lines += [f"## {d.name}", "",
              f"- command: `{' '.join(run['command'])}`"]
    for r in run.get("resumes", []):
        lines.append(f"- resumed at iteration {r['from_iteration']} ({r['date']}, commit {r['commit']}): "
                     f"`{' '.join(r['command'])}`")
    lines += [f"- commit: {run['commit']}", f"- date: {run['date']}",
              f"- machine: {m['uname']}; {m['cores']} cores; python {m['python']}, torch {m['torch']}, "
              f"gymnasium {m['gymnasium']}, mujoco {m.get('mujoco', '?')}; torch threads {m['torch_threads']}",
              f"- result: {last['iteration']} iterations, {last['total_steps']} steps, last mean return "
              f"{float(last['mean_return']):.1f}, wall time {float(last['wall_time']):.0f} s", ""]
(res / "PROVENANCE.md").write_text("\n".join(lines))
print("wrote", res / "PROVENANCE.md")
PY
# ... and the core-hours of the sweep specs (book/results/specs), from those runs' wall times.
.venv/bin/python book/results/specs/estimate.py >> book/results/PROVENANCE.md
