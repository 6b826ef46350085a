"""The book: every chapter executes, holds its figures and animations, and the built site works
offline in a real browser.

The chapters are executed once per test run (jupytext + nbclient, via ``scripts/build_book.py``)
and the HTML site is built from those executed notebooks (Jupyter Book 1 with execution off), in a
temporary folder named after the run's id (``book/_build`` is left alone).  One test checks all of
that build, so that under pytest-xdist one worker builds while the other runs the rest of the
suite; it is the heaviest test of the suite (about four minutes), marked slow.
"""

from __future__ import annotations

import fcntl
import importlib.util
import json
import os
import re
import socket
import subprocess
import tempfile
import urllib.request
from pathlib import Path

import pytest

from waiting import kill_tree, patient, tree, until

ROOT = Path(__file__).resolve().parents[1]
BOOK = ROOT / "book"
OWN_CHAPTERS = ("01_preface", "02_blackbox", "03_negative_advantages", "04_ppo", "05_cma_es", "06_ppo_cma",
                "07_control")
CHROMIUM = "/usr/bin/chromium"  # Debian's; conftest's session-wide `browser` fixture drives it
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"


def _load_build_book():
    spec = importlib.util.spec_from_file_location("build_book", ROOT / "scripts" / "build_book.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


bb = _load_build_book()


# --- the one build of this test run ---------------------------------------------------------------

def _run_id() -> str:
    return os.environ.get("PYTEST_XDIST_TESTRUNUID") or f"single-{os.getpid()}"


ONLY = [s for s in os.environ.get("PPOCMA_BOOK_ONLY", "").split(",") if s]
"""For working on a few chapters: ``PPOCMA_BOOK_ONLY=04_ppo,05_cma_es pytest tests/test_book.py``
builds and checks only those.  Unset (the default, and in CI), every chapter is built."""


@pytest.fixture(scope="session")
def built_book():
    """Execute every chapter and build the site once per test run; shared by xdist workers."""
    out_root = Path(tempfile.gettempdir()) / f"ppocma-book-test-{_run_id()}"
    out_root.mkdir(parents=True, exist_ok=True)
    done = out_root / "summary.json"
    with open(out_root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if done.exists():
            summary = json.loads(done.read_text())
        else:
            lines: list[str] = []
            try:
                summary = bb.build(only=ONLY or None, out_root=out_root, log=lines.append)
                summary["error"] = None
            except bb.BookError as exc:
                summary = {"error": str(exc)}
            summary["log"] = lines
            done.write_text(json.dumps(summary))
    print("\n".join(summary["log"]))
    if summary["error"]:
        pytest.fail("the book did not build:\n" + "\n".join(summary["log"]) + "\n" + summary["error"])
    return summary


PANEL_TAG = 'class="ppocma-panel"'
"""How a page embeds the kernel-free panel (book/static/panel/panel.js): a plain HTML block, which
Sphinx passes through and JupyterLab shows as the div's text (a ``{raw} html`` block would show
there as its source)."""


def embeds_panel(stem) -> bool:
    """Whether a chapter's source embeds the kernel-free panel (its "Try it" since issue 30)."""
    return PANEL_TAG in bb.chapter_source(stem).read_text(encoding="utf-8")


def _notebook(summary, stem):
    import nbformat

    return nbformat.read(Path(summary["stage"]) / f"{stem}.ipynb", as_version=4)


def _outputs(nb):
    for cell in nb.cells:
        for out in cell.get("outputs", ()):
            yield out


# --- the chapters as notebooks (fast) ---------------------------------------------------------------

@pytest.mark.parametrize("stem", bb.chapters())
def test_every_chapter_is_a_myst_notebook_jupytext_opens(stem):
    import jupytext

    path = bb.chapter_source(stem)
    header = path.read_text().split("---")[1]
    assert "format_name: myst" in header
    nb = jupytext.read(path)
    assert nb.metadata["kernelspec"]["name"] == "python3"
    assert sum(c.cell_type == "code" for c in nb.cells) >= 1
    assert sum(c.cell_type == "markdown" for c in nb.cells) >= 1


def test_toc_lists_the_chapters_in_order_with_the_humanoid_chapter_after_control():
    stems = bb.chapters()
    assert stems[: len(OWN_CHAPTERS)] == list(OWN_CHAPTERS)
    assert stems[len(OWN_CHAPTERS)] == "08_humanoid"


_ALLOWED_NUMBER_CONTEXT = re.compile(
    r"(Eq(s)?\.|Fig\.|Figs\.|Table|Sec\.|Alg\.|line|lines|Hansen's|chapter|iteration|Roboschool|Humanoid|v\d|"
    r"MLSP|Jupyter Book)\s*$")


def _prose_numbers(markdown: str) -> list[str]:
    """Numbers typed in a chapter's prose, leaving out math, code, roles, links, headings, and
    references to the paper's equations, figures, tables, sections and algorithm lines."""
    text = re.sub(r"```.*?```", " ", markdown, flags=re.S)           # fenced blocks
    text = re.sub(r":::.*?:::", lambda m: m.group(0).split("\n", 1)[-1], text, flags=re.S)
    text = re.sub(r"\$\$.*?\$\$", " ", text, flags=re.S)              # display math
    text = re.sub(r"\$[^$]+\$", " ", text)                            # inline math
    text = re.sub(r"\{[a-z:]+\}`[^`]*`", " ", text)                   # roles, glue included
    text = re.sub(r"`[^`]*`", " ", text)                              # inline code
    text = re.sub(r"\]\([^)]*\)", "]", text)                          # link targets
    text = re.sub(r"<[^<>\n]+>", " ", text)                            # HTML tags (the panel's data-N="64")
    text = re.sub(r"^#+ .*$", " ", text, flags=re.M)                  # headings
    text = re.sub(r"^\s*\d+\.\s", " ", text, flags=re.M)              # list numbering
    found = []
    for m in re.finditer(r"(?<![\w.])\d+(?:[.,]\d+)*(?:-\d+)?", text):
        before = text[max(0, m.start() - 14): m.start()]
        if _ALLOWED_NUMBER_CONTEXT.search(before) or re.match(r"-D\b", text[m.end():]):
            continue  # a reference to the paper, or a dimension word like "3-D"
        found.append(f"{m.group(0)!r} after {before!r}")
    return found


PROSE_CHAPTERS = OWN_CHAPTERS + ("10_sensitivity", "11_conclusion", "12_appendix")
"""Chapters whose prose the number lint below checks."""


@pytest.mark.parametrize("stem", PROSE_CHAPTERS)
def test_no_number_is_typed_into_the_prose(stem):
    """Every number a chapter states is computed in it ({glue} or printed), not typed in."""
    import jupytext

    nb = jupytext.read(bb.chapter_source(stem))
    prose = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
    assert _prose_numbers(prose) == []


def test_the_prose_lint_leaves_html_attributes_alone():
    assert _prose_numbers('<div class="ppocma-panel" data-N="64" data-epsilon="0.2">text</div>') == []
    assert _prose_numbers('<div data-N="64">N is 64 here</div>')


def test_the_prose_lint_catches_a_typed_number():
    assert _prose_numbers("PPO's std ends at 0.035 after twenty iterations.") != []
    assert _prose_numbers("Eq. 3 and Fig. 2, with {glue:text}`x:.3f` and $N = 64$.") == []


_CAPTION_SETTING = re.compile(r"(epsilon|=|lr|rate|seed|seeds)\s*$")
_CAPTION_ITERATION = re.compile(r"iterations?\s*$|iterations? (\d+, )*\d+ (and|to) $")


def caption_numbers(caption: str) -> list[str]:
    """Numbers typed into a figure caption that describe what the run computed: a decimal ("5.7 to
    8.3 std") or an iteration ("falls below 1 std at iteration 4"), other than a setting after
    "epsilon", "=", "lr" or "seed".  A caption's small integers (a 1-std ellipse, minibatch step 0,
    a 95% interval) are the picture's definitions, not its findings, and stay."""
    text = re.sub(r"\s+", " ", caption)
    text = re.sub(r"\{[a-z:]+\}`[^`]*`", " ", text)      # roles, glue included
    text = re.sub(r"\$[^$]+\$|`[^`]*`", " ", text)        # math, code
    found = []
    for m in re.finditer(r"(?<![\w.])\d+(?:\.\d+)?(?![\w.]*\d)", text):
        before = text[max(0, m.start() - 30): m.start()]
        if _CAPTION_SETTING.search(before) or re.match(r"\d*-D\b", text[m.start():]):
            continue
        if "." in m.group(0) or _CAPTION_ITERATION.search(before):
            found.append(f"{m.group(0)!r} after {before!r}")
    return found


def test_the_caption_lint_tells_a_finding_from_a_setting():
    assert len(caption_numbers("PPO's median stays 5.7 to 8.3 std away; PPO-CMA-m's falls below 1 std\n"
                               "      at iteration 4.")) == 3
    assert caption_numbers("at iterations 1, 5, 9 and 20") != []
    assert caption_numbers("black 1-std ellipse at epsilon 0.2 (seed 0), minibatch steps 0 to K, the "
                           "95% interval, stays {glue:text}`lo:.1f` std away at iteration {glue:text}`it`") == []


@pytest.mark.parametrize("stem", bb.chapters())
def test_no_finding_is_typed_into_a_caption(stem):
    """A caption states the numbers the figure's data give through {glue}, so that it agrees with the
    data when they change (issue 30: the teaser's "5.7 to 8.3 std" and "iteration 4")."""
    import jupytext

    nb = jupytext.read(bb.chapter_source(stem))
    captions = [c.metadata.get("mystnb", {}).get("figure", {}).get("caption", "") for c in nb.cells]
    assert [n for cap in captions for n in caption_numbers(cap)] == []


# --- figures: numbered, captioned, with alt text (fast: the sources) ---------------------------------

_DRAWS = re.compile(r"(_figure\(|_animation\(|jshtml\(|explore\(|learning_curves\(|IFrame\(|<iframe|"
                    r"^fig$|SliderPanel\()", re.M)
_HASH_LIKE = re.compile(r"^[0-9a-f]{16,}(\.(png|jpg|svg))?$|\.(png|jpe?g|svg|gif)$", re.I)


def _figure_cells(stem):
    import jupytext

    nb = jupytext.read(bb.chapter_source(stem))
    return [c for c in nb.cells if c.cell_type == "code" and _DRAWS.search(c.source)]


@pytest.mark.parametrize("stem", bb.chapters())
def test_every_figure_cell_is_a_numbered_captioned_figure_with_alt_text(stem):
    """Each code cell that draws a figure, an animation, a slider panel or a viewer page carries
    MyST-NB figure metadata: a name (so it is numbered and can be referred to), a caption that says
    what to look at, and, for pictures, alt text."""
    cells = _figure_cells(stem)
    assert cells, f"{stem}: no figure cells found"
    for c in cells:
        fig = c.metadata.get("mystnb", {}).get("figure", {})
        head = c.source.strip().splitlines()[0][:60]
        assert str(fig.get("name", "")).startswith("fig-"), f"{stem}: cell {head!r} has no figure name"
        assert len(fig.get("caption", "")) >= 60, f"{stem}: cell {head!r} has no caption that says what to look at"
        if "jshtml(" not in c.source and "iframe" not in c.source.lower():
            alt = c.metadata["mystnb"].get("image", {}).get("alt", "")
            assert len(alt) >= 20 and not _HASH_LIKE.search(alt), f"{stem}: cell {head!r} has no alt text"


def test_figure_names_are_unique_across_the_book():
    names = [c.metadata["mystnb"]["figure"]["name"] for stem in bb.chapters() for c in _figure_cells(stem)
             if "mystnb" in c.metadata]
    assert len(names) == len(set(names)), sorted(n for n in names if names.count(n) > 1)


_UNQUALIFIED_FIG = re.compile(r"(?<![Pp]aper )(?<![Pp]aper's )\bFigs?\.\s*\d+(?![.\d]*\.\d)")
"""A "Fig. N" that does not say "paper": the book's figures are numbered per chapter (Fig. 3.2) and
referred to with {numref}, so a bare "Fig. N" would read as the book's own."""


def unqualified_figure_refs(text: str) -> list[str]:
    """The bits of ``text`` that write "Fig. N" without "paper" before it (a line break between the two,
    as jupytext folds a long caption, counts as a space)."""
    text = re.sub(r"\s+", " ", text)
    return [text[max(0, m.start() - 30): m.end() + 10] for m in _UNQUALIFIED_FIG.finditer(text)]


def test_the_paper_figure_check_tells_the_papers_from_the_books():
    assert unqualified_figure_refs("as in Fig. 4, PPO") and unqualified_figure_refs("Figs. 1")
    assert not unqualified_figure_refs("as in paper Fig. 4 and Paper Fig. 2's rows, the paper's Fig. 1")
    assert not unqualified_figure_refs("Fig. 3.2 is the second figure of chapter 3")
    assert not unqualified_figure_refs("caption: PPO at iterations 1 and 20 (paper\n      Fig. 1, right)")
    assert unqualified_figure_refs("caption: PPO at iterations 1 and 20 (as\n      Fig. 1, right)")


@pytest.mark.parametrize("stem", bb.chapters())
def test_the_prose_and_captions_write_paper_fig_for_the_papers_figures(stem):
    """Prose, captions and printed strings say "paper Fig. N" for the paper's figures (issue 30)."""
    assert unqualified_figure_refs(bb.chapter_source(stem).read_text()) == []


_UNQUALIFIED_TABLE = re.compile(r"(?<![Pp]aper )(?<![Pp]aper's )(?<!Hansen's )(?<!tutorial's )\bTables? \d+(?![.\d]*\.\d)")
"""A "Table N" that does not say "paper": the book's own tables are numbered per chapter (Table 6.1)
and referred to with {numref}; the paper's Table 1 is "paper Table 1"."""


def unqualified_table_refs(text: str) -> list[str]:
    """The bits of ``text`` that write "Table N" without "paper" before it (a folded line break counts
    as a space), as :func:`unqualified_figure_refs` does for "Fig. N"."""
    text = re.sub(r"\s+", " ", text)
    return [text[max(0, m.start() - 30): m.end() + 10] for m in _UNQUALIFIED_TABLE.finditer(text)]


def test_the_paper_table_check_tells_the_papers_from_the_books():
    assert unqualified_table_refs("as Table 1 shows") and unqualified_table_refs("## Table 1 on the quadratic")
    assert unqualified_table_refs("the shipped Table 1's runs") and unqualified_table_refs("Tables 1")
    assert not unqualified_table_refs("paper Table 1, Paper Table 1's order, the paper's Table 1")
    assert not unqualified_table_refs("Table 6.1 is the first table of chapter 6, {numref}`tab-x`")
    assert not unqualified_table_refs("caption: 'the ablation of paper\n      Table 1 on the suite'")


@pytest.mark.parametrize("stem", bb.chapters())
def test_the_prose_and_captions_write_paper_table_for_the_papers_tables(stem):
    """Prose, captions and printed strings say "paper Table N" for the paper's tables (issue 30)."""
    assert unqualified_table_refs(bb.chapter_source(stem).read_text()) == []


def test_the_preface_figures_are_numbered_as_chapter_zero():
    """book/_ext/lean_site.py numbers the root document's figures 0.N, the chapters' stay N.M."""
    numbers = {"01_preface": {"figure": {"fig-a": (1,), "fig-b": (2,)}}, "04_ppo": {"figure": {"fig-c": (3, 1)}}}
    fixed = _lean_site().chapter_zero(numbers, "01_preface")
    assert fixed["01_preface"]["figure"] == {"fig-a": (0, 1), "fig-b": (0, 2)}
    assert fixed["04_ppo"] == numbers["04_ppo"] and numbers["01_preface"]["figure"]["fig-a"] == (1,)
    import yaml

    config = yaml.safe_load((BOOK / "_config.yml").read_text())["sphinx"]["config"]
    assert config["numfig"] and config["numfig_secnum_depth"] == 1
    toc = yaml.safe_load((BOOK / "_toc.yml").read_text())
    chapters, *rest = toc["parts"]
    assert chapters["numbered"] and not any(part.get("numbered") for part in rest)  # the reference part is not


PANEL_CHAPTERS = ("01_preface", "02_blackbox", "03_negative_advantages", "04_ppo", "06_ppo_cma")
"""The chapters whose "Try it" is on the didactic problem: the kernel-free panel, inline."""


@pytest.mark.parametrize("stem", PANEL_CHAPTERS)
def test_a_try_it_on_the_quadratic_embeds_the_panel_preset_to_its_chapter(stem):
    """The "Try it" section shows the kernel-free panel in an HTML block (not code), preset to the
    method of the chapter's live explorer and to values the panel's grid holds; the
    explorer stays for JupyterLab, out of the built page and not executed by the build, and the
    note says what the panel does not hold and how to get the live sliders."""
    import jupytext

    source = bb.chapter_source(stem).read_text(encoding="utf-8")
    section = source[source.index("## Try it\n"):]
    section = section[:section.find("\n## ")]
    raw = re.search(r"^(<div [^\n]*</div>\n<script src=\"panel/panel.js\"></script>)$", section, re.M)
    assert raw and PANEL_TAG in raw.group(1), f"{stem}: no panel block (a div.ppocma-panel line, then the script)"
    assert "JupyterLab" in re.sub(r"<[^>]+>", "", raw.group(1)), f"{stem}: the div says nothing in the lab"
    attrs = dict(re.findall(r'data-([\w-]+)="([^"]*)"', raw.group(1)))
    explorer = re.search(r'^explore\((?:"([\w-]+)"|(\w+))', section, re.M)
    assert explorer, f"{stem}: the live explorer for JupyterLab is gone"
    method = explorer.group(1) or re.search(rf'^{explorer.group(2)} = "([\w-]+)"', source, re.M).group(1)
    assert attrs["method"] == method
    text = (BOOK / "static" / "panel" / "data-index.js").read_text()
    index = json.loads(text[text.index("(") + 1:text.rindex(")")])
    assert method in index["methods"]
    for key in ("N", "H", "epsilon", "seed"):
        if key in attrs:
            assert key in index["methods"][method]["keys"], f"{stem}: {method} has no {key}"
            assert float(attrs[key]) in index["grid"][key], f"{stem}: data-{key} is not in the panel's grid"
    cell = next(c for c in jupytext.read(bb.chapter_source(stem)).cells
                if c.cell_type == "code" and c.source.startswith("explore("))
    assert {"remove-cell", "skip-execution"} <= set(cell.metadata.get("tags", []))
    note = re.sub(r"\s+", " ", section[section.index(":::{note}"):])
    assert "make lab" in note and "K" in note and "learning rate" in note


VISIBLE_CODE_BUDGET = 500
"""Code lines the built book may show outside folded cells, in all (issue 30, item 4)."""
_HIDDEN_TAGS = {"remove-cell", "remove-input", "hide-input", "hide-cell"}


def visible_code_lines(stem) -> int:
    """Non-blank code lines of a chapter's cells that the page shows unfolded."""
    import jupytext

    nb = jupytext.read(bb.chapter_source(stem))
    return sum(len([line for line in c.source.splitlines() if line.strip()]) for c in nb.cells
               if c.cell_type == "code" and not _HIDDEN_TAGS & set(c.metadata.get("tags", [])))


def test_the_book_shows_at_most_500_code_lines_outside_folded_cells():
    """Cells that only glue, assert or tabulate are hidden or folded; what a student sees is short."""
    counts = {stem: visible_code_lines(stem) for stem in bb.chapters()}
    print(counts)
    assert sum(counts.values()) <= VISIBLE_CODE_BUDGET, counts


# --- the build script's errors (one small kernel) ---------------------------------------------------

def test_a_failing_cell_names_the_chapter_and_the_error(tmp_path):
    chapter = tmp_path / "09_broken.md"
    header = bb.chapter_source("05_cma_es").read_text().split("---")[1]
    chapter.write_text(
        f"---{header}---\n# Broken\n\n"
        "```{code-cell} ipython3\nx = 1\n```\n\n```{code-cell} ipython3\nraise ValueError('no such budget')\n```\n")
    with pytest.raises(bb.BookError, match=r"(?s)09_broken\.md: a cell failed.*ValueError: no such budget"):
        bb.execute_chapter(chapter, tmp_path, timeout=120)


def test_a_chapter_missing_from_the_toc_folder_is_named(tmp_path):
    (tmp_path / "_toc.yml").write_text("format: jb-book\nroot: 01_intro\nchapters:\n  - file: 02_gone\n")
    (tmp_path / "01_intro.md").write_text("# Intro\n")
    assert bb.pages(tmp_path) == ["01_intro", "02_gone"]
    with pytest.raises(bb.BookError, match="02_gone.*does not exist"):
        bb.chapter_source("02_gone", tmp_path)
    with pytest.raises(bb.BookError, match="02_gone.*does not exist"):
        bb.chapters(tmp_path)  # the chapters are the pages that are notebooks: it reads each one


def test_offline_filter_drops_remote_icon_stylesheets_only():
    import nbformat

    nb = nbformat.v4.new_notebook()
    html = ('<link rel="stylesheet"\nhref="https://cdn.example.org/font-awesome/4.4.0/css/font-awesome.min.css">'
            '<div class="animation">player</div>')
    nb.cells.append(nbformat.v4.new_code_cell(outputs=[
        nbformat.v4.new_output("display_data", data={"text/html": html, "text/plain": "x"})]))
    assert bb.make_offline(nb) == 1
    out = nb.cells[0].outputs[0]["data"]["text/html"]
    assert "font-awesome" not in out and 'class="animation"' in out


# --- JupyterLab -----------------------------------------------------------------------------------------

def test_lab_command_binds_loopback_and_serves_the_book():
    cmd = bb.lab_command(port=8899)
    assert "--ServerApp.ip=127.0.0.1" in cmd
    assert f"--ServerApp.root_dir={BOOK}" in cmd
    assert "--ServerApp.port=8899" in cmd


def test_lab_overrides_merge_without_losing_other_settings(tmp_path):
    path = bb.lab_settings_file(str(tmp_path))
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"@jupyterlab/apputils-extension:themes": {"theme": "JupyterLab Dark"},
                                "@jupyterlab/docmanager-extension:plugin": {"defaultViewers": {"python": "Editor"},
                                                                            "autosave": False}}))
    bb.install_lab_overrides(str(tmp_path))
    data = json.loads(path.read_text())
    assert data["@jupyterlab/apputils-extension:themes"] == {"theme": "JupyterLab Dark"}
    doc = data["@jupyterlab/docmanager-extension:plugin"]
    assert doc["autosave"] is False
    assert doc["defaultViewers"] == {"python": "Editor", "markdown": "Jupytext Notebook",
                                     "myst": "Jupytext Notebook"}
    # No news pop-up and no update check (both would reach the network).
    assert data["@jupyterlab/apputils-extension:notification"] == {"fetchNews": "false", "checkForUpdates": False}
    path.write_text("{not json")
    with pytest.raises(bb.BookError, match="not valid JSON"):
        bb.install_lab_overrides(str(tmp_path))
    assert path.read_text() == "{not json"


