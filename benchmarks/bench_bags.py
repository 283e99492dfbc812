"""Bags: a ROS 2 bag of 100,000 sensor_msgs/Range messages mapped at 0.05 m (reading + fusing), readings/s.

The bag is a synthetic scan of the box room (rescuemap.arenas.synthetic): raster scans at a step of pi/72 from ten
robot positions, sonar and IR read at each of 50,000 PTZ poses (100,000 Range messages), the base and PTZ
joints on /tf at every pose (50,000 TFMessages), the mounts on /tf_static. The issue's target is 20,000
readings/s for ``rescuemap map-bag`` on it (read the bag, decode, interpolate tf, fuse).

Baselines measured in the same run: the same readings fused from memory (``VoxelMap.insert_readings``, the
fusion alone), reading the bag alone, and decoding every message with rosbags' generic deserializer (what
reading would cost without the vectorised Range decoder).

The same readings in a Jazzy bag whose Range messages carry a variance (one timed run): each reading's own
error E = 2 sqrt(variance) goes to the map (``insert_readings(..., error_m=E)``), checked equal to the map of
those errors fused from memory.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap.agent.replay import map_bag, recorded_spec
from rescuemap.arenas.synthetic import BoxRoom, raster_angles
from rescuemap.geometry.frames import PtzGeometry, pose_to_transform
from rescuemap.io.bags import Storage, as_recorded, read_bag, write_readings_bag
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap

NAME = "bags"
RESOLUTION_M = 0.05
N_MESSAGES = 100_000
TARGET_PER_S = 20_000


def _batches(n_poses: int) -> list[ReadingBatch]:
    """Sonar and IR batches of ``n_poses`` PTZ poses, raster scans from successive positions in the box room."""
    room = BoxRoom()
    ptz = PtzGeometry()
    angles = raster_angles(np.pi / 72, ptz)
    rng = np.random.default_rng(0)
    rows: dict[str, list[ReadingBatch]] = {"sonar": [], "ir": []}
    done, k = 0, 0
    while done < n_poses:
        take = min(len(angles), n_poses - done)
        a = angles[:take]
        base = pose_to_transform(0.8 + 0.25 * (k % 5), 0.8 + 0.5 * (k // 5), 0.0, yaw=0.4 * k)
        stamps = 1_700_000_000.0 + 0.02 * np.arange(done, done + take, dtype=np.float64)
        for spec in (SONAR, IR):
            J = np.stack([ptz.tilt2base(p, t) for p, t in a])
            J[:, :3, 3] += np.einsum("nij,j->ni", J[:, :3, :3], spec.mount_xyz_m)
            poses = base @ J
            dist = room.read(spec, poses, rng)
            rows[spec.name].append(ReadingBatch(spec.name, stamps, dist, poses, np.repeat(base[None], take, 0),
                                                a[:, 0], a[:, 1]))  # fmt: skip
        done += take
        k += 1
    return [ReadingBatch.concatenate(rows["sonar"]), ReadingBatch.concatenate(rows["ir"])]


def _variances(batches: list[ReadingBatch]) -> dict[str, NDArray[np.float64]]:
    """Each reading's variance, 1e-4 to 4e-3 m^2 (E = 2 to 12.6 cm at k = 2), as a driver might report it."""
    rng = np.random.default_rng(1)
    return {b.sensor: rng.uniform(1e-4, 4e-3, len(b)) for b in batches}


def _generic_decode(path: Path) -> float:
    from rosbags.highlevel import AnyReader

    t0 = time.perf_counter()
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
    return time.perf_counter() - t0


