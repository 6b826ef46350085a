"""The MuJoCo viewer (playback) of the browser viewer: a trained policy played with real physics in viser.

:class:`RobotScene` turns a MuJoCo model's visible geoms into viser meshes, one mesh per body
(spheres, capsules, cylinders, ellipsoids, boxes and meshes; planes become a grid), and poses them
from ``MjData`` each frame.  Each body that an actuator drives is coloured by the policy's
exploration std of its actuators (actuator -> joint -> body), relative to half the action range:
the colour bar runs from dark blue (std near 0, exploiting) to yellow (std = half the range, the
initial policy's).

:class:`MujocoViewer` plays episodes of a checkpointed agent (``ppocma train``'s run directory,
loaded with :func:`ppocma.runs.load_agent`) in its own copy of the env, in a background thread,
with play, pause, speed, deterministic or stochastic actions and a new episode from the GUI.
:func:`export_episode` records episodes into a standalone HTML page with viser's scene serializer.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from .. import style
from ..threads import one_torch_thread
from .page import framed_page, live_header_html
from .scene import rgb
from .server import ServedViewer, make_server, markdown_text, server_url, stop_server

STD_COLOURS = np.array([rgb(c) for c in style.value_colors(5, 0.0, 1.0)], dtype=np.float64)
"""Anchor colours of the std colour bar (the style's value map, viridis, end to end), from std 0
to std = half the action range."""

SPEED_RANGE = (0.1, 4.0)
"""Speeds the GUI's slider offers (simulated seconds per second); ``--speed`` may be faster, up to inf."""

GEOM_PLANE, GEOM_HFIELD, GEOM_SPHERE, GEOM_CAPSULE, GEOM_ELLIPSOID, GEOM_CYLINDER, GEOM_BOX, GEOM_MESH = range(8)


def std_colour(relative_std: float) -> tuple[int, int, int]:
    """The colour of an exploration std given as a fraction of half the action range (clipped to [0, 1])."""
    x = float(np.clip(relative_std, 0.0, 1.0)) * (len(STD_COLOURS) - 1)
    i = min(int(x), len(STD_COLOURS) - 2)
    c = STD_COLOURS[i] + (x - i) * (STD_COLOURS[i + 1] - STD_COLOURS[i])
    return int(round(c[0])), int(round(c[1])), int(round(c[2]))


def colour_bar_html() -> str:
    stops = ", ".join(f"rgb({int(r)},{int(g)},{int(b)})" for r, g, b in STD_COLOURS)
    return ("<div style='font-size:0.8em'>exploration std / half action range"
            f"<div style='height:10px;background:linear-gradient(to right, {stops})'></div>"
            "<div style='display:flex;justify-content:space-between'><span>0</span><span>0.5</span>"
            "<span>1</span></div></div>")


AMBIENT_LIGHT = 0.4
"""Intensity of the scene's ambient light (:func:`light_robot_scene`)."""
SKY_LIGHT = 0.8
"""Intensity of its hemisphere light, white from above and a warm grey from the floor."""


def live_caption(env_id: str, iteration: int, total_steps: int) -> str:
    """What the live MuJoCo viewer shows and how to use it."""
    return (f"{env_id}: the policy of iteration {iteration} ({total_steps:,} simulator steps of training), played "
            "with real physics. Each driven body is coloured by its actuators' exploration std (the bar below). "
            "Play, Pause and New episode are in the panel; drag to turn the view, scroll to zoom.")


def light_robot_scene(scene: Any) -> list[Any]:
    """Light a robot scene so that a body's colour is the colour it means.

    viser's client lights every scene with a built-in outdoor HDR environment map at intensity 1
    on top of its default lights.  That image-based light adds white from every side, so the std
    colours lose their saturation (the yellow of a widely exploring body turns pastel) and, where
    the browser decodes the map (a GPU, and some software paths while the page starts), the whole
    body washes out against the light floor.  The map is switched off here; the default key light
    stays (without shadows), with an ambient and a hemisphere light to fill the sides turned away
    from it.  Returns the added light handles."""
    scene.configure_environment_map(hdri=None)
    scene.configure_default_lights(enabled=True, cast_shadow=False)
    return [scene.add_light_ambient("/lights/ambient", intensity=AMBIENT_LIGHT),
            scene.add_light_hemisphere("/lights/sky", sky_color=(255, 255, 255), ground_color=(150, 140, 130),
                                       intensity=SKY_LIGHT)]


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def geom_mesh(model: Any, g: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices (in the geom's frame) and faces of geom ``g``; None for planes and height fields."""
    import trimesh.creation as tc

    t, size = int(model.geom_type[g]), np.asarray(model.geom_size[g], dtype=np.float64)
    if t == GEOM_SPHERE:
        m = tc.icosphere(subdivisions=2, radius=size[0])
    elif t == GEOM_CAPSULE:
        m = tc.capsule(height=2 * size[1], radius=size[0], count=[12, 12])
    elif t == GEOM_ELLIPSOID:
        m = tc.icosphere(subdivisions=2, radius=1.0)
        m.vertices = m.vertices * size[None, :3]
    elif t == GEOM_CYLINDER:
        m = tc.cylinder(radius=size[0], height=2 * size[1], sections=16)
    elif t == GEOM_BOX:
        m = tc.box(extents=2 * size[:3])
    elif t == GEOM_MESH:
        k = int(model.geom_dataid[g])
        va, vn = int(model.mesh_vertadr[k]), int(model.mesh_vertnum[k])
        fa, fn = int(model.mesh_faceadr[k]), int(model.mesh_facenum[k])
        return (np.asarray(model.mesh_vert[va:va + vn], dtype=np.float64),
                np.asarray(model.mesh_face[fa:fa + fn], dtype=np.int64))
    else:
        return None
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def actuator_bodies(model: Any) -> list[int | None]:
    """For each actuator, the body it drives (joint and site transmissions), None otherwise."""
    out: list[int | None] = []
    for i in range(model.nu):
        kind, target = int(model.actuator_trntype[i]), int(model.actuator_trnid[i, 0])
        if kind in (0, 1):  # joint, joint in parent
            out.append(int(model.jnt_bodyid[target]))
        elif kind == 4:  # site
            out.append(int(model.site_bodyid[target]))
        elif kind == 5:  # body
            out.append(target)
        else:  # tendons and others: no single body
            out.append(None)
    return out


class RobotScene:
    """The visible geoms of a MuJoCo model as viser meshes, one per body, posed from ``MjData``.

    ``follow`` keeps the root body's x-y at the origin (the floor grid slides instead), so a
    running robot stays in view in the live viewer and in an exported page alike.
    """

    def __init__(self, scene: Any, model: Any, half_range: np.ndarray, prefix: str = "/robot",
                 follow: bool | None = None):
        import mujoco

        self.scene, self.model, self.prefix = scene, model, prefix
        self.half_range = np.asarray(half_range, dtype=np.float64)
        if self.half_range.shape != (model.nu,):
            raise ValueError(f"half_range must have one value per actuator ({model.nu}), got {self.half_range.shape}")
        self.body_of_actuator = actuator_bodies(model)
        self.actuator_names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"actuator {i}"
                               for i in range(model.nu)]
        self.body_names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in range(model.nbody)]
        root_free = model.njnt > 0 and int(model.jnt_type[0]) == 0 and int(model.jnt_bodyid[0]) == 1
        self.follow = root_free if follow is None else bool(follow)
        self.frames: dict[int, Any] = {}
        self.meshes: dict[int, Any] = {}
        self.base_colour: dict[int, tuple[int, int, int]] = {}
        self._shown_colour: dict[int, tuple[int, int, int]] = {}
        self.grid = None
        self._build()

    def _build(self) -> None:
        m = self.model
        per_body: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        colours: dict[int, list[np.ndarray]] = {}
        for g in range(m.ngeom):
            rgba = np.asarray(m.geom_rgba[g], dtype=np.float64)
            if rgba[3] <= 0.0 or int(m.geom_group[g]) >= 3:
                continue  # invisible, or a collision-only group that MuJoCo's viewer hides too
            b = int(m.geom_bodyid[g])
            if int(m.geom_type[g]) == GEOM_PLANE:
                size = np.asarray(m.geom_size[g])
                width = 2 * float(size[0]) if size[0] > 0 else 20.0
                height = 2 * float(size[1]) if size[1] > 0 else 20.0
                self.grid = self.scene.add_grid(f"{self.prefix}/floor", width=min(width, 40.0), height=min(height, 40.0),
                                                cell_size=0.25, section_size=1.0, plane_color=rgb(style.FLOOR),
                                                plane_opacity=1.0, shadow_opacity=0.0, position=tuple(np.asarray(m.geom_pos[g], float)))
                self._floor_position = np.asarray(m.geom_pos[g], dtype=np.float64)
                continue
            mesh = geom_mesh(m, g)
            if mesh is None:
                continue
            v, f = mesh
            v = v @ _quat_matrix(np.asarray(m.geom_quat[g], np.float64)).T + np.asarray(m.geom_pos[g], np.float64)
            per_body.setdefault(b, []).append((v, f))
            colours.setdefault(b, []).append(rgba[:3])
        for b, parts in per_body.items():
            verts, faces, offset = [], [], 0
            for v, f in parts:
                verts.append(v)
                faces.append(f + offset)
                offset += v.shape[0]
            base = tuple(int(round(255 * c)) for c in np.mean(colours[b], axis=0))
            self.base_colour[b] = base
            name = f"{self.prefix}/b{b}_{self.body_names[b]}"
            self.frames[b] = self.scene.add_frame(name, show_axes=False)
            self.meshes[b] = self.scene.add_mesh_simple(f"{name}/mesh", np.concatenate(verts), np.concatenate(faces),
                                                        color=base, flat_shading=False, cast_shadow=False,
                                                        receive_shadow=False)
            self._shown_colour[b] = base

    def body_std(self, std: np.ndarray) -> dict[int, float]:
        """Relative std (std / half range) per driven body, averaged over its actuators."""
        rel = np.asarray(std, dtype=np.float64).ravel() / self.half_range
        acc: dict[int, list[float]] = {}
        for i, b in enumerate(self.body_of_actuator):
            if b is not None:
                acc.setdefault(b, []).append(float(rel[i]))
        return {b: float(np.mean(v)) for b, v in acc.items()}

    def update(self, data: Any, std: np.ndarray | None = None) -> None:
        """Pose every body from ``data`` (xpos, xquat) and colour driven bodies by ``std``."""
        offset = np.zeros(3)
        if self.follow:
            offset[:2] = data.xpos[1, :2]
            if self.grid is not None:
                self.grid.position = tuple(self._floor_position - np.r_[np.mod(offset[:2], 1.0), 0.0])
        for b, frame in self.frames.items():
            frame.position = tuple(np.asarray(data.xpos[b], dtype=np.float64) - offset)
            frame.wxyz = tuple(np.asarray(data.xquat[b], dtype=np.float64))
        if std is not None:
            for b, rel in self.body_std(std).items():
                if b not in self.meshes:
                    continue
                c = std_colour(rel)
                if max(abs(x - y) for x, y in zip(c, self._shown_colour[b])) >= 3:
                    self.meshes[b].color = c
                    self._shown_colour[b] = c

    def camera(self, data: Any) -> tuple[np.ndarray, np.ndarray]:
        """(position, look_at) that frames the robot from the front-right."""
        target = np.array(data.xpos[1] if self.model.nbody > 1 else np.zeros(3), dtype=np.float64)
        if self.follow:
            target[:2] = 0.0
        extent = float(self.model.stat.extent) or 2.0
        reach = float(np.clip(0.3 * extent, 0.8, 3.0))
        return target + reach * np.array([0.9, -1.3, 0.45]), target


def load_policy(run_dir: str | Path):
    """The agent of a run directory written by ``ppocma train`` (:func:`ppocma.runs.load_agent`).

    Raises :class:`ppocma.runs.CheckpointError` (a ``ValueError``) naming the path and what was
    expected for a missing, corrupt or incompatible directory, which is never modified.
    """
    from ppocma.runs import load_agent

    return load_agent(run_dir)


def _env_id(agent: Any) -> str:
    spec = getattr(agent.env, "spec", None)
    if spec is None:
        raise ValueError("the agent's env has no registered id; the MuJoCo viewer needs a gymnasium env id")
    return spec.id


class Player:
    """Episodes of ``agent`` in a fresh copy of its env: the physics, with no drawing."""

    def __init__(self, agent: Any, deterministic: bool = False, seed: int = 0):
        from ppocma.agent import make_env

        self.agent = agent
        self.env_id = _env_id(agent)
        self.env = make_env(self.env_id)
        unwrapped = self.env.unwrapped
        if not hasattr(unwrapped, "model") or not hasattr(unwrapped, "data"):
            raise ValueError(f"{self.env_id} is not a MuJoCo env (no model/data); the viewer plays MuJoCo envs")
        self.model, self.data = unwrapped.model, unwrapped.data
        self.repeat = int(agent.config.action_repeat)
        self.dt = float(unwrapped.dt) * self.repeat
        """Simulated seconds per policy decision (env dt times the action repeat)."""
        self.deterministic = bool(deterministic)
        self.seed = int(seed)
        self.episode = 0
        self.half_range = 0.5 * (agent.high - agent.low)
        self.reset()

    def reset(self) -> np.ndarray:
        import mujoco

        self.obs, _ = self.env.reset(seed=self.seed + self.episode)
        self.episode += 1
        self.steps = 0
        self.episode_return = 0.0
        self.done = False
        self.std = self.agent.mean_std(np.asarray(self.obs, dtype=np.float64)[None])[1][0]
        mujoco.mj_kinematics(self.model, self.data)
        return self.obs

    def step(self) -> bool:
        """One policy decision (``action_repeat`` physics steps); True when the episode ended."""
        import mujoco

        obs = np.asarray(self.obs, dtype=np.float64)
        self.std = self.agent.mean_std(obs[None])[1][0]
        action = self.agent.act(obs, deterministic=self.deterministic)
        for _ in range(self.repeat):
            self.obs, reward, terminated, truncated, _ = self.env.step(action)
            self.episode_return += float(reward)
            if terminated or truncated:
                self.done = True
                break
        self.steps += 1
        mujoco.mj_kinematics(self.model, self.data)  # bodies at the state after the step
        return self.done

    def close(self) -> None:
        self.env.close()


class MujocoViewer(ServedViewer):
    """Plays a trained policy in viser with real physics; the GUI drives the playback thread.

    ``agent`` is an :class:`~ppocma.agent.Agent` (see :func:`load_policy`).  ``speed`` is simulated
    seconds per wall second (``math.inf`` runs as fast as the machine allows).  Handles:
    :attr:`buttons` (``play``, ``pause``, ``new episode``), :attr:`speed_slider`,
    :attr:`deterministic` checkbox; :attr:`frame_count`, :attr:`fps` (measured), :attr:`returns`.
    """

    def __init__(self, agent: Any, server: Any = None, *, host: str = "127.0.0.1", port: int = 8080,
                 deterministic: bool = False, speed: float = 1.0, seed: int = 0, autoplay: bool = True,
                 caption: str | None = None, pause_between_episodes: float = 1.0):
        _check_speed(speed)
        self.player = Player(agent, deterministic=deterministic, seed=seed)
        self._own_server = server is None
        self.server = make_server(host, port, label="PPO-CMA policy viewer") if server is None else server
        self.speed = float(speed)
        self.playing = bool(autoplay)
        self.pause_between_episodes = float(pause_between_episodes)
        self.frame_count = 0
        self.refused_count = 0
        """Speeds from the GUI refused as outside the slider's range (the slider was set back)."""
        self.fps = 0.0
        self.returns: list[float] = []
        self._new_episode = threading.Event()
        self._stopped = threading.Event()
        self._lock = threading.RLock()
        light_robot_scene(self.server.scene)
        self.robot = RobotScene(self.server.scene, self.player.model, self.player.half_range)
        self.caption = caption or live_caption(self.player.env_id, agent.iteration, agent.total_steps)
        self._build_gui()
        self.robot.update(self.player.data, self.player.std)
        position, look_at = self.robot.camera(self.player.data)
        self.server.initial_camera.position = tuple(position)
        self.server.initial_camera.look_at = tuple(look_at)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self._thread = threading.Thread(target=self._loop, name="ppocma-viewer-mujoco", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        return server_url(self.server)

    def _build_gui(self) -> None:
        gui = self.server.gui
        # first, above the controls and in screen space: the caption, the colour bar, no toasts
        self.header = gui.add_html(live_header_html(self.caption, colour_bar_html()))
        with gui.add_folder("Playback"):
            self.buttons = {"play": gui.add_button("Play"), "pause": gui.add_button("Pause"),
                            "new episode": gui.add_button("New episode")}
            self.speed_slider = gui.add_slider("speed", min=SPEED_RANGE[0], max=SPEED_RANGE[1], step=0.1,
                                               initial_value=float(min(max(self.speed, SPEED_RANGE[0]),
                                                                       SPEED_RANGE[1])),
                                               hint="simulated seconds per second")
            self.status = gui.add_markdown("")
            self.deterministic = gui.add_checkbox("deterministic actions", initial_value=self.player.deterministic,
                                                  hint="the policy mean instead of a sample")
        with gui.add_folder("Readout"):
            self.readout = gui.add_markdown("")
            self.std_table = gui.add_markdown("")
        self.buttons["play"].on_click(lambda e: setattr(self, "playing", True))
        self.buttons["pause"].on_click(lambda e: setattr(self, "playing", False))
        self.buttons["new episode"].on_click(lambda e: self.new_episode())
        self.speed_slider.on_update(self._on_speed)
        self.deterministic.on_update(lambda e: setattr(self.player, "deterministic", bool(self.deterministic.value)))

    def _on_speed(self, event: Any) -> None:
        """Take a speed from the slider if it is in the slider's range; otherwise set the slider back."""
        value = self.speed_slider.value
        low, high = SPEED_RANGE
        if isinstance(value, (int, float)) and not isinstance(value, bool) and low <= value <= high:
            self.speed = float(value)
            self.status.content = ""
            return
        self.speed_slider.value = float(min(max(self.speed, low), high))
        self.status.content = ("**refused:** "
                               + markdown_text(f"speed must be {low:g}..{high:g} simulated seconds per second; got {value!r}"))
        self.refused_count += 1

    def new_episode(self) -> None:
        """Start a new episode at the next frame."""
        self._new_episode.set()

    def _draw(self) -> None:
        p = self.player
        with self.server.atomic():
            self.robot.update(p.data, p.std)

    def _readout(self) -> None:
        p = self.player
        mode = "deterministic" if p.deterministic else "stochastic"
        last = f"; last return {self.returns[-1]:.1f}" if self.returns else ""
        self.readout.content = (f"episode {p.episode}, step {p.steps}, return {p.episode_return:.1f}{last}  \n"
                                f"{mode} actions, {self.fps:.1f} frames/s (real time: {1.0 / p.dt:.1f})")
        rows = "\n".join(f"| {markdown_text(n)} | {s:.3f} | {s / h:.2f} |"  # names come from the model file
                         for n, s, h in zip(self.robot.actuator_names, p.std, p.half_range))
        self.std_table.content = "| actuator | std | std / half range |\n|---|---|---|\n" + rows

    def _loop(self) -> None:
        one_torch_thread()
        p = self.player
        next_time = time.perf_counter()
        window: list[float] = []
        last_readout = 0.0
        while not self._stopped.is_set():
            if self._new_episode.is_set():
                self._new_episode.clear()
                with self._lock:
                    p.reset()
                    self._draw()
                self._readout()
                next_time = time.perf_counter()
                window.clear()
            if not self.playing:
                time.sleep(0.05)
                next_time = time.perf_counter()
                window.clear()  # the frame rate counts playing time only
                continue
            with self._lock:
                ended = p.step()
                self._draw()
            now = time.perf_counter()
            self.frame_count += 1
            window.append(now)
            while window and now - window[0] > 2.0:
                window.pop(0)
            if len(window) >= 2:
                self.fps = (len(window) - 1) / (window[-1] - window[0])
            if now - last_readout > 0.5 or ended:
                self._readout()
                last_readout = now
            if ended:
                self.returns.append(p.episode_return)
                self._readout()
                if self._stopped.wait(self.pause_between_episodes):
                    break
                with self._lock:
                    p.reset()
                    self._draw()
                next_time = time.perf_counter()
                window.clear()
            if math.isfinite(self.speed):
                next_time += p.dt / self.speed
                delay = next_time - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -0.25:
                    next_time = time.perf_counter()  # fell behind: do not try to catch up

    def stop_work(self) -> None:
        """Stop playback and close the episode's environment."""
        self._stopped.set()
        self._thread.join(5)
        self.player.close()


def _check_speed(speed: float) -> None:
    if isinstance(speed, bool) or not isinstance(speed, (int, float)) or math.isnan(speed) or speed <= 0:
        raise ValueError(f"speed must be a number > 0 (simulated seconds per second; inf = as fast as possible), "
                         f"got {speed!r}")


def export_episode(agent: Any, path: str | Path, *, episodes: int = 1, deterministic: bool = True, seed: int = 0,
                   max_steps: int | None = None, frame_stride: int = 2, caption: str | None = None) -> dict:
    """Record ``episodes`` episodes of ``agent`` into a standalone HTML page that plays with no server.

    Every ``frame_stride``-th policy decision becomes a frame, followed by a sleep of that many
    decisions' simulated time, so the page plays in real time.  Returns a summary: the path, the
    episodes' returns and lengths, frames and bytes.
    """
    path = Path(path)
    if path.suffix.lower() != ".html":
        raise ValueError(f"export path must end in .html, got {str(path)!r}")
    for name, value in (("episodes", episodes), ("frame_stride", frame_stride)):
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if max_steps is not None and (int(max_steps) != max_steps or max_steps < 1):
        raise ValueError(f"max_steps must be a positive integer or None, got {max_steps!r}")
    player = Player(agent, deterministic=deterministic, seed=seed)
    server = make_server("127.0.0.1", 0)
    returns, lengths, frames = [], [], 0
    try:
        light_robot_scene(server.scene)
        robot = RobotScene(server.scene, player.model, player.half_range)
        text = caption or f"{player.env_id}, iteration {agent.iteration}"
        mode = "deterministic" if deterministic else "stochastic"
        title = server.scene.add_label("/robot/title", text, position=(0.0, 0.0, 2.2), anchor="bottom-center")
        # the colour key is in screen space (framed_page), not a 3-D object a leg can hide
        position, look_at = robot.camera(player.data)
        server.initial_camera.position = tuple(position)
        server.initial_camera.look_at = tuple(look_at)
        server.initial_camera.up = (0.0, 0.0, 1.0)
        robot.update(player.data, player.std)
        serializer = server.get_scene_serializer()
        for e in range(int(episodes)):
            if e:
                player.reset()
            while True:
                ended = player.step()
                if ended or (max_steps is not None and player.steps >= max_steps):
                    break
                if player.steps % frame_stride == 0:
                    robot.update(player.data, player.std)
                    title.text = (f"{text}\nepisode {e + 1}, step {player.steps}, return {player.episode_return:.1f} "
                                  f"({mode} actions)")
                    serializer.insert_sleep(frame_stride * player.dt)
                    frames += 1
            robot.update(player.data, player.std)
            title.text = (f"{text}\nepisode {e + 1} ended at step {player.steps}, return {player.episode_return:.1f} "
                          f"({mode} actions)")
            serializer.insert_sleep(1.5)
            frames += 1
            returns.append(player.episode_return)
            lengths.append(player.steps)
        html = serializer.as_html()
    finally:
        player.close()
        stop_server(server)
    html = framed_page(html, f"{text}: one episode of the policy ({mode} actions), each driven body coloured by its "
                       "actuators' exploration std. Drag to turn the view; the bar at the bottom pauses and scrubs.",
                       keys_html=colour_bar_html())
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(html, encoding="utf-8")
    tmp.replace(path)
    return {"path": path, "returns": returns, "lengths": lengths, "frames": frames, "bytes": path.stat().st_size}