def test_lab_command_checks_for_no_updates():
    assert "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate" in bb.lab_command()


GLUE_JS = ROOT / "scripts" / "labextension" / "ppocma-glue" / "static" / "remoteEntry.js"

FAKE_LAB = """async (values) => {
    // A notebook panel as JupyterLab's shell hands it out: a model whose code cells carry glued
    // outputs (myst_nb.glue with display=False), and rendered Markdown with the spans that
    // jupyterlab-myst leaves for {glue:text} roles.
    const outputs = Object.entries(values).map(([name, plain]) => ({output_type: 'display_data',
        metadata: {scrapbook: {name, mime_prefix: 'application/papermill.record/'}},
        data: {'application/papermill.record/text/plain': plain}}));
    const cells = [{type: 'code', outputs: {toJSON: () => outputs}}, {type: 'markdown'}];
    const node = document.createElement('div');
    node.innerHTML = '<div class="jp-MarkdownCell"><div class="myst"><p>Of the <span>n</span> samples the mean moved '
        + '<span>gap:.3f</span>, <span>share:.1%</span> of <span>steps:,</span>; <span>name</span>; '
        + '<span>missing</span> <span class="x">n</span> <span>hum_1e+06:.0f</span></p></div></div>';
    document.body.appendChild(node);
    const panel = {node, content: {model: {cells: {length: cells.length, get: i => cells[i]}}}};
    const app = {shell: {widgets: function* () { yield panel; }}, restored: Promise.resolve()};
    const mod = (await window._JUPYTERLAB['ppocma-glue'].get('./extension'))();
    mod.default[0].activate(app);
    await new Promise(r => setTimeout(r, 600));
    return [...node.querySelectorAll('span')].map(e => [e.textContent, e.getAttribute('data-glue-key')]);
}"""


