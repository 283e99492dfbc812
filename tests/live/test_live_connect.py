"""``rescuemap live --connect`` streams as the simulated run does, through the same session and sinks: against
the Foxglove SDK's server replaying a recorded bag (tests/support/bridge_server.py), the MCAP it writes read back
with the ``mcap`` package, a WebSocket client of its Foxglove server seeing the map grow, our viewer served and
stopped, Ctrl-C in the middle of the stream; and the map it writes equals ``map-bag --order stamp --no-deconvolve``."""

from __future__ import annotations

import base64
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bag_scenes import scan_batches
from bridge_server import BagBridge
from mcap.reader import make_reader
from protobuf_wire import as_bytes, descriptor, message

from rescuemap.agent.replay import map_bag
from rescuemap.cli import main
from rescuemap.io.bags import read_bag, write_readings_bag
from rescuemap.live.foxglove_sink import TOPICS
from rescuemap.mapping.presets import preset
from rescuemap.mapping.voxelmap import VoxelMap

RES = "0.05"
SRC = str(Path(__file__).resolve().parents[2] / "src")


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_readings_bag(tmp_path_factory.mktemp("connect") / "scan", scan_batches(np.pi / 12))


def _map_bag_cli(bag: Path, out: Path, order: str, *extra: str) -> VoxelMap:
    assert main(["map-bag", str(bag), "--out", str(out), "--resolution", RES, "--order", order, "--json",
                 "--no-progress", *extra]) == 0  # fmt: skip
    return VoxelMap.load(out)


def test_map_bag_order_stamp_is_the_stream_order_and_differs_from_topics(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    stamp = _map_bag_cli(bag, tmp_path / "stamp.npz", "stamp", "--model", "murphy")
    want = VoxelMap(float(RES), preset("default").method, model="murphy")
    map_bag(read_bag(bag), want, order="stamp")
    assert stamp == want
    # Murphy's cones reach the clamps, where the order of log-odds updates shows: sonar topics first is another map.
    topics = _map_bag_cli(bag, tmp_path / "topics.npz", "topics", "--model", "murphy")
    assert topics != stamp and len(topics) == len(stamp)
    capsys.readouterr()
    with pytest.raises(SystemExit) as usage:
        main(["map-bag", str(bag), "--out", str(tmp_path / "x.npz"), "--order", "time"])
    assert usage.value.code == 2
    assert "invalid choice: 'time'" in capsys.readouterr().err


def _start(args: list[str], cwd: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": SRC}
    return subprocess.Popen([sys.executable, "-m", "rescuemap.cli", "live", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=cwd)  # fmt: skip


def _cloud(payload: bytes, schema: bytes) -> tuple[np.ndarray, str]:
    """A foxglove.PointCloud of x, y, z: its points (n, 3) float32 and its frame."""
    m = message(payload, schema, "PointCloud")
    pts = (
        np.frombuffer(as_bytes(m["data"][0]), np.float32).reshape(-1, 3)
        if "data" in m
        else np.empty((0, 3), np.float32)
    )
    return pts, as_bytes(m["frame_id"][0]).decode()


def _occupied_sizes(port: int, sizes: list[int], ready: threading.Event) -> None:
    """A Foxglove client of ``live --foxglove``: subscribes to /map/occupied and records each cloud's size."""
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    with connect(f"ws://127.0.0.1:{port}", subprotocols=[Subprotocol("foxglove.sdk.v1")], open_timeout=30) as ws:
        assert json.loads(ws.recv(timeout=30))["op"] == "serverInfo"
        channels: dict[str, dict[str, Any]] = {}
        while len(channels) < len(TOPICS):
            msg = json.loads(ws.recv(timeout=30))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        assert {t: c["schemaName"] for t, c in channels.items()} == TOPICS
        occupied = channels["/map/occupied"]
        schema = base64.b64decode(str(occupied["schema"]))
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 3, "channelId": occupied["id"]}]}))
        ready.set()
        try:
            while True:
                frame = ws.recv(timeout=60)
                if isinstance(frame, bytes) and frame[0] == 1:
                    sizes.append(_cloud(frame[13:], schema)[0].shape[0])
        except Exception:  # the server stops at the end of the run: the connection closes
            return


