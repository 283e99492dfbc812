"""Live: readings/s the live path sustains and the latency from a reading's arrival to its voxels leaving on the
stream, while streaming a map of about a million voxels to a subscribed WebSocket client (issue 18).

The scene is the box room of the tests (:class:`rescuemap.arenas.synthetic.BoxRoom`) at 0.02 m: the map is first
grown to about 1 M voxels by raster scans from other positions, then the timed run fuses a raster scan from one
more position stop by stop (a sonar and an IR reading a call, as ``rescuemap live`` fuses the simulator's stops),
through :class:`rescuemap.live.session.LiveSession` with a :class:`~rescuemap.live.foxglove_sink.FoxgloveSink`
serving 127.0.0.1, and a ``websockets`` client subscribed to the occupied cloud and the changes, counting what
it receives. The readings come from memory, as fast as the session takes them: what is measured is the live
path (fuse, list the changes, encode, send), not the simulator (whose stops come at ~140 a second here).

Latency: per reading, from its arrival in ``fuse`` to the message carrying its voxels handed to the server;
at a rate of R messages a second a reading waits up to 1/R for the next message, so the p95 is measured at
10 Hz (the target, <= 0.2 s) and reported at the default 2 Hz beside it (bounded below by ~0.475 s there).

Baseline in the same run: the same stops fused from memory with ``VoxelMap.insert_mixed`` one stop a call and no
stream (the fusion alone).
"""

from __future__ import annotations

import json
import statistics
import threading
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap.arenas.synthetic import BoxRoom, raster_angles
from rescuemap.geometry.frames import PtzGeometry, pose_to_transform, sensor2world
from rescuemap.live.foxglove_sink import FoxgloveSink
from rescuemap.live.session import LiveConfig, LiveSession
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap

NAME = "live"
RESOLUTION_M = 0.02
TARGET_READINGS_PER_S = 1000
TARGET_LATENCY_S = 0.2
TARGET_VOXELS = 1_000_000

_Stops = tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]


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


def _subscriber(port: int, counts: dict[str, int], ready: threading.Event) -> None:
    from websockets.sync.client import connect

    with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:  # type: ignore[list-item]
        channels: dict[str, int] = {}
        json.loads(ws.recv(timeout=30))  # serverInfo
        while len(channels) < 2:
            msg = json.loads(ws.recv(timeout=30))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c["id"] for c in msg["channels"]})
                channels = {t: i for t, i in channels.items() if t in ("/map/occupied", "/map/changes")}
        subs = [{"id": n, "channelId": channels[t]} for n, t in enumerate(("/map/occupied", "/map/changes"))]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        ready.set()
        try:
            while True:
                frame = ws.recv(timeout=60)
                if isinstance(frame, bytes) and frame[0] == 1:
                    counts["messages"] += 1
                    counts["bytes"] += len(frame)
        except Exception:  # the server stops at the end of the run
            return


def _live_run(base: VoxelMap, stops: _Stops, rate_hz: float) -> dict[str, float]:
    m = base.copy()
    sensor, poses, dist = stops
    sink = FoxgloveSink(port=0)
    counts = {"messages": 0, "bytes": 0}
    ready = threading.Event()
    client = threading.Thread(target=_subscriber, args=(sink.port, counts, ready), daemon=True)
    client.start()
    ready.wait(30)
    sink.wait_for_subscriber(30)
    session = LiveSession(m, (SONAR, IR), [sink], LiveConfig(rate_hz=rate_hz, grid_every_s=1e9))
    t0 = time.perf_counter()
    for i in range(0, dist.size, 2):
        session.fuse(sensor[i : i + 2], poses[i : i + 2], dist[i : i + 2], stamp_s=0.05 * i)
    session.publish()
    seconds = time.perf_counter() - t0
    occupied = len(session.occupied)
    session.close()
    client.join(30)
    return {
        "readings_per_s": dist.size / seconds,
        "latency_p95_s": session.latency_p95_s(),
        "latency_p50_s": float(np.percentile(session.latencies_s, 50)),
        "messages": session.published,
        "rate_hz": session.rate_hz,
        "voxels": len(m),
        "occupied": occupied,
        "received_messages": counts["messages"],
        "received_mb": counts["bytes"] / 1e6,
    }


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
    _live_run(base, _scan(room, 0, np.pi / 8, rng), 10.0)  # warm the kernels and the server
    fast = [_live_run(base, stops, 10.0) for _ in range(repeats)]
    default = [_live_run(base, stops, 2.0) for _ in range(repeats)]
    alone = statistics.median(_fusion_alone(base, stops) for _ in range(repeats))

    def med(runs: list[dict[str, float]], key: str) -> float:
        return float(statistics.median(r[key] for r in runs))

    per_s, p95 = med(fast, "readings_per_s"), med(fast, "latency_p95_s")
    data = {
        "live_readings_per_s": round(per_s, 1),
        "live_latency_p95_s": round(p95, 4),
        "live_rate_hz": 10.0,
        "live_latency_p50_s": round(med(fast, "latency_p50_s"), 4),
        "live_readings_per_s_at_2hz": round(med(default, "readings_per_s"), 1),
        "live_latency_p95_s_at_2hz": round(med(default, "latency_p95_s"), 4),
        "measured_rate_hz": round(med(fast, "rate_hz"), 2),
        "measured_rate_hz_at_2hz": round(med(default, "rate_hz"), 2),
        "fusion_alone_readings_per_s": round(alone, 1),
        "map_voxels": int(med(fast, "voxels")),
        "occupied_voxels": int(med(fast, "occupied")),
        "readings": int(stops[2].size),
        "received_messages": int(med(fast, "received_messages")),
        "received_mb": round(med(fast, "received_mb"), 1),
        "targets": {"readings_per_s": TARGET_READINGS_PER_S, "latency_p95_s": TARGET_LATENCY_S},
        "met": bool(per_s >= TARGET_READINGS_PER_S and p95 <= TARGET_LATENCY_S),
    }
    rows = [
        [f"live readings/s, {data['map_voxels']:,} voxel map streamed at 10 Hz (target >= 1,000)", f"{per_s:,.0f}",
         f"{alone:,.0f}", "fusion alone, one stop a call"],
        ["latency p95, arrival to stream, 10 Hz (target <= 0.2 s)", f"{p95:.3f} s", "-",
         f"p50 {data['live_latency_p50_s']:.3f} s"],
        ["the same at the default 2 Hz: readings/s, latency p95", f"{data['live_readings_per_s_at_2hz']:,.0f}",
         f"{data['live_latency_p95_s_at_2hz']:.3f} s", "a reading waits up to 0.5 s for the next message"],
        ["messages sent / received by the client, 10 Hz", f"{data['received_messages']}",
         f"{data['received_mb']} MB", f"measured rate {data['measured_rate_hz']} Hz"],
    ]  # fmt: skip
    return {"rows": rows, "data": data}
