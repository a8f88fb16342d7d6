"""The viewer's HTTP server: serves the page (``static/``, shipped in the package) and pushes updates.

Standard library only (``http.server.ThreadingHTTPServer``): one thread per connection, which is plenty
for the few pages a user opens, and nothing to install or download. A display thread asks the source for
one update per tick (at most ``rate_hz``, 10 by default) and hands the JSON to every open page through a
:class:`Hub`; each page's ``/api/stream`` connection (Server-Sent Events) is written by its own thread, so a
slow page only falls behind (and then gets a fresh snapshot), it never holds up the others or the source.

Endpoints: ``GET /`` (the page), ``GET /static/<file>``, ``GET /api/stream`` (SSE), ``GET /api/state`` (the
snapshot as JSON), ``GET /api/aircraft?acid=ID`` (one aircraft's state and last actions), ``POST /api/control``
(live: ``{"verb": "pause" | "resume" | "step" | "stack", ...}``; recording: ``{"play": ..., "speed": ...,
"seek": ...}``). The server listens on 127.0.0.1 only and answers only requests whose ``Host`` is that
address (or ``localhost``) and its port, so that another web site cannot drive it through the browser.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any, Protocol
from urllib.parse import parse_qs, urlsplit

log = logging.getLogger("sim_server.view")

MAX_RATE_HZ = 10.0
"""Display rate cap of the command line [updates per second]."""

STATIC_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                ".css": "text/css; charset=utf-8", ".svg": "image/svg+xml", ".png": "image/png"}
BACKLOG = 16
"""Updates a page may fall behind before it is resynchronised with a snapshot."""

KEEPALIVE_S = 10.0


class Source(Protocol):
    mode: str

    def start(self) -> None: ...
    def tick(self) -> dict[str, Any] | None: ...
    def snapshot(self) -> dict[str, Any]: ...
    def aircraft(self, acid: str) -> dict[str, Any] | None: ...
    def command(self, body: dict[str, Any]) -> dict[str, Any]: ...
    def close(self) -> None: ...


def _json(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_default)


def _default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON: {type(o).__name__}")


class Hub:
    """The latest updates, numbered; page threads wait for the next one."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._items: list[tuple[int, str]] = []
        self.seq = 0
        self.closed = False

    def publish(self, data: str) -> None:
        with self._cond:
            self.seq += 1
            self._items.append((self.seq, data))
            del self._items[:-BACKLOG]
            self._cond.notify_all()

    def since(self, seq: int, timeout: float) -> tuple[int, list[str] | None]:
        """(new seq, the updates after ``seq``); None when the page fell too far behind; [] on timeout."""
        with self._cond:
            if self.seq == seq and not self.closed:
                self._cond.wait(timeout)
            if self.seq == seq:
                return seq, []
            if not self._items or self._items[0][0] > seq + 1:
                return self.seq, None
            return self.seq, [d for s, d in self._items if s > seq]

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()


class ViewServer:
    """The page for one source on ``http://127.0.0.1:<port>/``."""

    def __init__(self, source: Source, *, port: int = 0, rate_hz: float = MAX_RATE_HZ, host: str = "127.0.0.1"
                 ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"display rate must be > 0 Hz, not {rate_hz}")
        self.source = source
        self.rate_hz = float(rate_hz)
        self.hub = Hub()
        self._stop = threading.Event()
        self._src_lock = threading.Lock()  # the source is ticked by one thread, read by the page threads
        self.httpd = ThreadingHTTPServer((host, int(port)), _Handler)
        self.httpd.daemon_threads = True
        self.httpd.view = self  # type: ignore[attr-defined]
        self.port = int(self.httpd.server_address[1])
        self.url = f"http://{host}:{self.port}/"
        self._threads: list[threading.Thread] = []
        self._serving = False
        self.ticks = 0
        self.tick_s = 0.0  # time spent in source.tick + JSON, summed

    def start(self) -> None:
        """Start the source, the display thread and the HTTP thread; return at once."""
        self.source.start()
        self._threads.append(threading.Thread(target=self._display, name="view-display", daemon=True))
        self._threads[-1].start()
        th = threading.Thread(target=self.httpd.serve_forever, name="view-http", daemon=True)
        th.start()
        self._threads.append(th)
        self._serving = True

    def _display(self) -> None:
        period = 1.0 / self.rate_hz
        nxt = time.monotonic()
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                with self._src_lock:
                    u = self.source.tick()
                if u:
                    self.hub.publish(_json(u))
            except Exception:  # a bad message or a bug in one tick must not stop the display
                log.exception("display tick failed")
            self.tick_s += time.perf_counter() - t0
            self.ticks += 1
            nxt += period
            now = time.monotonic()
            if nxt < now:
                nxt = now
            self._stop.wait(nxt - now)

    def snapshot_json(self) -> str:
        with self._src_lock:
            return _json(self.source.snapshot())

    def close(self) -> None:
        """Stop serving and close the source (its zenoh session)."""
        self._stop.set()
        self.hub.close()
        try:
            if self._serving:  # shutdown() waits for serve_forever: only when it runs
                self.httpd.shutdown()
        finally:
            self.httpd.server_close()
            for th in self._threads:
                th.join(timeout=5.0)
            self.source.close()


