"""Voids: unseen volumes enclosed by occupied voxels, where a person could be trapped (:func:`find_voids`).

A void is a connected region of never-observed voxels that cannot be reached from the observed free space
without crossing an occupied voxel. The map's occupied surfaces are samples: rays leave gaps between their
hits, and a void behind a wall seen in rows of hits would leak through the rows. So, in the voxel box of
:func:`~rescuemap.analysis.voxelstates.voxel_states`:

1. *blocked* are the voxels within ``closing_m`` of an occupied voxel (a gap narrower than about twice that is
   closed), and those whose centres lie below the floor's top (the floor closes a void from below: under it
   nothing was ever seen, and it is no way in);
2. *reachable* is every voxel connected (face to face) through unblocked voxels to an observed free voxel or
   to the sides or top of the box (beyond the box lies unknown space the map knows nothing of);
3. each remaining connected region holds no observed free voxel (those are where the flood starts): the scan did
   not see into it. It grows back through the unknown voxels around it up to its walls (what step 1 took off
   it), but not into what lies within ``closing_m`` of the reachable space (that is a gap in its walls), and is
   a void unless that is smaller than ``min_volume_m3``. Free voxels within ``closing_m`` of its walls do not
   count as seeing into it: a voxel on a wall's outer face is partly outside, and rays that end on the face
   mark it free. The unseen inside of its walls counts with it (a wall seen from outside only has an unknown
   thickness).

Voids are ranked by volume, largest first. Each has its centroid and bounding box (metres, ``world``), its
volume (voxels times the voxel's volume), the distance from the robot (``base_link``, when known) to the
centroid, and the observed free voxel nearest to it: the place to look from (a camera on a pole, a second
robot). The search box and the floor come from the map alone; only the robot's position is from outside.

What this cannot know: a void is unseen space, and a solid whose whole surface was seen is one too (a rubble
chunk looked at from all sides). Seen from one position, the far side of anything is not seen, so a region
behind it joins the unknown space around and is not a void: enclosed voids are found in maps built from
several positions around them.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from rescuemap.atomic import write_text_atomic
from rescuemap.checks import check_array, check_positive
from rescuemap.errors import MapFormatError

from .voxelstates import FREE, OCCUPIED, UNKNOWN, VoxelStates

__all__ = [
    "CLOSING_M",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MIN_VOLUME_M3",
    "Void",
    "find_voids",
    "read_voids",
    "void_regions",
    "write_voids",
]

#: Project defaults: gaps in the surfaces narrower than about twice this are closed; smaller voids are left out.
CLOSING_M = 0.10
MIN_VOLUME_M3 = 0.02
FORMAT_NAME = "rescuemap-voids"
FORMAT_VERSION = 1

_Vec = tuple[float, float, float]


@dataclass(frozen=True)
class Void:
    """One void (module docstring); lengths in metres, points in ``world``.

    Attributes:
        rank: 1 for the largest void.
        volume_m3: its volume.
        voxels: how many voxels it holds.
        centroid_m: the mean of its voxels' centres.
        bbox_min_m, bbox_max_m: the corners of the box holding its voxels (voxel faces).
        robot_distance_m: distance from the robot to the centroid; None when the robot's position is unknown.
        look_from_m: centre of the observed free voxel nearest to the void; None if the map has none.
        look_from_distance_m: distance from that voxel to the void's nearest voxel (centre to centre).
    """

    rank: int
    volume_m3: float
    voxels: int
    centroid_m: _Vec
    bbox_min_m: _Vec
    bbox_max_m: _Vec
    robot_distance_m: float | None
    look_from_m: _Vec | None
    look_from_distance_m: float | None

    def to_dict(self) -> dict[str, Any]:
        """Plain values for ``voids.json``."""
        return {
            "rank": self.rank,
            "volume_m3": self.volume_m3,
            "voxels": self.voxels,
            "centroid_m": list(self.centroid_m),
            "bbox_min_m": list(self.bbox_min_m),
            "bbox_max_m": list(self.bbox_max_m),
            "robot_distance_m": self.robot_distance_m,
            "look_from_m": None if self.look_from_m is None else list(self.look_from_m),
            "look_from_distance_m": self.look_from_distance_m,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Void:
        """The void written by :meth:`to_dict`.

        Raises:
            MapFormatError: a key is missing or a value has the wrong type.
        """
        try:

            def vec(v: Any) -> _Vec:
                x, y, z = (float(a) for a in v)
                return (x, y, z)

            def opt(v: Any) -> float | None:
                return None if v is None else float(v)

            return cls(
                rank=int(d["rank"]),
                volume_m3=float(d["volume_m3"]),
                voxels=int(d["voxels"]),
                centroid_m=vec(d["centroid_m"]),
                bbox_min_m=vec(d["bbox_min_m"]),
                bbox_max_m=vec(d["bbox_max_m"]),
                robot_distance_m=opt(d["robot_distance_m"]),
                look_from_m=None if d["look_from_m"] is None else vec(d["look_from_m"]),
                look_from_distance_m=opt(d["look_from_distance_m"]),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise MapFormatError(f"a void entry is malformed ({type(err).__name__}: {err})") from err


def _near(mask: NDArray[np.bool_], radius: float) -> NDArray[np.bool_]:
    """The voxels within ``radius`` voxels (centre to centre) of a voxel of ``mask``: a dilation by a ball,
    through the exact distance transform (its cost does not grow with the radius)."""
    if radius <= 0 or not mask.any():
        return mask.copy()
    return np.asarray(ndimage.distance_transform_edt(~mask) <= radius + 1e-9)


def _look_from(
    states: VoxelStates, abc: NDArray[np.int64], lo: NDArray[np.int64], hi: NDArray[np.int64]
) -> tuple[_Vec | None, float | None]:
    """The observed free voxel nearest to the void voxels ``abc`` (n, 3), searched in a box growing from the
    void's own (``lo``..``hi``, box positions) until one is found."""
    shape = np.array(states.shape)
    margin = 4
    while True:
        a0 = np.maximum(lo - margin, 0)
        a1 = np.minimum(hi + margin + 1, shape)
        crop = states.state[a0[0] : a1[0], a0[1] : a1[1], a0[2] : a1[2]]
        free = np.argwhere(crop == FREE)
        if free.size:
            tree = cKDTree(free + a0)
            dist, idx = tree.query(abc)
            best = int(np.argmin(dist))
            # Another free voxel outside the crop could be nearer than this one only if this one lies farther
            # than the crop's margin; then look again in a box that holds every voxel within that distance.
            if dist[best] <= margin or (np.all(a0 == 0) and np.all(a1 == shape)):
                where = states.centers(free[idx[best]][None] + a0)[0]
                return (float(where[0]), float(where[1]), float(where[2])), float(dist[best] * states.resolution_m)
            margin = math.ceil(dist[best]) + 1
        elif np.all(a0 == 0) and np.all(a1 == shape):
            return None, None
        else:
            margin *= 2


