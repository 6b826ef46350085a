"""The server layer that both viewers stand on: a viser server bound to a checked host, whose
websocket only the viewer's own pages may open, that turns a client's undecodable message into one
log line, and that starts and stops without viser's banner; and :func:`markdown_text`, through
which every string that reaches viser's markdown passes.
"""

from __future__ import annotations

import contextlib
import io
import re
import threading
from typing import Any, Callable

_ASCII_PUNCTUATION = re.compile(r"([!-/:-@\[-`{-~])")
_AUTOLINK_JOINTS = re.compile(r"(?i)(?<=www)(?=\.)|(?<=:)(?=//)|(?<=@)")
"""Where GitHub-flavoured markdown's literal autolinks (``www.``, ``http://``, ``a@b.c``) join."""
WORD_JOINER = "\u2060"
"""An invisible character of no width, which :func:`markdown_text` puts in each autolink joint."""


def markdown_text(text: Any) -> str:
    """``text`` as literal text inside viser's markdown, on one line.

    viser renders markdown with raw HTML allowed and GitHub's extensions (links, images, tables and
    literal autolinks), so a string from a client (a dropdown value echoed in a message) or from a
    file could put an iframe, a style, an image or a link into every open tab.  Every ASCII
    punctuation character is backslash-escaped (CommonMark allows that for each of them), so ``<``,
    ``&``, ``[``, ``*`` and ``|`` stay text; line breaks become spaces, so no text starts a block of
    its own.  Escapes do not stop the literal autolinks (remark-gfm finds them in the text after the
    escapes are read), so an invisible :data:`WORD_JOINER` goes between ``www`` and its dot, ``:``
    and ``//``, and after ``@``: the page shows the same characters, none of them a link.  Both
    viewers pass every string they put into markdown through here; only their own markup
    (``**bold**``, table rules) stays outside it."""
    text = _AUTOLINK_JOINTS.sub(WORD_JOINER, " ".join(str(text).split()))
    return _ASCII_PUNCTUATION.sub(r"\\\1", text)


@contextlib.contextmanager
def quiet_stdout():
    """viser prints a banner on construction and "Server stopped" when it stops, through rich's
    global console (which in a Jupyter kernel displays HTML instead of writing to stdout, so a
    redirect of stdout alone does not catch it); the viewer prints its own line with the real port.
    Silences both for the duration of the block."""
    import rich

    console = rich.get_console()
    was = console.quiet
    console.quiet = True
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        console.quiet = was


def stop_server(server) -> None:
    """Stop a viser server quietly: its last message comes from its own thread, so wait for that
    thread (up to 5 s) before the console speaks again."""
    with quiet_stdout():
        server.stop()
        thread = getattr(getattr(server, "_websock_server", None), "_server_thread", None)
        if thread is not None:
            thread.join(timeout=5.0)


class ServedViewer:
    """What both viewers share around their viser server: :meth:`stop` ends the viewer's own work
    (:meth:`stop_work`, each viewer's) and then the server if the viewer started it; a viewer is a
    context manager that stops on exit."""

    server: Any
    _own_server: bool

    def stop_work(self) -> None:
        """Stop what the viewer runs besides the server (training, playback)."""
        raise NotImplementedError

    def stop(self) -> None:
        """Stop the viewer's work and (if this viewer started it) the server."""
        self.stop_work()
        if self._own_server:
            stop_server(self.server)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


HOST_TIMEOUT = 5.0
"""Seconds to resolve ``--host`` before it is refused (viser itself would retry an unbindable host forever)."""
WILDCARD_HOSTS = ("0.0.0.0", "::", "")
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")


def check_host(host: str, timeout: float = HOST_TIMEOUT) -> None:
    """Raise ``ValueError`` naming ``host`` unless it resolves within ``timeout`` seconds to an address
    this machine can bind (an address of one of its interfaces, or a wildcard)."""
    import socket

    if not isinstance(host, str) or not host.strip():
        raise ValueError(f"host must be an address such as 127.0.0.1, got {host!r}")
    found: dict[str, Any] = {}

    def resolve() -> None:
        try:
            found["infos"] = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        except (OSError, UnicodeError) as exc:
            found["error"] = exc

    t = threading.Thread(target=resolve, name="ppocma-viewer-resolve", daemon=True)
    t.start()
    t.join(timeout)
    if t.is_alive():
        raise ValueError(f"--host {host}: did not resolve within {timeout:g} s; give an address of this machine "
                         "such as 127.0.0.1")
    if "error" in found:
        raise ValueError(f"--host {host}: cannot be resolved ({found['error']}); give an address of this machine "
                         "such as 127.0.0.1")
    errors = []
    for family, kind, proto, _, addr in found["infos"]:
        with socket.socket(family, kind, proto) as sock:
            try:
                sock.bind(addr[:1] + (0,) + tuple(addr[2:]))
                return
            except OSError as exc:
                errors.append(f"{addr[0]}: {exc.strerror or exc}")
    raise ValueError(f"--host {host}: cannot listen there ({'; '.join(errors)}); it is not an address of this "
                     "machine. Give one of its addresses, such as 127.0.0.1 (this machine only)")


