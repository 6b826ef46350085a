"""The browser viewer without a browser: serving, the training thread, the GUI handles, bad input,
the MuJoCo player and the exports (the browser draws them in test_viewer_browser.py)."""

from __future__ import annotations

import hashlib
import math
import os
import re
import socket
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from ppocma_viz import viewer
from waiting import family, patient, run, settled, until
from ppocma_viz.viewer import DidacticViewer, Settings, export_didactic
from ppocma_viz.viewer.scene import MEAN_RGB, NEGATIVE_RGB, POSITIVE_RGB, frame_state

FAST = dict(K=10, iterations=2, autoplay=False, port=0)


def http_get(url: str) -> tuple[int, str]:
    """(status, body) of a GET, retried on a timeout while the server makes progress (tests/waiting.py)."""
    def get():
        with urllib.request.build_opener(urllib.request.ProxyHandler({})).open(url, timeout=2) as r:
            return r.status, r.read().decode("utf-8", "replace")
    return patient(get)


def listening_addresses(port: int) -> set[str]:
    """Local addresses of LISTEN sockets on ``port`` (IPv4, from /proc/net/tcp)."""
    out = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if state == "0A" and int(p, 16) == port:
            out.add(socket.inet_ntoa(bytes.fromhex(addr)[::-1]))
    return out