def void_regions(
    states: VoxelStates, *, min_volume_m3: float = MIN_VOLUME_M3, closing_m: float = CLOSING_M
) -> list[NDArray[np.int64]]:
    """The voxels of each void of ``states`` (module docstring): box positions (n, 3) of ``states.state``,
    largest void first.

    Raises:
        ConfigError: ``min_volume_m3`` or ``closing_m`` is not a finite number >= 0.
    """
    min_volume_m3 = check_positive("min_volume_m3", min_volume_m3, allow_zero=True)
    closing_m = check_positive("closing_m", closing_m, allow_zero=True)
    r = states.resolution_m
    state = states.state
    g = closing_m / r
    blocked = _near(state == OCCUPIED, g)
    # Voxels whose centres lie below the floor's top are blocked (the floor closes voids from below).
    k_floor = math.ceil(states.floor_m / r - 0.5 - states.origin_ijk[2] - 1e-9)
    below = max(0, min(k_floor, state.shape[2]))
    blocked[:, :, :below] = True
    labels, n = ndimage.label(~blocked)
    if n == 0:
        return []
    seeds = (state == FREE) & ~blocked
    reached = np.zeros(n + 1, dtype=bool)
    reached[np.unique(labels[seeds])] = True
    for face in (labels[0], labels[-1], labels[:, 0], labels[:, -1], labels[:, :, -1]):
        reached[np.unique(face)] = True
    reached[0] = True
    candidates = np.flatnonzero(~reached)
    if candidates.size == 0:
        return []
    slices = ndimage.find_objects(labels)
    eroded = np.bincount(labels.reshape(-1), minlength=n + 1)
    claimed = np.zeros(state.shape, dtype=bool)
    shape = np.array(state.shape)
    found: list[tuple[int, NDArray[np.int64]]] = []
    # Largest first, so that a voxel within the closing distance of two voids goes to the larger one.
    for lab in candidates[np.argsort(-eroded[candidates], kind="stable")]:
        sl = slices[lab - 1]
        assert sl is not None
        # A void is at most its core's box grown by g on every side: too small a box, too small a void.
        if np.prod([s.stop - s.start + 2 * g for s in sl]) * r**3 < min_volume_m3:
            continue
        # The crop holds the candidate, the walls around it (within 2g: the candidate keeps g from them, and
        # they are g thick at least where they are closed) and the outside space within g of those.
        reach = math.ceil(3 * g) + 2
        a0 = np.maximum([s.start - reach for s in sl], 0)
        a1 = np.minimum([s.stop + reach for s in sl], shape)
        box = tuple(slice(int(a), int(b)) for a, b in zip(a0, a1, strict=True))
        crop_labels = labels[box]
        core = crop_labels == lab
        # Grown back through unknown voxels up to the walls, but not into what lies within g of the outside:
        # where the walls have a gap the closing shut, that is the gap, not the void.
        allowed = (state[box] == UNKNOWN) & ~claimed[box] & ~_near(reached[crop_labels] & (crop_labels > 0), g)
        if box[2].start < below:
            allowed[:, :, : below - box[2].start] = False
        parts, _ = ndimage.label(allowed)
        keep = np.unique(parts[core & allowed])
        region = np.isin(parts, keep[keep > 0])
        count = int(region.sum())
        if count == 0 or count * r**3 < min_volume_m3:
            continue
        claimed[box] |= region
        found.append((count, np.argwhere(region) + a0))
    found.sort(key=lambda item: -item[0])
    return [abc for _, abc in found]


