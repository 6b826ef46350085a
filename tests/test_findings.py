"""ppocma.analysis.findings reads the shipped results the way the chapters do, and ppocma_viz.findings
draws them; the preface's summary and the closing chapter glue these numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ppocma.analysis import findings as F
from ppocma.analysis.study import TABLE1_VARIANTS, load_study

RESULTS = Path(__file__).resolve().parents[1] / "book" / "results"


def test_ahead_reads_bands_of_one_std():
    a, b = np.array([10.0, 12.0]), np.array([1.0, 3.0])
    assert F.ahead(a, b) == "ahead" and F.ahead(b, a) == "behind"
    assert F.ahead(np.array([10.0, 12.0]), np.array([11.0, 13.0])) == "level"


def test_the_quadratic_findings_agree_with_the_studies():
    q = F.quadratic(RESULTS / "didactic")
    summary = load_study("methods", RESULTS / "didactic").summary()
    assert q["methods"]["ppo"]["median"] == summary["ppo"]["median"]
    assert q["methods"]["ppo-cma-m"]["seeds"] == summary["ppo-cma-m"]["seeds"]
    assert q["order"] == list(TABLE1_VARIANTS) and q["best"] in q["table1"]
    t1 = load_study("table1", RESULTS / "didactic")
    for v, row in q["table1"].items():
        assert row["low"] <= row["score"] <= row["high"]
        assert row["final"] == pytest.approx(float(np.median(t1.final(v))))
    # the flags are what the intervals say
    ci = {v: (r["low"], r["high"]) for v, r in q["table1"].items()}
    first = q["order"][0]
    assert q["rank_mu_separates"] == all(ci[first][1] < ci[v][0] for v in q["order"][1:])


def test_the_suite_and_humanoid_returns_are_per_task_and_method():
    suite = F.suite_at(RESULTS)
    assert suite and all(set(m) >= {"ppo-cma-m", "ppo", "sb3-ppo"} for m in suite.values())
    assert all("-" not in task for task in suite)
    assert all(np.all(np.isfinite(x)) and len(x) >= 1 for m in suite.values() for x in m.values())
    hum = F.humanoid_at(RESULTS)
    assert set(hum) == set(F.HUMANOID_SPECS.values())
    assert all(set(h) == set(F.MILESTONES) for h in hum.values())
    assert all(len(hum[m][5e6]) >= 1 for m in hum)


def test_the_findings_figures_draw(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ppocma_viz.findings import findings_figure, wall_time_figure

    suite = {"Hopper": {"ppo-cma-m": np.array([3.0, 4.0]), "ppo": np.array([1.0]), "sb3-ppo": np.array([2.0])}}
    hum = {m: {5e6: np.array([v, v + 1])} for m, v in (("ppo-cma-m", 10.0), ("ppo", 1.0), ("sb3-ppo", 2.0))}
    fig = findings_figure(suite, hum)
    left = fig.axes[0]
    ys = {line.get_label(): line.get_ydata()[0] for line in left.get_lines()}
    assert sorted(ys.values()) == pytest.approx([0.0, 0.4, 1.0])  # means 1, 2, 3.5
    fig.savefig(tmp_path / "f.png")
    fig2 = wall_time_figure({"suite": [0.5, 1.5], "humanoid": [20.0]})
    assert [t.get_text() for t in fig2.axes[0].get_yticklabels()] == ["suite", "humanoid"]
    plt.close("all")
