"""The book's table of contents, the preface's chapter list and the reference part (book/reference/):
the contents parse and list every page, the preface names every chapter, and the API pages list
every public module (scripts/api_pages.py).  That Sphinx reads the reference pages without an error
or a warning, autodoc importing every module, is checked by the whole book's build (test_book.py's
_check_sphinx_log), which builds them anyway."""

from __future__ import annotations

import importlib.util
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BOOK = ROOT / "book"
REFERENCE = BOOK / "reference"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


bb = _load("build_book")
api = _load("api_pages")


def reference_pages() -> list[str]:
    return [p for p in bb.pages() if p.startswith("reference/")]


def test_the_contents_parse_and_end_with_the_reference_part():
    from sphinx_external_toc.parsing import parse_toc_yaml

    toc = parse_toc_yaml(BOOK / "_toc.yml")  # what Jupyter Book reads
    parts = toc.root.subtrees
    assert toc.file_format == "jb-book" and toc.root.docname == bb.pages()[0] == "01_preface"
    assert parts[-1].caption == "Reference" and all(s.caption != "Reference" for s in parts[:-1])
    assert list(parts[-1].items) == reference_pages()
    assert [d for s in parts for d in s.items] == bb.pages()[1:]
    assert {"reference/command_line", "reference/runs", "reference/sweeps", "reference/results",
            "reference/maintenance", "reference/api_algorithm", "reference/api_infrastructure",
            "reference/api_viz"} <= set(reference_pages())


def test_every_page_of_the_book_is_in_the_contents():
    """only_build_toc_files: a page missing from _toc.yml would be left out of the site silently."""
    on_disk = {p.relative_to(BOOK).with_suffix("").as_posix() for p in BOOK.rglob("*.md")
               if not p.relative_to(BOOK).parts[0] in ("_build", "results", "static")}
    assert on_disk - {"README"} == set(bb.pages())


def test_the_chapters_are_notebooks_and_the_reference_pages_are_not():
    """build_book executes the notebooks only; the reference pages are read by Sphinx as they are."""
    chapters = bb.chapters()
    assert chapters[0] == "01_preface" and "10_sensitivity" in chapters
    assert not set(chapters) & set(reference_pages())
    assert [p for p in bb.pages() if p not in reference_pages()] == chapters
    assert bb.is_notebook(BOOK / "04_ppo.md") and not bb.is_notebook(REFERENCE / "runs.md")


def test_the_preface_names_every_chapter_in_book_order_and_the_reference_pages():
    text = (BOOK / "01_preface.md").read_text()
    section = text[text.index("## What you will see"):text.index("## How to read it")]
    listed = re.findall(r"^\d+\. \{doc\}`([^`]+)`", section, re.M)
    assert listed == bb.chapters()[1:], "the preface's numbered list names every chapter of _toc.yml, in order"
    numbers = [int(n) for n in re.findall(r"^(\d+)\. \{doc\}", section, re.M)]
    assert numbers == list(range(1, len(listed) + 1))
    assert set(re.findall(r"\{doc\}`(reference/[^`]+)`", section)) == set(reference_pages())


def test_the_api_pages_list_every_public_module():
    assert api.differing() == [], "book/reference/api_*.md are stale: python scripts/api_pages.py --write"
    documented = {m for stem in api.PAGES for m in api.page_modules(stem)}
    for package in ("ppocma", "ppocma_viz"):
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if any(p.startswith("_") for p in parts[:-1]) or (parts[-1].startswith("_") and parts[-1] != "__init__"):
                continue
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            assert name in documented, f"{name} is on no API page"
    assert "ppocma.agent" in api.page_modules("api_algorithm")
    assert "ppocma.runs.train" not in api.page_modules("api_algorithm")  # the infrastructure's page has it
    assert "ppocma.runs.train" in api.page_modules("api_infrastructure")


def test_a_new_module_changes_the_api_pages(tmp_path):
    tree = tmp_path / "tree"
    shutil.copytree(ROOT / "ppocma", tree / "ppocma", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "ppocma_viz", tree / "ppocma_viz", ignore=shutil.ignore_patterns("__pycache__"))
    before = api.page("api_algorithm", tree)
    (tree / "ppocma" / "planted.py").write_text('"""A module that does not exist."""\n')
    (tree / "ppocma" / "_private.py").write_text('"""Not public."""\n')
    after = api.page("api_algorithm", tree)
    assert after != before and ".. automodule:: ppocma.planted" in after and "_private" not in after
    with pytest.raises(FileNotFoundError, match="not a package"):
        api.modules("ppocma.nothing", tree)


