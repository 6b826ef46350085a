"""The viewer against other pages and careless or hostile clients (issues 15 and 31), with raw
websocket clients speaking viser's protocol: a foreign Origin, out-of-range GUI values, malformed
payloads, markup in a value, unbindable and exposed hosts."""

from __future__ import annotations

import html
import re
import threading
import urllib.request

import msgspec
import pytest
import viser
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from ppocma_viz import viewer
from ppocma_viz.viewer import DidacticViewer
from ppocma_viz.viewer.server import WORD_JOINER, exposure_warning, markdown_text, origin_allowed, server_url
from waiting import family, patient, settled
from waiting import until as until_progress

CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 3.0], "fov": 1.0,
          "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640, "look_at": [0.0, 0.0, 0.0],
          "up_direction": [0.0, 0.0, 1.0]}


def ws(port: int, origin: str | None):
    """A websocket client of the viewer (its opening handshake retried on a timeout while the viewer
    makes progress: tests/waiting.py)."""
    return patient(lambda: connect(f"ws://127.0.0.1:{port}", origin=origin,
                                   subprotocols=[f"viser-v{viser.__version__}"], open_timeout=2, proxy=None))


def http_status(url: str) -> int:
    with urllib.request.build_opener(urllib.request.ProxyHandler({})).open(url, timeout=2) as r:
        return r.status


def recv(client):
    """The next message, waiting on the viewer's progress rather than a fixed timeout."""
    return patient(lambda: client.recv(timeout=1))


def join(client, server) -> None:
    """Take the scene and send a camera, after which viser counts the client as connected."""
    recv(client)
    client.send(msgspec.msgpack.encode(CAMERA))
    assert until(server.get_clients)


def send_value(client, handle, value) -> None:
    client.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": handle._impl.uuid,
                                        "updates": {"value": value}}))


MARKUP = ('<iframe srcdoc="<script>parent.document.title=1</script>"></iframe> <style>*{display:none}</style> '
          '[click](javascript:alert(1)) ![i](http://evil.example/i.png) http://evil.example/x www.evil.example '
          'a@evil.example **bold** `code` | a | b |\n# heading\n<b>x</b> &amp;')
"""A value a hostile client might send: raw HTML, markdown links, an image, literal autolinks,
emphasis, code, a table row, a heading and an entity."""
GFM_AUTOLINKS = (re.compile(r"(?i)(https?://|www(?=\.))[-.\w]+"), re.compile(r"[-.\w+]+@[-\w]+(\.[-\w]+)+"))
"""The literal autolinks that viser's client (remark-gfm) finds in the text that markdown leaves."""


def rendered(markdown: str) -> tuple[set[str], str]:
    """The HTML tags and the text that ``markdown`` renders to, with raw HTML allowed as viser does
    (markdown-it, a CommonMark renderer, with GitHub's tables)."""
    from markdown_it import MarkdownIt

    out = MarkdownIt("commonmark", {"html": True}).enable("table").render(markdown)
    tags = set(re.findall(r"<([a-zA-Z][a-zA-Z0-9]*)", out))
    return tags, html.unescape(re.sub(r"<[^>]*>", "", out))


def shows_as_text(markdown: str, text: str) -> bool:
    """Whether ``markdown`` shows ``text`` literally (on one line), with no tag from it and no link."""
    tags, shown = rendered(markdown)
    literal = " ".join(shown.replace(WORD_JOINER, "").split())
    return (tags <= {"p", "strong"} and " ".join(text.split()) in literal
            and not any(p.search(shown) for p in GFM_AUTOLINKS))


def until(predicate) -> bool:
    """Wait for ``predicate()`` on the progress of this process's threads (the viewer's server), not
    on the wall clock (tests/waiting.py)."""
    return bool(until_progress(predicate, family(), cpu=60, poll=0.02))


@pytest.fixture
def didactic():
    v = DidacticViewer(K=5, iterations=1, autoplay=False, port=0, debounce=0.0)
    try:
        assert settled(v.wait)
        yield v
    finally:
        v.stop()


def test_a_foreign_origin_is_refused_and_the_viewers_own_page_connects(didactic, capfd):
    port = didactic.port
    for origin in (f"http://localhost:{port + 1}", "http://evil.example:%d" % port, "null", "file://",
                   f"https://127.0.0.1.evil.example:{port}"):
        with pytest.raises(InvalidStatus) as exc:
            ws(port, origin)
        assert exc.value.response.status_code == 403, origin
    assert f"refused a websocket from Origin 'http://localhost:{port + 1}'" in capfd.readouterr().err
    for origin in (f"http://127.0.0.1:{port}", f"http://localhost:{port}", None):  # None: not a browser
        with ws(port, origin) as c:
            assert len(recv(c)) > 1000  # the scene
    assert didactic.run_count == 1  # nothing started a run