def test_the_lab_glue_extension_writes_glued_values_into_the_prose(browser):
    """ppocma-glue (scripts/labextension) fills jupyterlab-myst's bare glue spans from the notebook's
    glued outputs, formatted by the roles' specs, and leaves other spans alone; runs in Chromium on a
    stand-in for JupyterLab's shell."""
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.set_content("<html><body></body></html>")
        page.add_script_tag(content=GLUE_JS.read_text())
        spans = page.evaluate(FAKE_LAB, {"n": "64", "gap": "0.25891", "share": "0.0637", "steps": "1000000",
                                         "name": "'authors/authors'", "hum_1e+06": "716.3"})
    finally:
        page.close()
    assert spans == [["64", "n"], ["0.259", "gap:.3f"], ["6.4%", "share:.1%"], ["1,000,000", "steps:,"],
                     ["authors/authors", "name"], ["missing", None], ["n", None], ["716", "hum_1e+06:.0f"]]
    assert not errors, errors


def _lab_state(nb) -> None:
    """What JupyterLab adds to a notebook while a reader opens, runs and folds it (in place)."""
    nb.metadata["language_info"] = {"name": "python", "version": "3.11.2"}
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}, "version_major": 2,
                                                                            "version_minor": 0}}
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        cell.execution_count = i + 1
        cell.outputs = [{"output_type": "stream", "name": "stdout", "text": "ran\n"}]
        cell.metadata["execution"] = {"iopub.status.busy": "2026-01-01T00:00:00Z"}
        cell.metadata["scrolled"] = True
        cell.metadata["collapsed"] = False
        cell.metadata["jupyter"] = {"outputs_hidden": True, "source_hidden": False}


