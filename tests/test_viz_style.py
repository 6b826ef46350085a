"""One colour and one name per method, from the one style table (issue 30.5).

Walks the figure, animation, panel and viewer code for colours written outside ppocma_viz/style.py,
checks that the kernel-free player's colours and names are the table's, and draws the figures that
plot methods from tiny data to see each method in its table colour."""

from __future__ import annotations

import json
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np
import pytest
from matplotlib.colors import to_hex

from ppocma.analysis.study import STUDIES, SeedStudy, _variants
from ppocma_viz import style

ROOT = Path(__file__).resolve().parents[1]
HEX = re.compile(r"""["']#[0-9a-fA-F]{3,8}["']""")
# a colour keyword given a literal string ("none" is no colour)
NAMED = re.compile(r"""\b(?:color|colors|fc|ec|facecolor|facecolors|edgecolor|edgecolors|cmap|sky_color|ground_color)"""
                   r"""\s*=\s*["']([^"']+)["']""")
STRUCTURE = {"POSITIVE": style.POSITIVE, "NEGATIVE": style.NEGATIVE, "MEAN": style.MEAN, "TRAIL": style.TRAIL,
             "CONTOUR": style.CONTOUR, "PRUNED": style.PRUNED, "OLD": style.OLD, "HISTORY": style.HISTORY,
             "OPTIMUM": style.OPTIMUM}


def _code_files():
    files = sorted((ROOT / "ppocma_viz").rglob("*.py"))
    assert len(files) > 20
    return [f for f in files if f.name != "style.py" or f.parent.name != "ppocma_viz"]


def test_no_colour_is_written_outside_the_style_module():
    problems = []
    for f in _code_files():
        for n, line in enumerate(f.read_text().splitlines(), 1):
            for m in HEX.finditer(line):
                problems.append(f"{f.relative_to(ROOT)}:{n}: hex colour {m.group(0)}")
            for m in NAMED.finditer(line):
                if m.group(1) != "none":
                    problems.append(f"{f.relative_to(ROOT)}:{n}: colour name {m.group(1)!r}")
    assert not problems, "colours belong in ppocma_viz/style.py:\n" + "\n".join(problems)


def test_the_scan_would_catch_a_planted_colour():
    planted = 'ax.plot(x, y, color="orange")\nax.fill(x, y, fc="#ff7f0e")\nax.imshow(a, cmap="magma")\n'
    found = [m.group(1) for m in NAMED.finditer(planted)] + [m.group(0) for m in HEX.finditer(planted)]
    assert found == ["orange", "#ff7f0e", "magma", '"#ff7f0e"']


def test_one_colour_and_one_name_per_method():
    assert set(style.METHOD_COLORS) == set(style.METHOD_LABELS)
    from ppocma.config import PRESETS

    assert set(PRESETS) | {"sb3-ppo"} <= set(style.METHOD_COLORS)
    # ablation-no-mirror has ppo-cma's switches, so its colour and name; every other method its own
    by_colour: dict[str, set[str]] = {}
    for m, c in style.METHOD_COLORS.items():
        by_colour.setdefault(c, set()).add(m)
        assert style.METHOD_LABELS[m] == style.METHOD_LABELS[sorted(by_colour[c])[0]]
    assert [ms for ms in by_colour.values() if len(ms) > 1] == [{"ppo-cma", "ablation-no-mirror"}]
    assert len(set(style.METHOD_LABELS.values())) == len(by_colour)
    assert style.method_label("ppo-cma-m") == "PPO-CMA-m"
    # no method colour means something else in a figure: samples, mean, optimum, greys, the old ellipse
    for name, c in STRUCTURE.items():
        assert c not in by_colour, f"style.{name} {c} is also {by_colour.get(c)}'s colour"
    # the value map, which hyperparameter values take, holds no method colour
    assert not set(style.value_colors(12)) & set(by_colour)


def test_the_kernel_free_player_uses_the_table():
    js = (ROOT / "book" / "static" / "panel" / "panel.js").read_text()
    colours = dict(re.findall(r'(\w+): "(#[0-9a-f]{6})"', js[js.index("var COLORS"):js.index("var LABELS")]))
    assert colours == {"pos": style.POSITIVE, "neg": style.NEGATIVE, "mir": style.MIRRORED, "mean": style.MEAN,
                       "trail": style.TRAIL, "contour": style.CONTOUR, "old": style.OLD, "opt": style.OPTIMUM,
                       "axis": style.NOTE_TEXT}
    block = js[js.index("var LABELS = ") + len("var LABELS = "):]
    labels = json.loads(block[:block.index("};") + 1])
    assert labels == {m: style.method_label(m) for m in labels}
    assert set(labels) == {"pg", "pg-pos", "ppo", "ppo-cma", "ppo-cma-m"}
    # the strip's curves: each method in its colour of the one table
    block = js[js.index("var METHOD_COLORS = ") + len("var METHOD_COLORS = "):]
    method_colours = json.loads(block[:block.index("};") + 1])
    assert method_colours == {m: style.method_color(m) for m in labels}
    # the fixed scale is the teaser's box
    from ppocma_viz.figures.parts import TEASER_LIMITS

    box = re.search(r"var FIXED_BOX = \[([-\d.]+), ([-\d.]+)\];", js)
    assert box and (float(box.group(1)), float(box.group(2))) == tuple(TEASER_LIMITS)


