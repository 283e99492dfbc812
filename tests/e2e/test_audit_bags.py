"""Issue 15's bag targets on bags the project was not tuned on (``audit_bags``): ``rescuemap map-bag BAG --out
m.npz`` and ``rescuemap export m.npz --format ply --out m.ply`` with every default, >= 95 % of the exported points
within 0.10 m of a true surface and >= 90 % of the true hits within 0.10 m of an exported point.

Kind A: other rooms, rasters, PTZ limits and storages than ``test_bag_targets``'s. Kind B: other corridors, ring
sizes, beam widths, noise, misses (REP 117's +inf too), odometry rates, REP 105 frames under other names, messages
logged late and a ring published on one topic. Before a bag is judged by its map, its poses are: every reading's
pose from the bag's tf (interpolated between odometry stamps) lies within 10 mm and 0.6 degrees of the truth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from audit_bags import build, map_and_score
from target_bags import TargetBag

from rescuemap.agent.stream import pick_fixed_frame
from rescuemap.io.bags import read_bag

pytestmark = pytest.mark.slow

#: (kind, case, measured on surface, measured hits covered): ``python tests/support/audit_bags.py``. Under the
#: default since session 11 (the sonar deconvolved, a line's band its end voxel), its rays capped at four rings
#: since session 13 (the second room 0.991 with 400 rays): the rooms A 0.991 and 0.983 under session 10's
#: (``--preset spread``, the README's table's column); B's rings get no local plane, their maps the same within
#: the tolerance.
CASES = [
    ("A", "3 x 3.5 m, one box, step 2.5, ROS 1", 0.999, 1.000),
    ("A", "4.5 x 3.5 m, pan +-60 tilt -30..+60, step 1.5, ROS 1", 0.989, 1.000),
    ("B", "wide L 2.5 m, 12 x 10 deg, 0.5 %, 2 %, 50 Hz, misses +inf", 0.977, 0.999),
    ("B", "T, 10 x 15 deg, frames /odom, base_footprint, a ring frame, map offset", 0.979, 0.989),
    ("B", "L, 8 x 20 deg, one /sonar topic, interleaved firing published per cycle", 0.985, 0.984),
]


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("audit")


def _pose_errors(bag: TargetBag) -> tuple[float, float, int]:
    """The worst translation (m) and axis (rad) error of the poses map-bag gives the readings, and how many."""
    contents = read_bag(bag.path)
    frames = sorted({f for s in contents.ranges.values() for f in s.frame_ids})
    root = pick_fixed_frame(contents.tf, frames, None)
    worst_t = worst_r = 0.0
    n = 0
    for s in contents.ranges.values():
        for k, fid in enumerate(s.frame_ids):
            stamps = s.stamp_ns[s.frame_index == k]
            T, ok = contents.tf.lookup(root, fid, stamps)
            assert ok.all()  # no reading's stamp lies outside the odometry
            true_stamps, true = bag.poses[fid]
            P = true[np.searchsorted(true_stamps, stamps)]
            worst_t = max(worst_t, float(np.linalg.norm(T[:, :3, 3] - P[:, :3, 3], axis=1).max()))
            cos = np.clip(np.einsum("ni,ni->n", T[:, :3, 0], P[:, :3, 0]), -1.0, 1.0)
            worst_r = max(worst_r, float(np.arccos(cos).max()))
            n += stamps.size
    return worst_t, worst_r, n


@pytest.mark.parametrize(("kind", "label", "on_surface", "covered"), CASES, ids=[c[1] for c in CASES])
def test_a_bag_not_tuned_on_maps_onto_its_walls(
    folder: Path, kind: str, label: str, on_surface: float, covered: float
) -> None:
    bag = build(kind, label, folder)
    worst_t, worst_r, n = _pose_errors(bag)
    assert n == bag.readings  # every reading found its frame and its stamp in tf
    assert worst_t <= 0.010 and worst_r <= np.radians(0.6)  # exact for A; B's corners interpolated linearly
    s, c, _, summary = map_and_score(bag, folder)
    assert "skipped 0" in summary  # none dropped: not the late ones, not the ring's interleaved stamps
    assert s >= 0.95 and c >= 0.90
    assert (s, c) == pytest.approx((on_surface, covered), abs=0.002)  # what the README says
