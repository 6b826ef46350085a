"""The house's rules, read from the source (``shared/design/house.md``, issue 28).

* No import cycles among the modules of ``ppocma`` and ``ppocma_viz``, counting imports inside
  functions too (a lazy import hides a cycle from Python, not from a reader).
* No module imports another module's underscore names, nor reaches them as ``module._name``.
* The algorithm (``ppocma``'s top-level modules) imports none of the infrastructure (``ppocma.runs``,
  ``.sweep``, ``.cli``, ``.analysis``, ``.baselines``), and ``ppocma`` imports nothing of ``ppocma_viz``.
* A plain install is the algorithm, the command line and MuJoCo training: ``import ppocma`` and a
  didactic run load none of Ray, viser, matplotlib or ipywidgets, and the package metadata puts
  those in extras.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ppocma", "ppocma_viz")
INFRASTRUCTURE = ("ppocma.runs", "ppocma.sweep", "ppocma.cli", "ppocma.analysis", "ppocma.baselines")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _package_of(name: str) -> str:
    """The package a module's relative imports start from."""
    return name if MODULES[name].name == "__init__.py" else name.rpartition(".")[0]


def _absolute(name: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = _package_of(name).split(".")
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(name: str) -> list[tuple[str, str | None, int]]:
    """``(module imported, name taken from it or None, line)`` for every import in module ``name``
    that lands in ``ppocma`` or ``ppocma_viz``; ``from pkg import sub`` counts as importing ``pkg.sub``
    when ``sub`` is a module."""
    tree = ast.parse(MODULES[name].read_text(), str(MODULES[name]))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names if a.name.split(".")[0] in PACKAGES]
        elif isinstance(node, ast.ImportFrom):
            mod = _absolute(name, node)
            if mod.split(".")[0] not in PACKAGES:
                continue
            for a in node.names:
                sub = f"{mod}.{a.name}"
                out.append((sub, None, node.lineno) if sub in MODULES else (mod, a.name, node.lineno))
    return out


def graph() -> dict[str, set[str]]:
    return {m: {target for target, _, _ in imports(m) if target in MODULES and target != m} for m in MODULES}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan's algorithm)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle_through_three_modules():
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(edges) == [["a", "b", "c"]] and cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    found = cycles(graph())
    assert not found, "import cycles (counting imports inside functions):\n" + "\n".join(
        " -> ".join(c) for c in found)


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_module_uses_another_modules_private_names():
    bad = []
    for m, path in MODULES.items():
        for target, taken, line in imports(m):
            if taken is not None and _private(taken) and target != m:
                bad.append(f"{path.relative_to(ROOT)}:{line}: from {target} import {taken}")
        # module._name, where module is bound by an import of one of our modules
        tree = ast.parse(path.read_text())
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] in PACKAGES:
                        aliases[a.asname or a.name] = a.name
            elif isinstance(node, ast.ImportFrom):
                mod = _absolute(m, node)
                for a in node.names:
                    if f"{mod}.{a.name}" in MODULES:
                        aliases[a.asname or a.name] = f"{mod}.{a.name}"
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and _private(node.attr) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and aliases[node.value.id] != m):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value.id}.{node.attr}")
    assert not bad, "another module's underscore names (make the name public, or move it):\n" + "\n".join(bad)


def test_the_algorithm_imports_no_infrastructure_and_ppocma_no_viz():
    bad = []
    for m in MODULES:
        top_level = MODULES[m].parent == ROOT / "ppocma"  # the algorithm's files (and ppocma/__init__.py)
        for target, _, line in imports(m):
            if m.startswith("ppocma") and not m.startswith("ppocma_viz") and target.startswith("ppocma_viz"):
                bad.append(f"{m}:{line} imports {target}")
            if top_level and m not in ("ppocma.__main__",) and target.startswith(INFRASTRUCTURE):
                bad.append(f"{m}:{line} imports {target}")
    assert not bad, "\n".join(bad)


