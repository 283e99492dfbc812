"""The bridge client against real loopback servers: the Foxglove SDK's server replaying a bag (the live map equals
map-bag's, also across a dropped connection), a scripted foxglove.websocket.v1 server (malformed frames), and
the command ``rescuemap live --connect``."""

from __future__ import annotations

import asyncio
import json
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bag_scenes import T0_S, scan_batches
from bridge_server import BagBridge, ScriptedBridge, message_data, run

from rescuemap.agent.replay import map_bag
from rescuemap.agent.stream import StreamMapper, StreamOptions
from rescuemap.cli import main
from rescuemap.errors import ConfigError, StreamError
from rescuemap.io.bags import _typestore, read_bag, write_readings_bag
from rescuemap.io.bridge import BridgeClient, BridgeOptions, parse_message_data
from rescuemap.mapping.presets import preset
from rescuemap.mapping.voxelmap import VoxelMap

RES = 0.05
T0 = int(T0_S * 1e9)


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_readings_bag(tmp_path_factory.mktemp("bridge") / "scan", scan_batches(np.pi / 12))


@pytest.fixture(scope="module")
def reference(bag: Path) -> tuple[VoxelMap, dict[str, Any]]:
    """map-bag of the bag in stamp order (the order a live stream of it arrives in)."""
    m = VoxelMap(RES, "logodds")
    return m, map_bag(read_bag(bag), m, order="stamp").to_dict()


def stream(server: BagBridge, **kw: object) -> tuple[VoxelMap, dict[str, Any], dict[str, Any]]:
    m = VoxelMap(RES, "logodds")
    mapper = StreamMapper(m, StreamOptions())
    client = BridgeClient(BridgeOptions(server.url, backoff_s=0.05, **kw))  # type: ignore[arg-type]
    resent = 1 if server.drop_after is not None else 0  # /tf_static again to the new subscriber
    server.until = lambda: sum(client.stats.messages.values()) >= len(server.messages) + resent
    try:
        stats = run(client.run(mapper))
    except StreamError as err:
        raise AssertionError(
            f"{err}; client {client.stats.to_dict()}; server sent {server.sent}, "
            f"subscriptions {sorted(server.subscriptions)}, error {server.error!r}"
        ) from err
    return m, mapper.finish().to_dict(), stats.to_dict()


def test_message_data_frames_are_parsed_and_checked() -> None:
    sub, stamp, payload = parse_message_data(message_data(7, b"abc", 123))
    assert (sub, stamp, bytes(payload)) == (7, 123, b"abc")
    assert bytes(parse_message_data(message_data(1, b""))[2]) == b""
    for frame, reason in [(b"", "empty_binary"), (b"\x03abcdefghijklm", "unknown_opcode"),
                          (b"\x01\x00\x00", "short_message_data")]:  # fmt: skip
        with pytest.raises(StreamError, match=reason):
            parse_message_data(frame)


def test_bridge_options_are_checked() -> None:
    with pytest.raises(ConfigError, match=r"must be ws://HOST:PORT or wss://HOST:PORT, got 'http://x:1'"):
        BridgeOptions("http://x:1")
    with pytest.raises(ConfigError, match="has a bad port"):
        BridgeOptions("ws://127.0.0.1:99999")
    with pytest.raises(ConfigError, match="retries must be >= 0, got -1"):
        BridgeOptions("ws://127.0.0.1:1", retries=-1)
    with pytest.raises(ConfigError, match="backoff_s must be a finite number of seconds > 0"):
        BridgeOptions("ws://127.0.0.1:1", backoff_s=float("nan"))


def test_the_live_map_equals_map_bag_of_the_same_bag(bag: Path, reference: tuple[VoxelMap, dict[str, Any]]) -> None:
    server = BagBridge(bag, speed=100).start()
    live, report, stats = stream(server)
    server.join()
    want, want_report = reference
    assert live == want and len(live) > 1000
    assert report["fused"] == want_report["fused"] == 338 and report["skipped"] == {} == want_report["skipped"]
    assert stats["subprotocol"] == "foxglove.sdk.v1"  # the SDK's server; foxglove_bridge picks foxglove.websocket.v1
    assert stats["messages"] == {"/ir": 169, "/sonar": 169, "/tf": 169, "/tf_static": 1}
    assert stats["connections"] == 1 and stats["lost"] == 0 and stats["ended"] == "the server closed the connection"


