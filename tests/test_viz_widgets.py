"""The slider explorer, driven through its ipywidgets objects (no kernel needed)."""

import base64
import io

import numpy as np
import pytest
from PIL import Image
from traitlets import TraitError

from ppocma_viz import draw
from ppocma_viz.widgets import BOUNDS, Explorer, explore
from waiting import settled

SMALL = dict(N=16, K=5, iterations=3)


@pytest.fixture
def ex():
    e = explore(method="ppo", seed=0, **SMALL)
    yield e
    e.close()


def _png(data: bytes) -> Image.Image:
    im = Image.open(io.BytesIO(data))
    im.load()
    return im


def test_first_output_is_the_finished_picture(ex):
    assert isinstance(ex, Explorer)
    assert set(ex.sliders) == {"N", "H", "epsilon", "K", "lr", "seed"}
    assert ex.run_count == 1 and len(ex.trace) == 3
    assert ex.iteration.max == ex.iteration.value == 3
    assert ex.step.max == ex.step.value == 5
    im = _png(ex.image.value)
    assert im.size[0] > 300 and np.asarray(im).std() > 5
    # drawn at twice the resolution it is shown at: sharp on a laptop screen
    assert im.size[0] == 2 * int(ex.image.width.removesuffix("px"))
    # PPO draws no mirrored samples, so its legend has no such entry
    (legend,) = [lg for lg in ex.figure.legends if lg.get_visible()]
    labels = [t.get_text() for t in legend.get_texts()]
    assert "optimum" in labels and not any("mirrored" in t for t in labels)
    # the view frames the samples of the shown iteration
    ax = ex.figure.axes[0]
    assert draw.inside(ex.trace[-1]["actions"], (*ax.get_xlim(), *ax.get_ylim())).all()
    bundle = ex._repr_mimebundle_()
    assert base64.b64decode(bundle["image/png"]) == ex.snapshot()  # what a static page keeps
    assert "application/vnd.jupyter.widget-view+json" in bundle
    assert "PPO: 3 iterations done (runs: 1)<" in ex.status.value


def test_one_iteration_is_singular():
    e = explore(method="ppo", seed=0, N=16, K=5, iterations=1)
    try:
        assert "PPO: 1 iteration done (runs: 1)<" in e.status.value
    finally:
        e.close()


@pytest.mark.slow  # trains three didactic runs
def test_setting_a_slider_reruns_with_that_value(ex):
    ex.sliders["N"].value = 24
    assert settled(ex.wait)
    assert ex.run_count == 2
    assert ex.trace.meta["config"]["iteration_budget"] == 24
    assert ex.trace[0]["actions"].shape[0] >= 24
    ex.sliders["K"].value = 7
    ex.sliders["epsilon"].value = 0.1
    ex.sliders["lr"].value = 1e-3
    assert settled(ex.wait)
    cfg = ex.trace.meta["config"]
    assert (cfg["minibatch_steps"], cfg["clip_eps"], cfg["learning_rate"]) == (7, 0.1, pytest.approx(1e-3))
    assert ex.step.max == 7
    ex.method.value = "ppo-cma-m"
    ex.sliders["H"].value = 3
    assert settled(ex.wait)
    cfg = ex.trace.meta["config"]
    assert (cfg["name"], cfg["history_len"]) == ("ppo-cma-m", 3)
    assert ex.step.max == 14  # K variance steps, then K mean steps


def test_a_burst_of_changes_trains_once_with_the_last_value(ex):
    before = ex.run_count
    for seed in range(1, 21):
        ex.sliders["seed"].value = seed
    assert settled(ex.wait)
    assert ex.run_count == before + 1
    assert ex.trace.meta["seed"] == 20


def test_sliders_are_bounded_and_bad_arguments_are_refused(ex):
    ex.sliders["N"].value = 10**6
    ex.sliders["K"].value = 0
    assert ex.sliders["N"].value == BOUNDS["N"][1]
    assert ex.sliders["K"].value == BOUNDS["K"][0]
    with pytest.raises(TraitError):
        ex.sliders["lr"].value = 1.0  # learning rates and clip ranges are fixed lists
    with pytest.raises(TraitError):
        ex.sliders["epsilon"].value = -3.0
    assert ex.sliders["epsilon"].value == 0.2
    assert settled(ex.wait)
    assert ex.trace.meta["config"]["iteration_budget"] == BOUNDS["N"][1]
    with pytest.raises(ValueError, match=r"N must be an integer in \[8, 512\]"):
        Explorer(N=4)
    with pytest.raises(ValueError, match="unknown method 'trpo'"):
        Explorer(method="trpo")
    with pytest.raises(ValueError, match=r"lr must be a number in \[1e-05, 0.01\]"):
        Explorer(lr=0.5)


def test_scrubbing_redraws_the_recorded_step_without_training(ex):
    runs, old = ex.run_count, ex.snapshot()
    ex.iteration.value = 2
    ex.step.value = 2
    assert ex.snapshot() != old and ex.run_count == runs
    e = ex.trace[1]
    ellipse = ex._panel.ellipse
    assert ellipse.get_gid() == draw.GIDS["ellipse"]
    assert np.allclose(ellipse.get_xydata(), draw.ellipse_points(e["step_mean"][2, 0], e["step_cov"][2, 0]))
    pos = ex._panel.pos
    assert np.array_equal(pos.get_offsets(), e["actions"][e["advantages_raw"] > 0])


def test_settings_a_method_does_not_use_are_disabled_and_do_not_retrain(ex):
    assert ex.sliders["H"].disabled and not ex.sliders["epsilon"].disabled
    runs = ex.run_count
    ex.sliders["H"].value = 9  # PPO has no history: nothing to re-run
    assert settled(ex.wait)
    assert ex.run_count == runs
    ex.method.value = "ppo-cma"
    assert not ex.sliders["H"].disabled and ex.sliders["epsilon"].disabled
