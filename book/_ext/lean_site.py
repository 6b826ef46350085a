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
"""

from __future__ import annotations

import shutil
from pathlib import Path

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
    app.connect("env-get-updated", _renumber_root, priority=900)
    # after sphinx-mathjax-offline, which copies MathJax at build-finished with the default priority 500
    app.connect("build-finished", _build_finished, priority=900)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
