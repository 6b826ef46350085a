"""The results tables of book/results/README.md, computed from the shipped runs under book/results.

    python scripts/readme_tables.py            # prints the blocks
    python scripts/readme_tables.py --write    # puts them in book/results/README.md in place of the old ones
    python scripts/readme_tables.py --check    # exit 1 (and say which) if book/results/README.md's differ

``tests/test_readme.py`` runs the check, so a ship that changes a number fails the suite until
book/results/README.md shows it (the book's reference part includes that file as its results page).  A
cell is :func:`ppocma.analysis.tables.cell`: the mean ± std (``np.std``, over seeds) of each run's mean
return at that many simulator steps over a window of the largest N among the table's runs of ours
(:func:`ppocma.runs.mean_return_at` and :func:`~ppocma.runs.comparison_window`, as the book's MuJoCo chapter
reads them), with the number of seeds in brackets.  The suite's table is
:func:`ppocma.analysis.tables.suite_markdown`, the one the MuJoCo chapter displays.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from ppocma.baselines import CLEANRL_PPO_HUMANOID_V5_1M, CLEANRL_PPO_V4_1M  # noqa: E402
from ppocma.analysis.scores import milestone_verdict, per_task_verdict, some_of, tally_seeds, tally_words  # noqa: E402
from ppocma.analysis.tables import cell, suite_markdown, suite_pairs, suite_returns  # noqa: E402
from ppocma.analysis import verdicts as A  # noqa: E402
from ppocma.sweep.ship import shipped_runs  # noqa: E402
from ppocma.sweep import coverage, load_spec, read_results  # noqa: E402
from ppocma.runs import comparison_window, read_run, returns_at  # noqa: E402

RESULTS = ROOT / "book" / "results"
SPECS = RESULTS / "specs"
README = RESULTS / "README.md"  # the file the blocks live in
WIDTH = 100  # its line length
HUMANOID_ROWS = {  # spec -> (label, milestones)
    "humanoid-ppo-cma-m": ("PPO-CMA-m, N 32000, minibatch 512, H 9", (1e6, 2e6, 5e6)),
    "humanoid-ppo": ("PPO, N 32000, minibatch 128, epsilon 0.0025", (1e6, 2e6, 5e6)),
    "humanoid-sb3-ppo": ("sb3-ppo at rl-zoo3's Humanoid settings, the outside baseline", (1e6, 2e6, 5e6)),
    "humanoid-n8000": ("PPO-CMA-m, N 8000, minibatch 512, H 9, to 1M", (1e6,)),
    "humanoid-lr": ("PPO-CMA-m, N 32000, lr 5e-4, to 1M", (1e6,)),
}
LEGACY_ROWS = {  # book/results/legacy run -> label
    "Humanoid-v5-ppo-0": "PPO, N 32000, minibatch 128, epsilon 0.0025, plain networks (legacy)",
    "Humanoid-v5-ppo-cma-m-8k-0": "PPO-CMA-m, N 8000, plain networks (legacy)",
}


def _fill(text: str, width: int = WIDTH) -> str:
    """``textwrap.fill`` that never breaks a line at a hyphen: Markdown joins the lines with a space,
    so "PPO-" at a line's end would read "PPO- CMA-m"."""
    return textwrap.fill(text, width, break_on_hyphens=False)


def _hours(runs, milestone: float) -> str:
    hours = [f"{read_run(p)['rows'][-1]['wall_time'] / 3600:.2f} h" for p in runs]
    if not hours:
        return "-"
    listed = hours[0] if len(hours) == 1 else ", ".join(hours[:-1]) + " and " + hours[-1]
    return f"{listed} to {milestone / 1e6:.0f}M"