def test_origin_rules_for_bound_hosts():
    assert origin_allowed("http://192.168.1.5:8080", "192.168.1.5", 8080)
    assert not origin_allowed("http://192.168.1.5:8081", "192.168.1.5", 8080)
    assert origin_allowed("http://10.0.0.7:8080", "0.0.0.0", 8080)  # a wildcard: any address of the machine
    assert not origin_allowed("http://rebinding.example:8080", "0.0.0.0", 8080)
    assert not origin_allowed("ftp://127.0.0.1:8080", "127.0.0.1", 8080)


def test_out_of_range_gui_values_are_refused_and_set_back(didactic):
    runs, settings = didactic.run_count, didactic.settings()
    with ws(didactic.port, f"http://127.0.0.1:{didactic.port}") as c:
        join(c, didactic.server)
        bad = [("N", 1e12), ("N", -5), ("K", 10**9), ("H", 0), ("seed", 2**40), ("epsilon", 50.0),
               ("lr", -1.0), ("lr", 1e9)]
        for k, (name, value) in enumerate(bad, start=1):
            send_value(c, didactic.sliders[name], value)
            assert until(lambda: didactic.refused_count >= k), (name, value)
            assert "not started" in didactic.status_text and name in didactic.status_text
        assert didactic.settings() == settings and didactic.run_count == runs
        assert didactic.sliders["N"].value == settings.N  # the GUI shows the setting in force again
        send_value(c, didactic.speed_slider, 1e300)
        assert until(lambda: didactic.refused_count == len(bad) + 1) and didactic.speed == 1.0
        send_value(c, didactic.sliders["N"], 32)  # an allowed value still trains
        assert until(lambda: didactic.settings().N == 32)
    assert settled(didactic.wait) and didactic.run_count == runs + 1


def test_markdown_text_shows_any_string_as_text():
    for text in (MARKUP, "a\n\n\n- item", "1. first", "> quote", "---", "x\\", "2.5e-4 (mean); 50%", ""):
        assert shows_as_text(markdown_text(text), text), text
    assert "\n" not in markdown_text(MARKUP)
    assert markdown_text("PPO-CMA, 2.5e-4") == "PPO\\-CMA\\, 2\\.5e\\-4"
    for raw in (MARKUP, "<b>x</b>", "[x](y)", "www.evil.example", "http://evil.example", "a@evil.example"):
        assert not shows_as_text(raw, raw), raw  # the check sees markup and links where they are


def test_a_clients_value_reaches_the_status_line_as_text(didactic):
    """A dropdown value that is not a method is refused, and the refusal that quotes it shows it as
    text: no iframe, style, image or link from it reaches the markdown of any open tab."""
    with ws(didactic.port, f"http://127.0.0.1:{didactic.port}") as c:
        join(c, didactic.server)
        send_value(c, didactic.method, MARKUP)
        assert until(lambda: didactic.refused_count >= 1)
    content = didactic.status.content
    assert "not started" in didactic.status_text and content.startswith("**not started:**")
    assert shows_as_text(content, repr(MARKUP)), content
    tags, _ = rendered(content)
    assert "iframe" not in tags and "a" not in tags and "img" not in tags


def test_a_malformed_payload_drops_that_client_and_the_viewer_serves_on(didactic, capfd):
    settings, err = didactic.settings(), []
    with ws(didactic.port, None) as c:
        join(c, didactic.server)
        send_value(c, didactic.sliders["N"], "many")  # viser cannot cast it: ignored
        assert until(lambda: err.append(capfd.readouterr().err) or "could not be applied" in "".join(err))
        c.send(b"\x00 not msgpack")  # not a message at all: that client is dropped
        assert until(lambda: err.append(capfd.readouterr().err) or "malformed message" in "".join(err))
    assert "Traceback" not in "".join(err)
    assert didactic.settings() == settings and didactic.sliders["N"].value == settings.N
    assert patient(lambda: http_status(didactic.url + "/")) == 200
    with ws(didactic.port, None) as c2:
        assert len(recv(c2)) > 1000