def _study(name: str, seeds: int = 3, T: int = 4) -> SeedStudy:
    variants = _variants(STUDIES[name]["methods"])
    rng = np.random.default_rng(0)
    data = {v: {"distance": rng.uniform(0.1, 1.0, (seeds, T + 1)), "std": rng.uniform(0.05, 0.3, (seeds, T + 1, 2)),
                "f": -rng.uniform(0.1, 1.0, (seeds, T + 1))} for v in variants}
    return SeedStudy(variants, {v: list(range(seeds)) for v in variants}, T, {}, data)


def _line_colours(fig) -> dict[str, str]:
    return {ln.get_gid(): to_hex(ln.get_color()) for ax in fig.axes for ln in ax.get_lines() if ln.get_gid()}


@pytest.mark.parametrize("name", ["methods", "table1", "table1-far", "ill"])
def test_band_figures_draw_each_method_in_its_colour_and_name(name):
    from ppocma_viz.bands import band_figure

    study = _study(name)
    fig = band_figure(study)
    lines = _line_colours(fig)
    assert lines
    for gid, colour in lines.items():
        variant = gid.split(":")[0]
        assert colour == style.method_color(study.variants[variant]["method"]), gid
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert texts == [style.variant_label(study.variants[v]) for v in study.variants]


def test_a_hyperparameter_sweep_takes_the_value_map_not_a_method_colour():
    from ppocma_viz.bands import band_figure

    study = _study("eps")
    lines = _line_colours(band_figure(study, quantities=("distance",)))
    eps = sorted(study.variants, key=lambda v: study.variants[v]["clip_eps"])
    assert [lines[f"{v}:distance"] for v in eps] == style.value_colors(len(eps))
    assert not set(lines.values()) & set(style.METHOD_COLORS.values())


def test_the_teaser_ratio_panel_and_the_variance_figure_use_the_table():
    from matplotlib.figure import Figure

    from ppocma_viz.figures import draw_ratio, variance_figure
    from ppocma_viz.figures.parts import didactic_traces

    study = _study("methods")
    fig = Figure()
    ax = fig.subplots()
    draw_ratio(ax, study, ["ppo", "ppo-cma-m"], seed=0)
    lines = _line_colours(fig)
    assert set(lines) == {f"{m}:{k}" for m in ("ppo", "ppo-cma-m") for k in ("median", "seed")}
    for gid, colour in lines.items():
        assert colour == style.method_color(gid.split(":")[0])
    # the quantity is one, so the median is solid and the one seed dotted, both in the method's colour
    assert {ln.get_linestyle() for ln in ax.get_lines() if ln.get_gid() and ln.get_gid().endswith(":median")} == {"-"}
    tr = didactic_traces(("ppo", "ppo-cma-m"), seed=0, iterations=2, iteration_budget=16, minibatch_steps=3)
    fig = variance_figure(tr)
    lines = {ln.get_gid(): to_hex(ln.get_color()) for a in fig.axes for ln in a.get_lines() if ln.get_gid() in tr}
    assert lines and all(c == style.method_color(m) for m, c in lines.items())


def test_css_names_are_not_used_as_method_colours():
    # a method colour is a hex string of the table, so the browser viewer and the player draw it too
    assert all(re.fullmatch(r"#[0-9a-f]{6}", c) for c in style.METHOD_COLORS.values())
    assert not set(style.METHOD_COLORS.values()) & {to_hex(c) for c in ("white", "black")}


def test_the_teaser_caption_numbers_are_the_ratio_panels_medians():
    """ratio_summary, which the preface glues into the teaser's caption, reads the medians that the
    ratio panel draws: their range, and the first iteration below 1 std and whether it stays there."""
    from ppocma_viz.figures import ratio_bands, ratio_summary

    ratios = {"ppo": [[6, 6, 7, 8, 9], [5, 6, 7, 8, 8], [7, 7, 7, 9, 8]],           # medians 6 6 7 8 8
              "ppo-cma-m": [[5, 2, 0.8, 1.5, 0.5], [5, 2, 0.6, 1.2, 0.4], [6, 3, 0.9, 0.9, 0.3]]}  # 5 2 .8 1.2 .4
    variants = _variants(STUDIES["methods"]["methods"])
    data = {v: {"distance": np.asarray(ratios.get(v, ratios["ppo"]), dtype=float), "std": np.ones((3, 5, 2)),
                "f": -np.ones((3, 5))} for v in variants}
    study = SeedStudy(variants, {v: [0, 1, 2] for v in variants}, 4, {}, data)
    assert np.allclose(ratio_bands(study, "ppo")[1], [6, 6, 7, 8, 8])
    got = ratio_summary(study)
    assert got["ppo"] == {"low": 6.0, "high": 8.0, "below_one": None, "stays_below": False, "seeds": 3}
    assert got["ppo-cma-m"]["below_one"] == 2 and not got["ppo-cma-m"]["stays_below"]   # 1.2 at iteration 3
    data["ppo-cma-m"]["distance"][:, 3] = 0.7
    assert ratio_summary(study)["ppo-cma-m"]["stays_below"]
    with pytest.raises(ValueError, match="has no variant 'nope'"):
        ratio_summary(study, ("nope",))
