"""The frame around an exported viewer page (issue 30.11): a caption in the page, a poster while
the scene loads, keys in screen space, and no toast over the picture.

viser's standalone page (``serializer.as_html()``) is a full-window 3-D canvas.  :func:`framed_page`
adds, without touching viser's own markup:

- a caption strip along the top of the window (what the scene shows, how to use it);
- a poster (the caption on white, and an image when given) over the canvas until the scene has
  drawn, so an embedded viewer is not blank for its first seconds; it fades once a canvas exists
  and :data:`POSTER_SECONDS` have passed;
- ``keys_html`` (a legend or colour bar) fixed in the window's lower left, above the playback bar,
  where no body or panel of the scene can hide it;
- a style rule that hides viser's notifications: the "Software WebGL rendering detected" toast
  sits over the top left of the picture in a headless or GPU-less browser.

The page stays self-contained: nothing is loaded from the network.

A live viewer (served by viser, with its GUI panel) gets the same from :func:`live_header_html`,
the first element of its GUI panel: the caption, the keys, and the style rule that hides the
notifications, which a ``<style>`` in the panel's HTML applies to the whole page.
"""

from __future__ import annotations

import base64
import html as _html

from .. import style

HIDE_TOASTS_CSS = ".mantine-Notifications-root{display:none!important}"
"""The style rule that hides viser's notification toasts (the "Software WebGL rendering detected"
one sits over the top left of the picture in a headless or GPU-less browser)."""

MARK = "<!-- ppocma framed page -->"
"""Marks a framed page, so framing twice changes nothing."""

POSTER_SECONDS = 4.0
"""How long the poster stays after the scene's canvas appears: in software WebGL the scene fades in over about 3 s."""


def framed_page(page: str, caption: str, keys_html: str = "", poster_png: bytes | None = None) -> str:
    """``page`` (viser's exported HTML) with a caption, a poster while loading, ``keys_html`` in
    screen space and no notification toasts; a page already framed is returned unchanged."""
    if MARK in page:
        return page
    if not isinstance(caption, str) or not caption.strip():
        raise ValueError(f"framed_page: caption must be a non-empty string, got {caption!r}")
    head_at, body_at = page.find("</head>"), page.find("<body")
    if head_at < 0 or body_at < 0:
        raise ValueError("framed_page: not an HTML page with <head> and <body> (is it viser's export?)")
    body_at = page.index(">", body_at) + 1
    text = _html.escape(caption).replace("\n", "<br>")
    image = ("" if poster_png is None else
             f"<img alt='the scene' src='data:image/png;base64,{base64.b64encode(poster_png).decode('ascii')}'>")
    css = (f"{MARK}<style>"
           f"{HIDE_TOASTS_CSS}"
           f"#ppocma-caption{{position:fixed;top:0;left:0;right:0;z-index:50;padding:4px 10px;"
           f"font:13px/1.35 system-ui,sans-serif;color:{style.NOTE_TEXT};background:rgba(255,255,255,0.88);"
           "pointer-events:none}"
           f"#ppocma-keys{{position:fixed;left:10px;bottom:56px;z-index:50;padding:4px 8px;"
           f"font:12px/1.3 system-ui,sans-serif;color:{style.NOTE_TEXT};background:rgba(255,255,255,0.9);"
           f"border:1px solid {style.CONTOUR};border-radius:4px;max-width:60%;pointer-events:none}}"
           "#ppocma-keys .ppocma-legend>div{display:inline-block;margin-right:12px}"  # a legend in a few lines
           f"#ppocma-poster{{position:fixed;inset:0;z-index:60;display:flex;flex-direction:column;"
           f"align-items:center;justify-content:center;gap:8px;background:{style.PAPER};"
           f"font:14px/1.4 system-ui,sans-serif;color:{style.NOTE_TEXT};transition:opacity 0.6s}}"
           "#ppocma-poster img{max-width:96%;max-height:80%}"
           "</style>")
    script = ("<script>(function(){var t0=null;function tick(){var p=document.getElementById('ppocma-poster');"
              "if(!p)return;if(document.querySelector('canvas')){if(t0===null)t0=Date.now();"
              f"if(Date.now()-t0>{int(POSTER_SECONDS * 1000)}){{p.style.opacity='0';"
              "setTimeout(function(){p.remove();},700);return;}}"
              "setTimeout(tick,200);}tick();})();</script>")
    overlay = (f"<div id='ppocma-caption'>{text}</div>"
               + (f"<div id='ppocma-keys'>{keys_html}</div>" if keys_html else "")
               + f"<div id='ppocma-poster' role='img' aria-label='loading the scene'>{image}"
               f"<div>{text}</div><div><em>loading the 3-D scene\u2026</em></div></div>" + script)
    return page[:head_at] + css + page[head_at:body_at] + overlay + page[body_at:]


def live_header_html(caption: str, keys_html: str = "") -> str:
    """The head of a live viewer's GUI panel (viser's ``gui.add_html``), in screen space above the
    controls: ``caption`` (escaped; what the scene shows and how to use it) in ``#ppocma-caption``,
    ``keys_html`` (a legend or colour bar, the viewer's own markup) in ``#ppocma-keys``, and a
    ``<style>`` that hides the notification toasts, which applies to the whole page."""
    if not isinstance(caption, str) or not caption.strip():
        raise ValueError(f"live_header_html: caption must be a non-empty string, got {caption!r}")
    text = _html.escape(caption).replace("\n", "<br>")
    return (f"<style>{HIDE_TOASTS_CSS}</style>"
            f"<div id='ppocma-caption' style='font-size:0.85em;line-height:1.35;color:{style.NOTE_TEXT};"
            f"margin:0 4px 6px'>{text}</div>"
            + (f"<div id='ppocma-keys' style='font-size:0.8em;line-height:1.3;color:{style.NOTE_TEXT};padding:4px 6px;"
               f"margin:0 4px;border:1px solid {style.CONTOUR};border-radius:4px'>{keys_html}</div>" if keys_html else ""))


def legend_html(entries: list[tuple[str, str, str]]) -> str:
    """A legend as HTML: ``(kind, colour, text)`` rows, ``kind`` one of ``dot``, ``ring``, ``line``,
    ``cross``, drawn in ``colour`` (a style colour)."""
    shapes = {
        "dot": "<span style='display:inline-block;width:9px;height:9px;border-radius:50%;background:{c}'></span>",
        "ring": "<span style='display:inline-block;width:7px;height:7px;border-radius:50%;border:1.5px solid {c}'></span>",
        "line": "<span style='display:inline-block;width:16px;height:0;border-top:2px solid {c};vertical-align:middle'></span>",
        "cross": "<span style='color:{c};font-weight:bold'>+</span>",
    }
    rows = []
    for kind, colour, text in entries:
        if kind not in shapes:
            raise ValueError(f"legend_html: unknown kind {kind!r}; choose from {', '.join(shapes)}")
        rows.append(f"<div>{shapes[kind].format(c=colour)} {_html.escape(text)}</div>")
    return "<div class='ppocma-legend'>" + "".join(rows) + "</div>"


__all__ = ["HIDE_TOASTS_CSS", "MARK", "POSTER_SECONDS", "framed_page", "legend_html", "live_header_html"]