def test_a_connection_dropped_mid_stream_is_retried_and_the_map_still_equals(
    bag: Path, reference: tuple[VoxelMap, dict[str, Any]]
) -> None:
    server = BagBridge(bag, speed=100, drop_after=200).start()
    try:
        live, report, stats = stream(server, retries=10)
    finally:
        server.join()  # a failure of the server's own (it raises it) says more than the client's
    assert server.dropped and server.proxy is not None and server.proxy.accepted == 2
    assert stats["connections"] == 2 and stats["lost"] == 1 and "connection lost" in stats["last_error"]
    assert live == reference[0] and report["fused"] == 338
    assert stats["messages"]["/tf_static"] == 2  # sent again to the new subscriber, as a latched topic is
    assert report["tf_repeated"] == 2  # its two mounts again: counted as repeats, not used twice


def test_an_unreachable_bridge_is_retried_then_given_up() -> None:
    with socket.create_server(("127.0.0.1", 0)) as s:
        port = s.getsockname()[1]  # nobody listens there once it is closed
    mapper = StreamMapper(VoxelMap(RES), StreamOptions())
    client = BridgeClient(BridgeOptions(f"ws://127.0.0.1:{port}", retries=2, backoff_s=0.01))
    with pytest.raises(StreamError, match=r"gave up after 3 failed attempts: cannot connect"):
        run(client.run(mapper))
    assert client.stats.lost == 3 and client.stats.connections == 0


def _schema(msgtype: str) -> str:
    return str(_typestore("sqlite3", "humble").generate_msgdef(msgtype, ros_version=2)[0])


def _cdr(msgtype: str, **fields: object) -> bytes:
    store = _typestore("sqlite3", "humble")
    return bytes(store.serialize_cdr(store.types[msgtype](**fields), msgtype))


def _header(stamp_ns: int, frame: str) -> object:
    types = _typestore("sqlite3", "humble").types
    stamp = types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def _tf(stamp_ns: int, parent: str, child: str, x: float) -> bytes:
    types = _typestore("sqlite3", "humble").types
    tr = types["geometry_msgs/msg/Transform"](translation=types["geometry_msgs/msg/Vector3"](x=x, y=0.0, z=0.2),
                                              rotation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                                             w=1.0))  # fmt: skip
    ts = types["geometry_msgs/msg/TransformStamped"](header=_header(stamp_ns, parent), child_frame_id=child,
                                                     transform=tr)  # fmt: skip
    return _cdr("tf2_msgs/msg/TFMessage", transforms=[ts])


def _range(stamp_ns: int, value: float) -> bytes:
    return _cdr("sensor_msgs/msg/Range", header=_header(stamp_ns, "ir"), radiation_type=1, field_of_view=0.0,
                min_range=0.1, max_range=5.0, range=value)  # fmt: skip


