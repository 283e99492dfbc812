"""The viewer's server cannot be tied up (issue 16, item 8): timeouts, a cap on connections, quiet disconnects,
one Host header, security headers on every answer; and its live API (replace_layer, /api/live)."""

from __future__ import annotations

import asyncio
import http.client
import json
import logging
import socket
import struct
import threading
import time
from typing import Any

import aiohttp
import numpy as np
import pytest

from rescuemap.errors import ConfigError
from rescuemap.viewer import MapLayer, ViewerServer
from rescuemap.viewer.layers import HEADER_SIZE
from rescuemap.viewer.server import _SECURITY_HEADERS, MAX_LIVE_SOCKETS

from .maps import sample_layer
from .test_server import get, raw


def room(n: int, seed: int = 1) -> MapLayer:
    """n voxels at random in a 4 x 4 x 2 m box, 0.02 m apart, P uniform."""
    rng = np.random.default_rng(seed)
    centers = (np.floor(rng.uniform([0, 0, 0], [4, 4, 2], (n, 3)) / 0.02) + 0.5) * 0.02
    return MapLayer(centers, rng.uniform(0, 1, n), 0.02, "logodds", f"room{n}")


def _closed(s: socket.socket) -> bool:
    try:
        return s.recv(1024) == b""
    except (ConnectionResetError, BrokenPipeError):
        return True
    except BlockingIOError:
        return False


