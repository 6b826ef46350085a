#!/usr/bin/env python
"""Look at a chapter in JupyterLab as `make lab` serves it: run it, move a slider, take screenshots.

    .venv/bin/python scripts/lab_look.py --out shots/ [--chapter 02_blackbox] [--slider N]

What it does, in order:

1. copies ``book/`` (without ``_build``) to a scratch folder, so running the chapter there cannot
   touch the sources;
2. starts JupyterLab on that copy the way ``scripts/build_book.py lab`` does (127.0.0.1, the
   chapters' ``.md`` opening as notebooks, news and update checks off, kernels on one torch/OpenMP
   thread) with a random token, its settings and IPython folder in the scratch folder, not in the
   venv or the user's home;
3. opens the chapter in headless Chromium (Playwright), runs all its cells from the Run menu and
   waits until every code cell has run;
4. saves ``lab_<chapter>_ran.png`` (the top of the notebook: MyST notes and roles rendered by
   jupyterlab-myst), ``lab_<chapter>_glue.png`` (a paragraph with glued values, filled in by
   ``scripts/labextension/ppocma-glue``), ``lab_<chapter>_panel_before.png`` (the slider panel), moves the slider with
   the keyboard (``--presses`` steps right, as a reader would), waits for the panel's picture to
   change and saves ``lab_<chapter>_panel_after.png``;
5. prints what it saw (time to run, whether the picture changed, any glued value left as its key,
   JavaScript errors) and stops the server, also on an error.

It exits 1 when the slider did not redraw the picture, a glued value shows as its key, the
equation numbers are not the HTML's (one per ``\\tag{N}``, none for an untagged equation), a
{cite}, {ref} or {numref} shows as an unresolved warning, or the chapter did not run.  It takes a
few minutes on this project's 2-core machine, most of it the chapter's cells;
``tests/test_lab_look.py`` runs it as a slow test, skipped only where Chromium is missing.
"""

from __future__ import annotations

import argparse
import os
import re
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
import build_book as bb  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]