def find_voids(
    states: VoxelStates,
    *,
    min_volume_m3: float = MIN_VOLUME_M3,
    closing_m: float = CLOSING_M,
    robot_xyz_m: Sequence[float] | None = None,
) -> tuple[Void, ...]:
    """The voids of ``states`` (module docstring), largest first.

    ``robot_xyz_m`` (3,): where the distances are from, in ``world`` (``analyze_map`` gives the point its sensors
    looked from, the pan-tilt unit above the robot's base); None leaves them out.

    Raises:
        ConfigError: ``min_volume_m3`` or ``closing_m`` is not a finite number >= 0.
        ArrayError: ``robot_xyz_m`` is not three finite numbers.
    """
    robot = None if robot_xyz_m is None else check_array("robot_xyz_m", robot_xyz_m, (3,))
    r = states.resolution_m
    voids = []
    for rank, abc in enumerate(void_regions(states, min_volume_m3=min_volume_m3, closing_m=closing_m), start=1):
        count = abc.shape[0]
        centres = states.centers(abc)
        centroid = centres.mean(axis=0)
        lo = abc.min(axis=0)
        hi = abc.max(axis=0)
        corner0 = (lo + np.asarray(states.origin_ijk)) * r
        corner1 = (hi + 1 + np.asarray(states.origin_ijk)) * r
        look, look_d = _look_from(states, abc, lo, hi)
        voids.append(
            Void(
                rank=rank,
                volume_m3=count * r**3,
                voxels=count,
                centroid_m=(float(centroid[0]), float(centroid[1]), float(centroid[2])),
                bbox_min_m=(float(corner0[0]), float(corner0[1]), float(corner0[2])),
                bbox_max_m=(float(corner1[0]), float(corner1[1]), float(corner1[2])),
                robot_distance_m=None if robot is None else float(np.linalg.norm(centroid - robot)),
                look_from_m=look,
                look_from_distance_m=look_d,
            )
        )
    return tuple(voids)


def write_voids(path: str | os.PathLike[str], voids: Sequence[Void], **about: Any) -> Path:
    """Write ``voids`` to ``path`` (``voids.json``) atomically, with ``about`` (parameters, the map's name).

    ``about`` must be JSON-serialisable; it is stored under ``"about"`` beside ``format`` and ``version``.
    """
    doc = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "about": about,
        "count": len(voids),
        "voids": [v.to_dict() for v in voids],
    }
    write_text_atomic(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return Path(path)


def read_voids(path: str | os.PathLike[str]) -> tuple[tuple[Void, ...], dict[str, Any]]:
    """The voids and the ``about`` entry of a ``voids.json`` written by :func:`write_voids`.

    Raises:
        MapFormatError: the file is missing, not JSON, of another format or version, or its count or an entry
            is wrong; the message names the file.
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise MapFormatError(f"{p}: no such voids file") from err
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise MapFormatError(f"{p}: not a readable voids file ({type(err).__name__}: {err})") from err
    if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
        raise MapFormatError(f"{p}: not a rescuemap voids file")
    if doc.get("version") != FORMAT_VERSION:
        raise MapFormatError(f"{p}: voids format version {doc.get('version')!r} is not {FORMAT_VERSION}")
    entries = doc.get("voids")
    if not isinstance(entries, list) or doc.get("count") != len(entries):
        raise MapFormatError(f"{p}: the count {doc.get('count')!r} does not match the voids listed")
    try:
        voids = tuple(Void.from_dict(e) for e in entries)
    except MapFormatError as err:
        raise MapFormatError(f"{p}: {err}") from err
    about = doc.get("about")
    return voids, about if isinstance(about, dict) else {}
