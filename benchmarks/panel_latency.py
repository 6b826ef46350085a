"""Latency of the kernel-free slider panel (book/static/panel): from a slider change to the redrawn
frame, in Debian's headless Chromium, with the page opened from file:// (no server, no Python).

For each control (method, N, H, epsilon, seed, iteration, step, and the fixed-scale and zoom
checkboxes) this prints, over --repeats changes:

* ``draw``: the synchronous work of the change (the input event's handler decodes the run if the
  setting changed and redraws the canvas: the picture and the strip of std and distance under it),
  performance.now() before and after ``dispatchEvent``;
* ``frame``: from the change to the next requestAnimationFrame callback, i.e. until the browser
  can present the redrawn canvas;
* the baseline, measured in the same page: a requestAnimationFrame round trip with no change, and
  the ratio frame / baseline.

The panel loads the shown method's data file (a ``<script>``) first and every other method's right
after its first picture (``prefetch`` in panel.js).  The benchmark prints when the last file has
arrived, then the first switch to each method (its runs parsed ahead, decoded on this switch), which
counts towards the slowest change, as do the repeated changes.  It also prints the cold case apart:
a switch in a fresh page at once after its first picture, which may still wait for that method's
file.  The goal of issue 11 is a frame under 50 ms.

Run: ``.venv/bin/python benchmarks/panel_latency.py [--repeats 20] [--folder book/static/panel]``.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]

MEASURE = """async ([sel, value]) => {
    const e = document.querySelector(sel), p = PPOCMA_PANEL.panels[0], n = p.draws;
    const t0 = performance.now();
    if (e.type === 'checkbox') { e.checked = value; e.dispatchEvent(new Event('change', {bubbles: true})); }
    else { e.value = value; e.dispatchEvent(new Event(e.tagName === 'SELECT' ? 'change' : 'input', {bubbles: true})); }
    const t1 = performance.now();
    const t2 = await new Promise(r => requestAnimationFrame(() => r(performance.now())));
    while (p.draws === n) { await new Promise(r => setTimeout(r, 1)); }  // an async data load
    return {draw: t1 - t0, frame: t2 - t0, drawn: p.lastDrawAt - t0, loaded: p.draws > n};
}"""

BASELINE = """async () => { const t0 = performance.now();
    return (await new Promise(r => requestAnimationFrame(() => r(performance.now())))) - t0; }"""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=20, help="changes per control (default 20)")
    p.add_argument("--folder", type=Path, default=ROOT / "book" / "static" / "panel",
                   help="the panel's folder (panel.html, panel.js, data-*.js)")
    p.add_argument("--chromium", default="/usr/bin/chromium")
    args = p.parse_args()

    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        for f in args.folder.iterdir():
            shutil.copy(f, Path(tmp) / f.name)
        data = sum(f.stat().st_size for f in Path(tmp).glob("data-*.js"))
        print(f"panel data: {data} bytes ({data / 1024:.0f} kB) in {len(list(Path(tmp).glob('data-*.js')))} files")
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=args.chromium, args=ARGS)
            try:
                errors: list[str] = []

                def open_panel():
                    page = browser.new_page(viewport={"width": 1000, "height": 700})
                    page.on("pageerror", lambda e: errors.append(str(e)))
                    page.goto((Path(tmp) / "panel.html").as_uri())
                    page.wait_for_function("window.PPOCMA_PANEL && PPOCMA_PANEL.panels.length "
                                           "&& PPOCMA_PANEL.panels[0].draws > 0", timeout=30000)
                    return page

                page = open_panel()
                methods = page.evaluate("Object.keys(PPOCMA_PANEL.index.methods)")
                first = page.evaluate("PPOCMA_PANEL.panels[0].method")
                grid = page.evaluate("PPOCMA_PANEL.index.grid")
                iterations = page.evaluate("PPOCMA_PANEL.index.iterations")

                print("cold: a fresh page, the method switched at once after its first picture "
                      "(may wait for that method's data file; not counted below):")
                for m in [m for m in methods if m != first]:
                    cold = open_panel()
                    r = cold.evaluate(MEASURE, [".ppocma-panel select", m])
                    print(f"  {m:<10s} {r['drawn']:7.1f} ms")
                    cold.close()

                page.wait_for_function("PPOCMA_PANEL.prefetched > 0", timeout=30000)
                print(f"every data file loaded ahead {page.evaluate('PPOCMA_PANEL.prefetched'):.0f} ms "
                      "after the page started loading")
                print("first switch to each method (its file loaded ahead), change to redrawn frame:")
                worst = 0.0
                for m in methods[::-1]:
                    r = page.evaluate(MEASURE, [".ppocma-panel select", m])
                    worst = max(worst, r["drawn"], r["frame"])
                    print(f"  {m:<10s} {max(r['drawn'], r['frame']):7.1f} ms")

                base = [page.evaluate(BASELINE) for _ in range(args.repeats)]
                rng = lambda name: f".ppocma-panel input[aria-label='{name}']"  # noqa: E731
                controls = [
                    ("method", None, ".ppocma-panel select", methods),
                    ("N", "ppo-cma-m", rng("N"), list(range(len(grid["N"])))),
                    ("H", "ppo-cma-m", rng("H"), list(range(len(grid["H"])))),
                    ("epsilon", "ppo", rng("epsilon"), list(range(len(grid["epsilon"])))),
                    ("seed", "ppo-cma-m", rng("seed"), list(range(len(grid["seed"])))),
                    ("iteration", "ppo-cma-m", rng("iteration"), list(range(1, iterations + 1))),
                    ("step", "ppo-cma-m", rng("step"), list(range(0, 40))),
                    ("fixed", "ppo-cma-m", rng("fixed scale"), [True, False]),
                    ("zoom", "ppo-cma-m", rng("zoom"), [True, False]),
                ]
                b = statistics.median(base)
                print(f"baseline: requestAnimationFrame round trip with no change, median {b:.1f} ms, "
                      f"max {max(base):.1f} ms ({args.repeats} repeats)")
                print(f"{'control':<10s} {'draw median':>12s} {'draw max':>9s} {'frame median':>13s} "
                      f"{'frame max':>10s} {'frame/baseline':>15s}")
                for name, method, sel, values in controls:
                    if method:
                        page.evaluate(MEASURE, [".ppocma-panel select", method])
                    draws, frames = [], []
                    for i in range(args.repeats):
                        v = values[(i + 1) % len(values)]
                        r = page.evaluate(MEASURE, [sel, v])
                        draws.append(r["draw"])
                        frames.append(max(r["frame"], r["drawn"]))
                    fm = statistics.median(frames)
                    worst = max(worst, max(frames))
                    print(f"{name:<10s} {statistics.median(draws):10.1f} ms {max(draws):6.1f} ms "
                          f"{fm:11.1f} ms {max(frames):7.1f} ms {fm / b if b > 0 else float('nan'):14.2f}")
                print(f"slowest change to redrawn frame: {worst:.1f} ms (goal: under 50 ms)")
                if errors:
                    print("JavaScript errors:", errors)
            finally:
                browser.close()


if __name__ == "__main__":
    main()
