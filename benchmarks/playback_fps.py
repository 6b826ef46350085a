"""Frame rate of MuJoCo playback in the browser viewer.

    .venv/bin/python benchmarks/playback_fps.py [--env Humanoid-v5] [--checkpoint RUN_DIR] [--seconds 10]

A frame is one policy decision: the policy's mean and std, ``action_repeat`` physics steps of the
env and a pose update of every body (plus colour updates) sent to the connected clients.  Three
measurements in the same run, each ``--seconds`` long:

* baseline: the same decisions with no viewer (physics and policy only, ``Player.step``);
* viewer unthrottled (``speed = inf``) with headless Chromium connected and drawing;
* viewer at real time (``speed = 1``), where the target is 1 / (env dt * action repeat) frames/s.

With no ``--checkpoint`` the policy is a freshly initialised agent (its episodes are short: the
humanoid falls within a second, so resets are part of the figure).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _agent(env_id: str, checkpoint: str | None):
    if checkpoint:
        from ppocma_viz.viewer import load_policy

        return load_policy(checkpoint), f"checkpoint {checkpoint}"
    from ppocma.agent import Agent
    from ppocma.config import preset
    from ppocma.runs import load_agent, save_checkpoint

    with tempfile.TemporaryDirectory() as d:  # through a checkpoint, as the viewer gets it
        save_checkpoint(Agent(env_id, preset("ppo-cma-m", iteration_budget=1000, action_repeat=2), seed=0), d,
                        {"wall_time": 0.0})
        return load_agent(d), "freshly initialised policy (untrained)"


def _measure_viewer(v, seconds: float) -> tuple[float, int, int]:
    time.sleep(1.0)  # warm up
    f0, e0, t0 = v.frame_count, v.player.episode, time.perf_counter()
    time.sleep(seconds)
    return (v.frame_count - f0) / (time.perf_counter() - t0), v.frame_count - f0, v.player.episode - e0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="Humanoid-v5")
    p.add_argument("--checkpoint", default=None, help="a run directory of `ppocma train` (default: a fresh policy)")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--no-browser", action="store_true", help="no client connected")
    args = p.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from ppocma_viz.viewer.playback import MujocoViewer, Player

    agent, what = _agent(args.env, args.checkpoint)

    player = Player(agent, deterministic=False, seed=0)
    frames, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < args.seconds:
        if player.step():
            player.reset()
        frames += 1
    base_fps = frames / (time.perf_counter() - t0)
    target = 1.0 / player.dt
    player.close()

    v = MujocoViewer(agent, port=0, speed=math.inf, autoplay=True, pause_between_episodes=0.0)
    browser = pw = None
    try:
        if not args.no_browser and Path(CHROMIUM).exists():
            from playwright.sync_api import sync_playwright

            pw = sync_playwright().start()
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = browser.new_page(viewport={"width": 1200, "height": 800})
            page.goto(v.url)
            deadline = time.monotonic() + 30
            while not v.server.get_clients() and time.monotonic() < deadline:
                time.sleep(0.05)
        clients = len(v.server.get_clients())
        fast_fps, fast_frames, fast_eps = _measure_viewer(v, args.seconds)
        v.speed = 1.0
        rt_fps, rt_frames, rt_eps = _measure_viewer(v, args.seconds)
    finally:
        if browser is not None:
            browser.close()
            pw.stop()
        v.stop()

    print(f"MuJoCo playback, {args.env}, {what}, action repeat {agent.config.action_repeat}, "
          f"{args.seconds:.0f} s each, {clients} browser client(s) connected")
    print(f"  baseline (physics + policy, no viewer): {base_fps:8.1f} frames/s")
    print(f"  viewer, unthrottled:                    {fast_fps:8.1f} frames/s  ({fast_fps / base_fps:.2f} x baseline, "
          f"{fast_fps / target:.1f} x real time; {fast_frames} frames, {fast_eps} episodes)")
    print(f"  viewer, real time (target {target:.1f}/s):      {rt_fps:8.1f} frames/s  ({rt_fps / target:.2f} x target; "
          f"{rt_frames} frames, {rt_eps} episodes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