@pytest.mark.slow
def test_connect_streams_to_foxglove_and_mcap_and_writes_map_bags_map(bag: Path, tmp_path: Path) -> None:
    server = BagBridge(bag, speed=6).start()  # about 1.4 s of the robot's 8.45 s
    out, mcap = tmp_path / "live.npz", tmp_path / "run.mcap"
    proc = _start(["--connect", server.url, "--out", str(out), "--mcap", str(mcap), "--foxglove", "0",
                   "--wait-viewer", "60", "--resolution", RES, "--rate", "10", "--json"], tmp_path)  # fmt: skip
    sizes: list[int] = []
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        port = re.match(r"foxglove: ws://127\.0\.0\.1:(\d+) ", line)
        assert port is not None, line + (proc.stderr.read() if proc.stderr else "")
        ready = threading.Event()
        client = threading.Thread(target=_occupied_sizes, args=(int(port.group(1)), sizes, ready), daemon=True)
        client.start()
        stdout, stderr = proc.communicate(timeout=180)
        client.join(30)
    finally:
        proc.kill()
        server.join()
    assert proc.returncode == 0, stderr
    summary = json.loads(stdout)
    live = VoxelMap.load(out)
    want = _map_bag_cli(bag, tmp_path / "bag.npz", "stamp", "--no-deconvolve")
    assert live == want and len(live) > 1000
    # map-bag's keys, and what the stream did.
    assert summary["fused"] == 338 and summary["skipped"] == {} and summary["limits"]["max_reading_voxels"] > 0
    assert summary["fixed_frame"] == "world" and summary["occupied"] == live.occupied().shape[0]
    assert summary["stream"]["frames"] >= summary["stream"]["snapshots"] >= 3 and not summary["interrupted"]
    # The client saw the whole occupied set grow to the final map's.
    assert len(sizes) >= 3 and sizes[0] < sizes[-1] == summary["occupied"]
    with mcap.open("rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        assert s is not None and s.statistics is not None
        assert {c.topic: s.schemas[c.schema_id].name for c in s.channels.values()} == TOPICS
        counts = {s.channels[cid].topic: n for cid, n in s.statistics.channel_message_counts.items()}
        assert counts["/map/changes"] == counts["/scene"] == summary["stream"]["frames"]
        assert counts["/map/occupied"] == summary["stream"]["snapshots"] and counts["/tf"] >= 1
        last = [(descriptor(sch), msg.data) for sch, _, msg in reader.iter_messages(topics=["/map/occupied"])][-1]
        f.seek(0)
        tf = [(descriptor(sch), msg.data) for sch, _, msg in make_reader(f).iter_messages(topics=["/tf"])][-1]
    points, frame = _cloud(last[1], last[0])
    assert frame == "world" and points.shape[0] == summary["occupied"]
    np.testing.assert_array_equal(points, live.occupied().astype(np.float32))
    # /tf: the transforms the robot sent (the moving base and the sensors' static mounts).
    edges = {(as_bytes(e["parent_frame_id"][0]).decode(), as_bytes(e["child_frame_id"][0]).decode())
             for e in (message(as_bytes(t), tf[0], "FrameTransform")
                       for t in message(tf[1], tf[0], "FrameTransforms")["transforms"])}  # fmt: skip
    assert ("world", "base_link") in edges and len(edges) >= 3


@pytest.mark.slow
def test_ctrl_c_mid_stream_saves_the_map_of_what_had_arrived(bag: Path, tmp_path: Path) -> None:
    server = BagBridge(bag, speed=1.5, timeout_s=60).start()  # about 5.6 s of replay: stopped well before
    out, mcap = tmp_path / "live.npz", tmp_path / "run.mcap"
    proc = _start(["--connect", server.url, "--out", str(out), "--mcap", str(mcap), "--save-every", "0.2",
                   "--resolution", RES, "--json"], tmp_path)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not out.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert out.exists(), proc.stderr.read() if proc.stderr else ""
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
        server.until = lambda: True  # nobody is left to wait for
        server.join()
    assert proc.returncode == 130, stderr
    summary = json.loads(stdout)
    assert summary["interrupted"] and summary["ended"] == "interrupted (Ctrl-C)"
    received = sum(summary["bridge"]["messages"].values())
    assert 0 < received < len(server.messages), summary["bridge"]
    # The map saved is map-bag's, in stamp order, of exactly the messages that had arrived.
    got = VoxelMap.load(out)
    want = VoxelMap(float(RES), preset("default").method, model=preset("default").model)
    # A live stream fuses cones (rescuemap.live): map-bag's map without the default preset's deconvolution.
    report = map_bag(read_bag(server.prefix_bag(received, tmp_path / "prefix")), want, order="stamp",
                     deconvolve=False)  # fmt: skip
    assert got == want and summary["fused"] == report.fused and 0 < report.fused < 338
    assert summary["skipped"] == report.skipped
    with mcap.open("rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None and s.statistics is not None and s.statistics.message_count > 0
    assert not [p.name for p in tmp_path.rglob("*") if ".tmp" in p.name]


def test_connect_serves_our_viewer_and_stops_it_at_the_end(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import urllib.error
    import urllib.request

    server = BagBridge(bag, speed=100).start()
    out = tmp_path / "live.npz"
    code = main(["live", "--connect", server.url, "--out", str(out), "--view", "0", "--resolution", RES])
    server.join()
    printed = capsys.readouterr().out
    assert code == 0, printed
    url = re.search(r"viewer: (http://127\.0\.0\.1:\d+/)", printed)
    assert url is not None, printed
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(url.group(1), timeout=2)
    assert "readings fused 338" in printed and "snapshots at" in printed
    assert len(VoxelMap.load(out)) > 1000


def test_a_robots_batch_decays_stamp_by_stamp_and_streams_the_robots_frames() -> None:
    """The feed's insertion, without a server: with decay a batch is fused in runs of one stamp (as if each
    stamp's readings had come alone); the frames are the transforms the robot sent, at the batch's newest stamp;
    the beams the last reading of each sensor."""
    from rescuemap.geometry.frames import pose_to_transform, sensor2world
    from rescuemap.live.connected import RobotFeed
    from rescuemap.live.session import LiveConfig, LiveSession
    from rescuemap.mapping.sensors import IR, SONAR

    rng = np.random.default_rng(4)
    n = 12
    base = pose_to_transform(1.0, 2.0, 0.0, yaw=0.3)
    poses = sensor2world(np.repeat(base[None], n, 0), rng.uniform(-1, 1, n), rng.uniform(-0.5, 0.5, n), (0, 0, 0))
    which = np.tile(np.array([0, 1], np.int64), n // 2)
    dist = rng.uniform(0.5, 3.0, n)
    stamps = (10**9 * np.repeat([1, 2, 3, 5], 3)).astype(np.int64)
    specs = [SONAR, IR]
    config = LiveConfig(decay_half_life_s=2.0, changes_every_s=1e9)
    feed = RobotFeed(LiveSession(VoxelMap(0.05, "logodds"), config=config))
    moving = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]])
    feed.add_transforms("world", "base_link", np.array([0, 10 * 10**9]), moving, static=False)
    feed.add_transforms("base_link", "ir", np.array([0]), moving[:1], static=True)
    feed._insert(specs, which, poses, dist, error_m=None, max_reading_voxels=10**6, stamps_ns=stamps)
    want = LiveSession(VoxelMap(0.05, "logodds"), specs, config=config)
    for s in np.unique(stamps):
        sel = stamps == s
        want.fuse(which[sel], poses[sel], dist[sel], stamp_s=s / 1e9)
    assert feed.session.map == want.map and feed.session.decay is not None and feed.session.decay.applied == 3
    tree = feed.session.frames
    assert tree is not None and tree.stamp_s == 5.0
    edges = {(p, c): T for p, c, T in tree.edges}
    assert set(edges) == {("world", "base_link"), ("base_link", "ir")}
    np.testing.assert_allclose(edges["world", "base_link"][:3, 3], [0.5, 0.0, 0.0])  # halfway from 0 to 10 s
    assert [(b.sensor, b.distance_m) for b in feed.session.beams] == [("sonar", dist[-2]), ("ir", dist[-1])]
