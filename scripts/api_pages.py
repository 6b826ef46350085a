#!/usr/bin/env python
"""The book's API reference pages, one section per module, generated from the package tree.

    python scripts/api_pages.py            # prints the pages
    python scripts/api_pages.py --write    # writes book/reference/api_*.md
    python scripts/api_pages.py --check    # exit 1 (and say which) if a page differs

Each page lists every public module of its packages (found in the source tree, so a new module
appears and a removed one goes), each as a heading and an ``automodule`` of its members, which
Sphinx's autodoc fills in from the docstrings when the book is built (napoleon reads their NumPy
sections).  ``tests/test_reference.py`` runs the check, so a module added, moved or removed fails
the suite until the pages follow.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "book" / "reference"

PAGES = {  # page stem -> (title, introduction, the packages or modules it documents, recursively)
    "api_algorithm": (
        "API: the algorithm",
        "The top level of `ppocma` is the algorithm and nothing else: the agent, its policy and networks, "
        "the losses, the configuration and presets, rollouts, the observation scaler, the records, the "
        "quadratic, CMA-ES and EMNA, and the didactic runs. A student starts at `ppocma.agent`, whose "
        "`Agent._update` reads as the paper's Algorithm 2.",
        ("ppocma",),
    ),
    "api_infrastructure": (
        "API: runs, sweeps and analysis",
        "The infrastructure around the algorithm, in subpackages named for their job: training runs and "
        "their directories (`ppocma.runs`), sweeps on Ray and shipping their results (`ppocma.sweep`), "
        "scores, seed studies and the shared tables (`ppocma.analysis`), the command line (`ppocma.cli`), "
        "the outside baseline (`ppocma.baselines`) and small utilities (`ppocma.utils`).",
        ("ppocma.runs", "ppocma.sweep", "ppocma.analysis", "ppocma.cli", "ppocma.baselines", "ppocma.utils"),
    ),
    "api_viz": (
        "API: figures, panels and the viewer",
        "`ppocma_viz` draws what `ppocma` records: the paper's figures and animations, the slider panels, "
        "the learning curves, Fig. 4 and Table 1 from a sweep's results, and the browser viewer. It "
        "re-implements no update.",
        ("ppocma_viz",),
    ),
}
PAPER_AND_CODE = (
    "Each docstring says which. The main choices: the first iteration samples straight from the initial "
    "Gaussian (authors' code); advantages are divided by their standard deviation, not mean-centred "
    "(authors), except PPO's on control tasks, which `paper_settings` centres (measured: uncentred, PPO's"
    " std runs away to the soft clip's ceiling on Reacher-v5; see `Config.center_advantages`); the "
    "mirroring kernel psi is the average over action dimensions of `exp(-0.5 (a - mu)^2 / c)`, with mu "
    "the mean before the iteration's updates and c the already-updated variance (authors); the variance "
    "network trains on the positive advantages of the last H iterations, each minibatch element drawn "
    "from a random stored iteration (authors); the observation scaler is the authors' (`k` starts at 1, "
    "`k <- min(k, 1 / (2 rho + 0.001))`, so no input is scaled up; `--obs-scaler paper` gives the "
    "appendix's `min(k, 1 / (rho + 0.001))`); the networks are the authors' (`--network authors`): the "
    "appendix says \"fully connected\", but the code the paper's results came from gives every hidden layer"
    " a dense skip (its input concatenated to its output), unit-norm weight rows and data-dependent "
    "biases, and pretrains the policy for all 2000 steps; `--network plain` is the fully connected MLP, "
    "which every run logged before these options existed used; the critic is trained with L1 loss on "
    "discounted returns-to-go before GAE is computed (Alg. 2's order, the authors' targets). The didactic"
    " defaults are the authors' (lr 5e-4); `ppocma train` uses the paper's table (lr 3e-4)."
)
"""The algorithm page's section on the paper and the authors' code (the README's, before issue 28)."""

SUBPACKAGES_ELSEWHERE = ("ppocma.runs", "ppocma.sweep", "ppocma.analysis", "ppocma.cli", "ppocma.baselines",
                         "ppocma.utils")
"""Subpackages of ``ppocma`` that the infrastructure page documents, not the algorithm's."""


def modules(package: str, root: Path = ROOT) -> list[str]:
    """The public modules of ``package`` (itself first, then its modules and subpackages in name
    order, recursively), read from the source tree: no import, no ``_private`` or ``__main__``."""
    folder = root.joinpath(*package.split("."))
    if not (folder / "__init__.py").is_file():
        raise FileNotFoundError(f"{package} is not a package under {root} (no {folder / '__init__.py'})")
    found = [package]
    for path in sorted(folder.iterdir()):
        name = path.stem if path.suffix == ".py" else path.name
        if name.startswith("_"):
            continue
        dotted = f"{package}.{name}"
        if path.suffix == ".py":
            found.append(dotted)
        elif (path / "__init__.py").is_file():
            found += modules(dotted, root)
    return found


def page_modules(stem: str, root: Path = ROOT) -> list[str]:
    """The modules one page documents, in page order."""
    found = []
    for package in PAGES[stem][2]:
        for name in modules(package, root):
            if stem == "api_algorithm" and any(name == s or name.startswith(s + ".") for s in SUBPACKAGES_ELSEWHERE):
                continue
            found.append(name)
    return found


def page(stem: str, root: Path = ROOT) -> str:
    """One API page's MyST markdown."""
    title, intro, _ = PAGES[stem]
    lines = [f"# {title}", "", "<!-- Written by scripts/api_pages.py --write; edit that script, not this page. -->",
             "", textwrap.fill(intro, 100, break_on_hyphens=False), ""]
    if stem == "api_algorithm":
        lines += ["## Where the code follows the paper, and where the authors' code", "",
                  textwrap.fill(PAPER_AND_CODE, 100, break_on_hyphens=False), ""]
    for name in page_modules(stem, root):
        # a package's own members only: the names it re-exports are documented where they are defined
        package = root.joinpath(*name.split("."), "__init__.py").is_file()
        lines += [f"## `{name}`", "", "```{eval-rst}", f".. automodule:: {name}", "   :members:"]
        lines += ["   :ignore-module-all:"] if package else []
        lines += ["```", ""]
    return "\n".join(lines)


def differing(root: Path = ROOT) -> list[str]:
    """The pages whose file differs from what :func:`page` writes."""
    return [stem for stem in PAGES
            if not (REFERENCE / f"{stem}.md").is_file() or (REFERENCE / f"{stem}.md").read_text() != page(stem, root)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--write", action="store_true", help="write book/reference/api_*.md")
    what.add_argument("--check", action="store_true", help="exit 1 if a page differs from the package tree")
    args = parser.parse_args(argv)
    if args.write:
        for stem in PAGES:
            (REFERENCE / f"{stem}.md").write_text(page(stem))
            print(f"wrote {REFERENCE / stem}.md")
        return 0
    if args.check:
        stale = differing()
        for stem in stale:
            print(f"book/reference/{stem}.md differs from the package tree; "
                  f"`python scripts/api_pages.py --write` updates it")
        return 1 if stale else 0
    for stem in PAGES:
        print(page(stem))
    return 0


if __name__ == "__main__":
    sys.exit(main())
