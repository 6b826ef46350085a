"""The frame of an exported viewer page (issue 30.11): caption, poster, screen-space keys, no toast."""

from __future__ import annotations

import pytest

from ppocma_viz.viewer.page import MARK, framed_page, legend_html

PAGE = "<!doctype html><html><head><title>Viser</title></head><body class='x'><div id='root'></div></body></html>"


def test_the_frame_adds_a_caption_a_poster_keys_and_hides_the_toasts():
    out = framed_page(PAGE, "PPO & PPO-CMA-m\non the quadratic", keys_html="<b>key</b>", poster_png=b"\x89PNG")
    head, body = out.split("</head>")
    assert MARK in head and ".mantine-Notifications-root{display:none!important}" in head
    assert body.index("ppocma-caption") < body.index("id='root'")   # before viser's own markup
    assert "PPO &amp; PPO-CMA-m<br>on the quadratic" in body           # escaped, lines kept
    assert "<div id='ppocma-keys'><b>key</b></div>" in body
    assert "data:image/png;base64,iVBORw==" in body and "loading the 3-D scene" in body
    assert framed_page(out, "another caption") == out                 # framing twice changes nothing
    assert "<div id='ppocma-keys'" not in framed_page(PAGE, "no keys")


def test_the_frame_refuses_what_it_cannot_frame():
    with pytest.raises(ValueError, match="caption must be a non-empty string"):
        framed_page(PAGE, "  ")
    with pytest.raises(ValueError, match="not an HTML page with <head> and <body>"):
        framed_page("<div>no page</div>", "caption")
    with pytest.raises(ValueError, match="unknown kind 'star'; choose from dot, ring, line, cross"):
        legend_html([("star", "#000000", "x")])
    assert "border-radius:50%;background:#2ca02c" in legend_html([("dot", "#2ca02c", "sample, A > 0")])


def test_an_exported_didactic_page_is_framed(tmp_path):
    from ppocma_viz.viewer import export_didactic

    path = export_didactic(tmp_path / "d.html", methods=("ppo-cma-m",), seed=0, iterations=2, minibatch_steps=4,
                           frames_per_iteration=2)
    text = path.read_text()
    assert text.count(MARK) == 1
    assert "PPO-CMA-m on the quadratic, 2 iterations of seed 0" in text
    assert "data:image/png;base64," in text   # the poster: iteration 1 as the figures draw it