def test_malformed_frames_are_counted_by_reason_and_the_good_ones_mapped() -> None:
    tf_type, range_type = "tf2_msgs/msg/TFMessage", "sensor_msgs/msg/Range"
    channels: list[dict[str, Any]] = [
        {"id": 1, "topic": "/ir", "encoding": "cdr", "schemaName": range_type, "schema": _schema(range_type),
         "schemaEncoding": "ros2msg"},
        {"id": 2, "topic": "/tf", "encoding": "cdr", "schemaName": tf_type, "schema": _schema(tf_type),
         "schemaEncoding": "ros2msg"},
        {"id": 3, "topic": "/tf_static", "encoding": "json", "schemaName": tf_type, "schema": "{}"},
        {"id": 4, "topic": "/camera", "encoding": "cdr", "schemaName": "sensor_msgs/msg/Image", "schema": ""},
        {"id": "5", "topic": "/bad"},
    ]  # fmt: skip

    def script(subs: dict[int, int]) -> list[str | bytes]:
        ir, tf = subs[1], subs[2]
        good = _range(T0 + 500_000_000, 1.0)
        return [
            "not json", json.dumps([1, 2]), json.dumps({"no": "op"}), json.dumps({"op": 3}),
            json.dumps({"op": "status", "level": 1, "message": "slow"}),
            b"", b"\x01\x00", b"\x07" + bytes(12), message_data(99, good), b"\x02" + bytes(8),
            message_data(tf, _tf(T0, "world", "base_link", 0.0)),
            message_data(tf, _tf(T0 + 10**9, "world", "base_link", 1.0)),
            message_data(tf, b"\x00\x01\x00\x00\xff"),  # a cut TFMessage
            # The mount, on /tf here (the static channel was json, refused): a static-looking dynamic link.
            message_data(tf, _tf(T0, "base_link", "ir", 0.0)),
            message_data(tf, _tf(T0 + 10**9, "base_link", "ir", 0.0)),
            message_data(ir, good), message_data(ir, good[:9]),  # the second is cut: corrupt_message
        ]  # fmt: skip

    async def go() -> tuple[VoxelMap, dict[str, Any], dict[str, Any], ScriptedBridge]:
        async with ScriptedBridge(channels, script) as server:
            m = VoxelMap(RES, "logodds")
            mapper = StreamMapper(m, StreamOptions())
            stats = await BridgeClient(BridgeOptions(server.url)).run(mapper)
            return m, mapper.finish().to_dict(), stats.to_dict(), server

    m, report, stats, server = asyncio.run(go())
    assert server.subprotocols == ["foxglove.websocket.v1"]  # what foxglove_bridge speaks, preferred
    assert server.subscribed[0]["subscriptions"] == [{"id": 0, "channelId": 1}, {"id": 1, "channelId": 2}]
    assert stats["malformed"] == {"bad_advertise": 1, "bad_json": 2, "corrupt_tf": 1, "empty_binary": 1,
                                  "no_op": 2, "short_message_data": 1, "unknown_opcode": 1,
                                  "unknown_subscription": 1}  # fmt: skip
    assert stats["refused_channels"] == {"/tf_static": "encoding json (only cdr, ROS 2's, is read)"}
    assert stats["status"] == {"warning": 1} and stats["ended"] == "the server closed the connection"
    assert report["fused"] == 1 and report["skipped"] == {"corrupt_message": 1}
    assert report["topics"][0]["first_skipped"] == {"corrupt_message": 1} and report["fixed_frame"] == "world"
    assert len(m) > 0


def test_the_servers_of_these_tests_listen_on_loopback_only(bag: Path) -> None:
    server = BagBridge(bag, drop_after=1)
    try:
        listening = _listening_addresses()
        assert server.proxy is not None  # drop_after makes one
        for port in (server.server.port, server.proxy.port):
            assert listening[port] == {"127.0.0.1"}, listening[port]
    finally:
        server.server.stop()
        if server.proxy is not None:
            server.proxy.close()

    async def scripted() -> set[str]:
        async with ScriptedBridge([], lambda subs: []) as s:
            return _listening_addresses()[s.port]

    assert run(scripted()) == {"127.0.0.1"}


def _listening_addresses() -> dict[int, set[str]]:
    """Port -> addresses of the TCP sockets listening on this machine (Linux's /proc/net/tcp and tcp6)."""
    out: dict[int, set[str]] = {}
    for name in ("tcp", "tcp6"):
        with open(f"/proc/net/{name}") as f:
            next(f)
            for line in f:
                local, state = line.split()[1], line.split()[3]
                if state != "0A":  # LISTEN
                    continue
                addr, port = local.split(":")
                raw = bytes.fromhex(addr)
                if len(raw) == 4:
                    ip = socket.inet_ntop(socket.AF_INET, raw[::-1])
                else:
                    ip = socket.inet_ntop(socket.AF_INET6, b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4)))
                out.setdefault(int(port, 16), set()).add(ip)
    return out


