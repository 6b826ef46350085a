"""The browser viewer in a real browser: Debian's Chromium, headless, draws what viser serves.

Screenshots are checked for the paper's colours: green and red samples, and a black ellipse (found
by hiding the ellipse and seeing exactly those dark pixels go).  The same for the exported pages,
opened from file:// with no server.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest

from waiting import family, patient, settled, until

pytestmark = pytest.mark.browser  # ``browser`` (tests/conftest.py) skips when Chromium is missing
W, H = 1200, 800


def grab(page) -> np.ndarray:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(np.int16)
    img = img.copy()
    img[:200, :340] = 255        # viser's "software WebGL" notice, top left
    img[:, W - 345:] = 255       # the GUI panel, right
    img[H - 50:] = 255           # an exported page's playback bar, bottom
    return img


def near(img: np.ndarray, rgb, tol: int = 30) -> np.ndarray:
    return np.all(np.abs(img - np.asarray(rgb)) <= tol, axis=-1)


def dark(img: np.ndarray) -> np.ndarray:
    return img.max(axis=-1) < 70


def wait_for(page, test) -> np.ndarray:
    """The first screenshot that passes ``test`` (or the last one taken), waiting on the progress of
    this process's threads and descendants (Chromium among them), not on the wall clock."""
    img = []

    def passes():
        img[:] = [grab(page)]
        return test(img[0])

    until(passes, family(), cpu=120, poll=0.4)
    return img[0]


def samples_drawn(img: np.ndarray) -> bool:
    from ppocma_viz.viewer.scene import NEGATIVE_RGB, POSITIVE_RGB

    return near(img, POSITIVE_RGB).sum() > 40 and near(img, NEGATIVE_RGB).sum() > 40


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": W, "height": H})
    page.goto(url)
    return page


def http_get(url: str) -> tuple[int, str]:
    import urllib.request

    def get():  # retried on a timeout while the server makes progress (tests/waiting.py)
        with urllib.request.build_opener(urllib.request.ProxyHandler({})).open(url, timeout=2) as r:
            return r.status, r.read().decode("utf-8", "replace")
    return patient(get)


def poster_gone(page) -> bool:
    """Wait, on progress (tests/waiting.py), until an exported page's loading poster is gone."""
    return bool(until(lambda: page.query_selector("#ppocma-poster") is None, family(), cpu=120, poll=0.2))


def wait_clients(server, n: int) -> bool:
    return bool(until(lambda: len(server.get_clients()) == n, family(), cpu=60))


@pytest.mark.slow
def test_chromium_draws_samples_and_ellipse_and_a_reconnect_gets_the_current_scene(browser, tmp_path):
    from ppocma_viz.viewer import DidacticViewer
    from ppocma_viz.viewer.scene import frame_state

    v = DidacticViewer(K=10, iterations=2, autoplay=False, port=0)
    try:
        assert settled(v.wait)
        page = open_page(browser, v.url)
        img = wait_for(page, samples_drawn)
        Path(tmp_path / "viewer.png").write_bytes(page.screenshot())
        assert img.min() < 250 and samples_drawn(img), "no green and red samples in the screenshot"
        # The ellipse is black: hiding it removes a ring of dark pixels, and nothing else changes colour.
        ellipse = v.scene.handles["A"]["ellipse"]
        ellipse.visible = False
        hidden = wait_for(page, lambda im: (dark(img) & ~dark(im)).sum() > 150)
        ring = dark(img) & ~dark(hidden)
        assert ring.sum() > 150, f"hiding the ellipse removed only {ring.sum()} dark pixels"
        ellipse.visible = True

        # Disconnect, change the setting while nobody watches, reconnect: the new client gets the new scene.
        page.close()
        assert wait_clients(v.server, 0)
        v.sliders["seed"].value = 5
        assert settled(v.wait)
        assert http_get(v.url + "/")[0] == 200  # still serving
        mean = frame_state(v.records()[-1], 20)["mean"]
        page = open_page(browser, v.url)
        assert wait_clients(v.server, 1)
        img = wait_for(page, samples_drawn)
        assert samples_drawn(img)
        assert until(lambda: f"{mean[0]:+.3f}" in page.inner_text("body"), family(), cpu=60), \
            "the reconnected client shows an old readout"
        page.close()
    finally:
        v.stop()


