"""The viewer's server: what it serves, what it refuses (paths, Host headers, methods, binding)."""

from __future__ import annotations

import http.client
import json
import socket
import struct

import numpy as np
import pytest

from rescuemap.errors import ConfigError, RequestError
from rescuemap.viewer import ViewerServer
from rescuemap.viewer.layers import HEADER_SIZE, decimate
from rescuemap.viewer.server import is_loopback
from rescuemap.viewer.view_state import window_detail

from .maps import noisy_layer, sample_layer


def get(
    server: ViewerServer, path: str, host: str | None = None, method: str = "GET"
) -> tuple[int, bytes, dict[str, str]]:
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    try:
        conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
        conn.putheader("Host", host if host is not None else f"127.0.0.1:{server.port}")
        conn.endheaders()
        res = conn.getresponse()
        return res.status, res.read(), dict(res.getheaders())
    finally:
        conn.close()


def raw(server: ViewerServer, request: bytes) -> bytes:
    """Send bytes as they are (a request without Host, a path no client would build) and read the answer."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as s:
        s.sendall(request)
        chunks = []
        while True:
            b = s.recv(65536)
            if not b:
                break
            chunks.append(b)
    return b"".join(chunks)


def test_serves_the_page_assets_and_meta(server: ViewerServer) -> None:
    assert server.url == f"http://127.0.0.1:{server.port}/"
    status, body, headers = get(server, "/")
    assert status == 200
    assert b'<script type="module" src="/static/viewer.js">' in body
    assert headers["Content-Type"].startswith("text/html")
    assert headers["X-Content-Type-Options"] == "nosniff"
    assert "default-src 'self'" in headers["Content-Security-Policy"]
    scripts = ("viewer.js", "wire.js", "points.js", "scene.js", "windowbox.js", "three.min.js")
    for name in (*scripts, "viewer.css", "THREE-LICENSE.txt"):
        status, body, _ = get(server, f"/static/{name}")
        assert status == 200, name
        assert len(body) > 500, name
    status, body, _ = get(server, "/api/meta.json")
    meta = json.loads(body)
    (m,) = meta["layers"]
    assert (m["total"], m["sent"], m["decimated"]) == (868, 868, False)
    assert m["resolution_m"] == 0.1
    assert m["method"] == "bayes"
    assert [p["name"] for p in m["positions"]] == ["A", "B"]
    assert meta["budget"] == 1_000_000
    assert meta["colours"]["band_edges"] == [0.25, 0.5, 0.75]


def test_layer_payload_is_the_decimated_float32_arrays() -> None:
    layer = sample_layer()
    with ViewerServer([layer], budget=300) as s:
        status, body, headers = get(s, "/api/layer/0.bin")
        meta = json.loads(get(s, "/api/meta.json")[1])
    assert status == 200
    assert headers["Content-Type"] == "application/octet-stream"
    pos, prob = decimate(layer, 300)
    assert meta["layers"][0]["sent"] == 300
    assert meta["layers"][0]["decimated"] is True
    np.testing.assert_array_equal(np.frombuffer(body, "<f4", 900, HEADER_SIZE).reshape(300, 3), pos)
    np.testing.assert_array_equal(np.frombuffer(body, "<f4", 300, HEADER_SIZE + 3600), prob)


TRAVERSALS = [
    "/static/../server.py",
    "/static/..%2fserver.py",
    "/static/%2e%2e/server.py",
    "/static/%2e%2e%2fserver.py",
    "/static//etc/passwd",
    "/static/../../../../etc/passwd",
    "/../../etc/passwd",
    "//etc/passwd",
    "/static/",
    "/static/.",
    "/static/viewer.js/../../server.py",
    "/static/vendor/build-three.sh",
    "/static/%76iewer.js",
    "/api/layer/../meta.json",
    "/api/layer/1.bin",
    "/api/layer/-1.bin",
    "/api/layer/0x0.bin",
    "/api/layer/%D9%A0.bin",
    "/server.py",
    "/etc/passwd",
]


@pytest.mark.parametrize("path", TRAVERSALS)
def test_path_traversal_finds_nothing(server: ViewerServer, path: str) -> None:
    answer = raw(server, f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\nConnection: close\r\n\r\n".encode())
    assert answer.startswith(b"HTTP/1.1 404"), answer[:80]
    assert b"root:" not in answer
    assert b"import" not in answer


def test_query_strings_do_not_change_the_file(server: ViewerServer) -> None:
    status, body, _ = get(server, "/static/viewer.js?../../server.py")
    assert status == 200
    assert body.startswith(b"// rescuemap map viewer")


@pytest.mark.parametrize(
    "host", ["evil.example:80", "evil.example", "127.0.0.1", "localhost:1", "127.0.0.1.evil.example", ""]
)
def test_foreign_host_header_is_refused(server: ViewerServer, host: str) -> None:
    status, body, _ = get(server, "/api/meta.json", host=host)
    assert status == 403
    assert b"foreign Host header refused" in body


@pytest.mark.parametrize("host", ["127.0.0.1:{port}", "localhost:{port}", "[::1]:{port}", "LOCALHOST:{port}"])
def test_own_host_names_are_accepted(server: ViewerServer, host: str) -> None:
    assert get(server, "/", host=host.format(port=server.port))[0] == 200


def test_request_without_host_header_is_refused(server: ViewerServer) -> None:
    answer = raw(server, b"GET / HTTP/1.0\r\n\r\n")
    # aiohttp answers an HTTP/1.0 request in HTTP/1.0 (http.server said 1.1): the status is what matters.
    assert answer.startswith(b"HTTP/1.0 403")
    assert b"\r\nX-Content-Type-Options: nosniff\r\n" in answer


@pytest.mark.parametrize("method", ["POST", "PUT", "DELETE", "PATCH", "OPTIONS"])
def test_only_get_and_head(server: ViewerServer, method: str) -> None:
    assert get(server, "/", method=method)[0] == 405


def test_head_has_no_body(server: ViewerServer) -> None:
    status, body, headers = get(server, "/api/meta.json", method="HEAD")
    assert status == 200
    assert body == b""
    assert int(headers["Content-Length"]) > 100


def test_non_loopback_binding_needs_allow_remote() -> None:
    with pytest.raises(ConfigError, match=r"host '0.0.0.0' is not a loopback address; .*--allow-remote"):
        ViewerServer([sample_layer()], host="0.0.0.0")
    with ViewerServer([sample_layer()], host="0.0.0.0", allow_remote=True) as s:
        assert s.remote
        assert s.host_allowed(f"127.0.0.1:{s.port}")
        assert s.host_allowed(f"192.0.2.7:{s.port}")  # an IP literal: how a remote client names us
        assert not s.host_allowed("192.0.2.7:1")
        assert not s.host_allowed(f"evil.example:{s.port}")  # a name could be rebound: still refused
        assert get(s, "/")[0] == 200
        assert get(s, "/", host=f"evil.example:{s.port}")[0] == 403


def test_loopback_server_refuses_ip_literals_of_other_machines(server: ViewerServer) -> None:
    assert not server.remote
    assert not server.host_allowed(f"192.0.2.7:{server.port}")


def test_is_loopback() -> None:
    assert is_loopback("127.0.0.1")
    assert is_loopback("127.8.9.10")
    assert is_loopback("::1")
    assert is_loopback("[::1]")
    assert is_loopback("localhost")
    assert not is_loopback("0.0.0.0")
    assert not is_loopback("::")
    assert not is_loopback("192.168.1.2")
    assert not is_loopback("example.org")


def test_server_argument_errors() -> None:
    with pytest.raises(ConfigError, match="needs at least one map"):
        ViewerServer([])
    with pytest.raises(ConfigError, match="one or two maps, got 3"):
        ViewerServer([sample_layer(), noisy_layer(), sample_layer()])
    with pytest.raises(ConfigError, match="port must be within"):
        ViewerServer([sample_layer()], port=70000)
    with (
        ViewerServer([sample_layer()]) as s,
        pytest.raises(ConfigError, match=f"cannot listen on 127.0.0.1:{s.port}"),
    ):
        ViewerServer([sample_layer()], port=s.port)


def test_two_layers_are_served(server2: ViewerServer) -> None:
    meta = json.loads(get(server2, "/api/meta.json")[1])
    assert [m["name"] for m in meta["layers"]] == ["test", "noisy"]
    assert get(server2, "/api/layer/1.bin")[0] == 200
    assert get(server2, "/api/layer/2.bin")[0] == 404


def test_ipv6_loopback(server: ViewerServer) -> None:
    with ViewerServer([sample_layer()], host="::1") as s:
        assert s.url == f"http://[::1]:{s.port}/"
        assert not s.remote
        conn = http.client.HTTPConnection("::1", s.port, timeout=10)
        try:
            conn.request("GET", "/api/meta.json", headers={"Host": f"[::1]:{s.port}"})
            assert conn.getresponse().status == 200
        finally:
            conn.close()


def window(server: ViewerServer, query: str) -> tuple[int, bytes]:
    status, body, _ = get(server, f"/api/layer/0/window.bin?{query}")
    return status, body


@pytest.mark.parametrize(
    ("query", "message"),
    [
        ("", b"box must be 6 comma-separated numbers"),
        ("box=0,1,0,1,0", b"box must be 6 comma-separated numbers"),
        ("box=0,1,0,1,0,x", b"box must be 6 comma-separated numbers"),
        ("box=0,1,0,1,0,nan", b"box[5] must be finite"),
        ("box=0,1,0,1,0,inf", b"box[5] must be finite"),
        ("box=1,0,0,1,0,1", b"box x_min (1.0) must not exceed x_max (0.0)"),
        ("box=0,1,0,1,0,1&mode=around", b"box_mode must be one of inside, outside"),
        ("box=0,1,0,1,0,1&box=0,2,0,2,0,2", b"one box and at most one mode"),
    ],
)
def test_window_query_errors_are_400(server: ViewerServer, query: str, message: bytes) -> None:
    status, body = window(server, query)
    assert status == 400
    assert message in body


def test_resolve_raises_request_error_for_a_malformed_window(server: ViewerServer) -> None:
    with pytest.raises(RequestError, match=r"box must be 6 comma-separated numbers, got '0,1'"):
        server.resolve("/api/layer/0/window.bin", "box=0,1")
    with pytest.raises(RequestError, match="box_mode must be one of inside, outside; got 'around'") as caught:
        server.resolve("/api/layer/0/window.bin", "box=0,1,0,1,0,1&mode=around")
    assert isinstance(caught.value.__cause__, ConfigError)  # the ViewState's own message, chained
    assert server.resolve("/api/layer/9/window.bin", "box=0,1") is None  # no such layer: 404, whatever the query


def test_window_detail_is_served_decimated_under_the_budget() -> None:
    layer = sample_layer()
    box = (0.0, 1.0, 0.0, 2.0, 0.0, 2.0)
    with ViewerServer([layer], budget=100) as s:
        status, body = window(s, "box=0,1,0,2,0,2&mode=inside")
        assert window(s, "box=0,1,0,2,0,2&mode=inside")[1] == body  # cached, same bytes
        status_out, body_out = window(s, "box=0,1,0,2,0,2&mode=outside")
        assert get(s, "/api/layer/0/../0/window.bin?box=0,1,0,2,0,2")[0] == 404
        assert get(s, "/api/layer/1/window.bin?box=0,1,0,2,0,2")[0] == 404
    assert status == status_out == 200
    pos, prob, selected = window_detail(layer, box, "inside", 100)
    count, total, _ = struct.unpack("<III", body[4:HEADER_SIZE])
    assert (count, total) == (100, selected)
    assert selected == 200  # floor x < 1 m: 10 x 20 voxels; nothing else there below x = 1 m
    np.testing.assert_array_equal(np.frombuffer(body, "<f4", 300, HEADER_SIZE).reshape(100, 3), pos)
    np.testing.assert_array_equal(np.frombuffer(body, "<f4", 100, HEADER_SIZE + 1200), prob)
    assert struct.unpack("<III", body_out[4:HEADER_SIZE])[1] == 868 - 200
