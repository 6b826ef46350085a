"""Every reading in words says when its intervals overlap and then names no lead; where they are apart
it still says the lead.  And the normalisation set is a parameter: the Appendix's (every run of the
task) and the table's own, each giving its own scores, with a reading that turns between them said so."""

from __future__ import annotations

import re

import pytest

from ppocma.analysis import scores as SC
from ppocma.analysis import verdicts as A

LEADS = re.compile(r"\b(ahead|behind|better|worse|wins?|beats?|leads?|best version is|scores higher)\b")


def no_lead(words: str) -> bool:
    return LEADS.search(words) is None


# -- compare_seeds and the words made of it (chapter 8, the README's suite and Humanoid blocks) ------

def test_compare_seeds_names_a_lead_only_where_the_bands_are_apart():
    assert SC.compare_seeds([10, 12], [1, 3]) == "ahead by 9 (the bands of one std do not overlap)"
    assert SC.compare_seeds([1, 3], [10, 12]) == "behind by 9 (the bands of one std do not overlap)"
    within = SC.compare_seeds([10, 20], [12, 14])
    assert within == "within the bands of one std, the means 2 apart" and no_lead(within)
    assert SC.seeds_apart([10, 12], [1, 3]) and not SC.seeds_apart([10, 20], [12, 14])


def test_per_task_milestone_and_tally_words_say_overlap_in_words():
    pairs = {"Hopper": ([10, 12], [1, 3]), "Ant": ([10, 20], [12, 14]), "Reacher": ([1, 2], [8, 9]),
             "Swimmer": ([5], [4, 6])}
    words = SC.per_task_verdict(pairs)
    assert "Hopper ahead by 9 (the bands of one std do not overlap)" in words
    assert "Ant within the bands of one std, the means 2 apart" in words
    assert "Reacher behind by 7" in words and "Swimmer not compared yet" in words
    ant = next(w for w in words.split("; ") if w.startswith("Ant"))
    assert no_lead(ant)
    t = SC.tally_seeds(pairs)
    assert t == {"ahead": ["Hopper"], "behind": ["Reacher"], "within": ["Ant"], "short": ["Swimmer"]}
    assert SC.tally_words(t, "PPO") == (
        "above PPO's with the bands of one std apart on 1 task (Hopper), below them with the bands apart on 1 task "
        "(Reacher), within the bands of one std, which these seeds do not tell apart, on 1 task (Ant) and not "
        "compared yet (fewer than two seeds of each) on 1 task (Swimmer)")
    words = SC.milestone_verdict({1e6: [10, 12], 2e6: [10, 20]}, {1e6: [1, 3], 2e6: [12, 14]}, "A", "B")
    assert words == ("at 1M ahead by 9 (the bands of one std do not overlap); "
                     "at 2M within the bands of one std, the means 2 apart")


# -- Table 1 -------------------------------------------------------------------------------------

def _row(label, score, lo, hi):
    return {"label": label, "score": score, "iqm": (lo + hi) / 2, "iqm_low": lo, "iqm_high": hi}


def test_ablation_verdict_with_overlapping_intervals_names_no_best_version():
    rows = [_row("off", 0.6, 0.3, 0.7), _row("one", 0.7, 0.4, 0.8), _row("two", 0.8, 0.5, 0.9),
            _row("full", 1.0, 0.6, 1.0)]
    words = A.ablation_verdict(rows, "on 2 tasks")
    assert words.startswith("the scores rise with each component, as in the paper, but 3 of the 3 steps lie within "
                            "overlapping intervals, on 2 tasks")
    assert "the 95% intervals of 0 of the 3 neighbouring pairs of versions do not overlap" in words
    assert ("the highest score is full's (1.00, IQM 0.80 [0.60, 1.00]), but its interval overlaps that of off, one, "
            "two, so these seeds do not single out a best version") in words
    assert no_lead(words)