def test_running_and_saving_a_chapter_in_the_lab_leaves_its_md_unchanged(tmp_path):
    """JupyterLab reads and writes the chapters through jupytext's contents manager: a chapter opened,
    run (outputs, execution counts, kernel info, widget state), folded and saved is byte-identical.
    Two things make it so: the chapters are in jupytext's canonical MyST form (a blank line after a
    code cell's options), and book/jupytext.toml filters the lab's cell UI state."""
    import shutil

    from jupytext import TextFileContentsManager

    for f in list(BOOK.glob("*.md")) + [BOOK / "jupytext.toml"]:
        shutil.copy(f, tmp_path / f.name)
    cm = TextFileContentsManager(root_dir=str(tmp_path))
    changed = []
    for stem in bb.chapters():
        name = f"{stem}.md"
        before = (tmp_path / name).read_bytes()
        nb = cm.get(name, content=True, type="notebook")["content"]
        _lab_state(nb)
        cm.save({"type": "notebook", "format": "json", "content": nb}, name)
        if (tmp_path / name).read_bytes() != before:
            import difflib

            diff = difflib.unified_diff(before.decode().splitlines(), (tmp_path / name).read_text().splitlines(),
                                        lineterm="", n=0)
            changed.append(f"{name}:\n" + "\n".join(list(diff)[2:12]))
    assert not changed, "saving from JupyterLab rewrites (run `jupytext --to myst` on the chapter):\n" + \
        "\n".join(changed)


def test_without_the_jupytext_settings_the_lab_would_rewrite_a_chapter(tmp_path):
    """The check above can fail: without book/jupytext.toml a folded output lands in the .md."""
    from jupytext import TextFileContentsManager

    (tmp_path / "04_ppo.md").write_bytes((BOOK / "04_ppo.md").read_bytes())
    cm = TextFileContentsManager(root_dir=str(tmp_path))
    nb = cm.get("04_ppo.md", content=True, type="notebook")["content"]
    _lab_state(nb)
    cm.save({"type": "notebook", "format": "json", "content": nb}, "04_ppo.md")
    assert "outputs_hidden" in (tmp_path / "04_ppo.md").read_text()


def test_lab_env_gives_kernels_one_thread(tmp_path):
    env = bb.lab_env(str(tmp_path), base={"OMP_NUM_THREADS": "2", "HOME": "/nonexistent"})
    assert env["OMP_NUM_THREADS"] == "1" and env["MKL_NUM_THREADS"] == "1"
    assert Path(env["IPYTHONDIR"]).is_relative_to(tmp_path)
    startup = Path(env["IPYTHONDIR"]) / "profile_default" / "startup" / "00-ppocma-threads.py"
    assert "torch.set_num_threads(1)" in startup.read_text()


@pytest.mark.slow
def test_a_lab_kernel_runs_torch_on_one_thread(tmp_path):
    """A kernel started as the lab starts it reports one torch thread, even when the caller's
    OMP_NUM_THREADS says 2 (the lab's IPython startup file sets it)."""
    from jupyter_client.manager import start_new_kernel

    env = bb.lab_env(str(tmp_path))
    env["OMP_NUM_THREADS"] = "2"
    env["JUPYTER_RUNTIME_DIR"] = str(tmp_path / "runtime")
    km, kc = start_new_kernel(kernel_name="python3", env=env, cwd=str(tmp_path))
    try:
        lines = []
        kc.execute_interactive("import torch, os; print(torch.get_num_threads(), os.environ['MKL_NUM_THREADS'])",
                               timeout=60, output_hook=lambda m: lines.append(m["content"].get("text", "")))
        assert "".join(lines).split() == ["1", "1"]
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)