def test_the_finder_sees_lazy_and_relative_imports():
    """The rules above read imports inside functions and relative ones; a check that saw neither
    would pass on anything."""
    found = imports("ppocma.cli")
    assert any(t == "ppocma.cli.train" for t, _, _ in found)  # inside build_parser
    assert any(t == "ppocma.agent" for t, _, _ in imports("ppocma.didactic"))  # `from .agent import Agent`


HEAVY = ("ray", "viser", "matplotlib", "ipywidgets")


@pytest.mark.slow  # a fresh process that imports torch and runs a didactic iteration
def test_import_ppocma_and_a_didactic_run_load_no_heavy_extra():
    code = ("import sys, ppocma; ppocma.run_didactic('ppo-cma-m', seed=0, iterations=1); "
            "import ppocma.runs, ppocma.cli; ppocma.cli.build_parser(); "
            f"print([m for m in {HEAVY!r} if m in sys.modules])")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          env={"PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]", proc.stdout


def test_the_extras_follow_the_ecosystems_habits():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    plain = {d.split("[")[0].split(">")[0].split("=")[0].split("<")[0].strip().lower() for d in meta["dependencies"]}
    assert not plain & {"ray", "viser", "matplotlib", "ipywidgets", "stable-baselines3", "jupyter-book"}, plain
    assert {"numpy", "torch", "gymnasium"} <= plain
    extras = meta["optional-dependencies"]
    names = {k: {d.split("[")[0].split(">")[0].split("=")[0].split("<")[0].strip().lower() for d in v}
             for k, v in extras.items()}
    assert {"viz", "sweep", "baselines", "book", "all"} <= set(extras)
    assert {"matplotlib", "ipywidgets", "viser"} <= names["viz"] and "ray" in names["sweep"]
    assert "stable-baselines3" in names["baselines"] and "jupyter-book" in names["book"]
    assert any(d.replace(" ", "").startswith("ppocma[") for d in extras["all"]), extras["all"]


@pytest.mark.parametrize("rule", ["cycles", "private"])
def test_the_rules_fail_on_a_planted_violation(rule, tmp_path, monkeypatch):
    """Plant a cycle, or a private import, in a copy of the module table and check the rules see it."""
    a, b = tmp_path / "ppocma" / "aa.py", tmp_path / "ppocma" / "bb.py"
    a.parent.mkdir()
    a.write_text("from ppocma import bb\n" if rule == "cycles" else "from ppocma.bb import _hidden\n")
    b.write_text("def f():\n    from ppocma import aa\n" if rule == "cycles" else "_hidden = 1\n")
    monkeypatch.setattr(sys.modules[__name__], "MODULES", {"ppocma.aa": a, "ppocma.bb": b})
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    if rule == "cycles":
        assert cycles(graph()) == [["ppocma.aa", "ppocma.bb"]]
    else:
        with pytest.raises(AssertionError, match="_hidden"):
            test_no_module_uses_another_modules_private_names()


def test_the_tree_tracks_no_environment_or_build_output():
    """Nothing that setup or a build makes is committed.  A worktree's ``.venv`` is often a symlink to
    the main checkout's, which a ``.venv/`` pattern (directories only) does not ignore: committed, the
    link replaced the main checkout's whole environment with a link to itself at the next merge."""
    tracked = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True)
    if tracked.returncode != 0:
        pytest.skip("not a git checkout")
    made = (".venv", "book/_build", "__pycache__", ".pytest_cache")
    bad = [p for p in tracked.stdout.split("\0") if p and any(p == m or p.startswith(m + "/") or f"/{m}/" in f"/{p}"
                                                              for m in made)]
    assert not bad, f"tracked files that setup or a build makes: {bad[:5]}"
    ignored = subprocess.run(["git", "check-ignore", "-q", "--no-index", "wt/.venv"], cwd=ROOT)
    assert ignored.returncode == 0, ".gitignore must ignore .venv as a file or link too (write '.venv', not '.venv/')"