def suite_block() -> str:
    """The v5 suite at 1M steps: one row per task, a column per method (:mod:`ppocma.analysis.tables`)."""
    shipped = shipped_runs(RESULTS / "mujoco", [SPECS / "suite.toml", SPECS / "suite-sb3.toml"])
    runs = [p for s in shipped.values() for p in s["finished"]]
    window = comparison_window(runs)
    returns = suite_returns(runs, 1e6, window, envs=load_spec(SPECS / "suite.toml").envs)
    n = {k: (len(v["finished"]), v["expected"]) for k, v in shipped.items()}
    sb3 = shipped["suite-sb3"]["finished"]
    lines = [_fill(
        f"The v5 suite at 1M steps, today's defaults (the authors' networks and scaler), mean ± std over "
        f"seeds (number of seeds): {some_of(*n['suite'], 'runs')} of `suite.toml` and "
        f"{some_of(*n['suite-sb3'], 'runs')} of `suite-sb3.toml` are shipped (sb3-ppo's wall "
        f"times: {_hours(sb3, 1e6)}, sharing the cores). Each run's return at 1M is its mean over the "
        f"{window} steps up to there (`mean_return_at`):", WIDTH), "", suite_markdown(returns)]
    vs = {other: suite_pairs(returns, "ppo-cma-m", other) for other in ("sb3-ppo", "ppo")}
    verdict = _fill(
        "What the seeds support (`ppocma.analysis.scores.per_task_verdict` and `tally_words`, as the MuJoCo chapter words "
        f"it): over the {len(vs['sb3-ppo'])} tasks that both have, PPO-CMA-m's mean at 1M is "
        f"{tally_words(tally_seeds(vs['sb3-ppo']), '`sb3-ppo`')}; task by task, {per_task_verdict(vs['sb3-ppo'])}. "
        f"Against the paper's PPO, over {len(vs['ppo'])} tasks, it is {tally_words(tally_seeds(vs['ppo']), 'PPO')}: "
        f"{per_task_verdict(vs['ppo'])}. The MuJoCo chapter plays `sb3-ppo`'s Hopper policies to show what their return "
        "means.", WIDTH)
    return "\n".join(lines) + "\n\n" + verdict


def humanoid_block() -> str:
    """Humanoid-v5 at 1M, 2M and 5M steps: a row per spec, then the legacy runs."""
    shipped = shipped_runs(RESULTS / "humanoid", [SPECS / f"{s}.toml" for s in HUMANOID_ROWS])
    window = comparison_window([p for s in shipped.values() for p in s["finished"]]
                               + [RESULTS / "legacy" / n for n in LEGACY_ROWS])
    lines = [_fill(f"Humanoid-v5, mean ± std over seeds (number of seeds), each run's mean return over the "
                           f"{window} steps up to each count, wall times sharing the cores; a single seed is an "
                           "illustration, not a comparison:", WIDTH), "",
             "| run | 1M steps | 2M steps | 5M steps | wall time per run |", "| --- | ---: | ---: | ---: | ---: |"]
    for spec, (label, milestones) in HUMANOID_ROWS.items():
        runs = shipped[spec]["finished"]
        cells = [cell(returns_at(runs, s, window)) if s in milestones else "-" for s in (1e6, 2e6, 5e6)]
        lines.append(f"| {label} (`{spec}.toml`, {len(runs)} of {shipped[spec]['expected']}) | "
                     + " | ".join(cells) + f" | {_hours(runs, milestones[-1])} |")
    for name, label in LEGACY_ROWS.items():
        run = [RESULTS / "legacy" / name]
        got = [returns_at(run, s, window) for s in (1e6, 2e6, 5e6)]
        reached = max((s for s, g in zip((1e6, 2e6, 5e6), got) if len(g)), default=1e6)
        lines.append(f"| {label} | " + " | ".join(cell(g) if len(g) else "-" for g in got) + f" | {_hours(run, reached)} |")
    lines += [f"| CleanRL PPO, Humanoid-v4, published (outside reference) | {CLEANRL_PPO_V4_1M['Humanoid']} | - | - | - |",
              f"| CleanRL PPO, Humanoid-v5, measured on a machine like ours (outside reference) | "
              f"{CLEANRL_PPO_HUMANOID_V5_1M} | - | - | - |"]
    at = {m: {s: returns_at(shipped[spec]["finished"], s, window) for s in (1e6, 2e6, 5e6)}
          for m, spec in (("cma", "humanoid-ppo-cma-m"), ("ppo", "humanoid-ppo"), ("sb3", "humanoid-sb3-ppo"))}
    verdict = _fill(
        "What the seeds support (`ppocma.analysis.scores.milestone_verdict`, as the MuJoCo chapter words it): PPO-CMA-m at N "
        f"32000 against `sb3-ppo`, {milestone_verdict(at['cma'], at['sb3'], 'PPO-CMA-m', 'sb3-ppo')}. Against "
        f"the paper's PPO, {milestone_verdict(at['cma'], at['ppo'], 'PPO-CMA-m', 'PPO')}.", WIDTH)
    return "\n".join(lines) + "\n\n" + verdict