def toasts_shown(page) -> int:
    """viser's notification toasts (the "Software WebGL rendering detected" one) that show."""
    return page.evaluate("Array.from(document.querySelectorAll('.mantine-Notifications-root, .mantine-Notification-root'))"
                         ".filter(e => getComputedStyle(e).display !== 'none' && e.getClientRects().length).length")


def box(page, selector: str) -> tuple[float, float, float, float]:
    b = page.locator(selector).bounding_box()
    return (b["x"], b["y"], b["width"], b["height"])


@pytest.mark.slow
def test_the_live_viewer_has_a_caption_a_screen_space_legend_and_no_toast(browser, tmp_path):
    """Issue 30.11 for the live viewer: the caption is in the page, the legend is HTML in the GUI
    panel (it stays where it is when the camera turns, and the scene holds no legend object), the
    legend follows the methods shown, and no notification toast covers the picture."""
    from ppocma_viz.viewer import DidacticViewer

    v = DidacticViewer(K=10, iterations=2, autoplay=False, port=0)
    try:
        assert settled(v.wait)
        assert not any(name.startswith("/didactic/legend") for name in v.scene._legend_names)
        page = open_page(browser, v.url)
        wait_for(page, samples_drawn)
        page.screenshot(path=str(tmp_path / "live.png"))
        assert page.is_visible("#ppocma-caption") and "on the quadratic" in page.inner_text("#ppocma-caption")
        keys = page.inner_text("#ppocma-keys")
        assert "sample, A > 0" in keys and "mirrored sample" in keys and "optimum" in keys   # PPO-CMA-m mirrors
        assert toasts_shown(page) == 0, "a notification toast shows over the live scene"
        # the camera turns: the picture changes, the legend stays where it was on the screen
        before, where = grab(page), box(page, "#ppocma-keys")
        assert wait_clients(v.server, 1)
        for client in v.server.get_clients().values():
            client.camera.position = tuple(np.asarray(client.camera.position) + (1.5, 0.0, 0.0))
        wait_for(page, lambda im: np.abs(im - before).max(axis=-1).astype(bool).sum() > 2000)
        assert box(page, "#ppocma-keys") == where
        # PPO alone does not mirror: the legend drops the mirrored entry
        v.method.value = "ppo"
        assert until(lambda: "mirrored sample" not in page.inner_text("#ppocma-keys"), family(), cpu=60, poll=0.3)
        assert until(lambda: "PPO-CMA" not in page.inner_text("#ppocma-caption"), family(), cpu=60, poll=0.3)
        page.close()
    finally:
        v.stop()


def test_a_clients_markup_shows_as_text_in_every_open_tab(browser):
    """A hostile value sent over the websocket (issue 31, item 3) is quoted in the status line of
    the open tab as text: viser's client (react-markdown with raw HTML and remark-gfm) makes no
    iframe, style, image or link of it."""
    from test_viewer_security import MARKUP, join, send_value, ws

    from ppocma_viz.viewer import DidacticViewer

    v = DidacticViewer(K=5, iterations=1, autoplay=False, port=0, debounce=0.0)
    try:
        assert settled(v.wait)
        page = open_page(browser, v.url)
        page.set_default_timeout(120_000)
        assert wait_clients(v.server, 1)
        with ws(v.port, v.url) as c:
            join(c, v.server)
            send_value(c, v.method, MARKUP)
            assert until(lambda: v.refused_count >= 1, family(), cpu=60)
        assert v.refused_count == 1
        assert until(lambda: "&amp;" in page.inner_text("body"), family(), cpu=120, poll=0.3)
        shown = " ".join(page.inner_text("body").replace("\u2060", "").split())
        assert " ".join(repr(MARKUP).split()) in shown, "the value is not shown as it was sent"
        found = page.evaluate("""() => ({
            iframes: document.querySelectorAll('iframe').length,
            images: [...document.querySelectorAll('img')].map(i => i.src).filter(s => s.includes('evil')),
            links: [...document.querySelectorAll('a')].map(a => a.href).filter(h => h),
            styles: [...document.querySelectorAll('style')].filter(s => s.textContent.includes('*{display:none}')).length,
            headings: [...document.querySelectorAll('h1')].map(h => h.textContent)})""")
        assert found == {"iframes": 0, "images": [], "links": [], "styles": 0, "headings": []}, found
        page.close()
    finally:
        v.stop()


