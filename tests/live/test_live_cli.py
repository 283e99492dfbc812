"""``rescuemap live`` end to end: the MCAP it writes read back with the ``mcap`` package, a WebSocket client of
its Foxglove server, the map it saves equal to the batch map of the same scan, Ctrl-C, and its bad flags."""

from __future__ import annotations

import base64
import json
import math
import os
import re
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from protobuf_wire import as_bytes, descriptor, message

from rescuemap.cli import main
from rescuemap.live.foxglove_sink import TOPICS
from rescuemap.mapping.voxelmap import VoxelMap

#: A short raster: 7 x 4 stops in front of position 1 of the yellow arena.
SHORT = ["--arena", "yellow", "--pan-deg", "-30", "30", "--tilt-deg", "-10", "20", "--step-deg", "10"]
SRC = str(Path(__file__).resolve().parents[2] / "src")


def _batch_map() -> VoxelMap:
    """The batch path on the same scan: run_scan, then build_map of both sensors, the default preset, each reading
    a cone or a line as a live stream fuses it (no deconvolution of the sonar's sweep: :mod:`rescuemap.live`)."""
    from rescuemap.agent.build import build_map
    from rescuemap.agent.scan import ScanConfig, raster, run_scan
    from rescuemap.mapping.fusion import make_fusion
    from rescuemap.sim import MujocoBackend, SimConfig

    r = math.radians
    cfg = ScanConfig(pan_min_rad=r(-30), pan_max_rad=r(30), tilt_min_rad=r(-10), tilt_max_rad=r(20), step_rad=r(10))
    backend = MujocoBackend("yellow", config=SimConfig(noise_seed=0), start="1")
    scan = run_scan(backend, *raster(cfg), position="1", settle_timeout_s=cfg.settle_timeout_s)
    return build_map(scan, "both", ideal=False, fusion=make_fusion("logodds"), resolution_m=0.02, model="default",
                     specs={"sonar": backend.sonar, "ir": backend.ir}, deconvolve=False)  # fmt: skip


def _points(payload: bytes, schema: bytes) -> np.ndarray:
    m = message(payload, schema, "PointCloud")
    assert m["point_stride"] == [12]
    return (
        np.frombuffer(as_bytes(m["data"][0]), np.float32).reshape(-1, 3)
        if "data" in m
        else np.empty((0, 3), np.float32)
    )