def _shipped_cover(name: str):
    """A MuJoCo spec's coverage in the shipped table (:func:`ppocma.sweep.coverage`), the names of its
    tasks where every cell has a finished seed, and what a verdict over them stands on."""
    from ppocma_viz import sensitivity as V

    spec = load_spec(SPECS / f"{name}.toml")
    c = coverage(spec, read_results(RESULTS / "mujoco" / "results.csv"))
    c["paper_set"] = A.paper_set(RESULTS / "mujoco" / "results.csv")
    tasks = ", ".join(e.split("-")[0] for e in c["envs"]) or "none yet"
    basis = (f"on {some_of(len(c['envs']), len(spec.envs), 'tasks')}, with at least "
             f"{V.fewest_seeds(c['envs_rows'])} seed(s) per cell")
    return spec, c, tasks, basis


def _where_every(k: int, n: int, what: str) -> str:
    """The tasks a table is over: "the 2 of the 3 tasks where every cell has finished runs", or "all 3
    tasks, every cell with finished runs"."""
    if k == n:
        return f"{some_of(k, n, 'tasks')}, every {what} with finished runs"
    return f"the {some_of(k, n, 'tasks')} where every {what} has finished runs"


def _sets(c) -> tuple[str, str]:
    """The names of the two normalisation sets of a coverage: the paper's and the table's own runs."""
    ref = [r for r in c["paper_set"] if r["env"] in c["envs"]]
    return (f"all {len(ref)} shipped runs of our methods on these tasks",
            f"the table's own {len(A.paper_set(c['envs_rows']))} runs")


def table1_block() -> str:
    """Table 1 on the v5 suite (``table1.toml``): the shipped versions' scores, over the tasks where
    every version has a finished seed, normalised over the paper's set and, beside it, over the table's
    own runs, and what they say (:func:`ppocma.analysis.verdicts.ablation_verdict`, then which readings
    turn with the set: :func:`~ppocma.analysis.verdicts.changed_readings`)."""
    from ppocma_viz import sensitivity as V

    spec, c, tasks, basis = _shipped_cover("table1")
    paper, own = _sets(c)
    head = _fill(
        f"Table 1 on the v5 suite at 1M steps ({some_of(len(c['finished']), c['runs'], 'runs')} of `table1.toml` "
        f"shipped): each version's score (the Appendix's normalisation, the best version 1) and the IQM of its "
        f"runs' normalised returns with a stratified-bootstrap 95% interval, over "
        f"{_where_every(len(c['envs']), len(spec.envs), 'version')} ({tasks}). Each task's minimum and maximum "
        f"are, as in the Appendix (\"all training runs and tested hyperparameters\"), those of {paper}; the last "
        f"two columns normalise over {own} instead:", WIDTH)
    if c["envs"]:
        table = V.ablation_markdown(c["envs_rows"], reference=c["paper_set"], beside=c["envs_rows"],
                                    beside_name="Table 1's runs")
        rows = A.ablation_rows(c["envs_rows"], reference=c["paper_set"])
        words = (A.ablation_verdict(rows, basis) + "; " + A.changed_readings(
            A.ablation_readings(rows), A.ablation_readings(A.ablation_rows(c["envs_rows"])), own))
    else:  # the same shape (a table, then one paragraph), so that --write finds the block again
        table = V.ABLATION_TABLE_HEAD + "\n| not yet | - | - | 0 | - |"
        words = "no task has a finished run of every version yet, so there is no Table 1 to read"
    return (head + "\n\n" + table + "\n\n"
            + _fill(f"What the seeds support (`ppocma.analysis.verdicts.ablation_verdict`, as the sensitivity chapter "
                            f"words it): {words}.", WIDTH))


