"""Building maps from a scan (:func:`build_map`): one sensor's readings, or both interleaved as the thesis's
loop reads them, fused into a new :class:`~rescuemap.mapping.voxelmap.VoxelMap` (cone or line per reading, SPEC §3).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from rescuemap.errors import ConfigError
from rescuemap.mapping.deconvolve import Deconvolution
from rescuemap.mapping.fusion import Fusion
from rescuemap.mapping.models import ModelSpec
from rescuemap.mapping.planecone import insert_deconvolved
from rescuemap.mapping.sensors import SensorSpec
from rescuemap.mapping.voxelmap import VoxelMap

if TYPE_CHECKING:  # the scan module re-exports build_map, so it cannot be imported from here at run time
    from .scan import Scan

__all__ = ["build_map"]

#: Readings inserted per call when a map is built from one sensor (large batches keep the kernel busy).
_BATCH = 512


def build_map(
    scan: Scan,
    sensor: str,
    *,
    ideal: bool,
    fusion: Fusion,
    specs: dict[str, SensorSpec],
    resolution_m: float,
    max_occupied: float = 0.98,
    bounded_model: bool = False,
    model: ModelSpec | None = None,
    bounds_m: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None,
    metadata: dict[str, Any] | None = None,
    on_readings: Callable[[int], None] | None = None,
    deconvolve: bool | Deconvolution | Literal["default"] = "default",
) -> VoxelMap:
    """Fuse a scan into a new map: ``sensor`` is ``sonar``, ``ir`` or ``both``; ``ideal`` picks the ideal
    readings and the ideal sensor model (E = 0, ``spec.ideal()``) for a reference map.

    ``specs`` maps ``sonar``/``ir`` to the noisy sensors' specifications. For ``both`` each stop's sonar
    reading is fused, then its IR reading, as the thesis's loop does (the order matters for the dumb mean).
    ``model`` is the inverse sensor model (:class:`~rescuemap.mapping.voxelmap.VoxelMap`'s); ``on_readings(k)`` is
    called with the number of readings fused since the last call.

    ``deconvolve`` (``"default"``: the map's, :class:`~rescuemap.mapping.voxelmap.VoxelMap`'s ``deconvolve``, the
    default preset's for a log-odds map of the default model and none for any other; True: the map's or, if it
    has none, ``Deconvolution()``; False: none; or a
    :class:`~rescuemap.mapping.deconvolve.Deconvolution`): the sonar's
    valid readings are fused as the virtual line readings of their local planes
    (:func:`~rescuemap.mapping.deconvolve.virtual_rays`), as the sonar's line (its model; the error of
    :meth:`~rescuemap.mapping.deconvolve.Deconvolution.line_errors`); its other readings (no-returns above all)
    stay cones. For ``both``, each stop's
    virtual rays (or its cone), then its IR reading. ``on_readings`` then counts the rays and readings fused, and
    the map records the settings (:attr:`~rescuemap.mapping.voxelmap.VoxelMap.deconvolved`, in its file's header).

    Raises:
        ConfigError: an unknown ``sensor``, an ideal map from a scan without ideal readings, or a map setting
            the map refuses.
    """
    if sensor not in ("sonar", "ir", "both"):
        raise ConfigError(f"sensor must be sonar, ir or both, got {sensor!r}")
    if ideal and not scan.has_ideal:
        raise ConfigError(f"the scan of position {scan.position!r} holds no ideal readings")
    chosen: Deconvolution | Literal["default"] | None = (
        "default" if deconvolve is True else None if deconvolve is False else deconvolve
    )
    m = VoxelMap(
        resolution_m, fusion, max_occupied=max_occupied, bounded_model=bounded_model, model=model,
        bounds_m=bounds_m, metadata=metadata, deconvolve=chosen,
    )  # fmt: skip
    if deconvolve is True and m.deconvolve is None:
        m.deconvolve = Deconvolution()  # asked for on a map of no deconvolving preset: the whole band's settings
    names = ("sonar", "ir") if sensor == "both" else (sensor,)
    parts = []
    for name in names:
        spec = specs[name].ideal() if ideal else specs[name]
        b = scan.batch(name, ideal=ideal)
        parts.append((spec, b.sensor2world, b.distance_m))
    n = len(scan)
    if m.deconvolve is not None and "sonar" in names:
        _insert_deconvolved(m, parts, m.deconvolve, on_readings)
        m.deconvolved = m.deconvolve
        return m
    if len(parts) == 1:
        spec, poses, dist = parts[0]
        for i in range(0, n, _BATCH):
            m.insert_readings(spec, poses[i : i + _BATCH], dist[i : i + _BATCH])
            if on_readings is not None:
                on_readings(min(_BATCH, n - i))
        return m
    # Interleaved: stop i's sonar reading, then its IR reading.
    both_specs = [part[0] for part in parts]
    both_poses = np.stack([part[1] for part in parts], axis=1).reshape(-1, 4, 4)
    both_dist = np.stack([part[2] for part in parts], axis=1).reshape(-1)
    which = np.tile(np.arange(len(parts)), n)
    step = len(parts) * _BATCH
    for i in range(0, both_dist.size, step):
        m.insert_mixed(both_specs, which[i : i + step], both_poses[i : i + step], both_dist[i : i + step])
        if on_readings is not None:
            on_readings(min(step, both_dist.size - i))
    return m


def _insert_deconvolved(
    m: VoxelMap,
    parts: list[tuple[SensorSpec, np.ndarray, np.ndarray]],
    settings: Deconvolution,
    on_readings: Callable[[int], None] | None,
) -> None:
    """Fuse the readings ``parts`` (spec, poses, distances per sensor) in stop order, stop by stop
    the sonar's reading (its virtual rays or its plane cone, or its cone if it has no plane) and then the IR's
    (:func:`build_map`'s ``deconvolve``; :func:`~rescuemap.mapping.planecone.insert_deconvolved`)."""
    specs = [part[0] for part in parts]
    poses = np.stack([part[1] for part in parts], axis=1).reshape(-1, 4, 4)
    dist = np.stack([part[2] for part in parts], axis=1).reshape(-1)
    which = np.tile(np.arange(len(parts)), parts[0][2].size)
    insert_deconvolved(m, specs, which, poses, dist, settings, on_fused=on_readings)