def run(quick: bool) -> dict[str, Any]:
    repeats = 1 if quick else 3
    batches = _batches(N_MESSAGES // 2)
    with tempfile.TemporaryDirectory(prefix="rescuemap-bench-bags-") as tmp:
        path = write_readings_bag(Path(tmp) / "scan", batches)
        # Warm the compiled kernels (and the page cache) once.
        map_bag(read_bag(path), VoxelMap(RESOLUTION_M, "bayes"))
        full, read_only, fused = [], [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            contents = read_bag(path)
            t1 = time.perf_counter()
            m = VoxelMap(RESOLUTION_M, "bayes")
            report = map_bag(contents, m)
            t2 = time.perf_counter()
            full.append(t2 - t0)
            read_only.append(t1 - t0)
            ref = VoxelMap(RESOLUTION_M, "bayes")
            recs = [as_recorded(b) for b in batches]
            t3 = time.perf_counter()
            for b, spec in zip(recs, (SONAR, IR), strict=True):
                ref.insert_readings(recorded_spec(spec), b.sensor2world, b.distance_m)
            fused.append(time.perf_counter() - t3)
        generic = _generic_decode(path)
        equal = m == ref
        var = _variances(batches)
        # dict(): write_readings_bag asks for a dict[str, ArrayLike], and a dict's value type is invariant
        jazzy = write_readings_bag(Path(tmp) / "scan_jazzy", batches, distro="jazzy", variances=var)
        t0 = time.perf_counter()
        m_var = VoxelMap(RESOLUTION_M, "bayes")
        contents_var = read_bag(jazzy)
        report_var = map_bag(contents_var, m_var)
        seconds_var = time.perf_counter() - t0
        ref_var = VoxelMap(RESOLUTION_M, "bayes")
        for b, spec in zip(recs, (SONAR, IR), strict=True):
            v = var[b.sensor].astype(np.float32).astype(np.float64)
            # At the poses the bag's tf gives: its quaternions move a pose by up to ~1e-15, which can move a
            # float32 voxel value by one ulp once Region I's width differs from reading to reading.
            poses, _ = contents_var.tf.lookup("world", b.sensor, np.round(b.stamp_s * 1e9).astype(np.int64))
            ref_var.insert_readings(recorded_spec(spec), poses, b.distance_m, error_m=2 * np.sqrt(v))
        equal_var = m_var == ref_var
        others: dict[Storage, float] = {}
        if not quick:  # the same bag stored as MCAP and as ROS 1: one timed run each
            storages: tuple[tuple[Storage, str], ...] = (("mcap", "scan_mcap"), ("ros1", "scan.bag"))
            for storage, name in storages:
                other = write_readings_bag(Path(tmp) / name, batches, storage=storage)
                t0 = time.perf_counter()
                map_bag(read_bag(other), VoxelMap(RESOLUTION_M, "bayes"))
                others[storage] = time.perf_counter() - t0
    n = report.fused
    rate = n / statistics.median(full)
    rate_fuse = n / statistics.median(fused)
    rate_read = n / statistics.median(read_only)
    rate_generic = N_MESSAGES / generic  # readings/s when every message (Range and tf) goes through rosbags
    rows = [
        ["map-bag readings/s (read + fuse, 0.05 m)", f"{rate:,.0f}", f"target {TARGET_PER_S:,}",
         f"{rate / TARGET_PER_S:.2f}x target: {'pass' if rate >= TARGET_PER_S else 'FAIL'}"],
        ["  fusion from memory readings/s", f"{rate_fuse:,.0f}", "-", f"bag path at {rate / rate_fuse:.2f} of it"],
        ["  reading the bag alone readings/s", f"{rate_read:,.0f}", f"{rate_generic:,.0f} with rosbags' decoder",
         f"{rate_read / rate_generic:.2f}x (vectorised Range, compiled tf decoders)"],
        ["  readings fused / voxels", f"{n:,} / {len(m):,}", f"{len(ref):,} voxels from memory",
         "maps equal" if equal else "MAPS DIFFER"],
    ]  # fmt: skip
    r = report_var.fused / seconds_var
    rows.append(
        [
            "  map-bag readings/s, Jazzy bag with variances",
            f"{r:,.0f}",
            f"{report_var.variance_used:,} readings with E = 2 sqrt(variance)",
            f"{r / rate:.2f}x the plain bag (one run); {'maps equal' if equal_var else 'MAPS DIFFER'}",
        ]
    )
    for storage, seconds in others.items():
        r = n / seconds
        rows.append([f"  map-bag readings/s, {storage} bag", f"{r:,.0f}", f"target {TARGET_PER_S:,}",
                     f"{r / TARGET_PER_S:.2f}x target (one run)"])  # fmt: skip
    return {
        "rows": rows,
        "data": {
            "messages": N_MESSAGES,
            "readings_fused": n,
            "resolution_m": RESOLUTION_M,
            "seconds_map_bag": full,
            "seconds_read_only": read_only,
            "seconds_fuse_from_memory": fused,
            "seconds_rosbags_generic_decode": generic,
            "readings_per_s": rate,
            "target_readings_per_s": TARGET_PER_S,
            "maps_equal": bool(equal),
            "seconds_map_bag_other_storage": others,
            "seconds_map_bag_jazzy_variance": seconds_var,
            "readings_own_variance": report_var.variance_used,
            "maps_equal_variance": bool(equal_var),
        },
    }