def test_ablation_verdict_with_separated_intervals_names_the_best():
    rows = [_row("off", 0.2, 0.1, 0.2), _row("one", 0.4, 0.3, 0.4), _row("two", 0.6, 0.5, 0.6),
            _row("full", 1.0, 0.8, 1.0)]
    words = A.ablation_verdict(rows, "on 2 tasks")
    assert words.startswith("the scores rise with each component, as in the paper, on 2 tasks;")
    assert "the 95% intervals of 3 of the 3 neighbouring pairs of versions do not overlap" in words
    assert words.endswith("the best version is full (1.00, IQM 0.90 [0.80, 1.00]), its interval apart from every "
                          "other version's")


def test_pair_verdict_says_which_is_higher_only_when_apart():
    a, b = _row("a", 1.0, 0.8, 1.0), _row("b", 0.5, 0.3, 0.5)
    assert A.pair_verdict(a, b, "PPO-CMA-m", "PPO") == "PPO-CMA-m scores higher than PPO, and the IQM intervals do not overlap"
    assert A.pair_verdict(b, a, "PPO", "PPO-CMA-m") == "PPO-CMA-m scores higher than PPO, and the IQM intervals do not overlap"
    words = A.pair_verdict(a, _row("c", 0.9, 0.7, 0.9), "PPO-CMA-m", "PPO")
    assert words == ("the IQM intervals of PPO-CMA-m and PPO overlap, so with this many runs the data does not tell "
                     "the two apart") and no_lead(words)


# -- Fig. 4 --------------------------------------------------------------------------------------

def _fig4_rows(spread: float):
    """A reduced Fig. 4 on one task with two seeds per cell, the seeds ``spread`` apart: PPO's best
    epsilon moves from 0.005 at N 2000 to 0.2 at N 8000, and H 9 scores above H 1."""
    base = {("ppo", 2000, 0.005): 60, ("ppo", 2000, 0.2): 20, ("ppo", 8000, 0.005): 20, ("ppo", 8000, 0.2): 50,
            ("ppo-cma-m", 2000, 1): 70, ("ppo-cma-m", 2000, 9): 90, ("ppo-cma-m", 8000, 1): 75,
            ("ppo-cma-m", 8000, 9): 85}
    rows = []
    for (method, n, v), r in base.items():
        for seed in (0, 1):
            rows.append({"env": "T-v0", "method": method, "seed": seed, "status": "finished", "N": n,
                         "eps": v if method == "ppo" else "", "H": v if method == "ppo-cma-m" else "",
                         "score": r + (spread if seed else -spread), "run_dir": f"{method}-{n}-{v}-{seed}"})
    return rows


REFERENCE = [{"env": "T-v0", "method": "ppo", "status": "finished", "score": s} for s in (0.0, 100.0)]  # R_min, R_max


def test_fig4_verdict_with_separated_intervals_says_the_readings():
    w = A.fig4_verdict(_fig4_rows(0.5), "on one task", reps=200, reference=REFERENCE)
    assert w["wide"] and w["wide_apart"] and w["eps_shown"] and w["history_at"] == ["ahead", "ahead"]
    assert w["verdict"].startswith("every PPO-CMA-m cell with H of five or more scores above PPO's median cell, as "
                                   "in the paper, and the weakest one's 95% interval lies above the median cell's")
    assert w["interaction"].startswith("PPO's best epsilon changes with N (0.005 at N = 2000")
    assert w["history"].endswith("; the longer history is ahead, the intervals apart, at every N")


def test_fig4_verdict_with_overlapping_intervals_names_no_lead():
    w = A.fig4_verdict(_fig4_rows(20.0), "on one task", reps=200, reference=REFERENCE)
    assert not w["wide_apart"] and not w["eps_shown"] and w["history_at"] == ["within", "within"]
    assert w["verdict"].startswith("the weakest PPO-CMA-m cell with H of five or more and PPO's median cell lie "
                                   "within overlapping 95% intervals, so these seeds do not tell")
    assert ("PPO's highest-scoring epsilon differs between values of N" in w["interaction"]
            and w["interaction"].endswith("but within overlapping intervals: these seeds do not show that the best "
                                          "epsilon changes with N"))
    assert "its interval overlapping that of epsilon" in w["interaction"]
    assert w["history"].endswith("; the two lie within overlapping intervals, which these seeds do not tell apart, "
                                 "at every N")
    for words in (w["interaction"], w["history"]):
        assert no_lead(words), words