def tree_state(path: Path) -> dict[str, tuple[str, int]]:
    """sha256 and mtime of every file under ``path`` (to show nothing was changed)."""
    return {str(p.relative_to(path)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
            for p in sorted(path.rglob("*")) if p.is_file()}


@pytest.fixture
def didactic():
    v = DidacticViewer(**FAST)
    try:
        yield v
    finally:
        v.stop()


# --- it serves ------------------------------------------------------------------------------------
def test_serves_client_page_on_loopback_only(didactic):
    port = didactic.port
    assert didactic.url == f"http://127.0.0.1:{port}"
    status, body = http_get(didactic.url + "/")
    assert status == 200 and "<html" in body.lower() and len(body) > 10_000  # viser's bundled client
    assert listening_addresses(port) == {"127.0.0.1"}
    with pytest.raises(OSError):  # another address of this machine: nothing listens there
        socket.create_connection(("127.0.0.2", port), timeout=2).close()


def test_host_option_binds_that_address(tmp_path):
    v = DidacticViewer(host="127.0.0.2", **FAST)
    try:
        assert listening_addresses(v.port) == {"127.0.0.2"}
        assert http_get(f"http://127.0.0.2:{v.port}/")[0] == 200
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.1", v.port), timeout=2).close()
    finally:
        v.stop()


def test_busy_port_is_reported_and_the_used_port_printed(capsys):
    blocker = socket.socket()
    blocker.bind(("127.0.0.1", 0))
    blocker.listen()
    busy = blocker.getsockname()[1]
    args = viewer.build_parser().parse_args(["--port", str(busy), "--duration", "3", "--K", "5", "--iterations", "1",
                                             "--no-autoplay"])
    result = {}
    t = threading.Thread(target=lambda: result.setdefault("rc", viewer.run(args)))
    t.start()
    try:
        seen = []
        assert until(lambda: seen.append(capsys.readouterr().out) or "serving" in "".join(seen), family(), cpu=60)
        out = "".join(seen)
        assert f"port {busy} is busy" in out
        used = int(re.search(r"serving http://127\.0\.0\.1:(\d+)", out).group(1))
        assert used != busy
        assert http_get(f"http://127.0.0.1:{used}/")[0] == 200  # the printed port is the real one
    finally:
        t.join(30)
        blocker.close()
    assert result["rc"] == 0


def test_bad_port_and_host_are_refused():
    with pytest.raises(ValueError, match="port must be an integer in 0..65535"):
        DidacticViewer(port=70000, autoplay=False)
    with pytest.raises(SystemExit):
        viewer.build_parser().parse_args(["--port", "eighty"])


# --- the GUI drives training -------------------------------------------------------------------------
def test_n_slider_restarts_training_with_that_n(didactic):
    assert settled(didactic.wait)
    assert didactic.records()[0]["actions"].shape == (64, 2)
    runs = didactic.run_count
    didactic.sliders["N"].value = 24  # as a browser's slider would, through the server's handle
    assert settled(lambda t: didactic.wait_for_records(1, timeout=t))
    first = didactic.records()[0]
    assert first["actions"].shape == (24, 2) and first["rewards"].shape == (24,)
    assert didactic.settings().N == 24
    assert settled(didactic.wait) and didactic.run_count == runs + 1


def test_fifty_quick_changes_train_once_with_the_last_setting(didactic):
    assert settled(didactic.wait)
    runs, finished = didactic.run_count, didactic.worker.finished_count
    for n in range(10, 60):
        didactic.sliders["N"].value = n
    assert settled(didactic.wait)
    assert didactic.run_count == runs + 1
    assert didactic.worker.finished_count == finished + 1
    recs = didactic.records()
    assert len(recs) == 2 and all(r["actions"].shape == (59, 2) for r in recs)


@pytest.mark.slow  # trains two didactic runs, of seeds 0 and 3
def test_a_change_cancels_the_running_training():
    v = DidacticViewer(K=20, iterations=40, autoplay=False, port=0, debounce=0.05)
    try:
        assert settled(lambda t: v.wait_for_records(1, timeout=t))
        v.sliders["seed"].value = 3
        assert settled(lambda t: v.wait_for_records(1, timeout=t))
        # the old 40-iteration run stopped at its next iteration boundary instead of finishing (no
        # wall-clock bound here: the machine is shared; benchmarks/viewer_latency.py measures it)
        assert v.worker.finished_count == 0
        assert all(r["actions"].shape == (64, 2) for r in v.records())
        assert v.settings().seed == 3
    finally:
        v.stop()


def test_other_sliders_and_dropdowns_reach_the_config(didactic):
    settled(didactic.wait)
    didactic.method.value = "ppo"
    assert settled(didactic.wait)
    rec = didactic.records()[0]
    assert rec["step_phase"].shape == (10,) and set(rec["step_phase"].tolist()) == {2}  # one joint network
    assert didactic.sliders["H"].disabled and not didactic.sliders["epsilon"].disabled
    didactic.sliders["K"].value = 7
    assert settled(didactic.wait)
    assert didactic.records()[0]["step_mean"].shape == (8, 1, 2)
    assert didactic.step.max == 7
    didactic.compare.value = "ppo-cma-m"  # side by side, same seed: identical first samples
    assert settled(didactic.wait)
    a, b = didactic.records("A"), didactic.records("B")
    assert len(a) == len(b) == 2
    np.testing.assert_array_equal(a[0]["actions"], b[0]["actions"])
    assert b[0]["step_mean"].shape == (15, 1, 2)  # 2K + 1 for separate networks
    assert len(b[0]["mirrored_actions"]) > 0
    assert "PPO" in didactic.readout.content and "mean (" in didactic.readout.content


def test_scrubbers_and_step_button_pick_the_frame(didactic):
    assert settled(didactic.wait)
    recs = didactic.records()
    didactic.iteration.value = 1
    didactic.step.value = 5
    st = frame_state(recs[0], 5)
    assert didactic._frame == (0, 5)
    assert f"{st['mean'][0]:+.3f}" in didactic.readout.content
    ellipse = didactic.scene.handles["A"]["ellipse"]
    centre = ellipse.points[:, 0, :2].mean(axis=0)
    np.testing.assert_allclose(centre, didactic.scene.to_box(st["mean"])[0], atol=1e-3)  # the view's coordinates
    draws = didactic.draw_count
    didactic.buttons["step"].value = True  # a click, as the server's handle receives it
    assert didactic._frame == (0, 6) and didactic.draw_count > draws
    didactic.show(2, 0)
    assert didactic.iteration.value == 2 and didactic.step.value == 0


def test_playback_runs_through_the_records():
    v = DidacticViewer(K=10, iterations=3, autoplay=False, port=0)
    try:
        assert settled(v.wait)
        v.show(1, 0)
        v.speed = 4.0
        v.play()
        assert until(lambda: not v.playing, family(), cpu=60)
        assert not v.playing and v._frame == (2, 20)  # stopped at the last step of the last iteration
    finally:
        v.stop()


def test_scene_colours_follow_the_paper(didactic):
    assert settled(didactic.wait)
    h = didactic.scene.handles["A"]
    rec = didactic.records()[-1]
    pos = rec["advantages_raw"] > 0
    colours = h["samples"].colors
    assert (colours[pos] == POSITIVE_RGB).all() and (colours[~pos] == NEGATIVE_RGB).all()
    assert tuple(h["ellipse"].colors.ravel()[:3]) == MEAN_RGB
    assert h["samples"].points.shape == (64, 3)
    assert "mirrored" in h and h["mirrored"].points.shape[0] == 12 * len(rec["mirrored_actions"])
    didactic.toggles["tube"].value = True
    assert "tube" in didactic.scene.handles["A"]
    didactic.toggles["surface"].value = True
    assert didactic.scene._static["A"]["surface"].visible


def test_invalid_settings_are_refused_and_nothing_changes(didactic):
    assert settled(didactic.wait)
    before, gen = didactic.records(), didactic.generation
    with pytest.raises(ValueError, match=r"N must be an integer 1\.\.10000; got 0"):
        didactic.update(N=0)
    with pytest.raises(ValueError, match="method must be one of"):
        didactic.update(method="ppo-cmaa")
    with pytest.raises(ValueError, match="unknown setting"):
        didactic.update(gamma=0.5)
    with pytest.raises(ValueError, match="iterations must be an integer"):
        Settings(iterations=0).validate()
    assert didactic.generation == gen and len(didactic.records()) == len(before)


def test_training_errors_show_in_the_gui_and_the_worker_survives(monkeypatch):
    from ppocma.rollouts import NonFiniteError
    from ppocma_viz.viewer import worker

    real = worker.didactic_agent
    calls = []

    def flaky(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise NonFiniteError("iteration 1: 3 of 64 rewards are NaN or infinite")
        return real(*args, **kwargs)

    monkeypatch.setattr(worker, "didactic_agent", flaky)
    v = DidacticViewer(**FAST)
    try:
        assert settled(v.wait)
        assert isinstance(v.worker.last_error, ValueError)
        assert "training failed" in v.status.content and "NaN" in v.status.content
        v.sliders["seed"].value = 1  # the worker lives on and trains the next setting
        assert settled(lambda t: v.wait_for_records(2, timeout=t)) and settled(v.wait)
        assert "done" in v.status.content
    finally:
        v.stop()


# --- checkpoints and the MuJoCo player -----------------------------------------------------------------
@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory):
    from ppocma.agent import Agent
    from ppocma.config import preset
    from ppocma.runs import save_checkpoint

    run_dir = tmp_path_factory.mktemp("run") / "pendulum"
    run_dir.mkdir()
    agent = Agent("InvertedPendulum-v5", preset("ppo-cma-m", iteration_budget=200, action_repeat=2), seed=0)
    save_checkpoint(agent, run_dir, {"wall_time": 0.0})
    return run_dir


def test_missing_or_corrupt_checkpoint_is_a_clear_error_and_changes_nothing(tmp_path, capsys, pendulum_run):
    missing = tmp_path / "no-such-run"
    assert viewer.main(["--checkpoint", str(missing)]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "run directory" in err
    assert not missing.exists()

    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("keep me")
    before = tree_state(empty)
    assert viewer.main(["--checkpoint", str(empty)]) == 2
    err = capsys.readouterr().err
    assert str(empty / "checkpoint.pt") in err and "checkpoint.pt" in err
    assert tree_state(empty) == before

    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "checkpoint.pt").write_bytes(b"\x80\x02 not a torch file" * 10)
    (corrupt / "progress.csv").write_text("iteration,total_steps\n1,100\n")
    before = tree_state(corrupt)
    assert viewer.main(["--checkpoint", str(corrupt), "--export", str(corrupt / "x.html")]) == 2
    err = capsys.readouterr().err
    assert str(corrupt / "checkpoint.pt") in err and "not a readable checkpoint" in err
    assert tree_state(corrupt) == before

    before = tree_state(pendulum_run)
    from ppocma.runs import CheckpointError

    with pytest.raises(CheckpointError):
        viewer.load_policy(corrupt)
    assert viewer.load_policy(pendulum_run).env.spec.id == "InvertedPendulum-v5"
    assert tree_state(pendulum_run) == before


def test_bad_export_path_and_speed_are_refused(tmp_path, capsys, pendulum_run):
    assert viewer.main(["--export", str(tmp_path / "scene.png")]) == 2
    assert ".html" in capsys.readouterr().err
    assert not (tmp_path / "scene.png").exists()
    with pytest.raises(SystemExit):
        viewer.build_parser().parse_args(["--speed", "-1"])
    with pytest.raises(ValueError, match="speed must be a number > 0"):
        viewer.MujocoViewer(viewer.load_policy(pendulum_run), port=0, speed=0)


@pytest.mark.mujoco
def test_actuators_map_to_the_bodies_they_drive():
    import gymnasium as gym
    import mujoco

    from ppocma_viz.viewer.playback import actuator_bodies

    env = gym.make("Humanoid-v5")
    m = env.unwrapped.model
    bodies = actuator_bodies(m)
    name = lambda kind, i: mujoco.mj_id2name(m, kind, i)  # noqa: E731
    by_actuator = {name(mujoco.mjtObj.mjOBJ_ACTUATOR, i): name(mujoco.mjtObj.mjOBJ_BODY, b) for i, b in enumerate(bodies)}
    assert by_actuator["right_knee"] == "right_shin"
    assert by_actuator["left_elbow"] == "left_lower_arm"
    assert by_actuator["abdomen_x"] == "pelvis"
    env.close()


@pytest.mark.mujoco
def test_mujoco_viewer_plays_pauses_and_starts_new_episodes(pendulum_run):
    from ppocma_viz.viewer.playback import std_colour

    agent = viewer.load_policy(pendulum_run)
    v = viewer.MujocoViewer(agent, port=0, speed=math.inf, autoplay=True, pause_between_episodes=0.0)
    try:
        assert until(lambda: v.frame_count >= 30, family(), cpu=60)
        assert v.frame_count >= 30
        # real physics: the cart-pole state moved and each frame is one decision of action_repeat steps
        assert v.player.repeat == 2 and v.player.dt == pytest.approx(2 * v.player.env.unwrapped.dt)
        v.buttons["pause"].value = True  # a click
        assert until(lambda: not v.playing, family(), cpu=60)
        with v._lock:  # a step in flight when the click came has finished (no fixed sleep: load stretches it)
            frozen = v.frame_count
        time.sleep(0.3)
        assert v.frame_count - frozen <= 1 and not v.playing  # at most that step's frame; playing on adds dozens
        v.deterministic.value = True
        assert v.player.deterministic
        steps_before = v.player.steps
        v.new_episode()
        v.playing = True
        assert until(lambda: v.player.episode >= 2, family(), cpu=60)
        assert v.player.episode >= 2 and (v.player.steps < steps_before + 40)
        # per-actuator std readout and the colour of the body the actuator drives (the cart)
        v.playing = False
        with v._lock:  # the playback thread makes no step meanwhile (instead of a sleep that load can outlast)
            # one decision as the playback loop makes it: its std is the policy's at the state it was made from
            obs = np.asarray(v.player.obs, dtype=np.float64)
            v.player.step()
            v._draw()
            std = agent.mean_std(obs[None])[1][0]
            np.testing.assert_allclose(v.player.std, std, rtol=1e-5)
            v._readout()
            assert v.robot.actuator_names[0] in v.std_table.content and f"{std[0]:.3f}" in v.std_table.content
            cart = v.robot.body_of_actuator[0]
            expected = std_colour(std[0] / v.player.half_range[0])
            assert max(abs(a - b) for a, b in zip(v.robot.meshes[cart].color, expected)) <= 3
        assert http_get(v.url + "/")[0] == 200 and listening_addresses(v.port) == {"127.0.0.1"}
    finally:
        v.stop()


# --- exports ----------------------------------------------------------------------------------------------
def test_export_didactic_writes_a_standalone_page(tmp_path):
    path = export_didactic(tmp_path / "d.html", methods=("ppo", "ppo-cma-m"), seed=0, iterations=2,
                           minibatch_steps=10, frames_per_iteration=4)
    html = path.read_text()
    assert "__VISER_EMBED_DATA__" in html and html.lower().startswith("<!doctype html>")
    assert 0.5e6 < path.stat().st_size < 3e6
    assert not re.search(r"(src|href)=\"https?://", html)  # loads nothing from the network
    with pytest.raises(ValueError, match="must end in .html"):
        export_didactic(tmp_path / "d.gif")


@pytest.mark.mujoco
def test_export_episode_summary(tmp_path, pendulum_run):
    agent = viewer.load_policy(pendulum_run)
    summary = viewer.export_episode(agent, tmp_path / "e.html", episodes=2, max_steps=15, deterministic=False)
    assert summary["path"].exists() and len(summary["returns"]) == 2
    assert all(1 <= n <= 15 for n in summary["lengths"])
    assert summary["bytes"] < 3e6 and "__VISER_EMBED_DATA__" in summary["path"].read_text()
    out = tmp_path / "cli.html"  # the same through the command line
    assert viewer.main(["--checkpoint", str(pendulum_run), "--export", str(out), "--max-steps", "10"]) == 0
    assert out.stat().st_size > 0.5e6


@pytest.mark.slow
def test_python_dash_m_entry_point_exports(tmp_path):
    out = tmp_path / "cli.html"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = run([sys.executable, "-m", "ppocma_viz.viewer", "--export", str(out), "--N", "16", "--K", "5",
                "--iterations", "2"], cpu=300, env=env)
    assert proc.returncode == 0, proc.stderr
    assert f"wrote {out}" in proc.stdout and "ppo vs ppo-cma-m" in proc.stdout
    assert out.stat().st_size > 0.5e6


# --- what the scene explains: legend, axes, camera, replay, no banner --------------------------------

def test_the_scene_has_a_legend_of_what_it_draws_and_axes_with_ticks(didactic):
    scene = didactic.scene
    assert scene.legend == ["positive", "negative", "mirrored", "mean", "trail", "optimum"]  # PPO-CMA mirrors
    assert scene.legend_entries(["ppo"]) == ["positive", "negative", "mean", "trail", "optimum"]
    assert scene.legend_entries(["pg", "pg-pos"]) == ["positive", "negative", "mean", "trail", "optimum"]
    nodes = scene._static["A"]
    labels = sorted((n.text for k, n in nodes.items() if k.startswith("xtick_")), key=float)
    assert labels == [scene.tick_label(v) for v in scene.ticks(0)] and len(labels) >= 3
    assert nodes["ticks"].points.shape == (len(scene.ticks(0)) + len(scene.ticks(1)), 2, 3)
    from ppocma_viz.viewer import DidacticScene

    whole = DidacticScene(didactic.server.scene)  # before any data: the action box, integer ticks
    assert list(whole.ticks()) == [-2.0, -1.0, 0.0, 1.0, 2.0]
    assert [whole.tick_label(v) for v in whole.ticks()] == ["-2", "-1", "0", "1", "2"]


class _Recording:
    """A stand-in for viser's scene that keeps what was added, by name."""

    def __init__(self):
        self.nodes = {}

    def remove_by_name(self, name):
        self.nodes.pop(name, None)

    def __getattr__(self, kind):
        def add(name, *args, **kwargs):
            node = type("Node", (), {})()
            node.kind, node.visible, node.args = kind, kwargs.get("visible", True), args
            node.text = args[0] if kind == "add_label" else ""
            node.points = np.asarray(args[0]) if kind in ("add_point_cloud", "add_line_segments") else None
            self.nodes[name] = node
            return node
        return add


@pytest.fixture(scope="module")
def didactic_runs():
    from ppocma.didactic import run_didactic

    return {m: run_didactic(m, seed=0, iterations=12, minibatch_steps=20) for m in ("ppo", "pg")}


def test_the_view_frames_the_run_with_labelled_ticks_and_keeps_still(didactic_runs):
    from ppocma_viz.figures import run_view
    from ppocma_viz.viewer import DidacticScene

    entries = didactic_runs["ppo"].entries
    scene = DidacticScene(_Recording())
    scene.layout(["ppo"])
    assert scene.fit_view([entries]) is True
    x0, x1, y0, y1 = scene.view
    assert x1 - x0 == pytest.approx(y1 - y0) and x1 - x0 < 0.8 * (scene.high - scene.low)  # zoomed in
    r = run_view([entries])
    assert x0 <= r[0] and r[1] <= x1 and y0 <= r[2] and r[3] <= y1  # frames the whole run
    for axis in (0, 1):
        ticks = scene.ticks(axis)
        assert len(ticks) >= 3 and scene.view[2 * axis] - 1e-9 <= ticks.min() and ticks.max() <= scene.view[2 * axis + 1] + 1e-9
    texts = {n.text for k, n in scene.scene.nodes.items() if "/xtick_" in k}
    assert texts == {scene.tick_label(v) for v in scene.ticks(0)}
    assert scene.fit_view([entries]) is False and scene.fit_view([entries[:6]], grow=True) is False  # per run
    for index in (0, len(entries) - 1):  # every sample lands inside its panel's box
        scene.draw("A", entries, index, 20)
        pts = scene.scene.nodes["/didactic/A/samples"].points
        assert len(pts) == len(entries[index]["actions"]) and scene.notes["A"] == ""
        assert (pts[:, :2] >= scene.low - 1e-6).all() and (pts[:, :2] <= scene.high + 1e-6).all()


def test_samples_that_leave_the_view_are_not_drawn_and_the_panel_says_where(didactic_runs):
    from ppocma_viz.figures import walk_off_iteration
    from ppocma_viz.viewer import DidacticScene

    entries = didactic_runs["pg"].entries
    gone = walk_off_iteration(entries)
    assert gone < len(entries), "PG should walk off within 12 iterations"
    scene = DidacticScene(_Recording())
    scene.layout(["pg"])
    scene.fit_view([entries])
    scene.draw("A", entries, len(entries) - 1, 20)
    drawn = scene.scene.nodes["/didactic/A/samples"].points
    assert len(drawn) < len(entries[-1]["actions"])
    assert "off view" in scene.notes["A"] and scene.scene.nodes["/didactic/A/note"].text == scene.notes["A"]
    scene.draw("A", entries, 0, 0)  # iteration 1 is in view: the note goes
    assert scene.notes["A"] == "" and "/didactic/A/note" not in scene.scene.nodes


def test_zoom_to_the_iteration_frames_the_shown_iteration_and_holds_through_its_steps(didactic):
    from ppocma_viz.figures import run_view
    from ppocma_viz.viewer.scene import snap_view

    assert settled(didactic.wait)
    recs = didactic.records()
    didactic.show(1, 0)
    whole = didactic.scene.view
    didactic.toggles["zoom"].value = True  # as the server's handle receives a click
    for it in (1, 2):
        didactic.show(it, 0)
        view = didactic.scene.view
        assert view == snap_view(run_view([recs[it - 1:it]]), didactic.scene.low, didactic.scene.high)
        didactic.show(it, 5)
        assert didactic.scene.view == view  # not per frame
    didactic.toggles["zoom"].value = False
    didactic.show(2, 0)
    assert didactic.scene.view == whole


def test_snapped_views_are_square_stable_and_at_most_the_box():
    from ppocma_viz.viewer.scene import snap_view

    v = snap_view((-1.03, -0.41, -1.1, -0.22), -2.0, 2.0)
    assert v[1] - v[0] == pytest.approx(v[3] - v[2]) and v[0] <= -1.1 and v[1] >= -0.22 - 0.5
    assert v[0] <= -1.03 and v[1] >= -0.41 and v[2] <= -1.1 and v[3] >= -0.22
    assert snap_view((-1.04, -0.40, -1.11, -0.21), -2.0, 2.0) == v  # a little more data: the same view
    assert snap_view((-3.0, 3.0, -1.0, 1.0), -2.0, 2.0) == (-2.0, 2.0, -2.0, 2.0)


def _project(point, position, look_at, fov_deg, aspect):
    """Normalised screen coordinates (x, y in [-1, 1]) of a world point for a camera with up = +z."""
    p, c, t = (np.asarray(v, dtype=np.float64) for v in (point, position, look_at))
    f = (t - c) / np.linalg.norm(t - c)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = p - c
    z = d @ f
    half_v = math.tan(math.radians(fov_deg) / 2)
    return np.array([(d @ r) / z / (half_v * aspect), (d @ u) / z / half_v])


@pytest.mark.parametrize("methods", [("ppo-cma-m",), ("ppo-cma-m", "ppo")])
def test_the_camera_frames_every_panel_left_of_the_gui(methods):
    from ppocma_viz.viewer.scene import CAMERA_FOV, GUI_FRACTION, LEGEND_DEPTH, DidacticScene

    class Scene:  # records nothing: the camera needs only the layout
        def __getattr__(self, name):
            return lambda *a, **k: type("H", (), {"text": "", "visible": True})()

    scene = DidacticScene(Scene())
    scene.layout(methods)
    position, look_at = scene.camera()
    right_edge = 1 - 2 * GUI_FRACTION  # the GUI covers the right GUI_FRACTION of the window
    for side in scene.sides:
        x0 = scene.offset(side)
        for x in (scene.low, scene.high):
            for y in (scene.low - LEGEND_DEPTH, scene.high):
                sx, sy = _project((x0 + x, y, 0.0), position, look_at, CAMERA_FOV, 1.6)
                assert -1 < sx < right_edge and -1 < sy < 1, f"corner {(x, y)} of panel {side} is out of view"
    # and it is not a speck: the panels span more than half of the free width
    left = _project((scene.low, scene.low, 0.0), position, look_at, CAMERA_FOV, 1.6)[0]
    right = _project((scene.offset(scene.sides and list(scene.sides)[-1]) + scene.high, scene.low, 0.0),
                     position, look_at, CAMERA_FOV, 1.6)[0]
    assert right - left > 0.4 * (right_edge + 1)


def test_a_newcomer_after_the_end_sees_the_run_play_again():
    v = DidacticViewer(K=10, iterations=2, autoplay=True, port=0)
    try:
        assert settled(v.wait)
        assert until(lambda: not v.playing, family(), cpu=60)
        assert not v.playing and v._frame == (1, 20)  # played through to the final frame
        v._on_connect(type("Client", (), {"camera": type("Camera", (), {})()})())
        assert v.playing and v._frame[0] == 0  # a new client: playing from iteration 1
        v.pause()
        v._frame = (1, 20)
        v._on_connect(type("Client", (), {"camera": type("Camera", (), {})()})())
        assert not v.playing  # someone paused: a newcomer does not override that
    finally:
        v.stop()


def test_starting_and_stopping_a_server_prints_no_viser_banner():
    import io

    import rich
    from rich.console import Console

    from ppocma_viz.viewer.server import make_server, stop_server

    buf = io.StringIO()
    saved = rich.get_console()
    rich.reconfigure(file=buf, force_terminal=False)  # rich's own console, as a notebook's would be
    try:
        stop_server(make_server("127.0.0.1", 0))
    finally:
        rich._console = saved if isinstance(saved, Console) else None
    assert buf.getvalue() == ""


def test_the_std_colour_bar_is_screen_space_html_in_the_bar_colours():
    """The colour bar of the MuJoCo viewers is HTML (the live viewer's GUI panel, the exported page's
    frame), not boxes in the scene that a leg can hide: its gradient runs through the std colours."""
    from ppocma_viz.viewer.playback import STD_COLOURS, colour_bar_html, std_colour

    bar = colour_bar_html()
    stops = re.findall(r"rgb\((\d+),(\d+),(\d+)\)", bar)
    assert [tuple(int(v) for v in c) for c in stops] == [tuple(int(v) for v in c) for c in STD_COLOURS]
    assert tuple(int(v) for v in stops[0]) == std_colour(0.0) and tuple(int(v) for v in stops[-1]) == std_colour(1.0)
    assert "exploration std / half action range" in bar


def test_the_live_header_escapes_its_caption_and_hides_the_toasts():
    from ppocma_viz.viewer.page import HIDE_TOASTS_CSS, live_header_html

    head = live_header_html("Hopper-v5 <b>&</b>", "<span>key</span>")
    assert f"<style>{HIDE_TOASTS_CSS}</style>" in head and "Hopper-v5 &lt;b&gt;&amp;&lt;/b&gt;" in head
    assert "<span>key</span>" in head and "<b>" not in head   # the keys are the viewer's own markup
    assert "ppocma-keys" not in live_header_html("a caption")
    with pytest.raises(ValueError, match="caption must be a non-empty string"):
        live_header_html("  ")


def test_the_didactic_legend_can_live_in_screen_space():
    """With ``scene_legend=False`` the scene adds no legend node and frames less room below the
    panels; :meth:`legend_html` lists the same entries, each in its colour."""
    from ppocma_viz import style
    from ppocma_viz.viewer import DidacticScene

    in_scene, off_scene = _Recording(), _Recording()
    a = DidacticScene(in_scene)
    b = DidacticScene(off_scene, scene_legend=False)
    a.layout(["ppo-cma-m"])
    b.layout(["ppo-cma-m"])
    assert any(n.startswith("/didactic/legend/") for n in in_scene.nodes)
    assert not any(n.startswith("/didactic/legend/") for n in off_scene.nodes)
    assert a.legend == b.legend == ["positive", "negative", "mirrored", "mean", "trail", "optimum"]
    assert b.extent()[1] < a.extent()[1]
    html = b.legend_html()
    assert html.count("<div>") == len(b.legend) and "mirrored sample" in html and "ppocma-legend" in html
    assert all(c in html for c in (style.POSITIVE, style.NEGATIVE, style.MIRRORED, style.OPTIMUM))
    assert "mirrored" not in b.legend_html(["ppo"])


def test_the_h_slider_sets_h_only_for_methods_that_keep_a_history():
    """Table 1's no-evolution-path version is H = 1 by definition: the viewer's H does not turn it
    into ablation-no-mirror (which it silently did), and its config builds."""
    from ppocma.config import preset

    s = Settings(method="ablation-no-mirror-no-history", compare="ablation-no-mirror", H=9)
    assert s.overrides("ablation-no-mirror-no-history")["history_len"] == 1
    assert s.overrides("ablation-no-mirror")["history_len"] == 9
    assert preset("ablation-no-mirror-no-history", **s.overrides("ablation-no-mirror-no-history")).history_len == 1
