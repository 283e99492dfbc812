"""The viewer's web server: aiohttp's low-level HTTP server, on an event loop in a thread of its own, serving one
page and its maps, and telling the open pages when a map changes.

Only these paths exist, each matched exactly on the path as sent (no file-system lookup happens per request, so
no path can escape the static folder, and no percent-encoding reaches another name): ``/`` (the page),
``/static/NAME`` for the files of ``viewer/static`` read once at start, ``/api/meta.json`` (layers, statistics,
colour tables, defaults, each layer's version), ``/api/layer/N.bin`` (the wire form of layer ``N``, see
:mod:`rescuemap.viewer.layers`) and ``/api/layer/N/window.bin?box=X0,X1,Y0,Y1,Z0,Z1&mode=inside|outside`` (the
voxels of the whole map the window keeps, decimated under the budget:
:func:`~rescuemap.viewer.view_state.window_detail`; a malformed query is 400); with an analysis
(:mod:`rescuemap.viewer.overlays`), ``/api/analysis.json`` and ``/api/analysis/KIND.bin`` for its layers of
cells; ``/api/live``, a WebSocket on which the server says ``{"type": "hello", "versions": [...]}`` and then
``{"type": "layer", "index": N, "version": V}`` each time :meth:`ViewerServer.replace_layer` changes a layer
(the page then fetches it and redraws in place). Anything else is 404; methods other than GET and HEAD are 405.

Requests whose ``Host`` header names anything but this server's loopback address and port are refused with
403 (this defeats DNS rebinding: a page from a foreign site cannot read the map through a name that resolves
to 127.0.0.1); a request with two Host headers is 400; a WebSocket whose ``Origin`` is another site's, 403.
The server binds 127.0.0.1 by default; binding any non-loopback address raises
:class:`~rescuemap.errors.ConfigError` unless ``allow_remote=True`` (the CLI prints a warning then). With
``allow_remote``, Host headers that are an IP literal, this machine's host name or the bound host are also
accepted, with the server's port.

Limits, so that no client can tie the server up (issue 16): a connection that has not sent a complete request
within ``timeout_s`` (10 s) of opening or of its last response is closed (a slowloris), and so is one whose
response makes no progress for ``timeout_s`` (a client that stops reading); at most ``max_connections`` (64)
connections are open, a new one beyond them closing the one idle the longest (so connections held open without
a request cannot lock a real client out), or itself closed when every one has a request in flight; at most
:data:`MAX_LIVE_SOCKETS` live pages. One thread serves every connection. A client that goes away mid-response
ends it quietly (a debug log line); every answer, the HTTP parser's own 400s included, carries the security
headers. The standard library's ``http.server`` (a thread per connection, no timeouts) served before;
``aiohttp`` was chosen over ``uvicorn`` + ``starlette`` because it was already locked for the live stream and
gives timeouts, WebSockets and a low-level server in one package; the 5 M voxel page opens as fast (README).
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import json
import logging
import socket
import threading
import time
from collections.abc import Coroutine, Sequence
from http import HTTPStatus
from importlib import resources
from typing import Any
from urllib.parse import parse_qs

import numpy as np
from aiohttp import web
from aiohttp.web import BaseRequest
from numpy.typing import NDArray

from rescuemap import __version__
from rescuemap.checks import check_int, check_range
from rescuemap.errors import ConfigError, RequestError
from rescuemap.viewer.colours import schemes_json
from rescuemap.viewer.layers import DEFAULT_POINT_BUDGET, MapLayer, decimate, encode_layer, layer_stats
from rescuemap.viewer.overlays import KINDS, AnalysisOverlay
from rescuemap.viewer.view_state import ViewState, window_detail

__all__ = [
    "DEFAULT_MAX_CONNECTIONS",
    "DEFAULT_TIMEOUT_S",
    "MAX_LIVE_SOCKETS",
    "STATIC_TYPES",
    "ViewerServer",
    "build_meta",
    "is_loopback",
]

log = logging.getLogger(__name__)
#: aiohttp's own log (a bad request is an error there, with its traceback): see _quiet_http_log.
_http_log = logging.getLogger(f"{__name__}.http")

#: Content types of the files served from ``viewer/static`` (other files there are not served).
STATIC_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".txt": "text/plain; charset=utf-8",
    ".png": "image/png",
}
_SECURITY_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-store",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
    "Cross-Origin-Resource-Policy": "same-origin",
    "Content-Security-Policy": (
        "default-src 'self'; img-src 'self' data: blob:; style-src 'self'; script-src 'self'; "
        "connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'"
    ),
}


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an IP literal, IPv6 with or without brackets) is a loopback address."""
    h = host.strip("[]")
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def _load_static() -> dict[str, tuple[bytes, str]]:
    table: dict[str, tuple[bytes, str]] = {}
    folder = resources.files("rescuemap.viewer").joinpath("static")
    for entry in folder.iterdir():
        name = entry.name
        suffix = name[name.rfind(".") :] if "." in name else ""
        if entry.is_file() and suffix in STATIC_TYPES and not name.startswith("."):
            table[name] = (entry.read_bytes(), STATIC_TYPES[suffix])
    if "index.html" not in table:
        raise ConfigError("the viewer's static folder lacks index.html (broken installation)")
    return table