def exposure_warning(host: str) -> str | None:
    """The warning for a host that other machines can reach, or None for a loopback address."""
    if host in WILDCARD_HOSTS:
        return (f"warning: --host {host} listens on every network interface: anyone who can reach this machine "
                "(its local network, or more) can open the viewer and start training runs in it; use "
                "127.0.0.1 to keep it to this machine")
    if _is_loopback(host):
        return None
    return (f"warning: --host {host} can be reached from other machines that reach that address; use 127.0.0.1 "
            "to keep the viewer to this machine")


def _is_loopback(host: str) -> bool:
    import ipaddress

    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def server_url(server: Any) -> str:
    """``http://HOST:PORT`` of a viser server, IPv6 hosts in brackets (``http://[::]:8080``)."""
    host = str(server.get_host())
    return f"http://[{host}]:{server.get_port()}" if ":" in host else f"http://{host}:{server.get_port()}"


def origin_allowed(origin: str, host: str, port: int) -> bool:
    """Whether a websocket ``Origin`` is a page of this viewer: http(s), this port, and a loopback
    name, the host the viewer was bound to, or (bound to a wildcard) this machine's name or an IP."""
    import ipaddress
    import socket
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(origin)
        o_host, o_port = (parts.hostname or ""), parts.port
    except ValueError:
        return False
    if parts.scheme not in ("http", "https") or not o_host:
        return False
    if (o_port or (443 if parts.scheme == "https" else 80)) != port:
        return False
    if _is_loopback(o_host) or o_host == host.strip("[]").lower():
        return True
    if host in WILDCARD_HOSTS:
        try:
            ipaddress.ip_address(o_host)
            return True
        except ValueError:
            return o_host in {socket.gethostname().lower(), socket.getfqdn().lower()}
    return False


_SERVE_LOCK = threading.Lock()


def _log(text: str) -> None:
    import sys

    print(f"ppocma-viz viewer: {text}", file=sys.stderr, flush=True)


def _guarded_serve(original: Callable, host: str) -> Callable:
    """``websockets.asyncio.server.serve`` with two guards around viser's handlers: a websocket whose
    ``Origin`` is not a page of this viewer is refused in the handshake (403, with a log line), and a
    client whose message cannot be decoded is dropped with one log line instead of a traceback."""
    import http

    def serve(handler, *args, process_request=None, **kwargs):
        def check(connection, request):
            if request.headers.get("Upgrade", "").lower() == "websocket":
                origin = request.headers.get("Origin")
                port = connection.local_address[1]
                if origin is not None and not origin_allowed(origin, host, port):
                    _log(f"refused a websocket from Origin {origin!r}: only pages served by this viewer "
                         f"(port {port}) may connect")
                    return connection.respond(http.HTTPStatus.FORBIDDEN, "Forbidden: foreign Origin\n")
            return process_request(connection, request) if process_request is not None else None

        async def guarded(connection):
            try:
                await handler(connection)
            except Exception as exc:  # a malformed message from the client: drop that client, keep serving
                _log(f"dropped a client after a malformed message ({type(exc).__name__}: "
                     f"{str(exc).splitlines()[0][:200] if str(exc) else ''})")

        return original(guarded, *args, process_request=check, **kwargs)

    return serve


def make_server(host: str = "127.0.0.1", port: int = 8080, label: str | None = None):
    """A viser server on ``host`` (loopback unless asked otherwise) and the first free port from
    ``port`` (viser moves on silently when a port is busy; ``server.get_port()`` is the real one).

    ``host`` is checked first (:func:`check_host`): one that does not resolve, or is not an
    address of this machine, raises ``ValueError`` within :data:`HOST_TIMEOUT` seconds.  Browsers
    send an ``Origin`` with every websocket; one that is not a page of this viewer is refused, so
    another page open in the browser cannot drive it (viser 1.1 has no hook for its handshake, so
    the guard wraps ``websockets.asyncio.server.serve`` while the server starts).
    """
    import viser
    import websockets.asyncio.server as ws_server

    if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
        raise ValueError(f"port must be an integer in 0..65535 (0 picks a free one), got {port!r}")
    if not isinstance(host, str) or not host:
        raise ValueError(f"host must be an address such as 127.0.0.1, got {host!r}")
    check_host(host)
    with _SERVE_LOCK:
        original = ws_server.serve
        ws_server.serve = _guarded_serve(original, host)
        try:
            with quiet_stdout():
                server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
        finally:
            ws_server.serve = original
    loop = getattr(getattr(server, "_websock_server", None), "_background_event_loop", None)
    if loop is not None:  # a GUI value viser cannot cast (a string for a slider): one line, not a traceback
        loop.call_soon_threadsafe(loop.set_exception_handler, _one_line_handler)
    return server


def _one_line_handler(loop: Any, context: dict) -> None:
    exc = context.get("exception")
    what = f"{type(exc).__name__}: {exc}" if exc is not None else context.get("message", "?")
    _log(f"ignored a client message that could not be applied ({' '.join(str(what).split())[:200]})")
