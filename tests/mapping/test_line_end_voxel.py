"""A line's Region I holds the end point's voxel, as OctoMap's ``coordToKey`` picks it, also when the reading ends
exactly on a voxel face, edge or corner (the walk used to stop at the face: no occupied voxel at all, and going
down an axis the end point's voxel marked free)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.geometry.frames import transform_from
from rescuemap.geometry.grid import indices_of, pack_keys
from rescuemap.mapping.beams import beam_model, prepare_beams
from rescuemap.mapping.models import resolve_model
from rescuemap.mapping.sensor_model import ReadingVoxels, reading_voxels
from rescuemap.mapping.sensors import IR
from rescuemap.mapping.voxelmap import VoxelMap

RES = 0.25  # a power of two: the origins, faces and end points below are exact in binary


def _pose(origin: np.ndarray, d: np.ndarray) -> np.ndarray:
    d = d / np.linalg.norm(d)
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, d)
    y /= np.linalg.norm(y)
    return transform_from(np.column_stack([d, y, np.cross(d, y)]), origin)


def _on_face(axis: int, sign: int) -> tuple[np.ndarray, np.ndarray]:
    """An origin at a voxel centre and a direction along ``axis`` whose reading of 0.375 m ends on the face
    between voxels 1 and 2 of that axis (at 0.5 m), coming from below (+) or from above (-)."""
    o = np.full(3, 0.125)
    o[axis] = 0.125 if sign > 0 else 0.875
    d = np.zeros(3)
    d[axis] = float(sign)
    return o, d


#: (origin, direction, reading, the voxels OctoMap marks free, the one it marks occupied), at RES: the end point
#: 0.5 m on the face belongs to voxel 2 of that axis whichever way the ray comes (floor(0.5 / 0.25) = 2).
CASES = [
    (*_on_face(0, 1), [(0, 0, 0), (1, 0, 0)], (2, 0, 0)),
    (*_on_face(0, -1), [(3, 0, 0)], (2, 0, 0)),
    (*_on_face(1, 1), [(0, 0, 0), (0, 1, 0)], (0, 2, 0)),
    (*_on_face(1, -1), [(0, 3, 0)], (0, 2, 0)),
    (*_on_face(2, 1), [(0, 0, 0), (0, 0, 1)], (0, 0, 2)),
    (*_on_face(2, -1), [(0, 0, 3)], (0, 0, 2)),
    # Along a face (y = 0.25) to an edge of it, and along an edge (y = z = 0.5) to a corner.
    (np.array([0.125, 0.25, 0.125]), np.array([1.0, 0.0, 0.0]), [(0, 1, 0), (1, 1, 0)], (2, 1, 0)),
    (np.array([0.875, 0.25, 0.25]), np.array([-1.0, 0.0, 0.0]), [(3, 1, 1)], (2, 1, 1)),
    (np.array([0.125, 0.5, 0.5]), np.array([1.0, 0.0, 0.0]), [(0, 2, 2), (1, 2, 2)], (2, 2, 2)),
]
IDS = ["+x", "-x", "+y", "-y", "+z", "-z", "edge", "corner -x", "corner +x"]


def _regions(v: ReadingVoxels) -> tuple[list[tuple[int, ...]], list[tuple[int, ...]]]:
    """The voxels of Region II and of Region I, in traversal order."""
    ijk = [tuple(int(c) for c in row) for row in v.ijk]
    return [k for k, r in zip(ijk, v.region, strict=True) if r == 2], [
        k for k, r in zip(ijk, v.region, strict=True) if r == 1
    ]


@pytest.mark.parametrize(("origin", "d", "free", "occupied"), CASES, ids=IDS)
def test_a_reading_ending_on_a_face_marks_the_end_point_s_voxel_occupied(
    origin: np.ndarray, d: np.ndarray, free: list[tuple[int, int, int]], occupied: tuple[int, int, int]
) -> None:
    free_ours, occupied_ours = _regions(reading_voxels(IR.ideal(), _pose(origin, d), 0.375, RES))
    assert occupied_ours == [occupied]
    assert free_ours == free
    # With an error band the band's voxels are Region I; the end point's voxel is one of them.
    free_e, occupied_e = _regions(reading_voxels(IR, _pose(origin, d), 0.375, RES, error_m=0.1))
    assert occupied in occupied_e and occupied not in free_e


@pytest.mark.parametrize(("origin", "d", "free", "occupied"), CASES, ids=IDS)
def test_the_face_cases_match_octomap(
    origin: np.ndarray, d: np.ndarray, free: list[tuple[int, int, int]], occupied: tuple[int, int, int]
) -> None:
    """The expected voxels above are OctoMap's: ``insertPointCloud`` of the end point from the origin."""
    pyoctomap = pytest.importorskip("pyoctomap")
    tree = pyoctomap.OcTree(RES)
    tree.insertPointCloud((origin + 0.375 * d)[None], origin, max_range=-1.0)
    theirs: dict[bool, list[tuple[int, ...]]] = {True: [], False: []}
    for leaf in tree.begin_leafs():
        c = np.array(leaf.getCoordinate())
        theirs[bool(tree.isNodeOccupied(tree.search(c)))].append(tuple(int(x) for x in indices_of(c[None], RES)[0]))
    assert theirs[True] == [occupied]
    assert sorted(theirs[False]) == sorted(free)


