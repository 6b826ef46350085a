#!/usr/bin/env bash
# Re-make (or complete: every command resumes) the shipped MuJoCo results of chapters 7, 8 and 10 from the specs in
# book/results/specs, with the project's own `ppocma sweep`, and ship them with `ppocma ship`.
# Run it from a clean checkout: `ppocma ship` refuses a run made by a commit with uncommitted changes.
#   RUNS=/scratch/ppocma book/results/reproduce.sh          # the sweep folders (full checkpoints) go there
#   ADDRESS=head:6379 book/results/reproduce.sh              # on a Ray cluster (see the book's reference page "Sweeps and clusters")
# Its core-hours are in book/results/specs/ESTIMATE.md (python -m ppocma.sweep.estimate, from the cost model in costs.json); on one machine it takes the cores it has.
set -euo pipefail
cd "$(dirname "$0")/../.."
RUNS=${RUNS:-runs}
PPOCMA=${PPOCMA:-.venv/bin/ppocma}
SPECS=book/results/specs
sweep() { "$PPOCMA" sweep "$SPECS/$1.toml" --out "$RUNS/$2" ${ADDRESS:+--address "$ADDRESS"}; }

# The v5 suite at 1M steps: PPO-CMA-m and the paper's PPO, the outside baseline, Table 1, Fig. 4 (reduced).
for spec in suite suite-sb3 table1 fig4-reduced; do sweep $spec mujoco; done
# Chapter 8 plays sb3-ppo's two Hopper policies (they stand still), so their slim checkpoints are shipped.
"$PPOCMA" ship "$RUNS/mujoco" book/results/mujoco \
  --spec $SPECS/suite.toml --spec $SPECS/suite-sb3.toml --spec $SPECS/table1.toml --spec $SPECS/fig4-reduced.toml \
  --checkpoint Hopper-v5-sb3-ppo-0 --checkpoint Hopper-v5-sb3-ppo-1
# PPO without centred advantages on Reacher (chapter 8's note).
sweep reacher-uncentred extra
"$PPOCMA" ship "$RUNS/extra" book/results/reacher-uncentred --spec $SPECS/reacher-uncentred.toml
# Chapter 7's InvertedPendulum runs at its own settings (N 1000, minibatch 256, 15,000 steps; seconds each): the
# chapter reads seeds 1 and 2 and checks its live seed 0 against the shipped one.
sweep control control
"$PPOCMA" ship "$RUNS/control" book/results/control --spec $SPECS/control.toml
# Humanoid-v5 to 5M steps, and PPO-CMA-m at N 8000 and at lr 5e-4 to 1M (chapter 8's notes); the chapter
# plays PPO-CMA-m seed 0, so its slim checkpoint is shipped.
for spec in humanoid-ppo-cma-m humanoid-ppo humanoid-sb3-ppo humanoid-n8000 humanoid-lr; do sweep $spec humanoid; done
"$PPOCMA" ship "$RUNS/humanoid" book/results/humanoid \
  --spec $SPECS/humanoid-ppo-cma-m.toml --spec $SPECS/humanoid-ppo.toml --spec $SPECS/humanoid-sb3-ppo.toml \
  --spec $SPECS/humanoid-n8000.toml --spec $SPECS/humanoid-lr.toml \
  --checkpoint Humanoid-v5-ppo-cma-m-H=9-N=32000-minibatch=512-0
# The core-hours of every spec, from the shipped runs' wall times.
.venv/bin/python -m ppocma.sweep.estimate > $SPECS/ESTIMATE.md
