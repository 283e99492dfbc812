"""The synthetic test map of the viewer tests: a floor, a wall, a crate and four probe voxels, one per band.

Resolution 0.1 m, frame ``world``. Every probability follows a formula, so the expected counts and colours are
computed from the same arrays in the tests. The probe voxels float at z = 1.55 m beside the floor
(y = -0.45 m), so that the top view sees each of them over the background.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rescuemap.viewer import MapLayer, RobotPosition

RES = 0.1
#: (x, y, z) metres and P of the probe voxels, one per four-colour band.
PROBES = (
    ((0.55, -0.45, 1.55), 0.1),
    ((1.05, -0.45, 1.55), 0.3),
    ((1.55, -0.45, 1.55), 0.6),
    ((2.05, -0.45, 1.55), 0.9),
)
POSITIONS = (
    RobotPosition("A", 0.5, 0.5, 0.2, 0.0),
    RobotPosition("B", 1.6, 1.2, 0.2, math.pi / 2),
)


def sample_arrays() -> tuple[np.ndarray, np.ndarray]:
    """Centres (n, 3) metres and P (n,) of the test map (n = 600 + 200 + 64 + 4 = 868)."""
    i, j = np.meshgrid(np.arange(30), np.arange(20), indexing="ij")
    floor = np.stack([(i + 0.5) * RES, (j + 0.5) * RES, np.full(i.shape, 0.05)], axis=-1).reshape(-1, 3)
    p_floor = (((i * 7 + j * 3) % 20) / 19.0).reshape(-1)
    j2, k2 = np.meshgrid(np.arange(20), np.arange(1, 11), indexing="ij")
    wall = np.stack([np.full(j2.shape, 2.95), (j2 + 0.5) * RES, (k2 + 0.5) * RES], axis=-1).reshape(-1, 3)
    p_wall = (0.55 + 0.04 * (k2 % 10)).reshape(-1)
    a, b, c = np.meshgrid(np.arange(4), np.arange(4), np.arange(1, 5), indexing="ij")
    crate = np.stack([(a + 10.5) * RES, (b + 5.5) * RES, (c + 0.5) * RES], axis=-1).reshape(-1, 3)
    p_crate = np.full(crate.shape[0], 0.8)
    probes = np.array([p for p, _ in PROBES])
    p_probes = np.array([q for _, q in PROBES])
    centers = np.concatenate([floor, wall, crate, probes])
    probs = np.concatenate([p_floor, p_wall, p_crate, p_probes])
    return centers, probs


def sample_layer(name: str = "test", method: str = "bayes") -> MapLayer:
    """The test map as a viewer layer."""
    c, p = sample_arrays()
    return MapLayer(c, p, RES, method, name, POSITIONS)


def noisy_layer() -> MapLayer:
    """A second map for two-map tests: the test map with P moved by a fixed pattern, clipped to [0, 1]."""
    c, p = sample_arrays()
    q = np.clip(p + 0.15 * np.sin(np.arange(p.size)), 0.0, 1.0)
    return MapLayer(c, q, RES, "dumb", "noisy", POSITIONS)


def save_as_map(layer: MapLayer, path: Path) -> Path:
    """Write ``layer`` as a real map file of the map store, with the layer's method.

    A voxel seen once takes the value given (dumb: the new value; Bayes with prior 0.5: P * 0.5 / 0.5 = P),
    stored as the store stores it (float32, Bayes in log-odds), so P agrees with the layer to about 1e-6.
    """
    from rescuemap.geometry.grid import indices_of, pack_keys
    from rescuemap.mapping.voxelmap import VoxelMap

    fusion: str | dict[str, object] = {"name": "bayes", "prior": 0.5} if layer.method == "bayes" else layer.method
    meta = {"robot_positions": [p.to_json() for p in layer.positions]}
    m = VoxelMap(layer.resolution_m, fusion, metadata=meta)
    m.update_voxels(pack_keys(indices_of(layer.centers, layer.resolution_m)), layer.probabilities)
    return m.save(path)


#: How the stored reference image (data/reference.png, made by make_reference.py) is rendered.
REFERENCE_SIZE = (800, 600)
REFERENCE_VIEW = "iso"


def probe_indices(layer: MapLayer) -> list[int]:
    """Where the four probe voxels are in ``layer`` (a map store keeps its voxels in key order)."""
    out = []
    for xyz, _ in PROBES:
        (hit,) = np.nonzero(np.all(np.abs(layer.centers - np.array(xyz)) < 1e-6, axis=1))
        out.append(int(hit[0]))
    return out