def get(url: str) -> bytes:
    """The body of a GET on loopback, retried on a timeout while this process's children make progress."""
    def once():
        with urllib.request.urlopen(url, timeout=2) as resp:
            return resp.read()
    return patient(once)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_jupyterlab_opens_a_chapter_as_a_notebook(tmp_path):
    """The server the `lab` target starts (127.0.0.1) hands a chapter's .md out as a notebook."""
    port = _free_port()
    env = dict(os.environ, JUPYTER_RUNTIME_DIR=str(tmp_path / "runtime"), JUPYTER_DATA_DIR=str(tmp_path / "data"))
    settings = bb.install_lab_overrides(str(tmp_path)).parent   # as `make lab` does, in a scratch prefix
    cmd = bb.lab_command(port=port, extra=["--no-browser", "--IdentityProvider.token=", "--ServerApp.password=",
                                           "--ServerApp.open_browser=False", f"--LabApp.app_settings_dir={settings}"])
    proc = subprocess.Popen(cmd, cwd=BOOK, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        url = f"http://127.0.0.1:{port}/api/contents/04_ppo.md?type=notebook&content=1"
        model = None

        def answered() -> bool:
            nonlocal model
            try:
                with urllib.request.urlopen(url, timeout=2) as resp:
                    model = json.loads(resp.read())
                return True
            except OSError:
                return proc.poll() is not None

        # on the server's progress, not a fixed 90 s that load can outlast (tests/waiting.py)
        waited = until(answered, tree(proc.pid), cpu=300, poll=0.5)
        assert model is not None, f"JupyterLab did not answer on 127.0.0.1:{port}: {waited}"
        assert model["type"] == "notebook"
        cells = model["content"]["cells"]
        assert any(c["cell_type"] == "code" and "explore(" in "".join(c["source"]) for c in cells)
        # The default viewer of markdown files is the notebook (the override `make lab` installs).
        plugin = "@jupyterlab/docmanager-extension:plugin"
        schema = json.loads(get(f"http://127.0.0.1:{port}/lab/api/settings/{plugin}"))["schema"]
        assert schema["properties"]["defaultViewers"]["default"]["markdown"] == "Jupytext Notebook"
        # the lab loads the project's glue extension (scripts/labextension/ppocma-glue)
        page = get(f"http://127.0.0.1:{port}/lab").decode()
        config = json.loads(re.search(r'id="jupyter-config-data"[^>]*>(.*?)</script>', page, re.S).group(1))
        assert "ppocma-glue" in [e["name"] for e in config["federated_extensions"]]
        entry = get(f"http://127.0.0.1:{port}/lab/extensions/ppocma-glue/static/remoteEntry.js")
        assert b"window._JUPYTERLAB[NAME]" in entry
        with socket.socket() as s:  # nothing listens on another interface for this port
            other = socket.gethostbyname(socket.gethostname())
            if not other.startswith("127."):
                assert s.connect_ex((other, port)) != 0
    finally:
        proc.terminate()
        if not until(lambda: proc.poll() is not None, tree(proc.pid), cpu=60):
            kill_tree(proc.pid)
        proc.wait()


# --- the executed chapters and the built site: one test, one build ------------------------------------
#
# Everything that needs the executed book is checked by ONE test, so that under pytest-xdist a single
# worker builds and checks it while the other runs the rest of the suite (a session fixture shared by
# several tests would leave the second worker waiting for the build).  Each check below returns the
# problems it found; the test reports all of them at once.

def _check_execution(summary) -> list[str]:
    expected = set(ONLY or bb.chapters())
    problems = [] if set(summary["timings"]) == expected else [f"executed {sorted(summary['timings'])}, "
                                                              f"expected {sorted(expected)}"]
    return problems


def _check_chapter_outputs(summary, stem) -> list[str]:
    """A chapter's executed notebook: no error, at least one figure, one animation player that carries
    its frames (so it plays with no kernel), and slider panels that each carry a static picture; a
    chapter whose "Try it" is the kernel-free panel (:func:`embeds_panel`, checked in the built page
    by :func:`_check_panel`) needs no ipywidgets panel."""
    outs = list(_outputs(_notebook(summary, stem)))
    problems = [f"{stem}: an error output" for o in outs if o.get("output_type") == "error"]
    data = [o.get("data", {}) for o in outs]
    figures = [d for d in data if "image/png" in d and WIDGET_VIEW not in d]
    players = [str(d.get("text/html", "")) for d in data if '<div class="animation">' in str(d.get("text/html", ""))]
    panels = [d for d in data if WIDGET_VIEW in d]
    if not figures:
        problems.append(f"{stem}: no figure")
    if stem in OWN_CHAPTERS:
        if not players:
            problems.append(f"{stem}: no animation player")
        if (not panels and not embeds_panel(stem)) or not all("image/png" in d for d in panels):
            problems.append(f"{stem}: no slider panel with a static picture")
        problems += [f"{stem}: an animation player without embedded frames" for h in players
                     if h.count("data:image/png;base64,") < 2]
    return problems


_ARRAY_DUMP = re.compile(r"\[\s*[-+]?\d+\.\d*(e[-+]?\d+)?\s+[-+]?\d+\.\d*|array\(|np\.float64\(")
_MPL_REPR = re.compile(r"^\[?(<matplotlib\.|Text\(|Line2D\(|<Axes|\(\d+\.\d+, \d+\.\d+\)$)")
"""The repr of a matplotlib object that a cell's last line returned (``ax.set_title(...)``): a stray
output that also splits a captioned figure in two."""


def _check_no_array_dumps(summary, stem) -> list[str]:
    """No output prints a raw numpy array ("[0.25 0.25]", "array(...)"): numbers are formatted."""
    problems = []
    for o in _outputs(_notebook(summary, stem)):
        text = o.get("text", "") if o.get("output_type") == "stream" else o.get("data", {}).get("text/plain", "")
        text = "".join(text) if isinstance(text, list) else str(text)
        m = _ARRAY_DUMP.search(text)
        if m and not text.lstrip().startswith("<"):
            problems.append(f"{stem}: a raw array in an output: ...{text[max(0, m.start() - 30): m.end() + 30]!r}")
        if o.get("output_type") == "execute_result" and _MPL_REPR.search(text.strip()):
            problems.append(f"{stem}: a cell returns a matplotlib object, shown as {text.strip()[:60]!r} (end "
                            "the line with ';')")
    return problems


def shown_code_lines(html: str) -> int:
    """Non-blank lines of the code cells a built page shows outside a folded (details) block."""
    from bs4 import BeautifulSoup

    soup = BeautifulSoup(html, "html.parser")
    return sum(len([line for line in pre.get_text().splitlines() if line.strip()])
               for pre in soup.select("div.cell_input pre") if pre.find_parent("details") is None)


def test_shown_code_lines_leave_out_folded_cells():
    html = ('<div class="cell_input"><pre>a = 1\n\nb = 2</pre></div>'
            '<details class="hide above-input"><div class="cell_input"><pre>hidden = 3</pre></div></details>')
    assert shown_code_lines(html) == 2


def _check_visible_code(summary) -> list[str]:
    """The built pages show at most :data:`VISIBLE_CODE_BUDGET` code lines outside folded cells."""
    site = Path(summary["index"]).parent
    counts = {stem: shown_code_lines((site / f"{stem}.html").read_text(encoding="utf-8"))
              for stem in ONLY or bb.chapters() if (site / f"{stem}.html").exists()}
    print(f"visible code lines in the built pages: {sum(counts.values())} {counts}")
    return [] if sum(counts.values()) <= VISIBLE_CODE_BUDGET or ONLY else [
        f"the built book shows {sum(counts.values())} code lines outside folded cells, over {VISIBLE_CODE_BUDGET}: {counts}"]


def _check_pages(summary) -> list[str]:
    """Every chapter page exists; each of the chapters 01-07 holds a JavaScript animation player,
    no unresolved glue reference, and the bundled MathJax."""
    site = Path(summary["index"]).parent
    problems = [] if (site / "index.html").exists() else ["no index.html"]
    for stem in ONLY or bb.chapters():
        page = site / f"{stem}.html"
        if not page.exists():
            problems.append(f"no page for {stem}")
            continue
        if stem not in OWN_CHAPTERS:
            continue
        html = page.read_text(encoding="utf-8")
        if '<div class="animation">' not in html or "Animation.prototype" not in html:
            problems.append(f"{stem}.html: no animation player")
        if "{glue" in html:
            problems.append(f"{stem}.html: an unresolved glue reference")
        if "mathjax/tex-chtml.js" not in html:
            problems.append(f"{stem}.html: not the bundled MathJax")
    return problems


_RAW_TABLE = re.compile(r"\|\s*(?::?-{3,}:?|\u2014|\u2013)\s*\|")
"""A Markdown table's delimiter row ("| --- |", or the dashes typography made of it) left in the
page's text: the table was not parsed."""


def raw_markdown_tables(html: str) -> list[str]:
    """The bits of a page's text (tags and scripts stripped) that are Markdown tables left unparsed."""
    text = re.sub(r"<(script|style|pre)\b.*?</\1>", " ", html, flags=re.S | re.I)
    text = re.sub(r"<[^>]+>", " ", text)
    return [text[max(0, m.start() - 40): m.end() + 20] for m in _RAW_TABLE.finditer(text)]


def unnumbered_tables(html: str) -> list[str]:
    """The tables of a page that are not numbered tables: no caption saying "Table N.M" (a table the
    prose writes is a ``{table}`` directive with a name; one a cell displays sits in a cell whose
    figure metadata names it ``tab-...``, which book/_ext/lean_site.py turns into a table), or held
    inside a figure, which would number it as a figure.  Each is given by its first cells' text."""
    from bs4 import BeautifulSoup

    soup = BeautifulSoup(html, "html.parser")
    found = []
    for table in soup.select("article table, main table") or soup.find_all("table"):
        caption = table.find("caption")
        if (caption is None or not re.search(r"Table \d+\.\d+", caption.get_text(" ", strip=True))
                or table.find_parent("figure") is not None):
            found.append(" | ".join(td.get_text(" ", strip=True) for td in table.find_all(["th", "td"])[:4]))
    return found


def test_the_numbered_table_check_finds_a_table_without_a_number():
    numbered = ('<article><table id="tab-a"><caption><span class="caption-number">Table 6.1 </span>'
                '<span class="caption-text">scores</span></caption><tr><th>a</th></tr></table></article>')
    assert unnumbered_tables(numbered) == []
    assert unnumbered_tables("<article><table><tr><th>task</th><th>PPO</th></tr></table></article>") == ["task | PPO"]
    in_figure = "<article><figure>" + numbered.removeprefix("<article>").removesuffix("</article>") + "</figure></article>"
    assert unnumbered_tables(in_figure) == ["a"]


def _check_tables(summary) -> list[str]:
    """A table that a cell displays as Markdown is a table on the page, not a paragraph of pipes, and
    every table of a chapter is a numbered table with a caption (issue 30: tables are tables)."""
    site = Path(summary["index"]).parent
    problems = []
    for stem in ONLY or bb.chapters():
        page = site / f"{stem}.html"
        if page.exists():
            html = page.read_text(encoding="utf-8")
            problems += [f"{stem}.html: a Markdown table left unparsed: ...{bit!r}" for bit in raw_markdown_tables(html)[:2]]
            problems += [f"{stem}.html: a table that is not a numbered table: {bit!r}" for bit in unnumbered_tables(html)]
    return problems


def test_the_table_check_tells_a_parsed_table_from_raw_pipes():
    assert raw_markdown_tables("<p>| task | PPO |\n| \u2014 | \u2014: |\n| Hopper | 1 |</p>")
    assert raw_markdown_tables("<p>| a | b | | --- | ---: |</p>")
    assert not raw_markdown_tables("<table><tr><th>task</th></tr><tr><td>1</td></tr></table>")
    assert not raw_markdown_tables("<pre>| --- | code, not prose |</pre>")


def test_cell_markdown_outputs_are_parsed_as_myst():
    """myst-nb's default for text/markdown outputs, CommonMark, has no tables (chapters 8 and 10
    display theirs as Markdown)."""
    import yaml

    config = yaml.safe_load((BOOK / "_config.yml").read_text())["sphinx"]["config"]
    assert config.get("nb_render_markdown_format") in ("myst", "gfm")


def _check_figures(summary) -> list[str]:
    """Every picture, animation and embedded page in a chapter's outputs sits in a numbered figure
    with a caption, and every picture has alt text that is not a hash file name."""
    from bs4 import BeautifulSoup

    site = Path(summary["index"]).parent
    problems = []
    for stem in ONLY or bb.chapters():
        page = site / f"{stem}.html"
        if not page.exists():
            continue
        soup = BeautifulSoup(page.read_text(encoding="utf-8"), "html.parser")
        shown = soup.select("div.cell_output img, div.cell_output div.animation, div.cell_output iframe")
        if not shown:
            problems.append(f"{stem}.html: no figure in the outputs")
        for el in shown:
            what = el.name + ("" if el.name != "img" else f" {str(el.get('src', ''))[:40]}")
            fig = el.find_parent("figure")
            caption = fig.find("figcaption") if fig else None
            if caption is None or len(caption.get_text(" ", strip=True)) < 40:
                problems.append(f"{stem}.html: {what} is not in a figure with a caption")
            elif not re.search(r"Fig(ure|\.)\s*\d", caption.get_text(" ", strip=True)):
                problems.append(f"{stem}.html: the caption of {what} is not numbered")
            if el.name == "img":
                alt = (el.get("alt") or "").strip()
                if len(alt) < 10 or _HASH_LIKE.search(alt):
                    problems.append(f"{stem}.html: {what} has alt text {alt!r}")
    return problems


CLAIM_CHAPTERS = ("01_preface", "03_negative_advantages", "04_ppo", "05_cma_es", "06_ppo_cma", "07_control",
                  "08_humanoid", "10_sensitivity", "11_conclusion", "12_appendix")
"""Chapters whose key claims are glued as booleans named ``claim_*``."""


def glued_claims(nb) -> dict[str, str]:
    """The ``claim_*`` values glued in an executed notebook, as their text/plain repr."""
    claims = {}
    for cell in nb.cells:
        for out in cell.get("outputs", []) if cell.cell_type == "code" else []:
            name = out.get("metadata", {}).get("scrapbook", {}).get("name", "")
            if name.startswith("claim_"):
                data = out.get("data", {})
                claims[name] = next((v for k, v in data.items() if k.endswith("text/plain")), "")
    return claims


def _check_claims(summary) -> list[str]:
    """Every claim a chapter glues (``claim_*``) is True in the executed chapter: prose and data agree."""
    import nbformat

    problems = []
    for stem in ONLY or bb.chapters():
        path = Path(summary["stage"]) / f"{stem}.ipynb"
        if not path.exists():
            continue
        claims = glued_claims(nbformat.read(path, as_version=4))
        if stem in CLAIM_CHAPTERS and not claims:
            problems.append(f"{stem}: no glued claim_* value")
        problems += [f"{stem}: the claim {k} is {v}, not True" for k, v in claims.items() if v != "True"]
    return problems


def test_glued_claims_are_read_from_an_executed_notebook():
    import nbformat

    def out(name, value):
        return nbformat.v4.new_output("display_data", data={"application/papermill.record/text/plain": value},
                                      metadata={"scrapbook": {"name": name, "mime_prefix": "application/papermill.record/"}})

    cell = nbformat.v4.new_code_cell("glue(...)")
    cell.outputs = [out("claim_a", "True"), out("claim_b", "False"), out("other", "3")]
    nb = nbformat.v4.new_notebook(cells=[cell])
    assert glued_claims(nb) == {"claim_a": "True", "claim_b": "False"}


CONTROL_SEED0 = {"ppo-cma-m": "InvertedPendulum-v5-ppo-cma-m-N=1000-minibatch=256-0",
                 "ppo, eps 0.005": "InvertedPendulum-v5-ppo-N=1000-eps=0.005-minibatch=256-0",
                 "ppo, eps 0.2": "InvertedPendulum-v5-ppo-N=1000-eps=0.2-minibatch=256-0"}
"""Chapter 7's variants and their shipped seed 0 in book/results/control."""


def _control_check(live_root: Path, fingerprint: str | None = None) -> tuple[bool, str]:
    """Run chapter 7's hidden cell that checks its live seed-0 logs against book/results/control, with the
    shipped seed 0 of each variant as given and the live ones read from ``live_root`` (and, given
    ``fingerprint``, as if on a machine of those floating-point kernels): (passed, what it printed or raised)."""
    import contextlib
    import io

    from ppocma.runs import read_progress, read_run

    source = next(c.source for c in __import__("jupytext").read(bb.chapter_source("07_control")).cells
                  if "def log_agreement" in c.source)
    if fingerprint is not None:
        source = source.replace("from ppocma.utils.numerics import fingerprint", f"fingerprint = lambda: {fingerprint!r}")
    shipped = BOOK / "results" / "control"
    glued = {}
    scope = dict(VARIANTS=CONTROL_SEED0, read_progress=read_progress, read_run=read_run,
                 shipped_seed0={n: shipped / d for n, d in CONTROL_SEED0.items()},
                 run_dirs={n: [live_root / d] for n, d in CONTROL_SEED0.items()},
                 glue=lambda name, value, display: glued.__setitem__(name, value))
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            exec(compile(source, "07_control.md", "exec"), scope)
    except AssertionError as exc:
        return False, f"{out.getvalue()}{exc}"
    assert glued == {"claim_live_runs_repeat_shipped": True}
    return True, out.getvalue()


def test_the_control_chapter_fails_when_a_live_run_stops_repeating_its_shipped_run(tmp_path):
    """Chapter 7 trains seed 0 of each variant live and reads seeds 1 and 2 from book/results/control; its
    hidden cell passes on logs equal to the shipped seed 0 (the clocks aside), and fails on one value off in
    its last bit; on other floating-point kernels it compares the first iteration within a relative 1e-3,
    and fails on one 1% off."""
    import shutil

    for d in CONTROL_SEED0.values():
        shutil.copytree(BOOK / "results" / "control" / d, tmp_path / d)
        log = tmp_path / d / "progress.csv"
        rows = log.read_text().splitlines()
        rows[1:] = [",".join(r.split(",")[:-2] + ["0.5", "0.25"]) for r in rows[1:]]  # other clocks
        log.write_text("\n".join(rows) + "\n")
    ok, text = _control_check(tmp_path)
    assert ok and text.count("equal bit for bit") == 3, text
    log = tmp_path / CONTROL_SEED0["ppo, eps 0.2"] / "progress.csv"
    rows = log.read_text().splitlines()
    cols = rows[5].split(",")
    cols[3] = repr(float(cols[3]) * (1 + 2.3e-16) if float(cols[3]) else 5e-324)   # median_return, its last bit
    assert cols[3] != rows[5].split(",")[3]
    log.write_text("\n".join(rows[:5] + [",".join(cols)] + rows[6:]) + "\n")
    ok, text = _control_check(tmp_path)
    assert not ok and "iterations [5] differ" in text, text
    ok, text = _control_check(tmp_path, fingerprint="0" * 12)   # other kernels: only the first iteration counts
    assert ok and text.count("first iteration within 0)") == 3, text
    log = tmp_path / CONTROL_SEED0["ppo-cma-m"] / "progress.csv"
    rows = log.read_text().splitlines()
    cols = rows[1].split(",")
    cols[2] = repr(float(cols[2]) * 1.01)                                         # mean_return, 1% off
    log.write_text("\n".join(rows[:1] + [",".join(cols)] + rows[2:]) + "\n")
    ok, text = _control_check(tmp_path, fingerprint="0" * 12)
    assert not ok and "DIFFERS from book/results/control (other kernels" in text, text


def _check_offline(summary) -> list[str]:
    """No page loads a script, stylesheet, image or frame from the network."""
    remote = re.compile(r"""<(script|link|img|iframe)\b[^>]*\b(src|href)\s*=\s*["']\s*(https?:)?//""", re.I)
    site = Path(summary["index"]).parent
    problems = [] if (site / "_static" / "mathjax" / "tex-chtml.js").exists() else ["MathJax is not bundled"]
    for page in sorted(site.glob("*.html")):
        hits = [m.group(0)[:120] for m in remote.finditer(page.read_text(encoding="utf-8"))]
        problems += [f"{page.name} loads {h}" for h in hits]
    return problems


def _check_panel(summary) -> list[str]:
    """The kernel-free slider panel: its page and every chapter that embeds it in its source show it
    (div.ppocma-panel and the player panel/panel.js, a path that holds from every chapter page: the
    chapters sit at the site's root, and html_extra_path copies book/static/panel to panel/), and
    the site holds the player and every data file it names."""
    site = Path(summary["index"]).parent
    stems = [s for s in ONLY or bb.chapters() if s == "09_sliders" or embeds_panel(s)]
    if not stems:
        return []
    problems = []
    for stem in stems:
        page = site / f"{stem}.html"
        html = page.read_text(encoding="utf-8") if page.exists() else ""
        if PANEL_TAG not in html or 'src="panel/panel.js"' not in html:
            problems.append(f"{stem}.html does not embed the panel (div.ppocma-panel and panel/panel.js)")
    for name in ("panel.js", "panel.html", "data-index.js"):
        if not (site / "panel" / name).exists():
            problems.append(f"the site has no panel/{name}")
    index = site / "panel" / "data-index.js"
    if index.exists():
        text = index.read_text()
        for method in json.loads(text[text.index("(") + 1:text.rindex(")")])["methods"].values():
            if not (site / "panel" / method["file"]).exists():
                problems.append(f"the site has no panel/{method['file']}")
    return problems


SITE_BUDGET = 50_000_000
"""Bytes the whole built HTML site may take (issue 11)."""


def site_bytes(site: Path) -> int:
    """Bytes of every file under a built site."""
    return sum(p.stat().st_size for p in Path(site).rglob("*") if p.is_file())


def _check_size(summary) -> list[str]:
    """The whole site stays under :data:`SITE_BUDGET` and ships no ``_sources`` copies."""
    site = Path(summary["index"]).parent
    size = site_bytes(site)
    print(f"site: {size} bytes")
    problems = [] if size < SITE_BUDGET else [f"the site takes {size} bytes, over the budget of {SITE_BUDGET}"]
    if (site / "_sources").exists():
        problems.append("the site ships _sources (book/_ext/lean_site.py should switch html_copy_source off)")
    return problems


def _lean_site():
    spec = importlib.util.spec_from_file_location("lean_site", BOOK / "_ext" / "lean_site.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_lean_site_extension_removes_only_what_the_pages_never_load(tmp_path):
    """book/_ext/lean_site.py after a build: MathJax keeps its CHTML component, fonts, TeX
    extensions and accessibility modules; source maps, locales and _sources go."""
    import yaml

    keep = ["_static/mathjax/tex-chtml.js", "_static/mathjax/output/chtml/fonts/woff-v2/MathJax_Main-Regular.woff",
            "_static/mathjax/input/tex/extensions/boldsymbol.js", "_static/mathjax/input/mml.js",
            "_static/mathjax/a11y/explorer.js", "_static/mathjax/sre/mathmaps/en.json",
            "_static/mathjax/ui/menu.js", "_static/scripts/bootstrap.js", "04_ppo.html", "_images/a.png"]
    drop = ["_static/mathjax/tex-svg.js", "_static/mathjax/output/svg.js", "_static/mathjax/output/svg/fonts/tex.js",
            "_static/mathjax/input/asciimath.js", "_static/mathjax/tex-mml-chtml.js", "_static/scripts/bootstrap.js.map",
            "_static/locales/de/LC_MESSAGES/sphinx.mo", "_sources/04_ppo.ipynb"]
    for rel in keep + drop:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"x" * 10)
    assert _lean_site().prune_site(tmp_path) == 10 * len(drop)
    assert [r for r in keep if not (tmp_path / r).exists()] == []
    assert [r for r in drop if (tmp_path / r).exists()] == []
    assert not (tmp_path / "_sources").exists() and not (tmp_path / "_static/mathjax/output/svg").exists()
    sphinx = yaml.safe_load((BOOK / "_config.yml").read_text())["sphinx"]
    assert "lean_site" in sphinx["config"]["extensions"] and sphinx["local_extensions"] == {"lean_site": "_ext"}


def test_wide_display_equations_scroll_instead_of_being_cut_off():
    """The book's stylesheet lets a display equation wider than the column scroll (issue 30, item 10);
    the browser check of the built book finds none cut off."""
    css = (BOOK / "_static" / "ppocma.css").read_text()
    rule = re.search(r"div\.math,\s*mjx-container\[jax=\"CHTML\"\]\[display=\"true\"\]\s*\{([^}]*)\}", css)
    assert rule and "overflow-x: auto" in rule.group(1) and "max-width: 100%" in rule.group(1)


def _check_sphinx_log(summary) -> list[str]:
    """No error, traceback, failed glue or (for a whole build) broken cross-reference, module that
    autodoc failed to import, or warning located in a reference page in the build log; and the
    reference part's API and results pages hold what they are for (a class with its docstring, the
    included results file with its tables parsed)."""
    log = (Path(summary["index"]).parents[1] / "sphinx.log").read_text()
    pattern = r"ERROR|glue|Traceback|CRITICAL" + ("" if ONLY else r"|unknown document|undefined label|"
                                                   r"failed to import|reference target not found")
    colours = re.compile("\x1b\\[[0-9;]*m")
    lines = [colours.sub("", line) for line in log.splitlines()]
    problems = ["sphinx: " + line for line in lines
                if re.search(pattern, line) or (not ONLY and "/reference/" in line.split(":")[0])]
    if not ONLY:
        html = Path(summary["index"]).parent / "reference"
        api = (html / "api_algorithm.html").read_text()
        if not ('id="ppocma.agent.Agent"' in api and "Algorithm 2" in api):
            problems.append("reference/api_algorithm.html: no ppocma.agent.Agent with its docstring")
        results = (html / "results.html").read_text()
        if not ("The shipped results" in results and "<table" in results):
            problems.append("reference/results.html: the included book/results/README.md or its tables are missing")
    return problems


def _visit(browser, url, shot):
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    problems, remote = [], []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type in ("error", "warning") else None)
    page.on("pageerror", lambda e: problems.append(f"pageerror: {e}"))
    page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url} {r.failure}"))
    page.on("request", lambda r: remote.append(r.url) if not r.url.startswith(("file:", "data:", "blob:", "about:")) else None)
    page.goto(url)
    page.wait_for_load_state("load")
    page.wait_for_timeout(3000)
    page.screenshot(path=str(shot), full_page=False)
    return page, problems + [f"fetched from the network: {u}" for u in remote]


