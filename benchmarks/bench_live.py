"""Live: readings/s the live path sustains and the latency from a reading's arrival to its voxels leaving on the
stream, while streaming a map of about a million voxels to a subscribed WebSocket client (issue 18).

The scene is the box room of the tests (:class:`rescuemap.arenas.synthetic.BoxRoom`) at 0.02 m: the map is first
grown to about 1 M voxels by raster scans from other positions, then the timed run fuses a raster scan from one
more position stop by stop (a sonar and an IR reading a call, as ``rescuemap live`` fuses the simulator's stops),
through :class:`rescuemap.live.session.LiveSession` with a :class:`~rescuemap.live.foxglove_sink.FoxgloveSink`
serving 127.0.0.1, and a ``websockets`` client subscribed to the occupied cloud and the changes, noting when each
message reaches it. The readings come from memory, as fast as the session takes them: what is measured is the
live path (fuse, list the changes, encode, send, receive), not the simulator (whose stops come at ~140 a second
here).

Latency, per reading: from its arrival in ``fuse`` to the moment the first message carrying its voxels reaches
the client (a frame of changes, ``/map/changes``, which goes before the frame's whole cloud when the frame is a
snapshot): each message is matched by its log time (the stamp of the newest reading in it) to the readings it
carries. Also reported: the session's own figure, to the moment the frame was handed to the server.

Runs, in the same process: the default settings (snapshots at 2 Hz, changes every 0.05 s), the same at 10 Hz,
and at 2 Hz with a frame of changes after every stop (``changes_every_s=0``: the latency floor, at the cost of a
message per stop). Baseline in the same run: the same stops fused from memory with ``VoxelMap.insert_mixed`` one
stop a call and no stream (the fusion alone).
"""

from __future__ import annotations

import json
import statistics
import struct
import threading
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap.arenas.synthetic import BoxRoom, raster_angles
from rescuemap.geometry.frames import PtzGeometry, pose_to_transform, sensor2world
from rescuemap.live.foxglove_sink import FoxgloveSink
from rescuemap.live.session import CHANGES_EVERY_S, LiveConfig, LiveSession
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap

NAME = "live"
RESOLUTION_M = 0.02
TARGET_READINGS_PER_S = 1000
TARGET_LATENCY_S = 0.2
TARGET_VOXELS = 1_000_000

_Stops = tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]
_TOPICS = ("/map/occupied", "/map/changes")


def _scan(room: BoxRoom, k: int, step_rad: float, rng: np.random.Generator) -> _Stops:
    """A raster from the k-th position: sensor (2n,), poses (2n, 4, 4), distances (2n,), sonar then IR a stop."""
    a = raster_angles(step_rad, PtzGeometry())
    base = pose_to_transform(0.8 + 0.3 * (k % 5), 0.8 + 0.6 * (k // 5), 0.0, yaw=0.5 * k)
    bases = np.repeat(base[None], len(a), 0)
    poses = np.stack([sensor2world(bases, a[:, 0], a[:, 1], s.mount_xyz_m) for s in (SONAR, IR)], 1)
    dist = np.stack([room.read(s, poses[:, i], rng) for i, s in enumerate((SONAR, IR))], 1)
    return np.tile(np.array([0, 1], np.int64), len(a)), poses.reshape(-1, 4, 4), dist.reshape(-1)


def _prefilled(room: BoxRoom, rng: np.random.Generator) -> VoxelMap:
    m = VoxelMap(RESOLUTION_M, "logodds", model="default")
    k = 1
    while len(m) < TARGET_VOXELS:
        m.insert_mixed([SONAR, IR], *_scan(room, k, np.pi / 36, rng))
        k += 1
    return m


def _subscriber(port: int, got: dict[str, list[Any]], ready: threading.Event) -> None:
    """Subscribe to the occupied cloud and the changes; note each message's size, and for the changes their log
    time (ns) and the wall time they arrived (the session's clock, ``time.monotonic``)."""
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    with connect(f"ws://127.0.0.1:{port}", subprotocols=[Subprotocol("foxglove.sdk.v1")], max_size=None) as ws:
        channels: dict[str, int] = {}
        json.loads(ws.recv(timeout=30))  # serverInfo
        while len(channels) < 2:
            msg = json.loads(ws.recv(timeout=30))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c["id"] for c in msg["channels"]})
                channels = {t: i for t, i in channels.items() if t in _TOPICS}
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": n, "channelId": channels[t]}
                                                                 for n, t in enumerate(_TOPICS)]}))  # fmt: skip
        ready.set()
        try:
            while True:
                frame = ws.recv(timeout=60)
                if isinstance(frame, bytes) and frame[0] == 1:
                    now = time.monotonic()
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    got["bytes"].append(len(frame))
                    if _TOPICS[sub] == "/map/changes":
                        got["changes_at"].append(now)
                        got["changes_log_ns"].append(log_time)
        except Exception as err:  # the server stops at the end of the run (or the client failed: reported)
            got["error"] = [f"{type(err).__name__}: {err}"]
            return


