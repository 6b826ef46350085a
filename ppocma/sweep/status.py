"""``ppocma sweep --status``: where each run of a spec stands in a sweep folder, read only.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

from ppocma.sweep.results import mismatch
from ppocma.sweep.rundirs import run_state, same_runs
from ppocma.sweep.spec import Spec

STATES = ("finished", "same", "training", "partial", "new", "stale", "damaged", "mismatch")
"""Where a run of a spec can stand in a sweep's DIR (:func:`status`)."""


def status(spec: Spec, out: str | os.PathLike) -> list[dict[str, Any]]:
    """Where each run of ``spec`` stands in ``out``, read only: nothing is written, locked or started.

    Returns ``[{"name", "env", "method", "state", "steps_done", "steps", "pid"}]`` in the spec's order.
    ``state`` (:data:`STATES`): ``finished``; ``same``, finished under another name with every setting
    equal (:func:`same_runs`); ``training``, a live process holds the run directory's lock (``pid``);
    ``partial``, a checkpoint short of the steps that the same command resumes; ``new``, nothing yet;
    ``stale``, killed before its first checkpoint (started anew); ``damaged``, an unreadable checkpoint;
    ``mismatch``, a finished run whose settings are not the spec's (a sweep records it as failed).
    On a cluster without a shared filesystem a run that trains on another node shows as it was
    when it last came back (a run's files come back under DIR when it finishes)."""
    from ppocma.runs import rundir

    out = Path(out)
    runs = spec.runs()
    twins = same_runs(out, runs) if out.is_dir() else {}
    rows = []
    for run in runs:
        run_dir = out / run.name
        try:
            st = run_state(run_dir, run.steps)
        except Exception:
            st = {"state": "damaged"}
        state = st["state"]
        pid = rundir.holder(run_dir) if run_dir.is_dir() else None
        if state == "finished" and mismatch(run, run_dir, st.get("budget")):
            state = "mismatch"
        elif state == "new" and run.name in twins:
            state = "same"
        elif pid is not None and state != "finished":
            state = "training"
        done = int(st.get("total_steps", 0))
        if state == "same":
            done = run.steps
        rows.append({"name": run.name, "env": run.env, "method": run.method, "state": state,
                     "steps_done": min(done, run.steps), "steps": run.steps, "pid": pid})
    return rows


def _tally(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """How many of ``rows`` (:func:`status`'s) are in each of :data:`STATES`, and the share of their
    steps done (``"done"``, 0 to 1)."""
    count: dict[str, Any] = {s: sum(r["state"] == s for r in rows) for s in STATES}
    count["done"] = sum(r["steps_done"] for r in rows) / max(1, sum(r["steps"] for r in rows))
    return count


def status_text(spec: Spec, out: str | os.PathLike, rows: Sequence[dict[str, Any]]) -> str:
    """:func:`status`'s rows as a line of totals and a table by env and method."""
    count = _tally(rows)
    head = (f"ppocma sweep --status: {len(rows)} runs in {spec.path}, in {out}: "
            f"{count['finished'] + count['same']} finished ({count['same']} of them under other names), "
            f"{count['training']} training now, {count['partial']} to resume, "
            f"{count['new'] + count['stale']} not started"
            + "".join(f", {count[s]} {s}" for s in ("damaged", "mismatch") if count[s])
            + f"; {100 * count['done']:.0f}% of the steps done")
    lines = [head, "", "| env | method | runs | finished | training | partial | not started | steps done |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["env"], r["method"]), []).append(r)
    for (env, method), rs in groups.items():
        n = _tally(rs)
        cells = (n["finished"] + n["same"], n["training"], n["partial"], n["new"] + n["stale"])
        lines.append(f"| {env} | {method} | {len(rs)} | " + " | ".join(map(str, cells))
                     + f" | {100 * n['done']:.0f}% |")
    bad = [r for r in rows if r["state"] in ("damaged", "mismatch")]
    lines += [f"{r['name']}: {r['state']}" for r in bad]
    return "\n".join(lines)