def _static(name: str) -> bytes | None:
    if "/" in name or "\\" in name or name.startswith("."):
        return None
    p = resources.files("sim_server.view").joinpath("static", name)
    try:
        return p.read_bytes()
    except (FileNotFoundError, IsADirectoryError, OSError):
        return None


class _Handler(BaseHTTPRequestHandler):
    server_version = "aamcm-view"
    protocol_version = "HTTP/1.1"

    @property
    def view(self) -> ViewServer:
        return self.server.view  # type: ignore[attr-defined]

    def log_message(self, fmt: str, *args: Any) -> None:
        log.debug("%s " + fmt, self.address_string(), *args)

    def _host_ok(self) -> bool:
        host = (self.headers.get("Host") or "").strip().lower()
        port = self.view.port
        return host in (f"127.0.0.1:{port}", f"localhost:{port}")

    def _send(self, status: int, body: bytes, ctype: str, extra: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def _send_json(self, status: int, obj: Any) -> None:
        self._send(status, _json(obj).encode(), "application/json")

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        if not self._host_ok():
            self._send_json(HTTPStatus.FORBIDDEN, {"ok": False, "error": "bad Host header"})
            return
        url = urlsplit(self.path)
        path = url.path
        if path in ("/", "/index.html"):
            body = _static("index.html")
            self._send(HTTPStatus.OK, body or b"", STATIC_TYPES[".html"])
        elif path.startswith("/static/"):
            name = path[len("/static/"):]
            body = _static(name)
            ext = name[name.rfind("."):] if "." in name else ""
            if body is None or ext not in STATIC_TYPES:
                self._send_json(HTTPStatus.NOT_FOUND, {"ok": False, "error": f"no such file {name!r}"})
            else:
                self._send(HTTPStatus.OK, body, STATIC_TYPES[ext])
        elif path == "/api/stream":
            self._stream()
        elif path == "/api/state":
            self._send(HTTPStatus.OK, self.view.snapshot_json().encode(), "application/json")
        elif path == "/api/aircraft":
            acid = (parse_qs(url.query).get("acid") or [""])[0]
            with self.view._src_lock:
                d = self.view.source.aircraft(acid)
            if d is None:
                self._send_json(HTTPStatus.NOT_FOUND, {"ok": False, "error": f"aircraft {acid!r} is not in the frame"})
            else:
                self._send_json(HTTPStatus.OK, {"ok": True, "aircraft": d})
        else:
            self._send_json(HTTPStatus.NOT_FOUND, {"ok": False, "error": f"no such path {path!r}"})

    def do_POST(self) -> None:  # noqa: N802
        if not self._host_ok():
            self._send_json(HTTPStatus.FORBIDDEN, {"ok": False, "error": "bad Host header"})
            return
        if urlsplit(self.path).path != "/api/control":
            self._send_json(HTTPStatus.NOT_FOUND, {"ok": False, "error": "no such path"})
            return
        try:
            n = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            n = -1
        if not 0 < n <= 4096:
            self._send_json(HTTPStatus.BAD_REQUEST, {"ok": False, "error": "a JSON body of at most 4 KiB expected"})
            return
        try:
            body = json.loads(self.rfile.read(n))
        except (ValueError, UnicodeDecodeError):
            self._send_json(HTTPStatus.BAD_REQUEST, {"ok": False, "error": "body is not JSON"})
            return
        if not isinstance(body, dict):
            self._send_json(HTTPStatus.BAD_REQUEST, {"ok": False, "error": "body must be a JSON object"})
            return
        # a live control verb waits for the sim's reply: not under the source lock (the display goes on)
        src = self.view.source
        if src.mode == "live":
            rep = src.command(body)
        else:
            with self.view._src_lock:
                rep = src.command(body)
        self._send_json(HTTPStatus.OK if rep.get("ok") else HTTPStatus.CONFLICT, rep)

    def _stream(self) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        hub = self.view.hub
        seq = hub.seq
        try:
            self._event(self.view.snapshot_json())
            while not hub.closed:
                seq, items = hub.since(seq, KEEPALIVE_S)
                if items is None:  # fell behind: start again from the whole state
                    self._event(self.view.snapshot_json())
                elif items:
                    for d in items:
                        self._event(d)
                else:
                    self.wfile.write(b": keepalive\n\n")
                    self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, ConnectionAbortedError, OSError):
            return

    def _event(self, data: str) -> None:
        self.wfile.write(b"data: " + data.encode() + b"\n\n")
        self.wfile.flush()
