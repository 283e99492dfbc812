"""The viewer's web server: the standard library's ``ThreadingHTTPServer`` serving one page and its maps.

Only these paths exist, each matched exactly (no file-system lookup happens per request, so no path can
escape the static folder): ``/`` (the page), ``/static/NAME`` for the files of ``viewer/static`` read once
at start, ``/api/meta.json`` (layers, statistics, colour tables, defaults), ``/api/layer/N.bin`` (the
wire form of layer ``N``, see :mod:`rescuemap.viewer.layers`) and ``/api/layer/N/window.bin?box=X0,X1,Y0,
Y1,Z0,Z1&mode=inside|outside`` (the voxels of the whole map the window keeps, decimated under the budget:
:func:`~rescuemap.viewer.view_state.window_detail`; a malformed query is 400); with an analysis
(:mod:`rescuemap.viewer.overlays`), ``/api/analysis.json`` and ``/api/analysis/KIND.bin`` for its layers of
cells. Anything else is 404; methods other than GET and HEAD are 405.

Requests whose ``Host`` header names anything but this server's loopback address and port are refused with
403 (this defeats DNS rebinding: a page from a foreign site cannot read the map through a name that resolves
to 127.0.0.1). The server binds 127.0.0.1 by default; binding any non-loopback address raises
:class:`~rescuemap.errors.ConfigError` unless ``allow_remote=True`` (the CLI prints a warning then). With
``allow_remote``, Host headers that are an IP literal, this machine's host name or the bound host are also
accepted, with the server's port.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import socket
import threading
from collections.abc import Sequence
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import parse_qs, urlsplit

import numpy as np
from numpy.typing import NDArray

from rescuemap import __version__
from rescuemap.checks import check_int
from rescuemap.errors import ConfigError, RequestError
from rescuemap.viewer.colours import schemes_json
from rescuemap.viewer.layers import DEFAULT_POINT_BUDGET, MapLayer, decimate, encode_layer, layer_stats
from rescuemap.viewer.overlays import KINDS, AnalysisOverlay
from rescuemap.viewer.view_state import ViewState, window_detail

__all__ = ["STATIC_TYPES", "ViewerServer", "build_meta", "is_loopback"]

log = logging.getLogger(__name__)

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


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = False
    viewer: ViewerServer


class _Server6(_Server):
    address_family = socket.AF_INET6


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    protocol_version = "HTTP/1.1"
    server_version = f"rescuemap-viewer/{__version__}"
    sys_version = ""

    def log_message(self, format: str, *args: Any) -> None:
        log.debug("%s %s", self.address_string(), format % args)

    def _send(self, status: HTTPStatus, body: bytes, ctype: str, *, head: bool = False) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        for k, v in _SECURITY_HEADERS.items():
            self.send_header(k, v)
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def _error(self, status: HTTPStatus, message: str, *, head: bool = False) -> None:
        self._send(status, f"{status.value} {message}\n".encode(), "text/plain; charset=utf-8", head=head)

    def _get(self, head: bool) -> None:
        viewer = self.server.viewer
        host = self.headers.get("Host")
        if host is None or not viewer.host_allowed(host):
            self._error(HTTPStatus.FORBIDDEN, "foreign Host header refused", head=head)
            return
        url = urlsplit(self.path)
        try:
            found = viewer.resolve(url.path, url.query)
        except RequestError as err:
            self._error(HTTPStatus.BAD_REQUEST, str(err), head=head)
            return
        if found is None:
            self._error(HTTPStatus.NOT_FOUND, "not found", head=head)
            return
        self._send(HTTPStatus.OK, found[0], found[1], head=head)

    def do_GET(self) -> None:
        self._get(head=False)

    def do_HEAD(self) -> None:
        self._get(head=True)

    def _refuse(self) -> None:
        self.close_connection = True
        self._error(HTTPStatus.METHOD_NOT_ALLOWED, "only GET and HEAD")

    def do_POST(self) -> None:
        self._refuse()

    def do_PUT(self) -> None:
        self._refuse()

    def do_DELETE(self) -> None:
        self._refuse()

    def do_PATCH(self) -> None:
        self._refuse()

    def do_OPTIONS(self) -> None:
        self._refuse()


class ViewerServer:
    """Serve ``layers`` on ``http://host:port/`` (port 0: an ephemeral one); a context manager.

    ``budget`` is the point budget per layer (see :mod:`rescuemap.viewer.layers`); ``defaults`` the setting
    the page opens with (URL parameters override it); ``analysis`` an analysis to draw over the maps.

    Raises:
        ConfigError: there are no layers or more than two, ``port`` or ``budget`` is out of range, ``host`` is
            not a loopback address and ``allow_remote`` is not set, the address cannot be bound, or the
            installation lacks the page.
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
    ) -> None:
        if not layers:
            raise ConfigError("the viewer needs at least one map")
        if len(layers) > 2:
            raise ConfigError(f"the viewer shows one or two maps, got {len(layers)}")
        check_int("port", port, 0, 65535)
        check_int("budget", budget, 1, 2**32 - 1)
        if not is_loopback(host) and not allow_remote:
            raise ConfigError(
                f"host {host!r} is not a loopback address; binding it needs allow_remote (--allow-remote)"
            )
        self.layers = tuple(layers)
        self.budget = budget
        self._static = _load_static()
        payloads: list[bytes] = []
        sent: list[int] = []
        for layer in self.layers:
            pos, prob = decimate(layer, budget)
            payloads.append(encode_layer(pos, prob, len(layer)))
            sent.append(int(prob.shape[0]))
        self._payloads = payloads
        meta = build_meta(self.layers, sent, budget, defaults or ViewState(), analysis=analysis is not None)
        self._meta = json.dumps(meta, allow_nan=False).encode()
        self.analysis = analysis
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
        cls = _Server6 if ":" in host.strip("[]") else _Server
        try:
            self._httpd = cls((host.strip("[]"), port), _Handler)
        except OSError as err:
            raise ConfigError(f"cannot listen on {host}:{port}: {err.strerror or err}") from err
        self._httpd.viewer = self
        self.host = host.strip("[]")
        self.port = int(self._httpd.server_address[1])
        self.remote = not is_loopback(host)
        self._allowed = {f"{h}:{self.port}" for h in ("127.0.0.1", "localhost", "[::1]")}
        if self.remote:
            self._allowed.add(f"{socket.gethostname().lower()}:{self.port}")
            self._allowed.add(f"{_bracket(self.host)}:{self.port}")
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._window_cache: dict[tuple[int, tuple[float, ...], str], bytes] = {}
        self._positions32: dict[int, NDArray[np.float32]] = {}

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
            if index not in self._positions32:
                self._positions32[index] = self.layers[index].centers.astype(np.float32)
            pos32 = self._positions32[index]
        pos, prob, selected = window_detail(self.layers[index], box, state.box_mode, self.budget, pos32)
        body = encode_layer(pos, prob, selected)
        with self._lock:
            self._window_cache[key] = body
            while len(self._window_cache) > 4:
                self._window_cache.pop(next(iter(self._window_cache)))
        return body

    def start(self) -> ViewerServer:
        """Serve in a background thread; returns ``self``."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._httpd.serve_forever, name="rescuemap-viewer", daemon=True)
            self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Serve in this thread until :meth:`stop` is called from another thread or KeyboardInterrupt."""
        try:
            self._httpd.serve_forever()
        finally:
            self._httpd.server_close()

    def stop(self) -> None:
        """Stop serving and close the socket."""
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join(timeout=10)
            self._thread = None
        self._httpd.server_close()

    def __enter__(self) -> ViewerServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _bracket(host: str) -> str:
    return f"[{host}]" if ":" in host else host