def test_live_writes_an_mcap_and_the_batch_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mcap, out = tmp_path / "run.mcap", tmp_path / "live.npz"
    args = ["live", *SHORT, "--mcap", str(mcap), "--out", str(out), "--rate", "50", "--changes-every", "0"]
    assert main([*args, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    live = VoxelMap.load(out)
    assert live == _batch_map()  # bit for bit: the same keys, the same float32 values, the same settings
    assert live.deconvolved is None and "deconvolve" not in live.header()
    assert summary["voxels"] == len(live) and summary["stops"] == 28 and not summary["interrupted"]
    # map-bag's keys where they mean the same: the 56 readings all went in (the simulator's are all valid or
    # no-returns), under the limit per reading.
    assert summary["fused"] == 56 and summary["skipped"] == {} == summary["first_skipped"]
    assert summary["limits"] == {"max_reading_voxels": 4194304}
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o600 and stat.S_IMODE(os.stat(mcap).st_mode) == 0o600
    with mcap.open("rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        assert s is not None and s.statistics is not None
        topics = {c.topic: s.schemas[c.schema_id].name for c in s.channels.values()}
        assert topics == TOPICS
        counts = {s.channels[cid].topic: n for cid, n in s.statistics.channel_message_counts.items()}
        # --changes-every 0: a frame of changes after each of the 28 stops, and the last one; the whole occupied
        # set with the snapshots among them (at most 50 a second, and the last).
        n, snapshots = summary["stream"]["frames"], summary["stream"]["snapshots"]
        assert n == 29 and 2 <= snapshots <= n
        assert counts["/map/changes"] == counts["/tf"] == counts["/scene"] == n
        assert counts["/map/occupied"] == snapshots and 1 <= counts["/map/grid"] <= snapshots
        clouds = [(descriptor(sch), msg.data) for sch, ch, msg in reader.iter_messages(topics=["/map/occupied"])]
    sizes = [_points(d, sch).shape[0] for sch, d in clouds]
    assert sizes[0] < sizes[-1] == summary["occupied"]
    np.testing.assert_array_equal(_points(clouds[-1][1], clouds[-1][0]), live.occupied().astype(np.float32))


def _start(args: list[str], tmp_path: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": SRC}
    return subprocess.Popen([sys.executable, "-m", "rescuemap.cli", "live", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)  # fmt: skip


def test_a_websocket_client_sees_the_map_grow(tmp_path: Path) -> None:
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    out = tmp_path / "live.npz"
    # A message after every stop (the rate's bound is never reached): on a quiet machine the short scan ends in
    # well under a second, too soon for a few messages at a rate of 20 a second.
    proc = _start([*SHORT, "--foxglove", "0", "--wait-viewer", "60", "--out", str(out), "--rate", "1000"], tmp_path)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("foxglove: ws://127.0.0.1:"), line
        found = re.match(r"foxglove: ws://127\.0\.0\.1:(\d+) ", line)
        assert found is not None, line
        port = int(found.group(1))
        sizes: list[int] = []
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[Subprotocol("foxglove.sdk.v1")], open_timeout=30) as ws:
            info = json.loads(ws.recv(timeout=30))
            assert info["op"] == "serverInfo"
            channels: dict[str, dict[str, object]] = {}
            while len(channels) < len(TOPICS):
                msg = json.loads(ws.recv(timeout=30))
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            assert {t: c["schemaName"] for t, c in channels.items()} == TOPICS
            occupied = channels["/map/occupied"]
            assert occupied["encoding"] == "protobuf"
            schema = base64.b64decode(str(occupied["schema"]))
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": occupied["id"]}]}))
            try:
                while True:
                    frame = ws.recv(timeout=60)
                    if isinstance(frame, bytes) and frame[0] == 1:  # message data: op, subscription, log time
                        assert int.from_bytes(frame[1:5], "little") == 7
                        sizes.append(_points(frame[13:], schema).shape[0])
            except Exception:  # the server stops at the end of the run: the connection closes
                pass
        assert proc.wait(timeout=120) == 0, proc.stderr.read() if proc.stderr else ""
    finally:
        proc.kill()
    final = VoxelMap.load(out)
    assert len(sizes) >= 3
    assert sizes[0] < sizes[-1] == final.occupied().shape[0]


@pytest.mark.slow
def test_ctrl_c_stops_the_scan_and_saves_the_map(tmp_path: Path) -> None:
    out, mcap = tmp_path / "live.npz", tmp_path / "run.mcap"
    full = ["--arena", "yellow", "--step-deg", "4"]  # 46 x 46 stops: far longer than the test waits
    proc = _start([*full, "--out", str(out), "--mcap", str(mcap), "--save-every", "0.5"], tmp_path)
    try:
        deadline = time.monotonic() + 120
        while not out.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        assert out.exists(), proc.stderr.read() if proc.stderr else ""
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert "interrupted after" in stdout
    saved = VoxelMap.load(out)
    assert len(saved) > 0 and f"({len(saved)} voxels" in stdout
    with mcap.open("rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None and s.statistics is not None and s.statistics.message_count > 0
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--out", "m.npz"], "needs --arena NAME"),
        (["--arena", "yellow"], "nowhere to send the map"),
        (["--arena", "yellow", "--out", "m.npz", "--rate", "0"], "--rate must be > 0"),
        (["--arena", "yellow", "--out", "m.npz", "--decay-half-life", "-2"], "half_life_s must be > 0"),
        (["--arena", "yellow", "--mcap", "r.mcap", "--save-every", "5"], "--save-every needs --out MAP"),
        (["--arena", "yellow", "--out", "m.npz", "--allow-remote"], "no server was asked for"),
        (["--arena", "yellow", "--foxglove", "70000"], r"a port in \[0, 65535\]"),
        (["--arena", "yellow", "--out", "m.npz", "--wait-viewer", "3"], "--wait-viewer needs --foxglove"),
        (["--arena", "yellow", "--out", "x", "--mcap", "x"], "--mcap and --out name the same file"),
        (["--arena", "yellow", "--out", "m.npz", "--method", "dumb", "--decay-half-life", "5"], "log-odds map"),
        (["--arena", "nowhere", "--out", "m.npz"], "unknown arena 'nowhere'; known arenas: yellow"),
        (["--arena", "yellow", "--position", "9", "--out", "m.npz"], "has no position '9'"),
        (["--arena", "yellow", "--out", "m.npz", "--step-deg", "0"], "step_rad"),
        (["--arena", "yellow", "--view", "70000"], r"--view must be a port in \[0, 65535\]"),
        (["--connect", "ws://127.0.0.1:9", "--arena", "yellow", "--out", "m.npz"], "--arena belong to the simulated"),
        (["--connect", "ws://127.0.0.1:9", "--view", "0"], "--connect needs --out MAP"),
        (["--connect", "ws://127.0.0.1:9", "--out", "m.npz", "--changes-every", "-1"], "changes_every_s must be"),
        (["--arena", "yellow", "--out", "m.npz", "--duration", "3"], "--duration is about --connect"),
    ],
)
def test_bad_flags_are_one_line_errors(
    args: list[str], match: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["live", *args]) == 1
    err = capsys.readouterr().err
    assert err.startswith("rescuemap: error: ") and err.count("\n") == 1
    assert re.search(match, err), err
    assert not list(tmp_path.iterdir())  # nothing written


def test_existing_outputs_are_refused_without_force(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "m.npz").write_bytes(b"keep")
    (tmp_path / "r.mcap").write_bytes(b"keep")
    assert main(["live", *SHORT, "--out", str(tmp_path / "m.npz")]) == 1
    assert "--out" in (err := capsys.readouterr().err) and "exists already (give --force" in err
    assert main(["live", *SHORT, "--mcap", str(tmp_path / "r.mcap")]) == 1
    assert "--mcap" in capsys.readouterr().err
    assert (tmp_path / "m.npz").read_bytes() == b"keep" and (tmp_path / "r.mcap").read_bytes() == b"keep"


def test_a_port_in_use_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["live", *SHORT, "--foxglove", str(port), "--mcap", str(tmp_path / "r.mcap")]) == 1
    assert f"--foxglove {port}: cannot listen on 127.0.0.1:{port}" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # the MCAP file begun for the run is gone with it


def test_view_serves_the_map_and_ends_with_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--view 0``: our viewer on a free port of 127.0.0.1, updated during the scan, stopped when the run ends
    (the page itself is checked in headless Chromium in tests/viewer/test_live_page.py)."""
    import urllib.error
    import urllib.request

    out = tmp_path / "m.npz"
    assert main(["live", *SHORT, "--view", "0", "--out", str(out), "--rate", "50"]) == 0
    printed = capsys.readouterr().out
    url = re.search(r"viewer: (http://127\.0\.0\.1:\d+/)", printed)
    assert url is not None, printed
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(url.group(1), timeout=2)
    assert len(VoxelMap.load(out)) > 0


def test_the_help_gives_the_sessions_default_cadence(capsys: pytest.CaptureFixture[str]) -> None:
    from rescuemap.live.session import CHANGES_EVERY_S

    with pytest.raises(SystemExit):
        main(["live", "--help"])
    assert f"(default {CHANGES_EVERY_S:g}, the session's CHANGES_EVERY_S" in " ".join(capsys.readouterr().out.split())
