"""Slider panels with a static fallback: a few ipywidgets controls and a picture drawn from their
values, whose current picture is also the panel's ``image/png`` output, which a static page keeps.

:class:`StaticPicture` is that fallback, for any box of widgets with a PNG ``image`` (the didactic
:class:`~ppocma_viz.widgets.Explorer` is one); :class:`SliderPanel` is a whole panel made from the
controls and a function that draws a matplotlib figure of their values, for a chapter's "try it"::

    panel = SliderPanel({"seed": widgets.IntSlider(value=0, min=0, max=99, description="seed")},
                        lambda seed: rank_mu_figure(rank_mu_data(seed)))
    panel  # live in JupyterLab; the book's HTML page shows the first picture

In a live kernel the panel redraws when a control changes (quick pictures), or, given a ``button``
label, when the button is pressed, in a background thread with a status line (slow work such as a
training run).  The book's ``nb_mime_priority_overrides`` drops the widget view from the HTML pages,
so they show the ``image/png`` beside it: the first picture, drawn when the chapter ran.
"""

from __future__ import annotations

import base64
import io
import sys
import threading
from typing import Any, Callable, Mapping

import ipywidgets as widgets


class StaticPicture:
    """Mixin for an ipywidgets box with a PNG picture in ``self.image`` (an ``ipywidgets.Image``):
    its rich output is the live widget and, beside it, the current picture as ``image/png``."""

    image: widgets.Image

    def snapshot(self) -> bytes:
        """PNG bytes of the current picture."""
        return bytes(self.image.value)

    def _repr_mimebundle_(self, **kwargs):
        data = super()._repr_mimebundle_(**kwargs) or {"text/plain": repr(self)}
        if self.image.value:
            data["image/png"] = base64.b64encode(bytes(self.image.value)).decode("ascii")
        return data


def figure_png(figure, dpi: float) -> bytes:
    """PNG bytes of a matplotlib figure at ``dpi``; a pyplot figure is closed afterwards, so a
    notebook does not show it a second time."""
    buf = io.BytesIO()
    figure.savefig(buf, format="png", dpi=dpi)
    pyplot = sys.modules.get("matplotlib.pyplot")
    if pyplot is not None:
        pyplot.close(figure)
    return buf.getvalue()


class SliderPanel(StaticPicture, widgets.VBox):
    """A row of controls over a picture drawn from their values.

    Parameters
    ----------
    controls:
        ``{name: widget}``, ipywidgets with a ``value`` (sliders, dropdowns, ...), shown in one row;
        :meth:`values` gives their values by these names.
    draw:
        ``draw(**values)`` returns the matplotlib figure to show for those values.
    button:
        None (the default): redraw in the caller's thread whenever a control changes.  A label: a
        button with that label redraws in a background thread when pressed (disabled meanwhile),
        and a status line says ``busy``, then ``done``, or the error that stopped the drawing.
    first:
        The first picture, a figure (for example the run a chapter made above the panel); by
        default ``draw(**values)`` of the controls' first values.
    dpi:
        Resolution of the PNG; shown at the panel's width, 160 dpi is sharp on a laptop screen.
    busy:
        The status line while a button's drawing runs.
    """

    def __init__(self, controls: Mapping[str, widgets.Widget], draw: Callable[..., Any], *,
                 button: str | None = None, first=None, dpi: float = 160, busy: str = "working..."):
        controls = dict(controls)
        bad = [name for name, w in controls.items() if not (isinstance(w, widgets.Widget) and hasattr(w, "value"))]
        if not controls or bad:
            raise ValueError("SliderPanel: controls must be a non-empty {name: widget} of ipywidgets with a value"
                             + (f"; not widgets with a value: {', '.join(map(str, bad))}" if bad else ""))
        if not callable(draw):
            raise ValueError(f"SliderPanel: draw must be a function of the controls' values, got {draw!r}")
        if not dpi > 0:
            raise ValueError(f"SliderPanel: dpi must be > 0, got {dpi!r}")
        self.controls = controls
        self.draw = draw
        self.dpi = float(dpi)
        self.busy = str(busy)
        self.error: BaseException | None = None
        self.image = widgets.Image(format="png", width="100%")
        self.status = widgets.Label("")
        self._thread: threading.Thread | None = None
        rows: list[widgets.Widget] = [widgets.HBox(list(controls.values()))]
        if button is None:
            self.button = None
            for w in controls.values():
                w.observe(self._on_change, names="value")
        else:
            self.button = widgets.Button(description=str(button))
            self.button.on_click(self._on_click)
            rows.append(widgets.HBox([self.button, self.status]))
        rows.append(self.image)
        super().__init__(rows)
        self.show(first if first is not None else self._figure())

    def values(self) -> dict[str, Any]:
        """The controls' current values, by name."""
        return {name: w.value for name, w in self.controls.items()}

    def _figure(self):
        figure = self.draw(**self.values())
        if not hasattr(figure, "savefig"):
            raise TypeError(f"SliderPanel: draw returned {type(figure).__name__}, not a matplotlib figure")
        return figure

    def show(self, figure) -> None:
        """Make ``figure`` the panel's picture."""
        self.image.value = figure_png(figure, self.dpi)

    def redraw(self) -> None:
        """Draw the controls' current values into the picture (in the caller's thread)."""
        self.show(self._figure())

    def _on_change(self, _change) -> None:
        self.redraw()

    def _on_click(self, _button=None) -> None:
        if self._thread is not None and self._thread.is_alive():
            return
        self.button.disabled = True
        self.status.value = self.busy
        self._thread = threading.Thread(target=self._work, name="ppocma-slider-panel", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        try:
            self.redraw()
        except Exception as exc:  # shown in the panel; the last picture stays
            self.error = exc
            self.status.value = f"error: {exc}"
        else:
            self.error = None
            self.status.value = "done"
        finally:
            self.button.disabled = False

    def wait(self) -> None:
        """Return when a button's drawing has finished (at once if none is running)."""
        if self._thread is not None:
            self._thread.join()
