#!/usr/bin/env bash
# Train sweeps in the background on every core without Ray: LANES cooperating drivers of
#   ppocma sweep SPEC --out RUNS/SWEEP --serial --skip-busy --quiet
# for each SWEEP:SPEC in turn.  The drivers share each spec's runs (each claims a run with its lock,
# leaves a run another driver trains to it, and goes on), so LANES of them keep LANES cores busy, and
# every command resumes: start the same line again after a stop and only what is missing is trained.
#
#   scripts/lanes.sh start RUNS SWEEP:SPEC [SWEEP:SPEC ...]   # e.g. runs mujoco:book/results/specs/table1.toml
#   scripts/lanes.sh status RUNS                              # each lane's last lines, and its spec's --status
#   scripts/lanes.sh stop RUNS                                # SIGTERM to every lane (a run keeps its checkpoint)
#
# Environment: LANES (default: the number of cores), CODE (the checkout whose ppocma trains, default
# this one: point it at a worktree of one clean commit so that every run names that commit), PYTHON
# (default CODE/.venv/bin/python, else this checkout's), LANES_STAGGER (seconds between starts, 5),
# LANES_NICE (0-19, default 19).  The lanes run at the lowest priority, as nice 19 and with their
# session's autogroup at nice 19: Linux schedules sessions against each other first (sched_autogroup),
# so nice alone does not keep background training from halving the speed of the shell's own work (a
# test run, a book build).  Logs: RUNS/lane-K.log; process groups: RUNS/lanes.pids.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cmd="${1:-}"; runs="${2:-}"
if [[ -z "$cmd" || -z "$runs" ]]; then
  sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; exit 2
fi
shift 2
case "$cmd" in
  start)
    [[ $# -ge 1 ]] || { echo "lanes.sh start: give at least one SWEEP:SPEC after RUNS" >&2; exit 2; }
    CODE="${CODE:-$ROOT}"
    nice="${LANES_NICE:-19}"
    [[ "$nice" =~ ^[0-9]+$ && "$nice" -le 19 ]] || { echo "lanes.sh: LANES_NICE must be an integer 0-19, got '$nice'" >&2; exit 2; }
    PYTHON="${PYTHON:-$CODE/.venv/bin/python}"; [[ -x "$PYTHON" ]] || PYTHON="$ROOT/.venv/bin/python"
    [[ -x "$PYTHON" ]] || { echo "lanes.sh: no Python at $PYTHON; run 'make setup' first" >&2; exit 2; }
    pairs=()
    for pair in "$@"; do
      spec="${pair#*:}"
      [[ "$pair" == *:* && -f "$spec" ]] || { echo "lanes.sh: '$pair' is not SWEEP:SPEC with SPEC a file" >&2; exit 2; }
      pairs+=("${pair%%:*}:$(cd "$(dirname "$spec")" && pwd)/$(basename "$spec")")  # the lanes run in CODE
    done
    CODE="$(cd "$CODE" && pwd)"
    mkdir -p "$runs"; runs="$(cd "$runs" && pwd)"
    if [[ -f "$runs/lanes.pids" ]]; then
      while read -r pg; do
        if kill -0 -- "-$pg" 2>/dev/null; then
          echo "lanes.sh: lanes already run in $runs (process group $pg is alive); 'lanes.sh stop $runs' first" >&2; exit 2
        fi
      done < "$runs/lanes.pids"
    fi
    : > "$runs/lanes.pids"
    for k in $(seq 1 "${LANES:-$(nproc)}"); do
      # each lane in its own session (setsid), so that it has its own autogroup to lower
      LANES_NICE="$nice" PYTHONPATH="$CODE" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 MUJOCO_GL="${MUJOCO_GL:-egl}" \
        setsid nohup bash -c '
          echo "$LANES_NICE" > /proc/self/autogroup 2>/dev/null || true
          trap "" INT
          python="$1"; runs="$2"; shift 2
          # in CODE: "python -m" puts the working folder before PYTHONPATH, so started from another
          # checkout the lanes would train that checkout'"'"'s ppocma and record its commit
          cd "$PYTHONPATH"
          for pair in "$@"; do
            echo "== $(date -u +%FT%TZ) $pair (code $PYTHONPATH, commit $(git -C "$PYTHONPATH" rev-parse --short HEAD 2>/dev/null || echo ?), ppocma from $("$python" -c "import ppocma, os; print(os.path.dirname(ppocma.__file__))" 2>&1 | tail -1))"
            nice -n "$LANES_NICE" "$python" -m ppocma sweep "${pair#*:}" --out "$runs/${pair%%:*}" --serial --skip-busy --quiet
            echo "== $(date -u +%FT%TZ) $pair exit $?"
          done' lane "$PYTHON" "$runs" "${pairs[@]}" >> "$runs/lane-$k.log" 2>&1 < /dev/null &
      echo $! >> "$runs/lanes.pids"
      sleep "${LANES_STAGGER:-5}"  # seconds: the next lane finds the first one's claims
    done
    echo "started $(wc -l < "$runs/lanes.pids") lanes in $runs (process groups: $(tr '\n' ' ' < "$runs/lanes.pids")); logs $runs/lane-*.log"
    ;;
  status)
    for log in "$runs"/lane-*.log; do echo "--- $log"; tail -n 3 "$log"; done
    # the spec each lane sweeps now (its log's last start line), as `ppocma sweep --status` sees it
    PYTHON="${PYTHON:-$ROOT/.venv/bin/python}"
    for pair in $(for log in "$runs"/lane-*.log; do grep '^== .* (code ' "$log" | tail -n 1 | cut -d' ' -f3; done | sort -u); do
      echo "--- ${pair%%:*}: ${pair#*:}"
      (cd "$ROOT" && "$PYTHON" -m ppocma sweep "${pair#*:}" --out "$runs/${pair%%:*}" --status) || true
    done
    ;;
  stop)
    [[ -f "$runs/lanes.pids" ]] || { echo "lanes.sh: no lanes.pids in $runs" >&2; exit 2; }
    while read -r pg; do kill -TERM -- "-$pg" 2>/dev/null && echo "stopped process group $pg" || true; done < "$runs/lanes.pids"
    rm -f "$runs/lanes.pids"
    ;;
  *) echo "lanes.sh: unknown command '$cmd' (start, status or stop)" >&2; exit 2 ;;
esac
