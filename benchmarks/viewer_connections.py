"""Benchmark: the viewer's memory over many websocket connections (issue 31, item 13).

Starts a viewer in this process (the didactic one, or the MuJoCo one on an untrained
InvertedPendulum-v5 agent) and, from a child process, opens and closes websocket connections one
after another, each doing what a browser tab does: viser's handshake (the subprotocol, the page's
Origin), reading the scene, sending its camera (after which viser counts it as a client) and a GUI
message (the speed slider, set to the value it has).  Every ``--every`` connections, once viser has
let go of all of them, it collects garbage and prints the viewer's RSS, its RSS after
``malloc_trim(0)`` (what glibc could give back: freed memory it keeps), Python's live objects and
the per-client structures (viser's clients, the connections its websocket server holds, our
viewers' own).  At the end: the growth per connection over the late connections (the second half),
and the object types that grew most between the first report and the last.

Measured on 2 cores at a load average of 3-5, as RSS after ``malloc_trim`` per connection over
the second half of the connections (and over all of them), with 0 clients and 0 connections at
every report and no Python object type growing with the connections:

    didactic, tab                  2000 connections   +1.9 kB each late   +5.6 MB over all
    MuJoCo, tab                    2000 connections   +1.5 kB each late   +4.6 MB over all
    didactic, page                 1000 connections   +0.1 kB each late   +5.8 MB over all
    didactic, no-camera            1000 connections   +0.6 kB each late   +4.8 MB over all
    didactic, abrupt               1000 connections   +0.5 kB each late   +5.6 MB over all
    didactic, concurrent (200)     1000 connections   +0.8 kB each late  +13.9 MB over all
    MuJoCo playing, tab            1600 connections   +3.4 kB each late   +6.0 MB over all
    didactic playing, tab          1600 connections   +0.2 kB each late   +6.1 MB over all

Most of the growth over all is in the first 200 connections (200 open at once for the
concurrent pattern), a one-off that does not recur; after it the RSS stays within a few kB per
connection of flat, the noise of the measurement.  So neither viewer, nor viser 1.1.1 under them,
keeps anything of a client that has gone, and the 16 kB per connection without a plateau of issue
31 (item 13) was not reproduced in any of these patterns.  A later run of the didactic viewer's
2000 tabs (after the environment was rebuilt, 431 MB at the start) gave -0.2 kB per late
connection and +3.3 MB over all, with 0 client handles alive at 10 of its 11 reports and 1 at the
other (the last tab's teardown still under way; 0 again at the next).

    python benchmarks/viewer_connections.py                          # didactic, 2000 connections
    python benchmarks/viewer_connections.py --viewer mujoco
    python benchmarks/viewer_connections.py --connections 400 --every 100   # a quick look
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import gc
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 3.0], "fov": 1.0,
          "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640, "look_at": [0.0, 0.0, 0.0],
          "up_direction": [0.0, 0.0, 1.0]}


PATTERNS = ("tab", "page", "no-camera", "abrupt", "concurrent")
"""How the child's connections behave: ``tab`` a browser tab opened and closed (the handshake, the
scene read, a camera and a GUI message, a close frame); ``page`` a tab that first loads the page
over HTTP, gzip accepted, as a browser without a cache (``/``, which in viser 1.1 is the whole
client in one file, and any script or style it names);
``no-camera`` a tab closed before it sends
its camera (viser never counts it as a client); ``abrupt`` a tab whose TCP connection drops without
a close frame (a crashed browser, a lost network); ``concurrent`` tabs opened ``--every`` at a time
and then closed together."""


def client_main(port: int, uuid: str, value: float, pattern: str) -> int:
    """The child: for each count read from stdin, that many browser-tab connections, then ``ok``."""
    import socket

    import msgspec
    import viser
    from websockets.sync.client import connect

    camera = msgspec.msgpack.encode(CAMERA)
    gui = msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})

    import re
    import urllib.request

    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    base = f"http://127.0.0.1:{port}"

    def get(path: str) -> bytes:
        req = urllib.request.Request(base + path, headers={"Accept-Encoding": "gzip"})
        with opener.open(req, timeout=60) as r:
            return r.read()

    def tab():
        if pattern == "page":
            index = get("/").decode(errors="replace")
            for path in re.findall(r'(?:src|href)="(/?[^"]+\.(?:js|css))"', index):
                get("/" + path.lstrip("/").removeprefix("./"))
        c = connect(f"ws://127.0.0.1:{port}", origin=f"http://127.0.0.1:{port}",
                    subprotocols=[f"viser-v{viser.__version__}"], open_timeout=60, proxy=None)
        c.recv(timeout=60)  # the scene
        if pattern != "no-camera":
            c.send(camera)
            c.send(gui)
        return c

    def drop(c):
        if pattern == "abrupt":
            c.socket.shutdown(socket.SHUT_RDWR)  # no close frame
            c.socket.close()
        else:
            c.close()

    for line in sys.stdin:
        n = int(line)
        if pattern == "concurrent":
            tabs = [tab() for _ in range(n)]
            for c in tabs:
                drop(c)
        else:
            for _ in range(n):
                drop(tab())
        print("ok", flush=True)
    return 0


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def malloc_trim() -> None:
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def per_client(v) -> dict[str, int]:
    """The sizes of what holds something per client: viser's clients and the connections and client
    states of its websocket server, and the client handles still alive anywhere (ours or viser's)."""
    ws = v.server._websock_server
    out = {"viser clients": len(v.server.get_clients())}
    for name in ("_client_state_from_id", "_live_connections"):
        if isinstance(getattr(ws, name, None), dict):
            out["websock " + name] = len(getattr(ws, name))
    return out


def make_viewer(kind: str, autoplay: bool = False):
    if kind == "didactic":
        from ppocma_viz.viewer import DidacticViewer

        v = DidacticViewer(K=5, iterations=1 if not autoplay else 20, autoplay=autoplay, port=0, debounce=0.0)
        v.wait(600)
        return v
    from ppocma import Agent, preset
    from ppocma_viz.viewer import MujocoViewer

    config = preset("ppo-cma-m", iteration_budget=200, action_repeat=2, network="plain")
    return MujocoViewer(Agent("InvertedPendulum-v5", config, seed=0), port=0, autoplay=autoplay)


def wait_let_go(v) -> None:
    """Until viser holds no client and no connection (the child's closes are handled on its loop)."""
    import time

    while any(per_client(v).values()):
        time.sleep(0.05)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--viewer", choices=("didactic", "mujoco"), default="didactic")
    parser.add_argument("--connections", type=int, default=2000)
    parser.add_argument("--every", type=int, default=200)
    parser.add_argument("--pattern", choices=PATTERNS, default="tab", help="how each connection behaves (see PATTERNS)")
    parser.add_argument("--autoplay", action="store_true", help="the viewer plays (the MuJoCo one; the didactic "
                        "one trains and plays its run) while the connections come and go")
    parser.add_argument("--client", nargs=4, metavar=("PORT", "UUID", "VALUE", "PATTERN"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.client:
        return client_main(int(args.client[0]), args.client[1], float(args.client[2]), args.client[3])
    import torch

    torch.set_num_threads(1)
    v = make_viewer(args.viewer, args.autoplay)
    child = subprocess.Popen([sys.executable, __file__, "--client", str(v.port), v.speed_slider._impl.uuid,
                              repr(float(v.speed_slider.value)), args.pattern], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    reports, types0 = [], None
    try:
        done = 0
        print(f"{args.viewer} viewer on port {v.port}{', playing' if args.autoplay else ''}; {args.connections} "
              f"connections ({args.pattern}), a report every {args.every}")
        print(f"{'connections':>11} {'RSS MB':>8} {'trimmed MB':>10} {'objects':>9}  per-client structures")
        while True:
            gc.collect()
            malloc_trim()
            rss_trimmed = rss_bytes()
            objects = gc.get_objects()
            sizes = {**per_client(v), "client handles alive": sum(1 for o in objects if type(o).__name__ == "ClientHandle")}
            reports.append((done, rss_trimmed, len(objects)))
            if done == args.every:
                types0 = collections.Counter(type(o).__qualname__ for o in objects)
            types1 = collections.Counter(type(o).__qualname__ for o in objects) if done >= args.connections else None
            del objects
            print(f"{done:11d} {rss_bytes() / 2**20:8.1f} {rss_trimmed / 2**20:10.1f} {reports[-1][2]:9d}  "
                  + ", ".join(f"{k} {n}" for k, n in sizes.items()), flush=True)
            if done >= args.connections:
                break
            child.stdin.write(f"{args.every}\n")
            child.stdin.flush()
            if child.stdout.readline().strip() != "ok":
                raise RuntimeError("the client process stopped")
            done += args.every
            wait_let_go(v)
    finally:
        child.stdin.close()
        child.wait()
        v.stop()
    half = [r for r in reports if r[0] >= args.connections // 2]
    (c0, m0, o0), (c1, m1, o1) = half[0], half[-1]
    print(f"late connections {c0}..{c1}: {(m1 - m0) / (c1 - c0) / 1024:+.2f} kB of RSS (trimmed) and "
          f"{(o1 - o0) / (c1 - c0):+.2f} Python objects per connection; over all {c1}: "
          f"{(m1 - reports[0][1]) / 2**20:+.1f} MB")
    if types0 is not None and types1 is not None:
        grew = (types1 - types0).most_common(8)
        print("objects that grew most from connection", args.every, "to", c1, ":",
              ", ".join(f"{t} +{n}" for t, n in grew) or "none")
    return 0


if __name__ == "__main__":
    sys.exit(main())