def test_mujoco_viewer_refuses_speeds_outside_its_slider():
    from ppocma import Agent, preset
    from ppocma_viz.viewer import MujocoViewer

    config = preset("ppo-cma-m", iteration_budget=200, action_repeat=2, network="plain")
    agent = Agent("InvertedPendulum-v5", config, seed=0)
    v = MujocoViewer(agent, port=0, autoplay=False)
    try:
        with ws(v.port, f"http://127.0.0.1:{v.port}") as c:
            join(c, v.server)
            for k, value in enumerate([0.0, -1.0, 1e300], start=1):
                send_value(c, v.speed_slider, value)
                assert until(lambda: v.refused_count == k)
            assert v.speed == 1.0 and "refused" in v.status.content
            send_value(c, v.speed_slider, 2.0)
            assert until(lambda: v.speed == 2.0)
        v.robot.actuator_names = [MARKUP]  # a model file's actuator names reach the std table
        v._readout()
        assert shows_as_text(v.std_table.content.splitlines()[-1], MARKUP), v.std_table.content
    finally:
        v.stop()


@pytest.mark.parametrize("host", ["8.8.8.8", "999.1.1.1", "bogus.invalid"])
def test_an_unbindable_host_fails_within_seconds_naming_it(host, capsys):
    # "within seconds" is: without waiting 15 s on anything (a DNS or connect timeout); time spent
    # computing, which load stretches, does not count (tests/waiting.py)
    got = {}
    t = threading.Thread(target=lambda: got.setdefault("rc", viewer.main(["--host", host, "--duration", "1", "--K", "2",
                                                                          "--iterations", "1"])))
    t.start()
    waited = until_progress(lambda: not t.is_alive(), family(), cpu=120, hang=15)
    t.join()
    assert waited and got["rc"] == 2, waited
    err = capsys.readouterr().err
    assert f"--host {host}:" in err and len(err.strip().splitlines()) == 1


def test_a_host_others_can_reach_is_warned_and_ipv6_urls_are_bracketed(monkeypatch, capsys):
    def stop(**kwargs):
        raise ValueError("stopped before serving")

    monkeypatch.setattr(viewer.command, "DidacticViewer", stop)
    assert viewer.main(["--host", "0.0.0.0"]) == 2
    err = capsys.readouterr().err
    assert "--host 0.0.0.0 listens on every network interface" in err and "stopped before serving" in err
    assert exposure_warning("127.0.0.1") is None and exposure_warning("::1") is None
    assert "other machines" in exposure_warning("192.168.1.5")

    class Fake:
        def __init__(self, host):
            self.host = host

        def get_host(self):
            return self.host

        def get_port(self):
            return 8791

    assert server_url(Fake("::")) == "http://[::]:8791" and server_url(Fake("127.0.0.1")) == "http://127.0.0.1:8791"


def _tabs_leave_nothing(v, tabs: int = 12) -> None:
    """``tabs`` browser tabs come and go (the handshake, the scene, a camera, a GUI message; the last
    third drop their TCP connection without a close frame): once viser has torn each down (its
    disconnect callbacks run last), it lists no client and no handle of those clients is alive
    anywhere: in our viewers' callbacks, scene or GUI, or viser's (issue 31, item 13)."""
    import asyncio
    import gc
    import socket
    import weakref

    handles, left = [], []

    async def on_leave(client):  # awaited at the end of viser's teardown of the connection
        left.append(client.client_id)

    v.server.on_client_connect(lambda client: handles.append(weakref.ref(client)))
    v.server.on_client_disconnect(on_leave)
    origin = f"http://127.0.0.1:{v.port}"
    for k in range(tabs):
        c = ws(v.port, origin)
        join(c, v.server)
        send_value(c, v.speed_slider, float(v.speed_slider.value))
        if k < 2 * tabs // 3:
            c.close()
        else:
            c.socket.shutdown(socket.SHUT_RDWR)
            c.socket.close()
    assert until(lambda: len(handles) == tabs and len(left) == tabs and not v.server.get_clients())
    loop = v.server._websock_server._background_event_loop
    for _ in range(3):  # a few turns of viser's loop: the teardown coroutines return past the callback
        asyncio.run_coroutine_threadsafe(asyncio.sleep(0), loop).result()
        gc.collect()
        if all(ref() is None for ref in handles):
            break
    alive = sum(ref() is not None for ref in handles)
    assert alive == 0, f"{alive} of {tabs} disconnected clients' handles are still alive"


def test_the_didactic_viewer_keeps_nothing_of_a_client_that_left(didactic):
    _tabs_leave_nothing(didactic)
    assert didactic.run_count == 1  # the GUI messages set the speed it had: nothing started a run


def test_the_mujoco_viewer_keeps_nothing_of_a_client_that_left():
    from ppocma import Agent, preset
    from ppocma_viz.viewer import MujocoViewer

    config = preset("ppo-cma-m", iteration_budget=200, action_repeat=2, network="plain")
    v = MujocoViewer(Agent("InvertedPendulum-v5", config, seed=0), port=0, autoplay=True)
    try:
        _tabs_leave_nothing(v)
    finally:
        v.stop()