def test_slowloris_connections_neither_lock_out_a_client_nor_stay(ref: MapLayer) -> None:
    threads = threading.active_count()
    with ViewerServer([ref], timeout_s=2.0) as s:
        idle = []
        for _ in range(200):  # each sends half a request, then nothing more
            c = socket.create_connection(("127.0.0.1", s.port), timeout=5)
            c.sendall(f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{s.port}\r\nX-Slow: ".encode())
            idle.append(c)
        assert threading.active_count() <= threads + 1  # one thread serves them all
        t0 = time.perf_counter()
        for path in ("/", "/static/viewer.js", "/api/meta.json", "/api/layer/0.bin"):
            status, body, _ = get(s, path)
            assert status == 200 and body, path
        assert time.perf_counter() - t0 < 3.0
        # Those beyond the cap were closed as others came; the rest go at the timeout.
        for c in idle:
            c.setblocking(False)
        deadline = time.monotonic() + 6.0
        while time.monotonic() < deadline and not all(_closed(c) for c in idle if c.fileno() >= 0):
            time.sleep(0.2)
        assert all(_closed(c) for c in idle)
        for c in idle:
            c.close()
        assert get(s, "/")[0] == 200


def test_beyond_the_cap_the_longest_idle_connection_makes_room(ref: MapLayer) -> None:
    with ViewerServer([ref], max_connections=4, timeout_s=30.0) as s:
        idle = [socket.create_connection(("127.0.0.1", s.port), timeout=5) for _ in range(4)]
        time.sleep(0.3)
        assert get(s, "/api/meta.json")[0] == 200  # the oldest idle one was closed for it
        idle[0].settimeout(5)
        assert _closed(idle[0])
        for c in idle:
            c.close()


def test_a_client_that_disconnects_mid_response_leaves_no_traceback(
    capfd: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.DEBUG)
    with ViewerServer([room(400_000)]) as s:  # a 6.4 MB layer
        for _ in range(10):
            c = socket.create_connection(("127.0.0.1", s.port), timeout=5)
            c.sendall(f"GET /api/layer/0.bin HTTP/1.1\r\nHost: 127.0.0.1:{s.port}\r\n\r\n".encode())
            assert c.recv(4096).startswith(b"HTTP/1.1 200")
            c.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # reset, not close
            c.close()
        time.sleep(0.5)
        status, body, _ = get(s, "/api/layer/0.bin")
        assert status == 200 and len(body) == HEADER_SIZE + 400_000 * 16
    err = capfd.readouterr().err
    assert "Traceback" not in err and err == ""
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


def test_a_client_that_stops_reading_is_dropped_after_the_timeout() -> None:
    size = HEADER_SIZE + 600_000 * 16  # 9.6 MB: more than the socket buffers hold
    with ViewerServer([room(600_000)], timeout_s=1.0) as s:
        c = socket.socket()
        c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        c.connect(("127.0.0.1", s.port))
        c.sendall(f"GET /api/layer/0.bin HTTP/1.1\r\nHost: 127.0.0.1:{s.port}\r\n\r\n".encode())
        time.sleep(3.0)  # reads nothing: the response stalls
        c.settimeout(5)
        got = 0
        while chunk := c.recv(1 << 16):
            got += len(chunk)
        c.close()
        assert got < size  # the server gave up on it and closed the connection
        assert get(s, "/api/layer/0.bin")[0] == 200


def test_a_duplicate_host_header_is_refused(server: ViewerServer) -> None:
    host = f"127.0.0.1:{server.port}"
    for second in (host, "evil.example"):
        answer = raw(server, f"GET /api/meta.json HTTP/1.1\r\nHost: {host}\r\nHost: {second}\r\n\r\n".encode())
        assert answer.split(b"\r\n")[0].split(b" ")[1] == b"400", answer[:60]  # HTTP/1.0: the parser's answer
        assert b"Duplicate 'Host' header" in answer
        assert b"\r\nContent-Security-Policy: default-src 'self'" in answer


@pytest.mark.parametrize(
    ("request_bytes", "status"),
    [
        (b"GET /nothing HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n", b"404"),
        (b"GET / HTTP/1.1\r\nHost: evil.example\r\nConnection: close\r\n\r\n", b"403"),
        (b"POST / HTTP/1.1\r\nHost: {host}\r\nContent-Length: 0\r\n\r\n", b"405"),
        (b"GET /api/layer/0/window.bin?box=1 HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n", b"400"),
        (b"NOT HTTP AT ALL\r\n\r\n", b"400"),
        (b"GET /api/live HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n", b"400"),
        (b"GET / HTTP/1.1\r\nHost: {host}\r\nBad Header\r\n\r\n", b"400"),
    ],
)
def test_error_pages_carry_the_security_headers(server: ViewerServer, request_bytes: bytes, status: bytes) -> None:
    answer = raw(server, request_bytes.replace(b"{host}", f"127.0.0.1:{server.port}".encode()))
    head = answer.split(b"\r\n\r\n", 1)[0].decode()
    assert head.split(" ")[1] == status.decode(), head
    for name, value in _SECURITY_HEADERS.items():
        assert f"\r\n{name}: {value}" in head, name


async def _live_messages(url: str, n: int, origin: str | None = None) -> list[dict[str, Any]]:
    headers = {} if origin is None else {"Origin": origin}
    async with aiohttp.ClientSession() as session, session.ws_connect(url, headers=headers) as ws:
        return [json.loads((await ws.receive(timeout=10)).data) for _ in range(n)]


def test_replace_layer_serves_the_new_map_and_tells_live_pages(ref: MapLayer) -> None:
    with ViewerServer([MapLayer(np.zeros((0, 3)), np.zeros(0), 0.1, "logodds", "live")]) as s:
        meta = json.loads(get(s, "/api/meta.json")[1])
        assert meta["versions"] == [0] and meta["layers"][0]["total"] == 0  # a live run starts empty
        url = f"ws://127.0.0.1:{s.port}/api/live"
        got: list[dict[str, Any]] = []
        listener = threading.Thread(target=lambda: got.extend(asyncio.run(_live_messages(url, 3))))
        listener.start()
        deadline = time.monotonic() + 10
        while s.live_pages == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        s.replace_layer(0, ref)
        threading.Thread(target=s.replace_layer, args=(0, room(5000))).start()  # from any thread
        listener.join(15)
        assert got[0] == {"type": "hello", "versions": [0]}
        assert got[1:] == [{"type": "layer", "index": 0, "version": 1}, {"type": "layer", "index": 0, "version": 2}]
        meta = json.loads(get(s, "/api/meta.json")[1])
        assert meta["versions"] == [2] and meta["layers"][0]["total"] == 5000
        body = get(s, "/api/layer/0.bin")[1]
        assert struct.unpack("<III", body[4:HEADER_SIZE])[:2] == (5000, 5000)
        with pytest.raises(ConfigError, match="index must be within"):
            s.replace_layer(1, ref)
        with pytest.raises(ConfigError, match="must be a MapLayer"):
            s.replace_layer(0, "map.npz")  # type: ignore[arg-type]


def test_live_sockets_refuse_foreign_origins_and_are_capped() -> None:
    with ViewerServer([sample_layer()]) as s:
        url = f"ws://127.0.0.1:{s.port}/api/live"
        ok = asyncio.run(_live_messages(url, 1, origin=f"http://127.0.0.1:{s.port}"))
        assert ok[0]["type"] == "hello"
        with pytest.raises(aiohttp.WSServerHandshakeError, match="403"):
            asyncio.run(_live_messages(url, 1, origin="http://evil.example"))

        async def many() -> int:
            async with aiohttp.ClientSession() as session:
                held = [await session.ws_connect(url) for _ in range(MAX_LIVE_SOCKETS)]
                try:
                    await session.ws_connect(url)
                except aiohttp.WSServerHandshakeError as err:
                    return err.status
                finally:
                    for ws in held:
                        await ws.close()
            return 0

        assert asyncio.run(many()) == 503


def test_the_server_refuses_bad_limits() -> None:
    with pytest.raises(ConfigError, match="timeout_s"):
        ViewerServer([sample_layer()], timeout_s=0)
    with pytest.raises(ConfigError, match="max_connections"):
        ViewerServer([sample_layer()], max_connections=0)


def test_a_stopped_server_lets_go_of_its_port() -> None:
    s = ViewerServer([sample_layer()]).start()
    port = s.port
    assert get(s, "/")[0] == 200
    s.stop()
    with pytest.raises(OSError):
        http.client.HTTPConnection("127.0.0.1", port, timeout=2).request("GET", "/")
    ViewerServer([sample_layer()], port=port).stop()  # the port is free again
    with pytest.raises(ConfigError, match="was stopped; make a new one"):
        s.start()