def build_meta(
    layers: Sequence[MapLayer], sent: Sequence[int], budget: int, defaults: ViewState, *, analysis: bool = False
) -> dict[str, Any]:
    """The page's ``/api/meta.json``: per layer name, method, resolution, counts, statistics, positions; and
    whether an analysis is served."""
    out = []
    for i, (layer, m) in enumerate(zip(layers, sent, strict=True)):
        stats = layer_stats(layer)
        out.append(
            {
                "index": i,
                "name": layer.name,
                "method": layer.method,
                "resolution_m": layer.resolution_m,
                "sent": m,
                "decimated": m < len(layer),
                "positions": [p.to_json() for p in layer.positions],
                **stats,
            }
        )
    return {
        "version": __version__,
        "budget": budget,
        "decimation": "seeded subset (PCG64, seed 0) of `budget` voxels, in map order",
        "layers": out,
        "analysis": analysis,
        "colours": schemes_json(),
        "defaults": {
            "scheme": defaults.scheme,
            "accessible": defaults.accessible,
            "pmin": defaults.p_min,
            "pmax": defaults.p_max,
            "box": list(defaults.box) if defaults.box is not None else None,
            "boxmode": defaults.box_mode,
            "view": defaults.view,
            "layout": defaults.layout,
        },
    }


#: A connection that has sent no complete request for this long, since it opened or since its last response, is
#: closed (a slowloris holds connections open by sending a request a byte at a time); so is one whose response
#: makes no progress for this long (a client that stops reading).
DEFAULT_TIMEOUT_S = 10.0
#: Connections served at once; a new one beyond them closes the one idle the longest (or, if every one has a
#: request in flight, is itself closed). A browser opens about six per page.
DEFAULT_MAX_CONNECTIONS = 64
#: Live WebSockets (``/api/live``) at once; more are answered 503.
MAX_LIVE_SOCKETS = 16
#: A response is written in pieces of this many bytes, each within the timeout.
_CHUNK = 1 << 20
_LIVE_PATH = "/api/live"


def _headers(ctype: str) -> dict[str, str]:
    return {"Content-Type": ctype, "Server": f"rescuemap-viewer/{__version__}", **_SECURITY_HEADERS}


def _text_response(status: int, message: str) -> web.Response:
    body = f"{status} {message}\n".encode()
    return web.Response(status=status, body=body, headers=_headers("text/plain; charset=utf-8"))


class _Connection(web.RequestHandler):
    """aiohttp's connection handler, whose error answers (a malformed request, a duplicate Host header: the HTTP
    parser's 400s) carry the security headers and log at debug level only: a bad client is no traceback. A 500
    is a fault of ours, logged as an error with its traceback."""

    #: Requests in flight on this connection (the server counts them), and when it was last idle.
    in_flight: int
    idle_since: float

    def handle_error(
        self, request: BaseRequest, status: int = 500, exc: BaseException | None = None, message: str | None = None
    ) -> web.StreamResponse:
        level = logging.ERROR if status >= 500 and not isinstance(exc, ConnectionError) else logging.DEBUG
        log.log(level, "request from %s failed with %d: %s", request.remote, status, message or exc, exc_info=exc)
        if request.writer.output_size > 0:  # the answer had begun: nothing left to do but close
            raise ConnectionError("the response had begun")
        # What the parser objected to ("Duplicate 'Host' header found."); an error of ours (500) says no more.
        detail = getattr(exc, "message", None) if status < 500 else None
        text = HTTPStatus(status).phrase + (f": {detail}" if isinstance(detail, str) and detail else "")
        resp = _text_response(status, text[:200])
        resp.force_close()
        return resp