def test_the_end_point_s_voxel_is_occupied_in_the_map() -> None:
    """The dumb method (ideal, E = 0) through the map: the end point's voxel at 1, the ray before it at 0."""
    origin, d = _on_face(0, 1)
    m = VoxelMap(RES, "dumb")
    m.insert_reading(IR, _pose(origin, d), 0.375)
    got = dict(zip(map(tuple, m.indices().tolist()), m.probabilities().tolist(), strict=True))
    assert got == {(0, 0, 0): 0.0, (1, 0, 0): 0.0, (2, 0, 0): 1.0}


def _end_key(origin: np.ndarray, d: np.ndarray, reading: float, res: float) -> tuple[int, float, float]:
    """The packed key of the end point's voxel from the beam as prepared (its origin, axis and reading, the
    kernel's inputs), the beam's reading and band."""
    bm = beam_model([IR], res, models=[resolve_model("murphy")])
    beams, _ = prepare_beams([IR], bm, [0], _pose(origin, d)[None], [reading], ideal=True)
    end = beams.origin[0] + beams.reading[0] * beams.axis[0]
    return int(pack_keys(np.floor(end / res).astype(np.int64)[None])[0]), float(beams.reading[0]), float(beams.band[0])


_unit = st.tuples(*[st.floats(-1.0, 1.0)] * 3).map(np.array).filter(lambda v: np.linalg.norm(v) > 0.1)
_origin = st.tuples(*[st.floats(-0.3, 0.3)] * 3).map(np.array)


@settings(max_examples=150, deadline=None)
@given(origin=_origin, d=_unit, reading=st.floats(0.05, 4.9), snap=st.sampled_from([None, 0, 1, 2]),
       res=st.sampled_from([0.02, 0.05, 0.25]), error=st.sampled_from([None, 0.0, 0.03]))  # fmt: skip
def test_every_reading_s_region_one_holds_the_end_point_s_voxel(
    origin: np.ndarray, d: np.ndarray, reading: float, snap: int | None, res: float, error: float | None
) -> None:
    """Every reading with a return: its Region I holds the end point's voxel; with E = 0 that voxel alone.
    ``snap`` moves the reading to where the ray meets the nearest face of that axis beyond the origin (the case
    that lost its occupied voxel)."""
    d = d / np.linalg.norm(d)
    if snap is not None and abs(d[snap]) > 1e-3:
        end = origin[snap] + reading * d[snap]
        face = (math.floor(end / res) + (d[snap] > 0)) * res
        snapped = (face - origin[snap]) / d[snap]
        if 0.05 <= snapped < IR.max_range_m:
            reading = snapped
    key, _, _ = _end_key(origin, d, reading, res)
    if error is None:
        v = reading_voxels(IR.ideal(), _pose(origin, d), reading, res)
    else:
        v = reading_voxels(IR, _pose(origin, d), reading, res, error_m=error)
    occupied = v.keys[v.region == 1].tolist()
    assert key in occupied
    assert key not in v.keys[v.region == 2].tolist()
    assert len(set(v.keys.tolist())) == v.keys.size  # each voxel once
    if error is None or error == 0.0:
        assert occupied == [key]
