"""The kernel-free slider panel: its grid, the quantised data read from the records, the shipped
files, and the player in Debian's Chromium (opened from file:// in a temp dir, no server, no book
build).  :func:`inline_panel_problems` is also the check of the panel inside the built PPO chapter
(tests/test_book.py's one build)."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from ppocma_viz import panel_data as pdata
from waiting import family, until

ROOT = Path(__file__).resolve().parents[1]
PANEL = ROOT / "book" / "static" / "panel"
FAST = {"minibatch_steps": 10, "pretrain_steps": 100}
"""Short runs for the tests: K = 10 and 100 pretraining batches (the data's layout does not depend on them)."""


def _index(folder: Path = PANEL) -> dict:
    text = (folder / "data-index.js").read_text()
    m = re.fullmatch(r"PPOCMA_PANEL\.setIndex\((.*)\);\n", text, flags=re.S)
    assert m, "data-index.js is not one PPOCMA_PANEL.setIndex(...) call"
    return json.loads(m.group(1))


# --- the grid ---------------------------------------------------------------------------------

def test_the_grid_crosses_each_method_only_with_its_own_keys():
    g = pdata.PanelGrid()
    counts = {m: len(g.settings(m)) for m in g.methods}
    assert counts == {"pg": 15, "pg-pos": 15, "ppo": 60, "ppo-cma": 60, "ppo-cma-m": 60}
    assert all(set(s) == {"N", "seed"} for s in g.settings("pg"))
    assert {s["epsilon"] for s in g.settings("ppo")} == {0.05, 0.1, 0.2, 0.3}
    assert {s["H"] for s in g.settings("ppo-cma-m")} == {1, 3, 5, 9}
    assert pdata.run_key({"N": 64, "epsilon": 0.05, "seed": 2}) == "N=64,epsilon=0.05,seed=2"


def test_bad_grids_name_the_problem():
    with pytest.raises(ValueError, match="unknown method.*choose from pg, pg-pos"):
        pdata.PanelGrid(methods=("ppo", "trpo"))
    with pytest.raises(ValueError, match="N needs distinct values"):
        pdata.PanelGrid(N=(16, 16))
    with pytest.raises(ValueError, match="grid's own keys"):
        pdata.PanelGrid(overrides={"history_len": 3})


def test_kept_states_include_the_start_the_stride_and_each_phase_end():
    phases = np.array([0] * 7 + [1] * 7)
    assert pdata.kept_states(phases, 5).tolist() == [0, 5, 7, 10, 14]


# --- the data, read from the records -------------------------------------------------------------

@pytest.fixture(scope="module")
def short_run():
    return pdata.run_setting("ppo-cma-m", {"N": 16, "H": 3, "seed": 1}, iterations=3, overrides=FAST)


def test_the_quantised_run_redraws_the_records(short_run):
    blob = pdata.extract_run(short_run, stride=3)
    assert blob["states"] == [0, 3, 6, 9, 10, 12, 15, 18, 20]  # both phase ends kept (10, 20)
    decoded = pdata.decode_run(blob, len(short_run))
    for e, d in zip(short_run, decoded):
        adv = e["advantages_raw"]
        pos = np.flatnonzero(adv > 0)
        assert d["n_pos"] == pos.size and d["n_mir"] == e["mirrored_index"].size > 0
        std0 = np.sqrt(np.diag(e["step_cov"][0, 0]))
        # positive samples first, then the mirrored negatives: within 0.04 std of the records
        np.testing.assert_allclose(d["actions"][:pos.size], e["actions"][pos], atol=0.04 * std0.max())
        np.testing.assert_allclose(d["actions"][pos.size:pos.size + d["n_mir"]], e["actions"][e["mirrored_index"]],
                                   atol=0.04 * std0.max())
        np.testing.assert_allclose(d["mirrored"], e["mirrored_actions"], atol=0.04 * std0.max())
        np.testing.assert_allclose(d["mean"], e["step_mean"][blob["states"], 0], atol=1e-3)
        np.testing.assert_allclose(d["std"], np.sqrt(np.diagonal(e["step_cov"][blob["states"], 0], axis1=1, axis2=2)),
                                   rtol=1e-3)


def test_a_trace_that_is_not_2d_policy_is_refused(short_run):
    from ppocma.records import Trace

    with pytest.raises(ValueError, match="kind 'policy'"):
        pdata.extract_run(Trace("es", {}, short_run.entries))


@pytest.mark.slow
def test_the_data_files_are_deterministic_and_do_not_depend_on_processes(tmp_path):
    grid = pdata.PanelGrid(N=(16,), H=(1,), epsilon=(0.2,), seed=(0,), methods=("pg", "ppo-cma-m"),
                           iterations=2, step_stride=4, overrides=FAST)
    a = pdata.build_panel_data(tmp_path / "a", grid, processes=1, progress=False)
    b = pdata.build_panel_data(tmp_path / "b", grid, processes=2, progress=False)
    for name in ("data-index.js", "data-pg.js", "data-ppo-cma-m.js"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    assert a == b and a["bytes"] == sum(p.stat().st_size for p in (tmp_path / "a").glob("data-*.js"))
    assert _index(tmp_path / "a")["methods"]["ppo-cma-m"]["keys"] == ["N", "H", "seed"]
    # read back: the same numbers as the runs' records, and the book page's figure from them
    index, runs = pdata.read_panel_data(tmp_path / "a")
    assert set(runs["ppo-cma-m"]) == {"N=16,H=1,seed=0"} and len(runs["pg"]["N=16,seed=0"]) == 2
    fig = pdata.final_state_figure(tmp_path / "a", H=1, epsilon=0.2)
    assert [len(ax.get_lines()) for ax in fig.axes] == [2, 2]
    with pytest.raises(ValueError, match="no data-index.js.*ppocma-viz panel-data"):
        pdata.read_panel_data(tmp_path)


@pytest.mark.slow
def test_reuse_adds_seeds_to_shipped_data_with_the_bytes_of_a_full_build(tmp_path):
    small = dict(N=(16,), H=(1,), epsilon=(0.2,), methods=("pg", "ppo-cma-m"), iterations=2, step_stride=4,
                 overrides=FAST)
    pdata.build_panel_data(tmp_path / "a", pdata.PanelGrid(seed=(0,), **small), processes=1, progress=False)
    both = pdata.PanelGrid(seed=(0, 1), **small)
    assert set(pdata.shipped_runs(tmp_path / "a", both)) == {("pg", "N=16,seed=0"), ("ppo-cma-m", "N=16,H=1,seed=0")}
    grown = pdata.build_panel_data(tmp_path / "a", both, processes=1, progress=False, reuse=True)
    full = pdata.build_panel_data(tmp_path / "b", both, processes=1, progress=False)
    assert grown["reused"] == 2 and full["reused"] == 0
    for name in ("data-index.js", "data-pg.js", "data-ppo-cma-m.js"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    # files of another layout are not reused
    assert pdata.shipped_runs(tmp_path / "a", pdata.PanelGrid(seed=(0, 1), **{**small, "step_stride": 5})) == {}


# --- the shipped files ----------------------------------------------------------------------------

def test_the_shipped_data_cover_the_grid_and_stay_small():
    ix = _index()
    assert ix["grid"]["N"] == [16, 32, 64, 128, 256] and ix["grid"]["H"] == [1, 3, 5, 9]
    assert ix["grid"]["epsilon"] == [0.05, 0.1, 0.2, 0.3] and len(ix["grid"]["seed"]) >= 1
    assert list(ix["methods"]) == list(pdata.PANEL_METHODS)
    grid = pdata.PanelGrid(N=tuple(ix["grid"]["N"]), H=tuple(ix["grid"]["H"]),
                           epsilon=tuple(ix["grid"]["epsilon"]), seed=tuple(ix["grid"]["seed"]))
    for method, info in ix["methods"].items():
        text = (PANEL / info["file"]).read_text()
        assert len(text) == info["bytes"]
        runs = json.loads(text[len("PPOCMA_PANEL.add("):-len(");\n")])["runs"]
        assert sorted(runs) == sorted(pdata.run_key(s) for s in grid.settings(method)), method
    # the index counts the method files; panel_data_bytes counts every data-*.js, the index too
    assert pdata.panel_data_bytes(PANEL) == ix["bytes"] + (PANEL / "data-index.js").stat().st_size
    assert ix["bytes"] < 4_000_000, f"the panel ships {ix['bytes']} bytes; keep it small"


# --- the player in a browser ----------------------------------------------------------------------

# ``browser``: one headless Chromium per session (tests/conftest.py)

def wait_js(page, expression: str, arg=None) -> None:
    """``page.wait_for_function(expression, arg=arg)`` on the progress of this process's threads and
    descendants (Chromium among them), not on one fixed timeout (tests/waiting.py)."""
    from playwright.sync_api import TimeoutError as PageTimeout

    def attempt() -> bool:
        try:
            page.wait_for_function(expression, arg=arg, timeout=1000)
            return True
        except PageTimeout:
            return False
    waited = until(attempt, family(), cpu=120, poll=0)
    assert waited, f"{expression}: {waited}"


@pytest.fixture(scope="module")
def panel_page(browser, tmp_path_factory):
    folder = tmp_path_factory.mktemp("panel")
    for f in PANEL.iterdir():
        shutil.copy(f, folder / f.name)
    errors: list[str] = []
    page = browser.new_page(viewport={"width": 1000, "height": 700})
    page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    page.on("console", lambda m: errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    page.on("request", lambda r: errors.append(f"network request: {r.url}") if not r.url.startswith("file://") else None)
    page.goto((folder / "panel.html").as_uri())
    wait_js(page, "window.PPOCMA_PANEL && PPOCMA_PANEL.panels.length === 1 "
           "&& PPOCMA_PANEL.panels[0].draws > 0")
    yield page, errors
    page.close()


def _canvas(page) -> str:
    return hashlib.sha1(page.evaluate("PPOCMA_PANEL.panels[0].canvas.toDataURL()").encode()).hexdigest()


def _set(page, selector: str, value) -> None:
    """Set a control as a reader would: its value, then the event the player listens to."""
    draws = page.evaluate("""([sel, v]) => { const e = document.querySelector(sel), n = PPOCMA_PANEL.panels[0].draws;
        e.value = v; e.dispatchEvent(new Event(e.tagName === 'SELECT' ? 'change' : 'input', {bubbles: true}));
        return n; }""", [selector, value])
    # a method's data file loads asynchronously the first time: wait for the redraw
    wait_js(page, "(n) => PPOCMA_PANEL.panels[0].draws > n", arg=draws)


def test_every_control_redraws_the_canvas_without_errors(panel_page):
    page, errors = panel_page
    rng = lambda name: f".ppocma-panel input[aria-label='{name}']"  # noqa: E731
    seen = {_canvas(page)}
    assert page.evaluate("PPOCMA_PANEL.panels[0].method") == "ppo-cma-m"
    seeds = page.evaluate("PPOCMA_PANEL.index.grid.seed.length")
    moves = [(rng("iteration"), 6), (rng("step"), 12),
             (rng("N"), 4), (rng("H"), 0)] + ([(rng("seed"), seeds - 1)] if seeds > 1 else []) + [
             (".ppocma-panel select", "ppo"), (rng("epsilon"), 0), (rng("step"), 3),
             (".ppocma-panel select", "pg"), (".ppocma-panel select", "pg-pos"), (".ppocma-panel select", "ppo-cma"),
             (rng("iteration"), 20)]
    for selector, value in moves:
        before = _canvas(page)
        _set(page, selector, value)
        after = _canvas(page)
        assert after != before, f"moving {selector} to {value!r} did not change the canvas"
        seen.add(after)
    assert len(seen) == len(moves) + 1
    # zooming to the iteration changes the axes (the last iteration sits in a corner of the run's view)
    before = _canvas(page)
    page.check(".ppocma-panel input[aria-label='zoom']")
    assert _canvas(page) != before
    # a key the method does not use is off: PG has no H and no epsilon
    _set(page, ".ppocma-panel select", "pg")
    assert page.evaluate("document.querySelector(\".ppocma-panel input[aria-label='H']\").disabled")
    assert page.evaluate("document.querySelector(\".ppocma-panel input[aria-label='epsilon']\").disabled")
    assert not errors, errors


def test_the_canvas_shows_the_papers_colours_and_the_legend_only_what_is_drawn(panel_page):
    page, errors = panel_page
    _set(page, ".ppocma-panel select", "ppo-cma-m")
    _set(page, ".ppocma-panel input[aria-label='iteration']", 3)
    counts = page.evaluate("""() => { const c = PPOCMA_PANEL.panels[0].canvas, g = c.getContext('2d');
        const d = g.getImageData(0, 0, c.width, c.height).data; let green = 0, red = 0, black = 0;
        for (let i = 0; i < d.length; i += 4) { const [r, gg, b] = [d[i], d[i+1], d[i+2]];
            if (Math.abs(r - 0x2c) < 30 && Math.abs(gg - 0xa0) < 30 && Math.abs(b - 0x2c) < 30) green++;
            if (Math.abs(r - 0xd6) < 30 && Math.abs(gg - 0x27) < 30 && Math.abs(b - 0x28) < 30) red++;
            if (r < 40 && gg < 40 && b < 40) black++; }
        return {green, red, black}; }""")
    assert counts["green"] > 50 and counts["red"] > 20 and counts["black"] > 50, counts
    legend = page.evaluate("document.querySelector('.ppocma-panel .pp-legend').textContent")
    assert "mirrored" in legend and "trail of past means" in legend and "optimum" in legend
    _set(page, ".ppocma-panel select", "ppo")
    assert "mirrored" not in page.evaluate("document.querySelector('.ppocma-panel .pp-legend').textContent")
    note = page.evaluate("document.querySelector('.ppocma-panel .pp-note').textContent")
    assert "subsampled" in note and "kB" in note
    assert not errors, errors


def test_play_steps_whole_iterations_and_steps_walks_one_iteration(panel_page):
    page, errors = panel_page
    _set(page, ".ppocma-panel select", "ppo-cma-m")
    _set(page, ".ppocma-panel input[aria-label='iteration']", 1)
    _set(page, ".ppocma-panel input[aria-label='step']", 0)
    last = page.evaluate("PPOCMA_PANEL.index.methods['ppo-cma-m'].states.length - 1")
    # play: each frame is an iteration after its update (the last kept step), never a step between
    page.evaluate("""() => { const p = PPOCMA_PANEL.panels[0], orig = p.draw.bind(p); window.__seen = [];
        p.draw = function () { orig(); window.__seen.push([p.iteration, p.state]); }; }""")
    page.click(".ppocma-panel button[aria-label='play']")
    wait_js(page, "PPOCMA_PANEL.panels[0].iteration >= 3")
    page.click(".ppocma-panel button[aria-label='play']")
    assert not page.evaluate("PPOCMA_PANEL.panels[0].playing")
    seen = page.evaluate("window.__seen")
    assert seen[:3] == [[1, last], [2, last], [3, last]], seen
    # steps: the kept minibatch steps of the shown iteration, which stays
    _set(page, ".ppocma-panel input[aria-label='step']", 0)
    page.evaluate("window.__seen = []")
    page.click(".ppocma-panel button[aria-label='play steps']")
    wait_js(page, "PPOCMA_PANEL.panels[0].state >= 3")
    page.click(".ppocma-panel button[aria-label='play steps']")
    seen = page.evaluate("window.__seen")
    assert [s for _, s in seen[:3]] == [1, 2, 3] and {i for i, _ in seen} == {page.evaluate(
        "PPOCMA_PANEL.panels[0].iteration")}, seen
    page.evaluate("() => { const p = PPOCMA_PANEL.panels[0]; delete p.draw; }")
    assert not errors, errors


def _panel_set(page, i: int, label: str, value) -> None:
    """Set the control ``label`` (aria-label) of the page's i-th panel and fire its event."""
    page.evaluate("""([i, label, v]) => { const p = PPOCMA_PANEL.panels[i], n = p.draws;
        const e = p.root.querySelector(`[aria-label='${label}']`);
        if (e.type === 'checkbox') { e.checked = v; e.dispatchEvent(new Event('change', {bubbles: true})); }
        else { e.value = v; e.dispatchEvent(new Event(e.tagName === 'SELECT' ? 'change' : 'input', {bubbles: true})); } }""",
                  [i, label, value])


def _panel_canvas(page, i: int) -> str:
    return hashlib.sha1(page.evaluate("(i) => PPOCMA_PANEL.panels[i].canvas.toDataURL()", i).encode()).hexdigest()


def inline_panel_problems(page, i: int = 0, method: str | None = None) -> list[str]:
    """The i-th panel of an open page, as a reader uses it: it has drawn (with ``method`` preset),
    starts in the fixed scale, redraws its canvas for every N, keeps its axes (picture and strip)
    while N moves in the fixed scale, and fits them to each run when the fixed scale is off."""
    wait_js(page, "(i) => window.PPOCMA_PANEL && PPOCMA_PANEL.panels.length > i && PPOCMA_PANEL.panels[i].draws > 0",
            arg=i)
    p = f"PPOCMA_PANEL.panels[{i}]"
    problems = []
    if method and page.evaluate(f"{p}.method") != method:
        problems.append(f"panel {i} shows {page.evaluate(f'{p}.method')}, not its preset {method}")
    if not page.evaluate(f"{p}.fixed.checked"):
        problems.append(f"panel {i} does not start in the fixed scale")
    _panel_set(page, i, "fixed scale", True)
    n_values = page.evaluate("PPOCMA_PANEL.index.grid.N.length")
    first = page.evaluate(f"{p}.sliders.N.input.value")
    canvases, views, fitted = set(), set(), set()
    for k in range(n_values):
        draws = page.evaluate(f"{p}.draws")
        _panel_set(page, i, "N", k)
        if page.evaluate(f"{p}.draws") == draws:
            problems.append(f"panel {i}: moving N to its value {k} did not redraw")
        canvases.add(_panel_canvas(page, i))
        views.add(json.dumps([page.evaluate(f"{p}.view"), page.evaluate(f"{p}.stripView")], sort_keys=True))
    if len(canvases) < n_values:
        problems.append(f"panel {i}: {n_values} values of N drew only {len(canvases)} different canvases")
    if len(views) != 1:
        problems.append(f"panel {i}: the fixed scale changed the axes as N moved: {sorted(views)}")
    _panel_set(page, i, "fixed scale", False)
    for k in range(n_values):
        _panel_set(page, i, "N", k)
        fitted.add(json.dumps(page.evaluate(f"{p}.view"), sort_keys=True))
    if len(fitted) < 2:
        problems.append(f"panel {i}: without the fixed scale every N has the same axes (the check would be vacuous)")
    _panel_set(page, i, "fixed scale", True)
    _panel_set(page, i, "N", int(first))
    return problems


def _open(browser, folder: Path, name: str):
    """A fresh page of ``folder/name`` with its JavaScript errors and network requests collected."""
    errors: list[str] = []
    page = browser.new_page(viewport={"width": 1000, "height": 700})
    page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    page.on("console", lambda m: errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    page.on("request", lambda r: errors.append(f"network request: {r.url}") if not r.url.startswith("file://") else None)
    page.goto((folder / name).as_uri())
    return page, errors


def test_the_fixed_scale_keeps_the_axes_across_settings_and_methods(browser, tmp_path):
    """In the fixed scale (on by default) the axes are the teaser's box for every run, so an
    ellipse's size compares across N, H, epsilon, seeds and methods; off, they fit each run."""
    for f in PANEL.iterdir():
        shutil.copy(f, tmp_path / f.name)
    page, errors = _open(browser, tmp_path, "panel.html")
    try:
        assert inline_panel_problems(page, 0, "ppo-cma-m") == []
        view = page.evaluate("PPOCMA_PANEL.panels[0].view")
        assert view == {"x0": -2, "x1": 1, "y0": -2, "y1": 1}
        for label, value in [("H", 0), ("seed", 1), ("iteration", 20), ("method", "ppo"), ("epsilon", 0),
                             ("method", "pg"), ("N", 4)]:
            _panel_set(page, 0, label, value)
            wait_js(page, "PPOCMA_PANEL.panels[0].run && PPOCMA_PANEL.panels[0].draws > 0")
            assert page.evaluate("PPOCMA_PANEL.panels[0].view") == view, (label, value)
            assert page.evaluate("PPOCMA_PANEL.panels[0].stripView") == {"y0": 0.001, "y1": 3}, (label, value)
        # ticking zoom unticks the fixed scale (and back)
        _panel_set(page, 0, "zoom", True)
        assert not page.evaluate("PPOCMA_PANEL.panels[0].fixed.checked")
        assert page.evaluate("PPOCMA_PANEL.panels[0].view") != view
        _panel_set(page, 0, "fixed scale", True)
        assert not page.evaluate("PPOCMA_PANEL.panels[0].zoom.checked")
    finally:
        page.close()
    assert not errors, errors


def test_several_panels_on_one_page_start_from_their_presets(browser, tmp_path):
    """Three panels and the player's script twice: it runs once, loads each data file once, and each
    panel starts from its data-* presets; a preset outside the grid is reported, naming the grid's
    values, and the default is shown."""
    for f in PANEL.iterdir():
        shutil.copy(f, tmp_path / f.name)
    (tmp_path / "three.html").write_text("""<!DOCTYPE html><html><head><meta charset="utf-8"></head><body>
<div class="ppocma-panel" data-method="ppo" data-N="32" data-epsilon="0.1" data-seed="1"
     data-iteration="last" data-step="last"></div><script src="panel.js"></script>
<p>between the panels</p>
<div class="ppocma-panel" data-method="pg-pos" data-iteration="1" data-step="3" data-fixed-scale="off"></div>
<div class="ppocma-panel" data-method="ppo-cma-m" data-N="100" data-H="9"></div><script src="panel.js"></script>
</body></html>""")
    page, errors = _open(browser, tmp_path, "three.html")
    try:
        wait_js(page, "window.PPOCMA_PANEL && PPOCMA_PANEL.panels.length === 3 && PPOCMA_PANEL.panels.every(p => p.draws > 0)")
        got = page.evaluate("""PPOCMA_PANEL.panels.map(p => [p.method, p.runKey, p.iteration, p.state,
            p.fixed.checked])""")
        states = page.evaluate("PPOCMA_PANEL.index.methods.ppo.states.length")
        assert got == [["ppo", "N=32,epsilon=0.1,seed=1", 20, states - 1, True],
                       ["pg-pos", "N=64,seed=0", 1, 3, False],
                       ["ppo-cma-m", "N=64,H=9,seed=0", 1, 0, True]], got
        assert page.evaluate("document.querySelectorAll('script[src$=\"data-index.js\"]').length") == 1
        loaded = page.evaluate("Array.from(document.querySelectorAll('script[src*=\"data-\"]'), s => s.src)")
        assert len(loaded) == len(set(loaded)), loaded
        warn = page.evaluate("PPOCMA_PANEL.panels[2].warn.textContent")
        assert 'data-N="100"' in warn and "16, 32, 64, 128, 256" in warn and "N = 64" in warn, warn
        assert page.evaluate("PPOCMA_PANEL.panels[0].warn.textContent") == ""
        # each panel redraws on its own: moving the first one's N leaves the others' canvases
        others = [_panel_canvas(page, 1), _panel_canvas(page, 2)]
        _panel_set(page, 0, "N", 0)
        assert page.evaluate("PPOCMA_PANEL.panels[0].runKey") == "N=16,epsilon=0.1,seed=1"
        assert [_panel_canvas(page, 1), _panel_canvas(page, 2)] == others
    finally:
        page.close()
    assert [e for e in errors if "network" in e or "error" in e] == [], errors


def test_the_standalone_page_has_a_heading_and_instructions():
    """panel.html is a shipped file (``ppocma-viz panel-data`` writes only the data-*.js files)."""
    from bs4 import BeautifulSoup

    soup = BeautifulSoup((PANEL / "panel.html").read_text(), "html.parser")
    assert "without a kernel" in soup.h1.get_text()
    text = soup.get_text(" ", strip=True)
    for word in ("fixed scale", "play", "steps", "strip", "std", "distance", "iteration"):
        assert word in text, word
    assert soup.select("div.ppocma-panel") and soup.find("script", src="panel.js")
    assert "panel.html" not in (ROOT / "ppocma_viz" / "panel_data.py").read_text()


def test_every_methods_data_loads_ahead_so_a_first_switch_redraws_at_once(browser, tmp_path):
    """After the first picture the player loads the other methods' files on its own: a first
    switch of the method then redraws inside its input event, without waiting for a script."""
    for f in PANEL.iterdir():
        shutil.copy(f, tmp_path / f.name)
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto((tmp_path / "panel.html").as_uri())
        wait_js(page, "window.PPOCMA_PANEL && PPOCMA_PANEL.prefetched > 0")
        assert page.evaluate("Object.keys(PPOCMA_PANEL.data).sort()") == \
            sorted(page.evaluate("Object.keys(PPOCMA_PANEL.index.methods)"))
        for m in ("pg", "ppo", "ppo-cma"):
            drawn = page.evaluate("""(m) => { const e = document.querySelector('.ppocma-panel select'),
                p = PPOCMA_PANEL.panels[0], n = p.draws; e.value = m;
                e.dispatchEvent(new Event('change', {bubbles: true})); return p.draws - n; }""", m)
            assert drawn == 1, f"switching to {m} did not redraw synchronously"
        # the decoded run is kept: switching back to a setting decodes nothing again
        again = page.evaluate("""() => { const p = PPOCMA_PANEL.panels[0], run = p.run,
            e = document.querySelector('.ppocma-panel select');
            e.value = 'pg'; e.dispatchEvent(new Event('change', {bubbles: true}));
            e.value = 'ppo-cma'; e.dispatchEvent(new Event('change', {bubbles: true}));
            return p.run === run; }""")
        assert again
    finally:
        page.close()
    assert not errors, errors


def test_missing_data_says_how_to_rebuild_it(browser, tmp_path):
    shutil.copy(PANEL / "panel.js", tmp_path / "panel.js")
    shutil.copy(PANEL / "panel.html", tmp_path / "panel.html")
    page = browser.new_page()
    try:
        page.goto((tmp_path / "panel.html").as_uri())
        wait_js(page, "PPOCMA_PANEL.errors.length > 0")
        text = page.evaluate("document.querySelector('.ppocma-panel').textContent")
    finally:
        page.close()
    assert "did not load" in text and "ppocma-viz panel-data" in text


def test_cli_reuse_runs_nothing_when_the_folder_holds_the_grid(tmp_path, capsys):
    from ppocma_viz.cli import main

    grid = pdata.PanelGrid(N=(16,), H=(1,), epsilon=(0.2,), seed=(0,), methods=("pg",), iterations=2, step_stride=4,
                           overrides=FAST)
    pdata.build_panel_data(tmp_path, grid, processes=1, progress=False)
    before = (tmp_path / "data-pg.js").read_bytes()
    args = ["panel-data", "--out", str(tmp_path), "--reuse", "--N", "16", "--H", "1", "--eps", "0.2", "--seeds", "0",
            "--methods", "pg", "--iterations", "2", "--step-stride", "4", "--processes", "1"]
    assert main(args) == 0
    assert "for 1 runs, 1 of them kept from the old files" in capsys.readouterr().out
    assert (tmp_path / "data-pg.js").read_bytes() == before