class _Refused(asyncio.Protocol):
    """A connection beyond the cap when every one has a request in flight: closed at once."""

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        transport.close()


class ViewerServer:
    """Serve ``layers`` on ``http://host:port/`` (port 0: an ephemeral one); a context manager.

    ``budget`` is the point budget per layer (see :mod:`rescuemap.viewer.layers`); ``defaults`` the setting
    the page opens with (URL parameters override it); ``analysis`` an analysis to draw over the maps;
    ``timeout_s`` and ``max_connections`` the limits of the module docstring. :meth:`replace_layer` changes a
    layer while the server runs (from any thread), and the open pages redraw it in place.

    Raises:
        ConfigError: there are no layers or more than two, ``port``, ``budget``, ``timeout_s`` or
            ``max_connections`` is out of range, ``host`` is not a loopback address and ``allow_remote`` is not
            set, the address cannot be bound, or the installation lacks the page.
    """

    def __init__(
        self,
        layers: Sequence[MapLayer],
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        allow_remote: bool = False,
        budget: int = DEFAULT_POINT_BUDGET,
        defaults: ViewState | None = None,
        analysis: AnalysisOverlay | None = None,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        max_connections: int = DEFAULT_MAX_CONNECTIONS,
    ) -> None:
        if not layers:
            raise ConfigError("the viewer needs at least one map")
        if len(layers) > 2:
            raise ConfigError(f"the viewer shows one or two maps, got {len(layers)}")
        check_int("port", port, 0, 65535)
        check_int("budget", budget, 1, 2**32 - 1)
        self.timeout_s = check_range("timeout_s", timeout_s, 0.05, 3600.0)
        self.max_connections = check_int("max_connections", max_connections, 1, 10_000)
        if not is_loopback(host) and not allow_remote:
            raise ConfigError(
                f"host {host!r} is not a loopback address; binding it needs allow_remote (--allow-remote)"
            )
        self.budget = budget
        self._defaults = defaults or ViewState()
        self._static = _load_static()
        self._lock = threading.Lock()
        self.layers: tuple[MapLayer, ...] = ()
        self._payloads: list[bytes] = []
        self._sent: list[int] = []
        self._versions: list[int] = []
        for layer in layers:
            self._check_layer(layer)
            payload, sent = self._encode(layer)
            self.layers += (layer,)
            self._payloads.append(payload)
            self._sent.append(sent)
            self._versions.append(0)
        self.analysis = analysis
        self._meta = self._encode_meta()
        self._analysis: dict[str, tuple[bytes, str]] = {}
        if analysis is not None:
            self._analysis["/api/analysis.json"] = (
                json.dumps(analysis.to_json(), allow_nan=False).encode(),
                "application/json",
            )
            for kind in KINDS:
                pos, val = analysis.cells[kind]
                body = encode_layer(pos, val, int(val.shape[0]))
                self._analysis[f"/api/analysis/{kind}.bin"] = (body, "application/octet-stream")
        self.host = host.strip("[]")
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            sock.bind((self.host, port))
            sock.listen(128)
        except OSError as err:
            sock.close()
            raise ConfigError(f"cannot listen on {host}:{port}: {err.strerror or err}") from err
        sock.setblocking(False)
        self._sock: socket.socket | None = sock
        self.port = int(sock.getsockname()[1])
        self.remote = not is_loopback(host)
        self._allowed = {f"{h}:{self.port}" for h in ("127.0.0.1", "localhost", "[::1]")}
        if self.remote:
            self._allowed.add(f"{socket.gethostname().lower()}:{self.port}")
            self._allowed.add(f"{_bracket(self.host)}:{self.port}")
        self._window_cache: dict[tuple[int, tuple[float, ...], str], bytes] = {}
        self._positions32: dict[int, NDArray[np.float32]] = {}
        # The event loop's side, made in its own thread (_serve).
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping: asyncio.Event | None = None
        self._sockets: set[web.WebSocketResponse] = set()
        self._tasks: set[asyncio.Task[None]] = set()

    # -- the layers ----------------------------------------------------------------------------------------

    @staticmethod
    def _check_layer(layer: object) -> None:
        if not isinstance(layer, MapLayer):
            raise ConfigError(f"a viewer layer must be a MapLayer, got {type(layer).__name__}")

    def _encode(self, layer: MapLayer) -> tuple[bytes, int]:
        pos, prob = decimate(layer, self.budget)
        return encode_layer(pos, prob, len(layer)), int(prob.shape[0])

    def _encode_meta(self) -> bytes:
        meta = build_meta(self.layers, self._sent, self.budget, self._defaults, analysis=self.analysis is not None)
        meta["versions"] = list(self._versions)
        return json.dumps(meta, allow_nan=False).encode()

    def replace_layer(self, index: int, layer: MapLayer) -> None:
        """Serve ``layer`` as layer ``index`` from now on, and tell the open pages (over ``/api/live``), which
        fetch and draw it in place, keeping their camera. Callable from any thread; the layer may be empty.

        Raises:
            ConfigError: ``index`` is not that of a served layer, or ``layer`` is not a :class:`MapLayer`.
        """
        check_int("index", index, 0, len(self.layers) - 1)
        self._check_layer(layer)
        payload, sent = self._encode(layer)  # the heavy part, outside the lock
        with self._lock:
            layers = list(self.layers)
            layers[index] = layer
            self.layers = tuple(layers)
            self._payloads[index] = payload
            self._sent[index] = sent
            self._versions[index] += 1
            version = self._versions[index]
            self._meta = self._encode_meta()
            self._positions32.pop(index, None)
            for key in [k for k in self._window_cache if k[0] == index]:
                del self._window_cache[key]
        loop = self._loop
        if loop is not None and not loop.is_closed():
            message = {"type": "layer", "index": index, "version": version}
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile: no page is left to tell
                loop.call_soon_threadsafe(self._spawn, self._broadcast(message))

    @property
    def live_pages(self) -> int:
        """Pages connected to ``/api/live`` now (those :meth:`replace_layer` tells)."""
        return len(self._sockets)

    # -- requests ------------------------------------------------------------------------------------------

    @property
    def url(self) -> str:
        """The page's address, e.g. ``http://127.0.0.1:8765/``."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "::") else _bracket(self.host)
        return f"http://{host}:{self.port}/"

    def host_allowed(self, host_header: str) -> bool:
        """Whether a request's ``Host`` header names this server (see the module docstring)."""
        h = host_header.strip().lower()
        if h in self._allowed:
            return True
        if not self.remote:
            return False
        name, _, port = h.rpartition(":")
        if port != str(self.port):
            return False
        try:
            ipaddress.ip_address(name.strip("[]"))
        except ValueError:
            return False
        return True

    def resolve(self, path: str, query: str = "") -> tuple[bytes, str] | None:
        """The body and content type served at ``path``, or ``None`` (404).

        Raises:
            RequestError: a malformed window query (the server answers 400 with its message).
        """
        if path in ("/", "/index.html"):
            return self._static["index.html"]
        if path == "/api/meta.json":
            return self._meta, "application/json"
        if path in self._analysis:
            return self._analysis[path]
        if path.startswith("/static/"):
            return self._static.get(path[len("/static/") :])
        if path.startswith("/api/layer/") and path.endswith("/window.bin"):
            num = path[len("/api/layer/") : -len("/window.bin")]
            if num.isascii() and num.isdigit() and int(num) < len(self._payloads):
                return self._window(int(num), query), "application/octet-stream"
            return None
        if path.startswith("/api/layer/") and path.endswith(".bin"):
            num = path[len("/api/layer/") : -len(".bin")]
            if num.isascii() and num.isdigit() and int(num) < len(self._payloads):
                return self._payloads[int(num)], "application/octet-stream"
        return None

    def _window(self, index: int, query: str) -> bytes:
        fields = parse_qs(query, keep_blank_values=True)
        box_text = fields.get("box", [""])
        mode = fields.get("mode", ["inside"])
        if len(box_text) != 1 or len(mode) != 1:
            raise RequestError("window query needs one box and at most one mode")
        parts = box_text[0].split(",")
        try:
            numbers = [float(v) for v in parts] if len(parts) == 6 else []
        except ValueError:
            numbers = []
        if len(numbers) != 6:
            raise RequestError(f"box must be 6 comma-separated numbers, got {box_text[0][:80]!r}")
        box = (numbers[0], numbers[1], numbers[2], numbers[3], numbers[4], numbers[5])
        try:
            state = ViewState(box=box, box_mode=mode[0])  # validates: finite, min <= max, a known mode
        except ConfigError as err:
            raise RequestError(str(err)) from err
        key = (index, box, state.box_mode)
        with self._lock:
            cached = self._window_cache.get(key)
            if cached is not None:
                return cached
            layer = self.layers[index]
            if index not in self._positions32:
                self._positions32[index] = layer.centers.astype(np.float32)
            pos32 = self._positions32[index]
        pos, prob, selected = window_detail(layer, box, state.box_mode, self.budget, pos32)
        body = encode_layer(pos, prob, selected)
        with self._lock:
            if self.layers[index] is layer:  # not replaced meanwhile
                self._window_cache[key] = body
            while len(self._window_cache) > 4:
                self._window_cache.pop(next(iter(self._window_cache)))
        return body

    async def _handle(self, request: BaseRequest) -> web.StreamResponse:
        conn = request.protocol
        if isinstance(conn, _Connection):
            conn.in_flight += 1
        try:
            return await self._answer(request)
        finally:
            if isinstance(conn, _Connection):
                conn.in_flight -= 1
                conn.idle_since = time.monotonic()

    async def _answer(self, request: BaseRequest) -> web.StreamResponse:
        head = request.method == "HEAD"
        if request.method not in ("GET", "HEAD"):
            resp = _text_response(HTTPStatus.METHOD_NOT_ALLOWED, "only GET and HEAD")
            resp.headers["Allow"] = "GET, HEAD"
            resp.force_close()
            return resp
        hosts = request.headers.getall("Host", [])
        if len(hosts) > 1:  # the parser refuses it already; this holds whatever parser runs
            return _text_response(HTTPStatus.BAD_REQUEST, "more than one Host header")
        if not hosts or not self.host_allowed(hosts[0]):
            return _text_response(HTTPStatus.FORBIDDEN, "foreign Host header refused")
        # The path as sent, undecoded: only exact names match, so no encoding can reach another file.
        path, _, query = request.raw_path.partition("?")
        if path == _LIVE_PATH:
            return await self._live(request)
        try:
            found = self.resolve(path, query)
        except RequestError as err:
            return _text_response(HTTPStatus.BAD_REQUEST, str(err))
        if found is None:
            return _text_response(HTTPStatus.NOT_FOUND, "not found")
        return await self._send(request, found[0], found[1], head=head)

    async def _send(self, request: BaseRequest, body: bytes, ctype: str, *, head: bool) -> web.StreamResponse:
        """Write ``body`` piece by piece, each piece within the timeout; a client that goes away or stops reading
        ends the response quietly (its connection closed)."""
        resp = web.StreamResponse(status=200, headers=_headers(ctype))
        resp.content_length = len(body)
        try:
            await asyncio.wait_for(resp.prepare(request), self.timeout_s)
            if not head:
                view = memoryview(body)
                for k in range(0, len(body), _CHUNK):
                    await asyncio.wait_for(resp.write(view[k : k + _CHUNK]), self.timeout_s)
            await asyncio.wait_for(resp.write_eof(), self.timeout_s)
        except (ConnectionError, TimeoutError) as err:
            log.debug("response to %s abandoned: %r", request.remote, err)
            resp.force_close()
            if request.transport is not None:
                request.transport.close()
        return resp

    async def _live(self, request: BaseRequest) -> web.StreamResponse:
        origin = request.headers.get("Origin")
        # A page of another site may open a WebSocket to us (its Host is ours): only our own pages may.
        if origin is not None and not (origin.startswith("http://") and self.host_allowed(origin[len("http://") :])):
            return _text_response(HTTPStatus.FORBIDDEN, "foreign Origin refused")
        if len(self._sockets) >= MAX_LIVE_SOCKETS:
            return _text_response(HTTPStatus.SERVICE_UNAVAILABLE, f"at most {MAX_LIVE_SOCKETS} live pages")
        ws = web.WebSocketResponse(heartbeat=max(self.timeout_s, 1.0), max_msg_size=4096)
        ws.headers.update(_SECURITY_HEADERS)
        if not ws.can_prepare(request).ok:
            return _text_response(HTTPStatus.BAD_REQUEST, f"{_LIVE_PATH} is a WebSocket: an upgrade is needed")
        try:
            await ws.prepare(request)
            self._sockets.add(ws)
            with self._lock:
                versions = list(self._versions)
            await ws.send_json({"type": "hello", "versions": versions})
            async for _ in ws:  # the page sends nothing we use; this waits until it goes
                pass
        except ConnectionError:
            log.debug("live page %s went away", request.remote)
        finally:
            self._sockets.discard(ws)
        return ws

    async def _broadcast(self, message: dict[str, Any]) -> None:
        async def tell(ws: web.WebSocketResponse) -> None:
            try:
                await asyncio.wait_for(ws.send_json(message), self.timeout_s)
            except (ConnectionError, TimeoutError, RuntimeError) as err:  # a page going away: it reloads anyway
                log.debug("could not tell a live page: %r", err)

        await asyncio.gather(*(tell(ws) for ws in list(self._sockets)))  # a stuck page delays no other

    def _spawn(self, coro: Coroutine[Any, Any, None]) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    # -- connections ---------------------------------------------------------------------------------------

    def _admit(self, manager: web.Server) -> asyncio.BaseProtocol:
        """The protocol of a new connection, within the cap: beyond it, the longest idle one is closed to make
        room; with none idle, the new one is refused."""
        open_now = [c for c in manager.connections if isinstance(c, _Connection)]
        if len(open_now) >= self.max_connections:
            idle = [c for c in open_now if c.in_flight == 0]
            if not idle:
                return _Refused()
            min(idle, key=lambda c: c.idle_since).force_close()
        conn = _Connection(
            manager, loop=asyncio.get_running_loop(), keepalive_timeout=self.timeout_s, logger=_http_log,
            access_log=_http_log,
        )  # fmt: skip
        conn.in_flight = 0
        conn.idle_since = time.monotonic()
        return conn

    async def _serve(self, ready: threading.Event) -> None:
        loop = asyncio.get_running_loop()
        self._loop = loop
        self._stopping = asyncio.Event()
        manager = web.Server(self._handle)
        sock, self._sock = self._sock, None
        if sock is None:
            ready.set()
            raise ConfigError("this viewer server was stopped; make a new one")
        server = await loop.create_server(lambda: self._admit(manager), sock=sock)
        ready.set()
        try:
            await self._stopping.wait()
        finally:
            server.close()
            for ws in list(self._sockets):
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(ws.close(), 1.0)
            await manager.shutdown(1.0)

    def _run(self, ready: threading.Event) -> None:
        _quiet_http_log()
        loop = asyncio.new_event_loop()
        task = loop.create_task(self._serve(ready))
        try:
            loop.run_until_complete(task)
        except BaseException:  # KeyboardInterrupt in serve_forever: close what is open, then let it go on
            if self._stopping is not None:
                self._stopping.set()
            with contextlib.suppress(BaseException):
                loop.run_until_complete(task)
            raise
        finally:
            # Whatever is still running (a broadcast, a connection's task) ends here, not as a warning at exit.
            pending = asyncio.all_tasks(loop)
            for t in pending:
                t.cancel()
            with contextlib.suppress(Exception):
                loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
                loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()

    def start(self) -> ViewerServer:
        """Serve from an event loop in a background thread; returns ``self`` once it accepts connections.

        Raises:
            ConfigError: the server was stopped (make a new one).
        """
        if self._thread is None and self._sock is None:
            raise ConfigError("this viewer server was stopped; make a new one")
        if self._thread is None:
            ready = threading.Event()
            self._thread = threading.Thread(target=self._run, args=(ready,), name="rescuemap-viewer", daemon=True)
            self._thread.start()
            ready.wait(30)
        return self

    def serve_forever(self) -> None:
        """Serve in this thread until :meth:`stop` is called from another thread or KeyboardInterrupt."""
        self._run(threading.Event())

    def stop(self) -> None:
        """Stop serving and close the socket."""
        loop, stopping = self._loop, self._stopping
        if loop is not None and stopping is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(stopping.set)
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> ViewerServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _quiet_http_log() -> None:
    """aiohttp logs a bad request as an error with its traceback: kept to our logger, shown only where the
    application configures logging, never by Python's last-resort handler on the terminal."""
    if not _http_log.handlers:
        _http_log.addHandler(logging.NullHandler())


def _bracket(host: str) -> str:
    return f"[{host}]" if ":" in host else host