@pytest.mark.slow
def test_exported_didactic_page_plays_from_file_url(browser, tmp_path):
    from ppocma_viz.viewer import export_didactic

    path = export_didactic(tmp_path / "didactic.html", methods=("ppo-cma-m",), iterations=2, minibatch_steps=10,
                           frames_per_iteration=3, titles=False)
    page = open_page(browser, path.as_uri())
    # the poster (iteration 1 as the figures draw it) covers the canvas while the scene loads, then goes
    assert page.is_visible("#ppocma-poster") or page.query_selector("#ppocma-poster") is None
    assert poster_gone(page)
    img = wait_for(page, lambda im: samples_drawn(im) and dark(im).sum() > 150)
    assert samples_drawn(img), "the exported page shows no samples"
    # the caption is in the page; viser's "Software WebGL" toast is not over the picture
    assert page.is_visible("#ppocma-caption") and "on the quadratic" in page.inner_text("#ppocma-caption")
    shown = page.evaluate("Array.from(document.querySelectorAll('.mantine-Notifications-root'))"
                          ".filter(e => getComputedStyle(e).display !== 'none').length")
    assert shown == 0, "a notification toast shows over the exported scene"
    # with the titles off, the only dark pixels are the policy's ellipse and mean
    assert dark(img).sum() > 150, "the exported page shows no black ellipse"
    assert "Embedded" not in page.title()  # a page, not an error
    page.close()


def _yellow(img):  # the std colour of a fresh policy (std = half the range), lit
    return (img[..., 0] > 150) & (img[..., 1] > 130) & (img[..., 2] < 100)


def _cyan(img):  # the pendulum's pole, in the model's own colour, lit
    return (img[..., 0] < 90) & (img[..., 1] > 90) & (img[..., 2] > 90) & (np.abs(img[..., 1] - img[..., 2]) < 40)


@pytest.mark.mujoco
@pytest.mark.slow
def test_chromium_draws_the_mujoco_robot_live_and_exported(browser, tmp_path):
    from ppocma.agent import Agent
    from ppocma.config import preset
    from ppocma.runs import save_checkpoint
    from ppocma_viz import viewer

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    save_checkpoint(Agent("InvertedPendulum-v5", preset("ppo-cma-m", iteration_budget=200, action_repeat=2), seed=0),
                    run_dir, {"wall_time": 0.0})
    agent = viewer.load_policy(run_dir)
    v = viewer.MujocoViewer(agent, port=0, autoplay=False)
    try:
        page = open_page(browser, v.url)
        img = wait_for(page, lambda im: _yellow(im).sum() > 80 and _cyan(im).sum() > 80)
        assert _yellow(img).sum() > 80, "the cart (coloured by its actuator's std) is not drawn"
        assert _cyan(img).sum() > 80, "the pole is not drawn"
        # the caption and the colour bar are in the GUI panel, in screen space; no toast
        assert "InvertedPendulum-v5" in page.inner_text("#ppocma-caption")
        assert "exploration std / half action range" in page.inner_text("#ppocma-keys")
        assert toasts_shown(page) == 0, "a notification toast shows over the live robot"
        page.close()
    finally:
        v.stop()

    summary = viewer.export_episode(agent, tmp_path / "episode.html", max_steps=20, deterministic=False)
    page = open_page(browser, summary["path"].as_uri())
    assert poster_gone(page)  # the poster fades over the scene until then: its pixels are not the scene's
    img = wait_for(page, lambda im: _yellow(im).sum() > 80 and _cyan(im).sum() > 80)
    assert _yellow(img).sum() > 80 and _cyan(img).sum() > 80, "the exported episode shows no robot"
    # the cart keeps its std colour: no environment light washes it out (with viser's default HDR
    # map about half of its yellowish pixels were pastel, 0.54 saturated; lit by light_robot_scene, 0.85)
    yellowish = (img[..., 0] > 150) & (img[..., 1] > 130) & (img[..., 0] - img[..., 2] > 40)
    share = _yellow(img).sum() / max(int(yellowish.sum()), 1)
    assert share > 0.75, f"the cart's yellow is washed out: {share:.2f} of its pixels saturated"
    page.close()
    assert math.isfinite(summary["returns"][0])
