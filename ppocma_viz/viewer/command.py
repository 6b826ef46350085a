"""The browser viewer (viser): ``ppocma-viz viewer`` and ``python -m ppocma_viz.viewer``.

Two modes:

``ppocma-viz viewer [--method M] [--compare M2] [--N 64 --H 5 --eps 0.2 --K 100 --lr 5e-4 --seed 0]``
    The didactic problem (paper Sec. 4): policy ellipses, samples, mirrored samples, the trail of
    means and the variance tube, trained live in a background thread while the GUI changes the
    parameters (:mod:`ppocma_viz.viewer.gui`).
``ppocma-viz viewer --checkpoint RUN_DIR``
    A policy trained by ``ppocma train`` played in its MuJoCo model with real physics, each driven
    body coloured by the policy's exploration std (:mod:`ppocma_viz.viewer.playback`).

Both serve on 127.0.0.1 unless ``--host`` says otherwise, on ``--port`` or the next free port
(viser moves on silently; the port actually bound is printed).  A ``--host`` this machine cannot
listen on is refused within seconds, one that other machines can reach (``0.0.0.0``) gets a
warning, and only the viewer's own page may open its websocket (another page in the same browser
is refused by its ``Origin``).  GUI values are checked on the server against the command line's
limits (:attr:`Settings.LIMITS`); a refused one is set back, with a message in the GUI.  ``--export FILE.html`` writes a
standalone page instead of serving: the didactic run side by side (``--compare``, default PPO vs
PPO-CMA), or ``--episodes`` recorded episodes of the checkpoint.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any, Sequence

from ppocma.utils import argtypes as T
from ppocma.utils.argtypes import port as _port
from ppocma.utils.argtypes import positive_float as _positive_float
from ppocma.utils.fileio import check_writable, describe_os_error

from ..threads import one_torch_thread
from .gui import DidacticViewer, export_didactic
from .playback import MujocoViewer, export_episode, load_policy
from .server import check_host, exposure_warning
from .worker import Settings

DEFAULT_PORT = 8080


def _limited(name: str):
    low, high, why = Settings.LIMITS[name]
    return T.bounded_int(low, high, why)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the viewer's options to ``parser`` (used by ``ppocma-viz viewer``).

    The didactic options have the limits the GUI enforces (:attr:`Settings.LIMITS`).
    """
    from ppocma.config import PRESETS

    net = parser.add_argument_group("server")
    net.add_argument("--host", default="127.0.0.1",
                     help="address to bind (default 127.0.0.1, this machine only; 0.0.0.0 exposes it on every interface)")
    net.add_argument("--port", type=_port, default=DEFAULT_PORT,
                     help=f"port to serve on (default {DEFAULT_PORT}; the next free one if busy; 0 = any free port)")
    net.add_argument("--duration", type=_positive_float, default=None,
                     help="serve this many seconds, then exit (default: until Ctrl-C)")
    net.add_argument("--export", metavar="FILE.html", default=None,
                     help="write a standalone HTML page of the scene instead of serving")

    did = parser.add_argument_group("didactic mode (no --checkpoint)")
    did.add_argument("--method", default="ppo-cma-m", choices=PRESETS, help="method of panel A (default ppo-cma-m)")
    did.add_argument("--compare", default=None, choices=PRESETS,
                     help="a second method shown side by side (the export defaults to ppo beside ppo-cma-m)")
    did.add_argument("--N", type=_limited("N"), default=64, help="N: actions per iteration (default 64)")
    did.add_argument("--H", type=_limited("H"), default=5, help="H: history length, PPO-CMA only (default 5)")
    did.add_argument("--eps", type=T.bounded_float(0.0, 1.0, "a clip range", open_low=True), default=0.2,
                     help="epsilon: PPO's clip range (default 0.2)")
    did.add_argument("--K", type=_limited("K"), default=100, help="K: minibatch steps per phase (default 100)")
    did.add_argument("--lr", type=T.bounded_float(0.0, 1.0, "a learning rate", open_low=True), default=5e-4,
                     help="Adam learning rate (default 5e-4)")
    did.add_argument("--seed", type=T.seed, default=0, help=f"seed, 0..{T.MAX_SEED} (default 0)")
    did.add_argument("--iterations", type=_limited("iterations"), default=20, help="iterations per run (default 20)")
    did.add_argument("--no-autoplay", action="store_true", help="start paused")

    mj = parser.add_argument_group("MuJoCo mode")
    mj.add_argument("--checkpoint", metavar="RUN_DIR", default=None,
                    help="a run directory written by `ppocma train`: play its policy in MuJoCo")
    mj.add_argument("--deterministic", action="store_true", help="play the policy mean instead of samples")
    mj.add_argument("--speed", type=T.positive_float_or_inf, default=1.0,
                    help="simulated seconds per second (default 1; inf = as fast as possible)")
    mj.add_argument("--episodes", type=T.bounded_int(1, 1000, "each episode's frames are kept in the page"),
                    default=1, help="episodes to record with --export (default 1)")
    mj.add_argument("--max-steps", type=T.bounded_int(1, 10**6, "each step's frame is kept in the page"),
                    default=None, help="cap on decisions per exported episode")
    mj.add_argument("--caption", default=None, help="caption of the page (exported: along its top; live: at the head of the GUI panel)")
    return parser


