"""`camnet ui`'s two halves (docs/ui.md): the poller, which joins the network read-only over Zenoh and feeds a
`NetworkModel`, and the web server, which serves the page and pushes each new state to it by Server-Sent Events.

The poller asks every node's status the way `camnet calibrate status` does (`camnet.status.operator_session`
and `query_status`, every `interval_s`) and subscribes to the nodes' liveliness tokens, so a daemon that dies is
shown gone as soon as its token goes (~30 ms after the process; one lease on a partition), not at the next poll.

The server is the standard library's `ThreadingHTTPServer`: one thread per connection, each event stream waiting
on the model's condition. The page and plotly.js are files on this machine (camnet/ui/static/, the `plotly`
package's own plotly.min.js): nothing is fetched from the internet.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path

from camnet.errors import CamnetError
from camnet.ui.model import NetworkModel

log = logging.getLogger("camnet.ui")

STATIC_FILES = {"/": ("index.html", "text/html; charset=utf-8"),
                "/index.html": ("index.html", "text/html; charset=utf-8"),
                "/app.js": ("app.js", "text/javascript; charset=utf-8"),
                "/style.css": ("style.css", "text/css; charset=utf-8")}
KEEPALIVE_S = 10.0  # an SSE comment this often keeps proxies and the browser from dropping an idle stream


class PlotlyMissingError(CamnetError, FileNotFoundError):
    pass


def plotly_js_path() -> Path:
    """plotly.js as the `plotly` pip package ships it (package_data/plotly.min.js): served from this machine,
    never from a CDN."""
    try:
        import plotly
    except ModuleNotFoundError:
        raise PlotlyMissingError("camnet ui needs the `plotly` package for its bundled plotly.min.js; "
                                 "install camnet's requirements (bash scripts/setup.sh)") from None
    p = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
    if not p.is_file():
        raise PlotlyMissingError(f"the plotly package has no plotly.min.js (expected {p})")
    return p


def to_json_bytes(doc: dict) -> bytes:
    from camnet.daemon import _jsonable

    return json.dumps(_jsonable(doc), separators=(",", ":"), allow_nan=False).encode()


# ------------------------------------------------------------------------------------------------
# The poller
# ------------------------------------------------------------------------------------------------
class Poller:
    """Every node's status every `interval_s` into `model`, and the nodes' liveliness as it changes, on one
    operator session (a Zenoh client of `connect`). `start()` runs it on a thread; `close()` ends it and closes
    the session."""

    def __init__(self, model: NetworkModel, session, interval_s: float = 1.0, timeout_s: float = 2.0) -> None:
        from camnet.transport.zenoh_transport import KeySpace

        self.model, self.session = model, session
        self.interval_s, self.timeout_s = interval_s, timeout_s
        self.keys = KeySpace(model.network)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._live_sub = session.liveliness().declare_subscriber(self.keys.alive("*"), self._on_live, history=True)

    def _on_live(self, sample) -> None:
        import zenoh

        tail = str(sample.key_expr).rsplit("/", 1)[-1]
        if tail.isdigit():
            self.model.liveliness(int(tail), sample.kind == zenoh.SampleKind.PUT, time.monotonic())

    def poll_once(self) -> None:
        from camnet.status import query_status

        t0 = time.monotonic()
        snap = query_status(self.session, self.model.network, self.timeout_s)
        self.model.update(snap, t0, time.monotonic() - t0)

    def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self.poll_once()
            except Exception as e:  # a failed query is shown on the page; the next poll tries again
                log.warning("status query failed: %s", e)
                self.model.poll_failed(f"status query failed: {e}")
            self._stop.wait(max(0.05, self.interval_s - (time.monotonic() - t0)))

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="camnet-ui-poller", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.timeout_s + self.interval_s + 2.0)
        try:
            self._live_sub.undeclare()
        finally:
            self.session.close()


# ------------------------------------------------------------------------------------------------
# The web server
# ------------------------------------------------------------------------------------------------
class UiServer:
    """The page, its files and the event stream on `host:port` (port 0: a free one; `url` says which)."""

    def __init__(self, model: NetworkModel, host: str = "127.0.0.1", port: int = 0) -> None:
        self.model = model
        self.plotly_js = plotly_js_path()
        self._stop = threading.Event()
        self._cache: tuple[int, bytes] | None = None
        self._cache_lock = threading.Lock()
        handler = type("Handler", (_Handler,), {"ui": self})
        try:
            self.httpd = ThreadingHTTPServer((host, port), handler)
        except OSError as e:
            raise CamnetError(f"cannot listen on {host}:{port}: {e}", where="--port") from None
        self.httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{port}/"

    def update_bytes(self) -> tuple[int, bytes]:
        """The page's document at the model's version, made once per version whatever the number of pages."""
        with self._cache_lock:
            v = self.model.version
            if self._cache is None or self._cache[0] != v:
                self._cache = (v, to_json_bytes(self.model.page_doc(time.monotonic())))
            return self._cache

    def start(self) -> None:
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="camnet-ui-http", daemon=True)
        self._thread.start()

    def serve_forever(self) -> None:
        self.httpd.serve_forever(poll_interval=0.2)

    def close(self) -> None:
        self._stop.set()
        with self.model.changed:
            self.model.changed.notify_all()  # the event streams see the stop flag
        self.httpd.shutdown()
        self.httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5.0)


class _Handler(BaseHTTPRequestHandler):
    ui: UiServer
    protocol_version = "HTTP/1.1"

    def log_message(self, format, *args) -> None:
        log.debug("%s " + format, self.address_string(), *args)

    def _send(self, body: bytes, content_type: str, cache: bool = False) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "max-age=3600" if cache else "no-store")
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self) -> None:
        path = self.path.split("?", 1)[0]
        if path in STATIC_FILES:
            name, ctype = STATIC_FILES[path]
            self._send(resources.files("camnet.ui").joinpath("static", name).read_bytes(), ctype)
        elif path == "/plotly.min.js":
            self._send(self.ui.plotly_js.read_bytes(), "text/javascript; charset=utf-8", cache=True)
        elif path == "/state.json":
            self._send(to_json_bytes(self.ui.model.page_doc(time.monotonic(), with_history=True)),
                       "application/json")
        elif path == "/events":
            self._events()
        else:
            self.send_error(HTTPStatus.NOT_FOUND, "camnet ui serves /, /state.json and /events")

    def _events(self) -> None:
        """Server-Sent Events: the whole state with the σ history first, then each new version as it comes."""
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        model, ui = self.ui.model, self.ui
        try:
            full = model.page_doc(time.monotonic(), with_history=True)
            seen = full["version"]
            self._event("full", to_json_bytes(full))
            while not ui._stop.is_set():
                with model.changed:
                    model.changed.wait_for(lambda v=seen: model.version != v or ui._stop.is_set(),
                                           timeout=KEEPALIVE_S)
                if ui._stop.is_set():
                    return
                if model.version == seen:
                    self.wfile.write(b": keepalive\n\n")
                    self.wfile.flush()
                    continue
                seen, body = ui.update_bytes()
                self._event("update", body)
        except (BrokenPipeError, ConnectionResetError):
            return  # the page went away

    def _event(self, kind: str, body: bytes) -> None:
        # the push time goes in the event, so the page can tell how long the way from here to its drawing took
        stamp = f',"pushed_unix_ms":{time.time() * 1e3:.1f}}}'.encode()
        self.wfile.write(b"event: " + kind.encode() + b"\ndata: " + body[:-1] + stamp + b"\n\n")
        self.wfile.flush()


# ------------------------------------------------------------------------------------------------
# Both together (camnet ui, camnet demo --ui, the tests)
# ------------------------------------------------------------------------------------------------
class OperatorUi:
    """A running `camnet ui`: the poller on its thread, the web server on another. `close()` stops both and
    closes the Zenoh session."""

    def __init__(self, network: str, session, *, host: str = "127.0.0.1", port: int = 0, interval_s: float = 1.0,
                 timeout_s: float = 2.0, gone_after_s: float = 3.0, track_cameras: str | None = "ucr3") -> None:
        self.model = NetworkModel(network, gone_after_s=gone_after_s, track_cameras=track_cameras)
        try:
            self.server = UiServer(self.model, host, port)
        except BaseException:
            session.close()
            raise
        self.poller = Poller(self.model, session, interval_s, timeout_s)

    @property
    def url(self) -> str:
        return self.server.url

    def start(self) -> OperatorUi:
        self.poller.start()
        self.server.start()
        return self

    def close(self) -> None:
        try:
            self.server.close()
        finally:
            self.poller.close()
