"""The sonar's raster-scan build alone (issue 19 item 4), in CPU seconds: ``python -m benchmarks.sonar_scan``.

The workload is ``bench_core``'s: the thesis's raster scan of the box room (5,184 sonar readings). For each
fusion method it times, on one thread, building the map from nothing and inserting the same scan again into the
built map ("steady"), and the cone kernel alone (every reading's voxels and P, no store). Each figure is the
median of ``--repeats`` runs of ``time.process_time``: on a machine shared with other work the wall clock
measures the others' load, the CPU time this process's work. It prints one JSON record, with a digest of each
built map (keys and value bytes) so that two versions of the code run side by side can be shown to build the
same maps.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.bench_core import _median_time

METHODS = ("dumb", "bayes", "logodds")


def _median_cpu(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    return _median_time(fn, repeats, clock=time.process_time)


def run(resolution_m: float, repeats: int, methods: tuple[str, ...] = METHODS) -> dict[str, Any]:
    """The record of one run: voxel updates per CPU second of each method (build, steady, kernel alone)."""
    import numba

    from rescuemap.arenas.synthetic import BoxRoom, raster_poses
    from rescuemap.mapping.beams import beam_model, prepare_beams
    from rescuemap.mapping.sensor_model import beam_voxels, scratch_buffers
    from rescuemap.mapping.sensors import SONAR
    from rescuemap.mapping.voxelmap import VoxelMap

    @numba.njit(nogil=True)
    def all_voxels(model: Any, beams: Any, keys: Any, p: Any, region: Any) -> tuple[int, float]:
        total = 0
        check = 0.0
        for b in range(beams.reading.size):
            n = beam_voxels(model, beams, b, keys, p, region)
            total += n
            check += p[n - 1] if n > 0 else 0.0  # the values are used, so none of the work is optimised away
        return total, check

    scan = raster_poses(SONAR, (0.8, 1.5, 0.0), SONAR.half_angle_rad)
    dist = BoxRoom().read(SONAR, scan, np.random.default_rng(0))
    rec: dict[str, Any] = {"resolution_m": resolution_m, "readings": len(scan), "repeats": repeats}
    for method in methods:
        VoxelMap(0.05, method, threads=1).insert_readings(SONAR, scan[:50], dist[:50])  # compile first

        def build(method: str = method) -> tuple[int, VoxelMap]:
            m = VoxelMap(resolution_m, method, threads=1)
            return m.insert_readings(SONAR, scan, dist).voxel_updates, m

        t_build, (updates, m) = _median_cpu(build, repeats)

        def steady(m: VoxelMap = m) -> Any:
            return m.insert_readings(SONAR, scan, dist)

        t_steady, st = _median_cpu(steady, repeats)
        # The kernel alone, on the beams the map itself made (its model and preparation).
        model = beam_model([SONAR], resolution_m, models=m.sensor_models([SONAR]), binary=m.fusion.binary)
        beams, _ = prepare_beams([SONAR], model, np.zeros(len(scan), np.int64), scan, dist)

        bufs = scratch_buffers(1 << 18)

        def kernel_only(model: Any = model, beams: Any = beams, bufs: Any = bufs) -> Any:
            return all_voxels(model, beams, *bufs)

        kernel_only()
        t_kernel, (voxels, _) = _median_cpu(kernel_only, repeats)
        fresh = VoxelMap(resolution_m, method, threads=1)
        fresh.insert_readings(SONAR, scan, dist)
        digest = hashlib.sha256(fresh.keys.tobytes() + fresh.values.tobytes()).hexdigest()[:16]
        rec[method] = {
            "voxel_updates": updates,
            "build_per_cpu_s": updates / t_build,
            "steady_per_cpu_s": st.voxel_updates / t_steady,
            "kernel_per_cpu_s": voxels / t_kernel,
            "voxels": len(fresh),
            "map_digest": digest,
        }
    rec["load"] = os.getloadavg()[0]
    return rec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--resolution", type=float, default=0.02)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--methods", nargs="*", default=list(METHODS), choices=METHODS)
    args = parser.parse_args()
    print(json.dumps(run(args.resolution, args.repeats, tuple(args.methods))))


if __name__ == "__main__":
    main()