def _blank(path) -> bool:
    from PIL import Image, ImageStat

    im = Image.open(path).convert("RGB")
    colours = len(im.getcolors(maxcolors=1 << 20) or [])
    return max(ImageStat.Stat(im).stddev) <= 10 or colours <= 50


def _check_browser(summary, shots: Path, browser) -> list[str]:
    """Debian's Chromium, headless and offline, opens the index and the PPO chapter: no JavaScript
    error or warning, nothing fetched from the network, screenshots that are not blank, equations
    typeset, images loaded, and an animation player that steps forward with no kernel behind it.
    ``browser`` is the session's Chromium (conftest's ``browser``): a second Playwright in the same
    process would fail inside the first one's event loop."""
    site = Path(summary["index"]).parent
    first = (ONLY or bb.chapters())[0]
    chapter = "04_ppo" if "04_ppo" in (ONLY or bb.chapters()) else first
    problems = []
    pages = len(browser.contexts)
    try:
        page, found = _visit(browser, site.joinpath("index.html").as_uri(), shots / "index.png")
        problems += [f"index: {f}" for f in found]
        if not page.url.endswith(f"{first}.html"):
            problems.append(f"index.html did not lead to {first}.html but to {page.url}")
        if _blank(shots / "index.png"):
            problems.append("the index screenshot is blank")

        page, found = _visit(browser, site.joinpath(f"{chapter}.html").as_uri(), shots / f"{chapter}.png")
        problems += [f"{chapter}: {f}" for f in found]
        if _blank(shots / f"{chapter}.png"):
            problems.append(f"the {chapter} screenshot is blank")
        if page.evaluate("document.querySelectorAll('mjx-container').length") < 3:
            problems.append(f"{chapter}: fewer than three equations typeset by MathJax")
        widths = page.evaluate("Array.from(document.querySelectorAll('div.cell_output img'), e => e.naturalWidth)")
        if len(widths) < 2 or min(widths) <= 100:  # the PPO chapter's animation and epsilon bands; its panel below
            problems.append(f"{chapter}: figures did not load: widths {widths}")
        if embeds_panel(chapter):  # its "Try it": moved as a reader would, the axes kept in the fixed scale
            from test_panel import inline_panel_problems

            problems += [f"{chapter}: {f}" for f in inline_panel_problems(page, 0, "ppo" if chapter == "04_ppo" else None)]
        if "09_sliders" in (ONLY or bb.chapters()):
            panel, found = _visit(browser, site.joinpath("09_sliders.html").as_uri(), shots / "09_sliders.png")
            problems += [f"09_sliders: {f}" for f in found]
            if not panel.evaluate("!!(window.PPOCMA_PANEL && PPOCMA_PANEL.panels.length "
                                  "&& PPOCMA_PANEL.panels[0].draws > 0)"):
                problems.append("09_sliders: the kernel-free panel did not draw")
        cut = page.evaluate("""Array.from(document.querySelectorAll('mjx-container[display="true"]'), e => {
            const cut = b => b.scrollWidth > b.clientWidth + 1
                             && !['auto', 'scroll'].includes(getComputedStyle(b).overflowX);
            const box = e.closest('div.math');
            return cut(e) || (box && cut(box)) ? e.textContent.slice(0, 40) : null; }).filter(x => x)""")
        if cut:
            problems.append(f"{chapter}: display equations cut off at the column's edge: {cut}")
        img = page.locator("div.animation img").first
        img.scroll_into_view_if_needed()
        if page.evaluate("e => e.naturalWidth", img.element_handle()) <= 100:
            problems.append(f"{chapter}: the animation shows no frame")
        before = img.get_attribute("src")
        page.locator("div.animation button[title='Next frame']").first.click()
        page.wait_for_timeout(300)
        if img.get_attribute("src") == before:
            problems.append(f"{chapter}: the animation did not step forward")
    finally:
        for context in browser.contexts[pages:]:  # each new_page made its own context
            context.close()
    return problems