def fig4_block() -> str:
    """The reduced Fig. 4 (``fig4-reduced.toml``): every cell's score, over the tasks where every cell
    has a finished seed, normalised over the paper's set (the table's own runs' scores in brackets), and
    what it says of the paper's claims (:func:`ppocma.analysis.verdicts.fig4_verdict`, then task by task:
    :func:`~ppocma.analysis.verdicts.fig4_per_task_words`, then which readings turn with the set)."""
    from ppocma_viz import sensitivity as V

    spec, c, tasks, basis = _shipped_cover("fig4-reduced")
    paper, own = _sets(c)
    head = _fill(
        f"The reduced Fig. 4 at 1M steps ({some_of(len(c['finished']), c['runs'], 'runs')} of `fig4-reduced.toml` "
        f"shipped): each cell's score (the Appendix's normalisation, the best cell 1) ± half its IQM's 95% "
        f"interval, over {_where_every(len(c['envs']), len(spec.envs), 'cell')} ({tasks}), each task normalised "
        f"over {paper}, and in brackets the score normalised over {own}:", WIDTH)
    if c["envs"]:
        table = V.fig4_markdown(c["envs_rows"], reference=c["paper_set"], beside=c["envs_rows"])
        w = A.fig4_verdict(c["envs_rows"], basis, reference=c["paper_set"])
        per_task = A.fig4_per_task_words(A.fig4_per_task(c["envs_rows"], reference=c["paper_set"]))
        turned = A.changed_readings(A.fig4_readings(w), A.fig4_readings(A.fig4_verdict(c["envs_rows"], basis)), own)
        words = (f"{w['verdict']}; {w['interaction']}; {per_task}. "
                 f"As for H itself: {w['history'] or 'the spec has no H below five to compare with'}. Last, {turned}")
    else:  # the same shape (a table, then one paragraph), so that --write finds the block again
        table = V.FIG4_TABLE_HEAD + " N |\n| --- | --- | ---: |\n| not yet | - | - |"
        words = "no task has a finished run of every cell yet, so there is no Fig. 4 to read"
    return (head + "\n\n" + table + "\n\n"
            + _fill(f"What the seeds support (`ppocma.analysis.verdicts.fig4_verdict`, as the sensitivity chapter "
                            f"words it): {words}.", WIDTH))


def blocks() -> list[str]:
    return [suite_block(), humanoid_block(), table1_block(), fig4_block()]


def missing_from_readme(text: str | None = None, made: list[str] | None = None) -> list[str]:
    """The generated blocks (``made``, else :func:`blocks`) that book/results/README.md (or ``text``)
    does not hold verbatim."""
    text = README.read_text() if text is None else text
    return [b for b in (blocks() if made is None else made) if b not in text]


def _span(text: str, block: str) -> tuple[int, int]:
    """Where the file's version of ``block`` is: from the line that starts as its first line
    does (its first five words) to the end of the table that follows it, and then as many
    paragraphs as the block has after its table."""
    head = " ".join(block.split(" ")[:5])
    start = text.find("\n" + head) + 1
    if start == 0:
        raise ValueError(f"{README} has no paragraph starting {head!r}")
    after = block.split("\n")
    last_row = max(i for i, line in enumerate(after) if line.startswith("|"))
    trailing = "\n".join(after[last_row + 1:]).strip()
    paragraphs = len(trailing.split("\n\n")) if trailing else 0
    lines, pos, in_table = text[start:].split("\n"), start, False
    for line in lines:
        if line.startswith("|"):
            in_table = True
        elif in_table:
            end = pos - 1
            for _ in range(paragraphs):  # skip the blank line, then the paragraph up to the next one
                nxt = text.find("\n\n", end + 2)
                end = len(text) if nxt < 0 else nxt
            return start, end
        pos += len(line) + 1
    return start, len(text)


def write_readme(made: list[str] | None = None) -> None:
    """Put the generated blocks (``made``, else :func:`blocks`) into book/results/README.md."""
    text = README.read_text()
    for b in (blocks() if made is None else made):
        start, end = _span(text, b)
        text = text[:start] + b + text[end:]
    README.write_text(text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if book/results/README.md does not hold every block")
    ap.add_argument("--write", action="store_true", help="replace book/results/README.md's blocks with today's")
    args = ap.parse_args(argv)
    if args.write:
        write_readme()
        return 0
    if args.check:
        missing = missing_from_readme()
        for b in missing:
            print(f"{README} does not hold this block (scripts/readme_tables.py --write puts it there):\n\n{b}\n")
        return 1 if missing else 0
    print("\n\n".join(blocks()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