def build_parser() -> argparse.ArgumentParser:
    parser = T.Parser(prog="ppocma-viz viewer", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    return add_arguments(parser)


def _say(text: str) -> None:
    print(text, flush=True)


def serve(viewer: Any, requested_port: int, duration: float | None = None) -> int:
    """Print where ``viewer`` serves (noting a busy port) and keep serving until Ctrl-C or ``duration``."""
    port = viewer.port
    if requested_port not in (0, port):
        _say(f"ppocma-viz viewer: port {requested_port} is busy; using port {port} instead")
    _say(f"ppocma-viz viewer: serving {viewer.url}  (Ctrl-C to stop)")
    try:
        if duration is None:
            while True:
                time.sleep(3600)
        else:
            time.sleep(duration)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the viewer for parsed ``args``; returns the exit code (2 for bad input, with a message)."""
    try:
        return _run(args)
    except ValueError as exc:  # includes ppocma.runs.CheckpointError
        return T.fail("ppocma-viz viewer", exc)
    except OSError as exc:
        return T.fail("ppocma-viz viewer", describe_os_error(exc))


def _run(args: argparse.Namespace) -> int:
    one_torch_thread()  # small networks: one core is fastest, and it leaves the other to the browser
    if args.export is not None and not str(args.export).lower().endswith(".html"):
        raise ValueError(f"--export needs a file name ending in .html, got {args.export!r}")
    if args.export is not None:
        from pathlib import Path

        Path(args.export).parent.mkdir(parents=True, exist_ok=True)
        check_writable(args.export)  # before the episodes are recorded
    else:
        check_host(args.host)  # fails within seconds for a host this machine cannot listen on
        warning = exposure_warning(args.host)
        if warning:
            print(f"ppocma-viz viewer: {warning}", file=sys.stderr, flush=True)
    if args.checkpoint is not None:
        agent = load_policy(args.checkpoint)
        if args.export is not None:
            summary = export_episode(agent, args.export, episodes=args.episodes, deterministic=args.deterministic,
                                     seed=args.seed, max_steps=args.max_steps, caption=args.caption)
            _say(f"ppocma-viz viewer: wrote {summary['path']} ({summary['bytes'] / 1e6:.2f} MB, "
                 f"{summary['frames']} frames, returns {', '.join(f'{r:.1f}' for r in summary['returns'])})")
            return 0
        viewer = MujocoViewer(agent, host=args.host, port=args.port, deterministic=args.deterministic,
                              speed=args.speed, seed=args.seed, caption=args.caption)
        return serve(viewer, args.port, args.duration)

    if args.export is not None:
        # The authors' teaser: PPO beside the chosen method, unless --compare names the partner.
        if args.compare is not None:
            methods = (args.method, args.compare)
        elif args.method != "ppo":
            methods = ("ppo", args.method)
        else:
            methods = ("ppo",)
        settings = Settings(method=methods[0], compare=methods[1] if len(methods) > 1 else None, N=args.N, H=args.H,
                            epsilon=args.eps, K=args.K, lr=args.lr, seed=args.seed,
                            iterations=args.iterations).validate()
        from ppocma.didactic import run_didactic

        traces = {m: run_didactic(m, seed=args.seed, iterations=args.iterations, **settings.overrides(m))
                  for m in methods}
        path = export_didactic(args.export, methods=methods, traces=traces)
        _say(f"ppocma-viz viewer: wrote {path} ({path.stat().st_size / 1e6:.2f} MB; {' vs '.join(methods)}, "
             f"{args.iterations} iterations, seed {args.seed})")
        return 0
    viewer = DidacticViewer(method=args.method, compare=args.compare, N=args.N, H=args.H, epsilon=args.eps, K=args.K,
                            lr=args.lr, seed=args.seed, iterations=args.iterations, host=args.host, port=args.port,
                            autoplay=not args.no_autoplay)
    return serve(viewer, args.port, args.duration)


def main(argv: Sequence[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))

