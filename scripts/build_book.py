#!/usr/bin/env python
"""Execute every chapter of the book once and build its HTML site, offline.

    python scripts/build_book.py            # execute all chapters, build book/_build/html
    python scripts/build_book.py --only 04_ppo 05_cma_es   # execute and build a subset
    python scripts/build_book.py lab        # open JupyterLab on the book (127.0.0.1)

What it does, in order:

1. reads ``book/_toc.yml`` for the chapters, in book order (the pages with a notebook header; the
   reference part's plain MyST pages are not executed, and Sphinx reads them as they are);
2. copies ``book/`` (without ``_build``) to a staging folder ``book/_build/stage``;
3. executes each chapter there with jupytext + nbclient, in its own fresh kernel, with the
   chapter's folder as the working directory (as Jupyter Book would), and stops at the first cell
   error, naming the chapter, the cell and the exception;
4. writes each executed notebook as ``<chapter>.ipynb`` in the staging folder (replacing the
   ``.md``) and the time each chapter took to ``book/_build/timings.json``;
5. runs Jupyter Book 1 (Sphinx) on the staging folder with execution switched off, so each
   chapter runs exactly once, writing the site to ``book/_build/html``;
6. prints the path of ``index.html`` as its last line.

Widget state is not stored in the executed notebooks: a slider panel needs a live kernel, so the
static page shows the panel's static fallback output instead, and no widget script is fetched.

The ``lab`` subcommand makes JupyterLab open the chapters' ``.md`` files as notebooks on a double
click and turns its news pop-up and update checks off (overrides written into this venv's
JupyterLab settings, nothing in the user's home), gives its kernels one torch/OpenMP thread like
the build (``OMP_NUM_THREADS``/``MKL_NUM_THREADS`` and an IPython startup file in a lab-only
``IPYTHONDIR`` under this venv), then starts JupyterLab on ``book/`` bound to 127.0.0.1.  MyST
directives and roles render in the lab through the ``jupyterlab-myst`` extension, and the values the
chapters glue through this project's ``scripts/labextension/ppocma-glue`` (jupyterlab-myst 2.7.0
leaves a ``{glue:text}`` role as its key); ``book/jupytext.toml`` keeps JupyterLab's cell UI state
out of the chapters' ``.md`` files.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BOOK = ROOT / "book"

INLINE_BACKEND = "module://matplotlib_inline.backend_inline"
JB_MAIN = "import sys; from jupyter_book.cli.main import main; sys.argv[0] = 'jupyter-book'; sys.exit(main())"


# matplotlib's own JavaScript animation player (``Animation.to_jshtml``) links Font Awesome 4 from
# a CDN for its button icons.  ``ppocma_viz.jshtml`` already leaves that link out; any player that
# still carries it loses it here (the book's theme ships Font Awesome, which draws the same
# ``fa fa-play`` icons), so the static pages fetch nothing from the network.
_REMOTE_ICON_CSS = re.compile(r'<link\s+rel="stylesheet"\s+href="https?://[^"]*font-awesome[^"]*"\s*/?>\s*')


class BookError(RuntimeError):
    """A chapter failed to execute or the site failed to build."""


def pages(book: Path = BOOK) -> list[str]:
    """Every page of ``_toc.yml`` in book order (root first): the chapters, then the reference part."""
    import yaml

    toc = yaml.safe_load((book / "_toc.yml").read_text())
    names = [toc["root"]]

    def walk(entries):
        for entry in entries or ():
            if "file" in entry:
                names.append(entry["file"])
            walk(entry.get("sections"))
            for part in entry.get("parts", ()):
                walk(part.get("chapters"))

    walk(toc.get("chapters"))
    for part in toc.get("parts", ()):
        walk(part.get("chapters"))
    return names


def is_notebook(path: Path) -> bool:
    """A MyST-markdown notebook: a page whose front matter names a kernel (jupytext's header).  The
    build executes those; a page without one (the reference part) is plain MyST markdown, which
    Sphinx reads as it is."""
    text = path.read_text(encoding="utf-8")
    if not text.startswith("---\n"):
        return False
    end = text.find("\n---", 4)
    return end > 0 and re.search(r"^kernelspec:", text[4:end], re.M) is not None


def chapters(book: Path = BOOK) -> list[str]:
    """The chapter stems of ``_toc.yml`` in book order (root first): its pages that are notebooks."""
    return [stem for stem in pages(book) if is_notebook(chapter_source(stem, book))]


def chapter_source(stem: str, book: Path = BOOK) -> Path:
    """The MyST-markdown file of a chapter, or a clear error if it is missing."""
    path = book / f"{stem}.md"
    if not path.exists():
        raise BookError(f"chapter {stem!r} is listed in {book / '_toc.yml'} but {path} does not exist")
    return path


def kernel_env() -> dict[str, str]:
    """The chapters' kernel environment: figures inline (whatever MPLBACKEND the caller had),
    torch on one thread like the tests, MuJoCo rendering offscreen."""
    env = dict(os.environ)
    env["MPLBACKEND"] = INLINE_BACKEND
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("OMP_NUM_THREADS", "1")
    env["PYDEVD_DISABLE_FILE_VALIDATION"] = "1"
    env["PPOCMA_BOOK_BUILD"] = "1"
    return env


def execute_chapter(source: Path, workdir: Path, timeout: int = 600):
    """Execute one MyST-markdown chapter; return the executed notebook (an nbformat node).

    Raises :class:`BookError` naming the chapter, the failing cell and the exception.
    """
    import jupytext
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError

    nb = jupytext.read(source)
    nb.metadata.setdefault("kernelspec", {"name": "python3", "display_name": "Python 3", "language": "python"})
    client = NotebookClient(
        nb, timeout=timeout, kernel_name=nb.metadata["kernelspec"].get("name", "python3"),
        resources={"metadata": {"path": str(workdir)}}, store_widget_state=False,
        allow_errors=False, record_timing=True,
        extra_arguments=["--IPKernelApp.log_level=ERROR"],  # no start-up chatter on the terminal
    )
    try:
        client.execute(env=kernel_env(), cwd=str(workdir))
    except CellExecutionError as exc:
        message = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))  # no terminal colours in the message
        raise BookError(f"chapter {source.name}: a cell failed\n{message}") from None
    except Exception as exc:  # kernel died, timeout, ...
        raise BookError(f"chapter {source.name}: execution failed: {type(exc).__name__}: {exc}") from None
    return nb


def make_offline(nb) -> int:
    """Drop remote stylesheet links of animation players from a notebook's HTML outputs (in
    place); return how many were dropped."""
    dropped = 0
    for cell in nb.cells:
        for out in cell.get("outputs", ()):
            data = out.get("data", {})
            html = data.get("text/html")
            if html is None:
                continue
            text = "".join(html) if isinstance(html, list) else html
            new, n = _REMOTE_ICON_CSS.subn("", text)
            if n:
                data["text/html"] = new
                dropped += n
    return dropped


def stage(book: Path = BOOK, stage_dir: Path | None = None) -> Path:
    """Copy the book (without ``_build``) to a fresh staging folder and return it."""
    stage_dir = stage_dir or book / "_build" / "stage"
    if stage_dir.exists():
        shutil.rmtree(stage_dir)
    shutil.copytree(book, stage_dir, ignore=shutil.ignore_patterns("_build", ".ipynb_checkpoints", "__pycache__"))
    cfg = stage_dir / "_config.yml"
    text = cfg.read_text()
    if "execute_notebooks: force" not in text:
        raise BookError(f"{book / '_config.yml'}: expected 'execute_notebooks: force' to switch off for the staged build")
    cfg.write_text(text.replace("execute_notebooks: force", "execute_notebooks: off"))
    return stage_dir


def execute_all(stems: list[str], stage_dir: Path, timeout: int = 600, log=print) -> dict[str, float]:
    """Execute each chapter in the staging folder, replace its ``.md`` with the executed
    ``.ipynb``; return the seconds each took."""
    import nbformat

    timings: dict[str, float] = {}
    for stem in stems:
        source = chapter_source(stem, stage_dir)
        t0, c0 = time.perf_counter(), _children_cpu()
        nb = execute_chapter(source, stage_dir, timeout=timeout)
        timings[stem] = time.perf_counter() - t0
        cpu = _children_cpu() - c0
        make_offline(nb)
        nbformat.write(nb, stage_dir / f"{stem}.ipynb")
        source.unlink()
        log(f"executed {stem:<28s} {timings[stem]:7.1f} s  (kernel CPU {cpu:6.1f} s)")
        CPU_SECONDS[stem] = cpu
    return timings


CPU_SECONDS: dict[str, float] = {}
"""CPU seconds (user + system) of each chapter's kernel in the last :func:`execute_all`; unlike the
wall time it hardly depends on what else the machine is doing."""


def _children_cpu() -> float:
    """User + system CPU seconds of the finished child processes (the chapters' kernels)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def build_html(stage_dir: Path, out_root: Path = BOOK, log=print) -> Path:
    """Run Jupyter Book 1 on the staged (already executed) chapters; return ``index.html``."""
    build_dir = out_root / "_build"
    html_dir = build_dir / "html"
    if html_dir.exists():
        shutil.rmtree(html_dir)
    for cache in (build_dir / ".doctrees", build_dir / "jupyter_execute"):
        if cache.exists():
            shutil.rmtree(cache)
    cmd = [sys.executable, "-c", JB_MAIN, "build", str(stage_dir), "--path-output", str(out_root),
           "--builder", "html", "--quiet"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=kernel_env())
    (build_dir / "sphinx.log").write_text(proc.stdout + "\n" + proc.stderr)
    if proc.returncode != 0:
        raise BookError(f"jupyter-book build failed (exit {proc.returncode}); see {build_dir / 'sphinx.log'}\n"
                        f"{proc.stderr[-3000:]}")
    index = html_dir / "index.html"
    if not index.exists():
        raise BookError(f"jupyter-book build finished but {index} is missing; see {build_dir / 'sphinx.log'}")
    log(f"built html in {time.perf_counter() - t0:.1f} s")
    return index


def build(only: list[str] | None = None, html: bool = True, timeout: int = 600, log=print,
          book: Path = BOOK, out_root: Path | None = None) -> dict:
    """Execute the chapters (all, or ``only``) and build the site.

    ``book`` is the source folder; the staging folder, the site and ``timings.json`` go to
    ``out_root/_build`` (default: ``book/_build``).  Returns a summary dict with ``timings``
    (seconds per chapter), ``total_execute``, ``stage`` and ``index`` (the path of
    ``index.html``, or None without ``html``).
    """
    book = Path(book)
    out_root = Path(out_root) if out_root is not None else book
    stems = chapters(book)
    if only:
        unknown = [s for s in only if s not in stems]
        if unknown:
            raise BookError(f"unknown chapter(s) {unknown}; the book has {stems}")
        stems = [s for s in stems if s in only]
    for stem in stems:
        chapter_source(stem, book)
    stage_dir = stage(book, out_root / "_build" / "stage")
    if only:  # a subset: a staged table of contents of just these chapters, the first as the root
        for stem in chapters(book):
            if stem not in stems and (stage_dir / f"{stem}.md").exists():
                (stage_dir / f"{stem}.md").unlink()
        toc = ["format: jb-book", f"root: {stems[0]}"]
        import yaml

        defaults = yaml.safe_load((book / "_toc.yml").read_text()).get("defaults")
        if defaults:  # the chapters stay numbered (and their figures Fig. N.M) in a subset too
            toc += ["defaults:"] + [f"  {k}: {json.dumps(v)}" for k, v in defaults.items()]
        if stems[1:]:
            toc += ["chapters:"] + [f"  - file: {s}" for s in stems[1:]]
        (stage_dir / "_toc.yml").write_text("\n".join(toc) + "\n")
    timings = execute_all(stems, stage_dir, timeout=timeout, log=log)
    summary = {"timings": timings, "total_execute": sum(timings.values()), "stage": str(stage_dir),
               "cpu": dict(CPU_SECONDS), "total_cpu": sum(CPU_SECONDS.values()), "index": None}
    if html:
        summary["index"] = str(build_html(stage_dir, out_root=out_root, log=log))
    (out_root / "_build" / "timings.json").write_text(json.dumps(summary, indent=2))
    return summary


# --- JupyterLab -------------------------------------------------------------------------------

LAB_OVERRIDES = {
    # The chapters' .md files open as notebooks on a double click.
    "@jupyterlab/docmanager-extension:plugin": {
        "defaultViewers": {"markdown": "Jupytext Notebook", "myst": "Jupytext Notebook"},
    },
    # No "would you like to receive official Jupyter news?" pop-up, no news or update requests.
    "@jupyterlab/apputils-extension:notification": {"fetchNews": "false", "checkForUpdates": False},
}

LAB_THREADS = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""One OpenMP/MKL thread in the lab's kernels, as in the book build: for the book's small networks
more threads on a shared 2-core machine are much slower (issue 11 measured a 10-iteration run at
35-62 s with 2 threads against 4-5 s with 1)."""

LAB_STARTUP = '''"""Written by scripts/build_book.py for `make lab`: one torch thread, as in the book build."""
import os

for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
try:
    import torch
except ImportError:  # a kernel without torch needs nothing here
    pass
else:
    torch.set_num_threads(1)
'''


def lab_settings_file(prefix: str = sys.prefix) -> Path:
    """JupyterLab's application-level settings overrides of this environment."""
    return Path(prefix) / "share" / "jupyter" / "lab" / "settings" / "overrides.json"


def lab_ipython_dir(prefix: str = sys.prefix) -> Path:
    """The IPython config folder of the lab's kernels (in this environment, not the user's home)."""
    return Path(prefix) / "share" / "ppocma" / "lab-ipython"


def install_lab_overrides(prefix: str = sys.prefix) -> Path:
    """Merge :data:`LAB_OVERRIDES` into this venv's overrides.json, keeping every other setting."""
    path = lab_settings_file(prefix)
    data = {}
    if path.exists():
        try:
            data = json.loads(path.read_text() or "{}")
        except json.JSONDecodeError as exc:
            raise BookError(f"{path} is not valid JSON ({exc}); fix or remove it") from None
    for plugin, settings in LAB_OVERRIDES.items():
        merged = dict(data.get(plugin, {}))
        for key, value in settings.items():
            if isinstance(value, dict):
                value = {**merged.get(key, {}), **value}
            merged[key] = value
        data[plugin] = merged
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path


def install_lab_startup(prefix: str = sys.prefix) -> Path:
    """Write the lab kernels' IPython startup file (one torch thread); return the IPython dir."""
    ipython_dir = lab_ipython_dir(prefix)
    startup = ipython_dir / "profile_default" / "startup" / "00-ppocma-threads.py"
    startup.parent.mkdir(parents=True, exist_ok=True)
    if not startup.exists() or startup.read_text() != LAB_STARTUP:
        startup.write_text(LAB_STARTUP)
    return ipython_dir


def lab_env(prefix: str = sys.prefix, base: dict[str, str] | None = None) -> dict[str, str]:
    """The lab server's environment, which its kernels inherit: one OpenMP/MKL thread, the lab's
    own IPython dir (its startup file sets torch to one thread), figures inline."""
    env = dict(os.environ if base is None else base)
    env.update(LAB_THREADS)
    env["IPYTHONDIR"] = str(install_lab_startup(prefix))
    env["MPLBACKEND"] = INLINE_BACKEND
    env.setdefault("MUJOCO_GL", "egl")
    env["PYDEVD_DISABLE_FILE_VALIDATION"] = "1"
    return env


LAB_EXTENSIONS = ROOT / "scripts" / "labextension"
"""The lab's own JupyterLab extension (``ppocma-glue``: glued values in the prose that jupyterlab-myst
renders), loaded from here with ``extra_labextensions_path``, so nothing is installed into the venv."""


def lab_command(port: int | None = None, extra: list[str] | None = None, root: Path = BOOK) -> list[str]:
    """The JupyterLab command line: the book folder (or ``root``), bound to 127.0.0.1, no update
    checks, the glue extension of :data:`LAB_EXTENSIONS`."""
    cmd = [sys.executable, "-m", "jupyterlab", "--ServerApp.ip=127.0.0.1", f"--ServerApp.root_dir={root}",
           "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
           f"--LabApp.extra_labextensions_path={LAB_EXTENSIONS}"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--allow-root")  # containers and CI machines run as root; Jupyter refuses without it
    if port is not None:
        cmd.append(f"--ServerApp.port={int(port)}")
    return cmd + list(extra or [])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command")
    b = sub.add_parser("build", help="execute the chapters and build the HTML site (the default)")
    lab = sub.add_parser("lab", help="open JupyterLab on the book, bound to 127.0.0.1")
    lab.add_argument("--port", type=int, default=None)
    lab.add_argument("lab_args", nargs=argparse.REMAINDER, help="further arguments for jupyter lab")
    for p in (parser, b):
        p.add_argument("--only", nargs="+", metavar="CHAPTER", help="execute and build only these chapters")
        p.add_argument("--no-html", action="store_true", help="execute the chapters but do not build the site")
        p.add_argument("--timeout", type=int, default=600, help="seconds one cell may run (default 600)")
    args, unknown = parser.parse_known_args(argv)
    if unknown and args.command != "lab":
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")

    if args.command == "lab":
        # everything else goes to jupyter lab (`lab --port 8890 --no-browser`, or after a `--`)
        args.lab_args = [a for a in list(args.lab_args) + unknown if a != "--"]
        path = install_lab_overrides()
        print(f"JupyterLab opens the chapters' .md files as notebooks (default viewer set in {path})")
        env = lab_env()
        print(f"kernels run with one torch/OpenMP thread (startup file in {env['IPYTHONDIR']})")
        cmd = lab_command(args.port, args.lab_args)
        os.chdir(BOOK)
        os.execve(cmd[0], cmd, env)

    try:
        summary = build(only=args.only, html=not args.no_html, timeout=args.timeout)
    except BookError as exc:
        print(f"build_book: {exc}", file=sys.stderr)
        return 1
    print(f"executed {len(summary['timings'])} chapters in {summary['total_execute']:.1f} s "
          f"(kernel CPU {summary['total_cpu']:.1f} s)")
    if summary["index"]:
        print(summary["index"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
