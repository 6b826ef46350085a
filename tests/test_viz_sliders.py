"""The slider panel of chapters 5 and 7 (ppocma_viz.sliders), driven through its ipywidgets objects."""

import base64
import io

import ipywidgets as widgets
import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from ppocma_viz import SliderPanel
from ppocma_viz.sliders import StaticPicture
from ppocma_viz.widgets import Explorer

WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"


def bar(height, width=1.0):
    """A figure whose picture depends on both values."""
    fig = Figure(figsize=(2, 2))
    ax = fig.subplots()
    ax.bar([0], [height], width=width)
    ax.set_ylim(0, 10)
    return fig


def _png(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def test_the_first_picture_is_the_static_output_and_a_change_redraws():
    h = widgets.IntSlider(value=2, min=0, max=10, description="h")
    panel = SliderPanel({"height": h, "width": widgets.FloatSlider(value=0.5, min=0.1, max=1.0)}, bar, dpi=50)
    first = panel.snapshot()
    assert _png(first).shape == (100, 100, 3)  # 2 inches at 50 dpi
    bundle = panel._repr_mimebundle_()
    assert WIDGET_VIEW in bundle and base64.b64decode(bundle["image/png"]) == first  # what a static page keeps
    assert panel.values() == {"height": 2, "width": 0.5}
    assert panel.button is None and panel.children[0].children == (h, panel.controls["width"])
    h.value = 8
    assert panel.snapshot() != first
    assert (_png(panel.snapshot()) != 255).sum() > (_png(first) != 255).sum()  # a taller bar
    h.value = 2
    assert panel.snapshot() == first


def test_a_button_draws_in_the_background_and_says_so():
    calls = []

    def slow(height):
        calls.append(height)
        return bar(height)

    panel = SliderPanel({"height": widgets.IntSlider(value=3)}, slow, button="train", busy="training...",
                        first=bar(1), dpi=40)
    assert calls == []  # `first` is shown; nothing is drawn until the button is pressed
    first = panel.snapshot()
    panel.controls["height"].value = 9
    assert calls == [] and panel.snapshot() == first  # a change alone draws nothing
    assert panel.button.description == "train" and panel.status.value == ""
    panel.button.click()
    panel.wait()
    assert calls == [9] and panel.status.value == "done" and not panel.button.disabled
    assert panel.snapshot() != first


def test_an_error_while_drawing_is_shown_and_the_picture_kept():
    def broken(height):
        raise RuntimeError(f"no run for height {height}")

    panel = SliderPanel({"height": widgets.IntSlider(value=4)}, broken, button="go", first=bar(1), dpi=40)
    before = panel.snapshot()
    panel.button.click()
    panel.wait()
    assert panel.status.value == "error: no run for height 4" and isinstance(panel.error, RuntimeError)
    assert panel.snapshot() == before and not panel.button.disabled


def test_bad_arguments_are_refused_clearly():
    with pytest.raises(ValueError, match="not widgets with a value: height"):
        SliderPanel({"height": 3}, bar)
    with pytest.raises(ValueError, match="non-empty"):
        SliderPanel({}, bar)
    with pytest.raises(ValueError, match="draw must be a function"):
        SliderPanel({"height": widgets.IntSlider()}, None)
    with pytest.raises(TypeError, match="draw returned int, not a matplotlib figure"):
        SliderPanel({"height": widgets.IntSlider()}, lambda height: height)


def test_the_explorer_uses_the_same_fallback():
    assert issubclass(Explorer, StaticPicture) and issubclass(SliderPanel, StaticPicture)
    assert "_repr_mimebundle_" not in vars(Explorer) and "snapshot" not in vars(Explorer)
