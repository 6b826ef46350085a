"""Latency from a slider change to the first redrawn policy ellipse in a connected browser.

    .venv/bin/python benchmarks/viewer_latency.py [--repeats 5] [--debounce 0.2]

A didactic viewer (the authors' settings: N = 64, K = 100) serves on 127.0.0.1; headless Chromium
connects.  A script in the page timestamps every batch of decoded websocket messages (viser's client decodes them
in a worker and posts them to the page) that carries the ellipse node (``/didactic/A/ellipse``) of a run's first iteration, and the animation frame after the next (by then
the scene has drawn it).  Each repeat
changes the N slider through the server's GUI handle, as a browser's drag does, and measures:

* server: change -> the viewer drew the new run's first ellipse (debounce + agent + one iteration);
* client: change -> the ellipse message arrived in the page, and -> the next painted frame.

Twice: with the viewer idle (the previous run finished) and while a run is training (the change
must first stop it at an iteration boundary).  The baseline in the same run is one bare
``agent.iterate()`` of the same settings, the floor for any redraw of new training results.
Times are wall-clock on this machine (``time.time()`` in Python, ``performance.timeOrigin +
performance.now()`` in the page: the same clock).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]

HOOK = """
(() => {
  // viser's client receives the websocket in a worker, which posts decoded message batches to the
  // page; listen to those.
  const Orig = window.Worker;
  window.__ellipse = [];
  window.Worker = function (...args) {
    const w = new Orig(...args);
    w.addEventListener("message", (ev) => {
      const d = ev.data;
      if (!d || d.type !== "message_batch") return;
      const t = performance.timeOrigin + performance.now();
      if (!d.messages.some((m) => m && m.name === "/didactic/A/ellipse")) return;
      // the new run's first draw: its title says iteration 1 (a run being stopped is further on)
      const title = d.messages.filter((m) => m && m.name === "/didactic/A/title");
      if (!title.some((m) => JSON.stringify(m).includes("iteration 1/"))) return;
      requestAnimationFrame(() => requestAnimationFrame(() =>
        window.__ellipse.push([t, performance.timeOrigin + performance.now()])));
    });
    return w;
  };
  window.Worker.prototype = Orig.prototype;
})();
"""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--debounce", type=float, default=0.2, help="the viewer's debounce (default 0.2 s, as shipped)")
    args = p.parse_args(argv)
    if not Path(CHROMIUM).exists():
        print("needs Debian's chromium at /usr/bin/chromium (apt-get install -y chromium)", file=sys.stderr)
        return 2

    import torch

    torch.set_num_threads(1)
    from playwright.sync_api import sync_playwright

    from ppocma.didactic import didactic_agent
    from ppocma_viz.viewer import DidacticViewer

    # Baseline: one iteration of the same settings, no viewer.
    agent = didactic_agent("ppo-cma-m", seed=0)
    agent.iterate()
    t = time.perf_counter()
    for _ in range(3):
        agent.iterate()
    iterate_s = (time.perf_counter() - t) / 3
    t = time.perf_counter()
    fresh = didactic_agent("ppo-cma-m", seed=1)
    fresh.iterate()
    first_s = time.perf_counter() - t

    v = DidacticViewer(port=0, autoplay=False, iterations=20, debounce=args.debounce)
    results: dict[str, dict[str, list[float]]] = {}
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        page.add_init_script(HOOK)
        page.goto(v.url)
        deadline = time.monotonic() + 30
        while not v.server.get_clients() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert v.wait(120)
        n = 64
        for case in ("idle", "busy"):
            rows = results.setdefault(case, {"server": [], "message": [], "painted": []})
            for _ in range(args.repeats):
                if case == "idle":
                    assert v.wait(120)
                else:  # let the previous run get going, then change in the middle of an iteration
                    v.wait_for_records(2, timeout=60)
                    time.sleep(0.1)
                time.sleep(0.5)
                page.evaluate("window.__ellipse = []")
                n = 65 if n == 64 else 64
                gen_before = v.generation
                t0 = time.time()
                p0 = time.perf_counter()
                v.sliders["N"].value = n
                deadline = time.monotonic() + 60
                while time.monotonic() < deadline:
                    gen, when = v.last_draw
                    if gen > gen_before:
                        break
                    time.sleep(0.002)
                rows["server"].append(when - p0)
                got = None
                while time.monotonic() < deadline:
                    got = page.evaluate("window.__ellipse.length ? window.__ellipse[0] : null")
                    if got:
                        break
                    time.sleep(0.01)
                rows["message"].append(got[0] / 1000.0 - t0)
                rows["painted"].append(got[1] / 1000.0 - t0)
                assert v.records()[0]["actions"].shape[0] == n
        browser.close()
    v.stop()

    print(f"viewer latency, slider change -> first redrawn ellipse (N = 64, K = 100, PPO-CMA, "
          f"debounce {args.debounce:.2f} s, {args.repeats} repeats, median [min-max] seconds)")
    print(f"  baseline: one agent.iterate() {iterate_s:.3f} s; new agent + first iteration {first_s:.3f} s")
    for case, rows in results.items():
        for key, label in (("server", "server drew it"), ("message", "message in the page"),
                           ("painted", "painted in the page")):
            xs = rows[key]
            print(f"  {case:>4}  {label:<22} {statistics.median(xs):.3f} [{min(xs):.3f}-{max(xs):.3f}]  "
                  f"= {statistics.median(xs) / first_s:.2f} x baseline")
    return 0


if __name__ == "__main__":
    sys.exit(main())
