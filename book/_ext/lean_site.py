"""A Sphinx extension of the book: keep the built HTML site lean (the book's budget is 50 MB).

Jupyter Book 1 ships three things the pages never load:

* ``_sources/``: a copy of every executed notebook (each as big as its page, since the figures
  and animation frames are embedded in both).  ``html_copy_source`` is switched off, and with it
  the theme's download menu, whose links would point there;
* most of MathJax: ``sphinx-mathjax-offline`` copies the whole MathJax 3 distribution (24 MB),
  while the pages load ``tex-chtml.js`` and its CHTML web fonts only.  :data:`MATHJAX_KEEP` is
  what stays: that component, its fonts, the TeX extensions it can autoload, and the menu's
  accessibility modules (``a11y``, ``sre``, ``ui``) that it loads when a reader turns them on;
* the themes' source maps (``*.map``, for browser developer tools) and translation catalogues
  (``_static/locales``, read by Sphinx while building, not by the browser).

Everything is removed after the build, from the output folder only.

It also numbers the preface's figures and tables 0.1, 0.2, ...: the chapters' are numbered per
chapter (Fig. 3.2), and the preface, the root of the table of contents, has no chapter number, so
Sphinx would number its figures 1, 2, ..., the paper's own figure numbers.

And it makes a table that a cell displays a numbered table: MyST-NB wraps a cell's output in a
figure when the cell's metadata names one (``mystnb: figure: {name, caption}``), which would number
a table as a figure.  When the name starts with ``tab-`` (:data:`TABLE_PREFIX`) and the output holds
one table, :class:`CellTables` moves the caption into the table as its title, with the name, and
drops the figure around it: Sphinx numbers it as a table (Table 8.1) and ``{numref}`` refers to it.
In JupyterLab the cell shows the same table as its output.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from docutils import nodes
from sphinx.transforms import SphinxTransform

MATHJAX_KEEP = ("tex-chtml.js", "output/chtml/fonts/woff-v2", "input/tex/extensions", "input/mml.js", "input/mml", "a11y", "sre", "ui")
"""Paths under ``_static/mathjax`` that are kept; everything else there is removed."""


def _kept(rel: Path) -> bool:
    parts = rel.as_posix()
    return any(parts == k or parts.startswith(k + "/") or k.startswith(parts + "/") for k in MATHJAX_KEEP)


def prune_mathjax(mathjax: Path) -> int:
    """Remove what :data:`MATHJAX_KEEP` does not name from a MathJax folder; return the bytes freed."""
    freed = 0
    if not mathjax.is_dir():
        return 0
    for path in sorted(mathjax.rglob("*"), key=lambda p: -len(p.parts)):
        rel = path.relative_to(mathjax)
        if _kept(rel):
            continue
        if path.is_file() or path.is_symlink():
            freed += path.stat().st_size
            path.unlink()
        elif path.is_dir() and not any(path.iterdir()):
            path.rmdir()
    return freed


def prune_site(outdir: str | Path) -> int:
    """Remove from a built site what its pages never load; return the bytes freed."""
    static = Path(outdir) / "_static"
    freed = prune_mathjax(static / "mathjax")
    for path in static.rglob("*.map"):
        if path.is_file():
            freed += path.stat().st_size
            path.unlink()
    locales = static / "locales"
    if locales.is_dir():
        freed += sum(p.stat().st_size for p in locales.rglob("*") if p.is_file())
        shutil.rmtree(locales)
    sources = Path(outdir) / "_sources"
    if sources.is_dir():
        freed += sum(p.stat().st_size for p in sources.rglob("*") if p.is_file())
        shutil.rmtree(sources)
    return freed


TABLE_PREFIX = "tab-"
"""A cell's figure name that makes its displayed table a numbered table (:class:`CellTables`)."""


def table_from_figure(document, figure) -> bool:
    """Make the one table inside ``figure`` (a cell output MyST-NB wrapped in a figure named
    ``tab-...``) a numbered table: the figure's caption becomes the table's title, its ids and names
    go to the table, and the figure is replaced by its other children.  False (and nothing changed)
    when the figure is not named ``tab-...``, has no caption or does not hold exactly one table."""
    if not any(n.startswith(TABLE_PREFIX) for n in figure["names"]):
        return False
    tables = list(figure.findall(nodes.table))
    captions = [c for c in figure.children if isinstance(c, nodes.caption)]
    if len(tables) != 1 or len(captions) != 1:
        return False
    table, caption = tables[0], captions[0]
    title = nodes.title(caption.rawsource, "", *caption.children)
    table.insert(0, title)
    table["ids"], table["names"] = list(figure["ids"]), list(figure["names"])
    for i in table["ids"]:
        document.ids[i] = table
    figure["ids"], figure["names"] = [], []
    figure.replace_self([c for c in figure.children if c is not caption])
    return True


class CellTables(SphinxTransform):
    """Every ``tab-...`` figure of a cell output becomes a numbered table (:func:`table_from_figure`)."""

    default_priority = 210  # before the std domain reads the labels (at doctree-read, after every transform)

    def apply(self, **kwargs) -> None:
        for figure in list(self.document.findall(nodes.figure)):
            table_from_figure(self.document, figure)


def _config_inited(app, config) -> None:
    config.html_copy_source = False
    options = dict(config.html_theme_options or {})
    options["use_download_button"] = False  # its links point into _sources
    config.html_theme_options = options


def _build_finished(app, exc) -> None:
    if exc is None and app.builder.format == "html":
        prune_site(app.outdir)


def chapter_zero(fignumbers: dict, root: str) -> dict:
    """Figure numbers (``env.toc_fignumbers``) with the root document's ``(n,)`` made ``(0, n)``."""
    fixed = dict(fignumbers)
    fixed[root] = {figtype: {fid: (0, *num) if len(num) == 1 else num for fid, num in ids.items()}
                   for figtype, ids in fignumbers.get(root, {}).items()}
    return fixed


def _renumber_root(app, env) -> list[str]:
    # env-get-updated, after Sphinx's toctree collector (priority 500) has assigned the numbers
    if env.config.numfig and env.config.numfig_secnum_depth and env.toc_fignumbers.get(env.config.root_doc):
        env.toc_fignumbers = chapter_zero(env.toc_fignumbers, env.config.root_doc)
    return []


def setup(app):
    app.connect("config-inited", _config_inited)
    app.add_transform(CellTables)
    app.connect("env-get-updated", _renumber_root, priority=900)
    # after sphinx-mathjax-offline, which copies MathJax at build-finished with the default priority 500
    app.connect("build-finished", _build_finished, priority=900)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
