"""The browser viewer (viser): ``ppocma-viz viewer`` and ``python -m ppocma_viz.viewer``.

One job per module:

- :mod:`.server`, the server layer both viewers use: a viser server on a checked host whose
  websocket only the viewer's own pages may open, and the one helper that escapes text for viser's
  markdown;
- :mod:`.worker`, the didactic training worker (:class:`Settings`, :class:`TrainingWorker`);
- :mod:`.scene`, the didactic scene (:class:`DidacticScene`);
- :mod:`.gui`, the didactic GUI (:class:`DidacticViewer`) and its export (:func:`export_didactic`);
- :mod:`.playback`, the MuJoCo viewer: a trained policy played with real physics
  (:class:`MujocoViewer`, :func:`export_episode`);
- :mod:`.command`, the command line (:func:`main`, :func:`add_arguments`).

The names below are those of the modules, gathered here for scripts and the command line.
"""

from __future__ import annotations

from .command import add_arguments, build_parser, main, run, serve
from .gui import DidacticViewer, export_didactic
from .playback import MujocoViewer, RobotScene, export_episode, load_policy
from .scene import DidacticScene
from .server import make_server, markdown_text
from .worker import Settings, TrainingWorker

__all__ = ["DidacticScene", "DidacticViewer", "MujocoViewer", "RobotScene", "Settings", "TrainingWorker",
           "add_arguments", "build_parser", "export_didactic", "export_episode", "load_policy", "main", "make_server",
           "markdown_text", "run", "serve"]