ALL_RAN = """() => {
    const cells = [...document.querySelectorAll('.jp-Notebook .jp-CodeCell')];
    if (!cells.length) return false;
    return cells.every(c => /\\[\\d+\\]/.test(c.querySelector('.jp-InputPrompt')?.textContent || ''));
}"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_lab(book: Path, scratch: Path, token: str, port: int) -> subprocess.Popen:
    """JupyterLab on ``book`` as `make lab` starts it, its state in ``scratch``."""
    settings = bb.install_lab_overrides(str(scratch))
    import json

    data = json.loads(settings.read_text())
    data["@jupyterlab/notebook-extension:tracker"] = {"windowingMode": "none"}  # every cell in the page
    settings.write_text(json.dumps(data, indent=2))
    settings = settings.parent
    env = bb.lab_env(str(scratch))
    env.update(JUPYTER_RUNTIME_DIR=str(scratch / "runtime"), JUPYTER_CONFIG_DIR=str(scratch / "config"))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    cmd = bb.lab_command(port=port, root=book, extra=[
        "--no-browser", f"--IdentityProvider.token={token}", "--ServerApp.open_browser=False",
        f"--LabApp.app_settings_dir={settings}"])
    log = open(scratch / "lab.log", "w")
    proc = subprocess.Popen(cmd, cwd=book, env=env, stdout=log, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"JupyterLab exited with {proc.returncode}; see {scratch / 'lab.log'}")
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/status?token={token}", timeout=5):
                return proc
        except OSError:
            time.sleep(0.5)
    proc.terminate()
    raise RuntimeError(f"JupyterLab did not answer on 127.0.0.1:{port} within 120 s")


def stop_lab(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def look(chapter: str, slider: str, out: Path, timeout: float, presses: int = 64, browser=None) -> int:
    """Start the lab on a copy of the book, run ``chapter``, check it, move ``slider``; 0 when every
    check held.  ``browser``: a Playwright browser to open the page in (a test session's own: one
    process can run only one Playwright sync API at a time); else one is launched and closed here."""
    import contextlib

    from playwright.sync_api import sync_playwright

    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ppocma-lab-") as tmp:
        scratch = Path(tmp)
        book = scratch / "book"
        shutil.copytree(bb.BOOK, book, ignore=shutil.ignore_patterns("_build", ".ipynb_checkpoints", "__pycache__"))
        token, port = secrets.token_hex(16), free_port()
        t0 = time.monotonic()
        proc = start_lab(book, scratch, token, port)
        print(f"JupyterLab on 127.0.0.1:{port} after {time.monotonic() - t0:.1f} s")
        errors: list[str] = []
        status = 0
        try:
            own = browser is None
            with sync_playwright() if own else contextlib.nullcontext() as pw:
                if own:
                    browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
                page = browser.new_page(viewport={"width": 1400, "height": 1000})
                try:
                    page.on("pageerror", lambda e: errors.append(str(e)))
                    page.goto(f"http://127.0.0.1:{port}/lab/tree/{chapter}.md?token={token}")
                    page.wait_for_selector(".jp-Notebook .jp-CodeCell", timeout=90_000)
                    page.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle'], "
                                           "#jp-main-statusbar :text('Idle')", timeout=90_000)
                    t1 = time.monotonic()
                    page.click("div.lm-MenuBar-itemLabel:text-is('Run')")
                    page.click("li.lm-Menu-item:has-text('Run All Cells')")
                    page.wait_for_function(ALL_RAN, timeout=timeout * 1000, polling=1000)
                    print(f"ran every cell of {chapter} in {time.monotonic() - t1:.1f} s")
                    page.locator(".jp-Notebook .jp-Cell").first.scroll_into_view_if_needed()
                    page.wait_for_timeout(1000)
                    page.screenshot(path=str(out / f"lab_{chapter}_ran.png"))
                    (out / f"lab_{chapter}_ran.html").write_text(page.content())
                    page.wait_for_timeout(1500)  # ppocma-glue fills the roles 250 ms after the page settles
                    # a glue role that jupyterlab-myst cannot resolve shows its key as a bare <span>
                    keys = sorted(set(re.findall(r"\{glue(?::\w+)?\}`([^`:]+)", (book / f"{chapter}.md").read_text())))
                    shown = page.evaluate("""(keys) => [...document.querySelectorAll('.jp-MarkdownCell .myst span')]
                        .filter(e => !e.className && keys.includes(e.textContent.split(":")[0])).map(e => e.textContent.split(":")[0])""", keys)
                    glued = page.locator(".jp-MarkdownCell .myst p", has=page.locator("span[data-glue-key]")).first
                    if glued.count():  # the first paragraph with a glued value, as the reader sees it
                        glued.screenshot(path=str(out / f"lab_{chapter}_glue.png"))
                    filled = page.evaluate("document.querySelectorAll('.jp-MarkdownCell .myst span[data-glue-key]').length")
                    print(f"glued values: {filled} roles show their value (ppocma-glue); {len(set(shown))} of the "
                          f"chapter's {len(keys)} glue keys still show as the key "
                          f"(e.g. {', '.join(sorted(set(shown))[:4]) or '-'})")
                    if shown:
                        status = 1
                    # equation numbers as in the HTML: one per \tag{N} of the chapter, none for an untagged one
                    source = (book / f"{chapter}.md").read_text()
                    tags = sorted(re.findall(r"\\tag\{([^}]*)\}", source))
                    numbers = page.evaluate("""() => {
                        const md = [...document.querySelectorAll('.jp-MarkdownCell .myst')];
                        const own = md.flatMap(m => [...m.querySelectorAll("a[title='Link to this Equation']")])
                            .filter(a => a.offsetParent !== null).map(a => a.textContent.trim());
                        const tagged = md.flatMap(m => [...m.querySelectorAll('.katex-display .tag, .katex-display .eqn-num')])
                            .filter(e => getComputedStyle(e).opacity !== '0').map(e => e.textContent.trim());
                        return {own, tagged};
                    }""")
                    shown_tags = sorted(n.strip("()") for n in numbers["tagged"])
                    print(f"equation numbers: {len(numbers['tagged'])} from the chapter's \\tag (HTML: {len(tags)}), "
                          f"{len(numbers['own'])} of jupyterlab-myst's own shown")
                    if numbers["own"] or shown_tags != tags:
                        print(f"  the lab's numbers {shown_tags} + {numbers['own']} are not the HTML's {tags}")
                        status = 1
                    # {cite}, {ref} and {numref}: resolved, or readable text, never the warning sign
                    unresolved = page.evaluate("""() => [...document.querySelectorAll(
                        ".jp-MarkdownCell .myst span[title$='Not Found']")].map(e => e.textContent.trim())""")
                    readable = page.evaluate("document.querySelectorAll('.ppocma-cite, .ppocma-ref').length")
                    print(f"references: {readable} shown as readable text, {len(unresolved)} left as warnings "
                          f"(e.g. {', '.join(unresolved[:3]) or '-'})")
                    if unresolved:
                        status = 1

                    panel = page.locator(".widget-vbox:has(.widget-slider)").last
                    if not panel.count():
                        raise RuntimeError(f"{chapter} has no slider panel (ppocma_viz.explore) to move")
                    panel.scroll_into_view_if_needed()
                    image = panel.locator("img.widget-image").first
                    page.wait_for_function("(e) => e && e.src && e.naturalWidth > 0", arg=image.element_handle(),
                                           timeout=60_000)
                    panel.screenshot(path=str(out / f"lab_{chapter}_panel_before.png"))
                    before = image.get_attribute("src")
                    row = panel.locator(f".widget-slider:has(.widget-label:text-is('{slider}'))").first
                    row.locator(".noUi-handle").focus()
                    for _ in range(presses):
                        page.keyboard.press("ArrowRight")
                    value = row.locator(".widget-readout").inner_text()
                    t2 = time.monotonic()
                    try:
                        page.wait_for_function("([e, s]) => e.src !== s", arg=[image.element_handle(), before],
                                               timeout=timeout * 1000, polling=200)
                        page.wait_for_timeout(3000)  # the re-run draws its later iterations too
                        print(f"moved {slider} to {value}: the picture changed after {time.monotonic() - t2:.1f} s")
                    except Exception:
                        print(f"moved {slider} to {value}: the picture did NOT change within {timeout:.0f} s")
                        status = 1
                    panel.screenshot(path=str(out / f"lab_{chapter}_panel_after.png"))
                except Exception:
                    page.screenshot(path=str(out / f"lab_{chapter}_error.png"))
                    (out / f"lab_{chapter}_error.html").write_text(page.content())
                    raise
                finally:
                    browser.close() if own else page.close()
        except Exception as exc:
            print(f"lab_look: {type(exc).__name__}: {exc}", file=sys.stderr)
            status = 1
        finally:
            stop_lab(proc)
            print("JupyterLab stopped")
        if errors:
            print("JavaScript errors:", errors)
    print(f"screenshots in {out}")
    return status


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True, help="folder for the screenshots")
    p.add_argument("--chapter", default="02_blackbox", help="a chapter with a slider panel (default 02_blackbox)")
    p.add_argument("--slider", default="N", help="the slider to move, by its label (default N)")
    p.add_argument("--presses", type=int, default=64,
                   help="right-arrow presses on the slider (default 64: N from 64 to 128)")
    p.add_argument("--timeout", type=float, default=300, help="seconds to wait for the cells and the redraw")
    args = p.parse_args(argv)
    if not Path(CHROMIUM).exists():
        print(f"lab_look: {CHROMIUM} is missing (scripts/setup.sh installs Debian's chromium)", file=sys.stderr)
        return 2
    return look(args.chapter, args.slider, args.out, args.timeout, args.presses)


if __name__ == "__main__":
    sys.exit(main())