def test_fig4_per_task_words_say_where_the_intervals_overlap():
    tasks = [{"env": "A-v0", "wide": True, "wide_apart": True}, {"env": "B-v0", "wide": True, "wide_apart": False},
             {"env": "C-v0", "wide": False, "wide_apart": False}]
    assert A.fig4_per_task_words(tasks) == (
        "task by task, each scored on its own (its best cell 1), the reading holds on 2 of the 3 tasks (A, B) and "
        "not on C; on B the weakest such cell's interval overlaps the median cell's, so there it is not told apart")


# -- the normalisation set, both ways -----------------------------------------------------------

def test_normalised_returns_over_the_table_or_over_a_reference_set():
    rows = [{"env": "T", "score": 10.0}, {"env": "T", "score": 20.0}, {"env": "U", "score": 5.0}]
    assert SC.normalized_returns(rows) == [0.0, 1.0, 1.0]   # each task over the rows alone
    ref = [{"env": "T", "score": 0.0}, {"env": "T", "score": 40.0}, {"env": "T", "score": 99.0, "status": "failed"}]
    assert SC.normalized_returns(rows, reference=ref) == [0.25, 0.5, 1.0]   # T over the finished reference and rows
    cells = SC.cell_scores([dict(r, method="m", status="finished") for r in rows[:2]], ("method",), reference=ref)
    assert cells[("m",)]["mean"] == pytest.approx(0.375)


def test_paper_set_is_every_finished_run_of_our_methods_once():
    rows = [{"env": "T", "method": "ppo", "status": "finished", "run_dir": "a", "score": 1.0},
            {"env": "T", "method": "ppo", "status": "finished", "run_dir": "a", "score": 1.0},  # one run, two names
            {"env": "T", "method": "ppo-cma-m", "status": "pending", "run_dir": "b", "score": ""},
            {"env": "T", "method": "sb3-ppo", "status": "finished", "run_dir": "c", "score": 9.0},  # outside baseline
            {"env": "T", "method": "ablation-no-mirror", "status": "finished", "run_dir": "d", "score": 2.0}]
    assert [r["run_dir"] for r in A.paper_set(rows)] == ["a", "d"]


def test_a_reading_that_turns_with_the_normalisation_set_is_said_so():
    """Two tasks: over the table alone, x has the highest score; a run of another table that scores far
    above both on task A squeezes A's normalised returns, and then y has it."""
    def rows_of(method, env, scores):
        return [{"env": env, "method": method, "seed": k, "status": "finished", "score": s, "run_dir": f"{method}{env}{k}"}
                for k, s in enumerate(scores)]

    table = (rows_of("ablation-no-mirror", "A", [10, 11]) + rows_of("ablation-no-mirror", "B", [0, 1])
             + rows_of("ppo-cma-m", "A", [0, 1]) + rows_of("ppo-cma-m", "B", [5, 6]))
    paper = table + rows_of("ppo", "A", [100])
    methods = ("ablation-no-mirror", "ppo-cma-m")
    own = A.ablation_rows(table, methods, reps=200)
    wide = A.ablation_rows(table, methods, reps=200, reference=paper)
    assert max(own, key=lambda r: r["score"])["method"] == "ablation-no-mirror"
    assert max(wide, key=lambda r: r["score"])["method"] == "ppo-cma-m"
    turned = A.changed_readings(A.ablation_readings(wide), A.ablation_readings(own), "the table's own 8 runs")
    assert turned.startswith("normalised over the table's own 8 runs instead, the readings turn: ")
    assert ("the highest score is No mirroring of negative-advantage actions's (rather than: the highest score is "
            "Full PPO-CMA's)") in turned
    assert "the scores do not rise with each component (rather than: the scores rise with each component)" in turned
    same = A.changed_readings(A.ablation_readings(own), A.ablation_readings(own), "X")
    assert same == "normalised over X instead, every one of these readings stays as it is"
