"""Writing animations: GIF (Pillow), MP4 (ffmpeg from the imageio-ffmpeg package) and HTML
(matplotlib's JavaScript player, ``to_jshtml``, which keeps working in a static page).

Output is deterministic for the same animation: the HTML player's random element id is replaced by
a hash of the frames, and ffmpeg is asked for bit-exact output without metadata.  Files are written
to a temporary name first and renamed, so a failure leaves an existing file as it was.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from pathlib import Path

from matplotlib.animation import Animation, FFMpegWriter, PillowWriter

from ppocma.utils.fileio import atomic_path

from . import style

ANIMATION_SUFFIXES = (".gif", ".mp4", ".html")
"""File types :func:`save_animation` writes."""

_UUID = re.compile(r"(?<![0-9a-f])[0-9a-f]{32}(?![0-9a-f])")
_ICON_LINK = re.compile(r"<link[^>]*font-awesome[^>]*>\s*", re.S)
_ICON = re.compile(r'<i class="fa ([^"]*)"></i>')
_ICON_TEXT = {
    "fa-minus": "\u2212", "fa-fast-backward": "\u2759\u25c0\u25c0", "fa-step-backward": "\u25c0\u2759",
    "fa-play fa-flip-horizontal": "\u25c0", "fa-pause": "\u2759\u2759", "fa-play": "\u25b6",
    "fa-step-forward": "\u2759\u25b6", "fa-fast-forward": "\u25b6\u25b6\u2759", "fa-plus": "+",
}
"""Text for the player's buttons: matplotlib's player takes its icons from a web font on a CDN,
which a page read offline cannot load, so the buttons get plain characters instead."""


def _fps(anim: Animation, fps: float | None) -> float:
    if fps is not None:
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
        return float(fps)
    interval = getattr(anim, "_interval", 200) or 200
    return 1000.0 / float(interval)


def jshtml(anim: Animation, fps: float | None = None, default_mode: str = "loop", alt: str | None = None) -> str:
    """The animation as a self-contained HTML snippet (matplotlib's JavaScript player, frames
    embedded as base64 PNG) that needs nothing from the network: the buttons are plain characters
    instead of icons from a web font.  Its element id is derived from the content, so the same
    animation gives the same text.

    ``alt`` is the frame image's alternative text (default: the animation's ``description``, which
    the figure functions set, or "animation"); the frames scale down to the page's width."""
    html = anim.to_jshtml(fps=_fps(anim, fps), embed_frames=True, default_mode=default_mode)
    text = alt if alt is not None else getattr(anim, "description", None) or "animation"
    text = text.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;").replace(">", "&gt;")
    html = re.sub(r'<img id="([^"]*)"', lambda m: f'<img id="{m.group(1)}" alt="{text}" style="max-width:100%;height:auto"',
                  html, count=1)
    html = _ICON_LINK.sub("", html)
    html = _ICON.sub(lambda m: _ICON_TEXT.get(m.group(1), m.group(1)), html)
    ids = set(_UUID.findall(html))
    for old in sorted(ids):
        stripped = html.replace(old, "")
        new = hashlib.sha1(stripped.encode("utf-8")).hexdigest()[:32]
        html = html.replace(old, new)
    return html


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary that the imageio-ffmpeg package ships."""
    try:
        import imageio_ffmpeg
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ValueError("writing .mp4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg)") from exc
    return imageio_ffmpeg.get_ffmpeg_exe()


def save_animation(anim: Animation, path: str | os.PathLike, fps: float | None = None,
                   dpi: float | None = None) -> Path:
    """Write ``anim`` to ``path`` by its suffix: ``.gif`` (Pillow), ``.mp4`` (H.264 via the ffmpeg
    of imageio-ffmpeg) or ``.html`` (:func:`jshtml` in a minimal page).  ``fps`` defaults to the
    animation's own interval."""
    import matplotlib as mpl

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in ANIMATION_SUFFIXES:
        raise ValueError(f"save_animation: cannot write {path.name!r}; the file name must end in "
                         f"{', '.join(ANIMATION_SUFFIXES)}")
    if not isinstance(anim, Animation):
        raise ValueError(f"save_animation needs a matplotlib Animation, got {type(anim).__name__}")
    if not path.parent.exists():
        raise ValueError(f"save_animation: the folder {str(path.parent)!r} does not exist")
    rate = _fps(anim, fps)
    dpi = style.DPI if dpi is None else style.check_dpi(dpi, "save_animation")
    with atomic_path(path, suffix=suffix) as tmp:
        if suffix == ".gif":
            anim.save(tmp, writer=PillowWriter(fps=rate), dpi=dpi)
        elif suffix == ".mp4":
            with mpl.rc_context({"animation.ffmpeg_path": ffmpeg_exe()}):
                writer = FFMpegWriter(fps=rate, codec="libx264", bitrate=-1,
                                      extra_args=["-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                                                  "-fflags", "+bitexact", "-flags:v", "+bitexact",
                                                  "-map_metadata", "-1", "-threads", "1"])
                anim.save(tmp, writer=writer, dpi=dpi)
        else:
            with mpl.rc_context({"savefig.dpi": dpi}):
                body = jshtml(anim, fps=rate)
            page = ("<!DOCTYPE html>\n<html>\n<head><meta charset=\"utf-8\"><title>"
                    f"{path.stem}</title></head>\n<body>\n{body}\n</body>\n</html>\n")
            Path(tmp).write_text(page, encoding="utf-8")
    return path