def test_live_connect_writes_map_bags_map_and_says_what_it_did(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    chosen = preset("default")
    want = VoxelMap(RES, chosen.method, model=chosen.model)
    map_bag(read_bag(bag), want, order="stamp")
    server = BagBridge(bag, speed=100).start()
    out = tmp_path / "live.npz"
    code = main(["live", "--connect", server.url, "--out", str(out), "--resolution", str(RES), "--json"])
    server.join()
    assert code == 0
    d = json.loads(capsys.readouterr().out)
    assert d["fused"] == 338 and d["bridge"]["connections"] == 1 and d["fixed_frame"] == "world"
    got = VoxelMap.load(out)
    assert got == want and got.metadata["source"] == "live --connect"
    assert (out.stat().st_mode & 0o777) == 0o600
    # The output policy: an existing map is refused before connecting, unless --force.
    assert main(["live", "--connect", server.url, "--out", str(out)]) == 1
    assert "exists" in capsys.readouterr().err


def test_live_connect_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["live", "--connect", "http://robot:8765", "--out", str(tmp_path / "m.npz")]) == 1
    assert capsys.readouterr().err.strip() == (
        "rescuemap: error: the bridge URL must be ws://HOST:PORT or wss://HOST:PORT, got 'http://robot:8765'"
    )
    with socket.create_server(("127.0.0.1", 0)) as s:
        port = s.getsockname()[1]
    code = main(["live", "--connect", f"ws://127.0.0.1:{port}", "--out", str(tmp_path / "m.npz"),
                 "--retries", "0"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and "gave up after 1 failed attempts" in err
    assert "no reading was fused, no map written" in err and not (tmp_path / "m.npz").exists()


def test_live_connect_saves_every_few_seconds_while_streaming(bag: Path, tmp_path: Path) -> None:
    server = BagBridge(bag, speed=8).start()  # about a second of stamps
    out = tmp_path / "live.npz"
    codes: list[int] = []
    cli = threading.Thread(target=lambda: codes.append(main(["live", "--connect", server.url, "--out",
                                                             str(out), "--resolution", str(RES),
                                                             "--save-every", "0.1"])))  # fmt: skip
    cli.start()
    sent_at_first_save = None
    while cli.is_alive() and sent_at_first_save is None:
        if out.exists():
            sent_at_first_save = server.sent
        time.sleep(0.01)
    cli.join(60)
    server.join()
    assert codes == [0]
    assert sent_at_first_save is not None and sent_at_first_save < len(server.messages)


def test_live_connect_keeps_the_map_so_far_when_the_retries_run_out(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    server = BagBridge(bag, speed=100, drop_after=200, rejoin_timeout_s=2).start()
    out = tmp_path / "live.npz"
    code = main(["live", "--connect", server.url, "--out", str(out), "--resolution", str(RES),
                 "--retries", "0"])  # fmt: skip
    with pytest.raises(TimeoutError, match="did not subscribe"):  # the server waited for the client in vain
        server.join()
    err = capsys.readouterr().err
    assert code == 1 and "gave up after 1 failed attempts: connection lost" in err
    assert f"the map so far is in {out}" in err
    partial = VoxelMap.load(out)
    assert len(partial) > 0 and partial.metadata["source"] == "live --connect"


def test_the_bridge_options_can_join_another_command() -> None:
    import argparse

    from rescuemap.cli._live_connect import add_arguments

    p = argparse.ArgumentParser()
    p.add_argument("--out")  # the host command's own
    add_arguments(p, common=False)
    args = p.parse_args(["--out", "m.npz", "--retries", "2", "--tf-wait", "0.5"])
    assert (args.connect, args.retries, args.tf_wait, args.out) == (None, 2, 0.5, "m.npz")
    with pytest.raises(SystemExit):
        p.parse_args(["--save-every", "3"])  # not a bridge option: the host command defines its own