def _live_run(base: VoxelMap, stops: _Stops, rate_hz: float, changes_every_s: float) -> dict[str, float]:
    m = base.copy()
    sensor, poses, dist = stops
    sink = FoxgloveSink(port=0)
    got: dict[str, list[Any]] = {"bytes": [], "changes_at": [], "changes_log_ns": [], "error": []}
    ready = threading.Event()
    client = threading.Thread(target=_subscriber, args=(sink.port, got, ready), daemon=True)
    client.start()
    ready.wait(30)
    sink.wait_for_subscriber(30)
    config = LiveConfig(rate_hz=rate_hz, changes_every_s=changes_every_s, grid_every_s=1e9)
    session = LiveSession(m, (SONAR, IR), [sink], config)
    arrival = np.empty(dist.size // 2)
    t0 = time.perf_counter()
    for k, i in enumerate(range(0, dist.size, 2)):
        arrival[k] = time.monotonic()
        session.fuse(sensor[i : i + 2], poses[i : i + 2], dist[i : i + 2], stamp_s=_stamp_s(k))
    session.publish()
    seconds = time.perf_counter() - t0
    occupied = len(session.occupied)
    # The server drops what it has not sent yet when it stops: wait until the client has every frame so far.
    deadline = time.monotonic() + 60
    while len(got["changes_at"]) < session.published and time.monotonic() < deadline:
        time.sleep(0.01)
    session.close()
    client.join(60)
    # Each stop's first message: the first frame of changes whose log time (its newest reading's stamp) is at
    # or after the stop's own.
    log_ns = np.asarray(got["changes_log_ns"], np.int64)
    if log_ns.size == 0:
        raise RuntimeError(f"the client received no frame of changes of the {session.published} sent ({got['error']})")
    stamps_ns = np.round(_stamp_s(np.arange(arrival.size)) * 1e9).astype(np.int64)
    first = np.searchsorted(log_ns, stamps_ns)
    missed = int(np.count_nonzero(first >= log_ns.size))
    received = np.asarray(got["changes_at"])[np.minimum(first, log_ns.size - 1)] - arrival
    return {
        "readings_per_s": dist.size / seconds,
        "latency_p95_s": float(np.percentile(received, 95)),
        "latency_p50_s": float(np.percentile(received, 50)),
        "latency_sent_p95_s": session.latency_p95_s(),
        "missed": missed,
        "frames": session.published,
        "snapshots": session.snapshots,
        "rate_hz": session.rate_hz,
        "voxels": len(m),
        "occupied": occupied,
        "received_messages": len(got["bytes"]),
        "received_mb": sum(got["bytes"]) / 1e6,
    }


def _stamp_s(k: Any) -> Any:
    """The robot's clock at stop ``k``: a stop every 0.05 s."""
    return 0.05 * np.asarray(k, np.float64) if np.ndim(k) else 0.05 * float(k)


def _fusion_alone(base: VoxelMap, stops: _Stops) -> float:
    m = base.copy()
    sensor, poses, dist = stops
    t0 = time.perf_counter()
    for i in range(0, dist.size, 2):
        m.insert_mixed([SONAR, IR], sensor[i : i + 2], poses[i : i + 2], dist[i : i + 2])
    return dist.size / (time.perf_counter() - t0)


def run(quick: bool) -> dict[str, Any]:
    repeats = 1 if quick else 3
    rng = np.random.default_rng(0)
    room = BoxRoom()
    base = _prefilled(room, rng)
    stops = _scan(room, 0, np.pi / (24 if quick else 48), rng)
    _live_run(base, _scan(room, 0, np.pi / 8, rng), 10.0, CHANGES_EVERY_S)  # warm the kernels and the server
    runs: dict[str, list[dict[str, float]]] = {"default": [], "10hz": [], "every_stop": []}
    for _ in range(repeats):  # interleaved: the machine's load falls on every setting alike
        runs["default"].append(_live_run(base, stops, 2.0, CHANGES_EVERY_S))
        runs["10hz"].append(_live_run(base, stops, 10.0, CHANGES_EVERY_S))
        runs["every_stop"].append(_live_run(base, stops, 2.0, 0.0))
    alone = statistics.median(_fusion_alone(base, stops) for _ in range(repeats))

    def med(name: str, key: str) -> float:
        return float(statistics.median(r[key] for r in runs[name]))

    per_s, p95 = med("default", "readings_per_s"), med("default", "latency_p95_s")
    data = {
        "live_readings_per_s": round(per_s, 1),
        "live_latency_p95_s": round(p95, 4),
        "live_rate_hz": 2.0,
        "live_changes_every_s": CHANGES_EVERY_S,
        "live_latency_p50_s": round(med("default", "latency_p50_s"), 4),
        "live_latency_sent_p95_s": round(med("default", "latency_sent_p95_s"), 4),
        "live_readings_per_s_at_10hz": round(med("10hz", "readings_per_s"), 1),
        "live_latency_p95_s_at_10hz": round(med("10hz", "latency_p95_s"), 4),
        "live_readings_per_s_every_stop": round(med("every_stop", "readings_per_s"), 1),
        "live_latency_p95_s_every_stop": round(med("every_stop", "latency_p95_s"), 4),
        "measured_rate_hz": round(med("default", "rate_hz"), 2),
        "measured_rate_hz_at_10hz": round(med("10hz", "rate_hz"), 2),
        "frames": int(med("default", "frames")),
        "frames_every_stop": int(med("every_stop", "frames")),
        "readings_without_a_message": int(max(r["missed"] for rs in runs.values() for r in rs)),
        "fusion_alone_readings_per_s": round(alone, 1),
        "map_voxels": int(med("default", "voxels")),
        "occupied_voxels": int(med("default", "occupied")),
        "readings": int(stops[2].size),
        "received_messages": int(med("default", "received_messages")),
        "received_mb": round(med("default", "received_mb"), 1),
        "targets": {"readings_per_s": TARGET_READINGS_PER_S, "latency_p95_s": TARGET_LATENCY_S},
        "met": bool(per_s >= TARGET_READINGS_PER_S and p95 <= TARGET_LATENCY_S),
    }
    d = data
    rows = [
        [f"live readings/s, {d['map_voxels']:,} voxel map streamed, default (2 Hz, changes every "
         f"{CHANGES_EVERY_S:g} s; target >= 1,000)", f"{per_s:,.0f}", f"{alone:,.0f}", "fusion alone, one stop a call"],
        ["latency p95, arrival to the client, default (target <= 0.2 s)", f"{p95:.3f} s",
         f"{d['live_latency_sent_p95_s']:.3f} s", f"to the server; p50 to the client {d['live_latency_p50_s']:.3f} s"],
        ["the same with snapshots at 10 Hz: readings/s, latency p95", f"{d['live_readings_per_s_at_10hz']:,.0f}",
         f"{d['live_latency_p95_s_at_10hz']:.3f} s", f"measured rate {d['measured_rate_hz_at_10hz']} Hz"],
        ["2 Hz, a frame of changes after every stop: readings/s, latency p95",
         f"{d['live_readings_per_s_every_stop']:,.0f}", f"{d['live_latency_p95_s_every_stop']:.3f} s",
         f"{d['frames_every_stop']} frames against {d['frames']}"],
        ["messages / MB received by the client, default", f"{d['received_messages']}", f"{d['received_mb']} MB",
         f"measured rate {d['measured_rate_hz']} Hz"],
    ]  # fmt: skip
    return {"rows": rows, "data": data}