@pytest.mark.slow
@pytest.mark.browser
def test_the_book_executes_builds_and_reads_in_a_browser(built_book, tmp_path, request):
    """Every chapter executes without a cell error (the fixture), holds its figures, animation and
    slider panel and every glued claim_* is True; the HTML site has every page, an animation player
    on each, fetches nothing from the network, logs no build problem; Chromium reads it without a
    JavaScript error; the whole site is under 50 MB."""
    times = ", ".join(f"{k} {v:.0f} s" for k, v in built_book["timings"].items())
    print(f"execution: {times}; total {built_book['total_execute']:.0f} s (kernel CPU {built_book['total_cpu']:.0f} s)")
    problems = _check_execution(built_book)
    for stem in ONLY or bb.chapters():
        problems += _check_chapter_outputs(built_book, stem) + _check_no_array_dumps(built_book, stem)
    problems += _check_pages(built_book) + _check_figures(built_book) + _check_offline(built_book)
    problems += _check_sphinx_log(built_book) + _check_panel(built_book) + _check_claims(built_book)
    problems += _check_size(built_book) + _check_tables(built_book) + _check_visible_code(built_book)
    if Path(CHROMIUM).exists():
        problems += _check_browser(built_book, tmp_path, request.getfixturevalue("browser"))
    else:
        problems.append(f"{CHROMIUM} is missing: scripts/setup.sh installs Debian's chromium")
    assert problems == [], "\n".join(problems)
