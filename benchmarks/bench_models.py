"""The sensor models' desktop cost: the default model's cost per voxel against Murphy's (issue 15, item 4).

One batch of sonar readings (a raster of the synthetic box room from one base pose, noisy) is fused into an
empty log-odds map at 0.02 m with each model, repeated and interleaved so that the machine's load hits every
model alike; the cost per voxel is the median CPU time (one insertion thread, ``time.process_time``: the
machines are shared, and a second thread's wait for a core would count in the wall clock) over the voxel
updates the insertion reports (every model touches the same voxels: they share the cone's discretisation).
``default_model_cost_ratio`` is the default model's cost per voxel over Murphy's (target <= 1.5), the default as
``VoxelMap(model="default")`` resolves it (``default_model_params``: the ``Spread()`` of today, whatever its
``free_falloff``); ``spread_cost_ratio`` gives the spread model's ratio with each value of ``free_falloff``.
"""

from __future__ import annotations

import math
import statistics
import time
from typing import Any

import numpy as np

from rescuemap.arenas.synthetic import BoxRoom, raster_poses
from rescuemap.mapping.models import DEFAULT_MODEL, MODEL_NAMES, ModelLike, Spread, resolve_model
from rescuemap.mapping.sensors import SONAR
from rescuemap.mapping.voxelmap import VoxelMap

NAME = "models"
#: The target of the issue: the default model's cost per voxel within 1.5 times Murphy's.
TARGET_RATIO = 1.5


def _readings(step_deg: float) -> tuple[np.ndarray, np.ndarray]:
    poses = raster_poses(SONAR, (1.0, 1.2, 0.3), math.radians(step_deg))
    return poses, BoxRoom().read(SONAR, poses, np.random.default_rng(0))


#: The spread model with each value of its free_falloff (a cone's Region II with or without the angular fall-off).
FALLOFF_VARIANTS: dict[str, Spread] = {
    f"spread free_falloff={str(v).lower()}": Spread(free_falloff=v) for v in (True, False)
}


def _cost(model: ModelLike, poses: np.ndarray, dist: np.ndarray) -> float:
    """CPU seconds per voxel update of one insertion into a fresh map, on one thread."""
    m = VoxelMap(0.02, "logodds", model=model, threads=1)
    t0 = time.process_time()
    stats = m.insert_readings(SONAR, poses, dist)
    return (time.process_time() - t0) / max(stats.voxel_updates, 1)


def run(quick: bool) -> dict[str, Any]:
    poses, dist = _readings(10.0 if quick else 5.0)
    models: dict[str, ModelLike] = {"default": "default", **{n: n for n in MODEL_NAMES}, **FALLOFF_VARIANTS}
    for model in models.values():  # compile (or load the cache) and warm the store's allocator
        _cost(model, poses[:8], dist[:8])
    costs: dict[str, list[float]] = {n: [] for n in models}
    for _ in range(3 if quick else 9):
        for name, model in models.items():
            costs[name].append(_cost(model, poses, dist))
    med = {n: statistics.median(v) for n, v in costs.items()}
    ratio = med["default"] / med["murphy"]
    rows: list[list[str]] = [
        [f"default model ({DEFAULT_MODEL}): CPU ns per voxel", f"{med['default'] * 1e9:.1f}",
         f"{med['murphy'] * 1e9:.1f} (murphy)", f"{ratio:.2f}x (target <= {TARGET_RATIO})"],
    ]  # fmt: skip
    rows.extend(
        [f"{name}: CPU ns per voxel", f"{med[name] * 1e9:.1f}", f"{med['murphy'] * 1e9:.1f} (murphy)",
         f"{med[name] / med['murphy']:.2f}x"]
        for name in (*MODEL_NAMES, *FALLOFF_VARIANTS)
        if name != "murphy"
    )  # fmt: skip
    data: dict[str, Any] = {
        "default_model": DEFAULT_MODEL,
        "default_model_params": resolve_model("default").to_dict(),
        "default_model_cost_ratio": ratio,
        "spread_cost_ratio": {
            str(m.free_falloff).lower(): med[name] / med["murphy"] for name, m in FALLOFF_VARIANTS.items()
        },
        "ns_per_voxel": {n: v * 1e9 for n, v in med.items()},
        "readings": int(dist.size),
    }
    return {"rows": rows, "data": data}
