"""Issue 15's bag targets, end to end: a bag of each kind (``target_bags``) through ``rescuemap map-bag BAG --out
m.npz`` and ``rescuemap export m.npz --format ply --out m.ply`` with every default, the cloud judged against the
bag's true surfaces and hit points (within 0.10 m).

Both kinds meet both targets under the default (the ``default`` preset: log-odds, the ``spread`` model, threshold
0.7): bag A (a thesis-like PTZ raster, 5-degree sonar and IR, ideal readings, ROS 2) and bag B (the ring of eight
15-degree sonars driving the L corridor, noise and specular misses, ROS 1): >= 95 % of the exported points on a
surface and >= 90 % of the true hits covered. The ``bounded`` model, the default before, covers B's hits but puts
about 93 % of its points on a surface (Region I arcs of wide beams that no later reading carves: the README's
"Choosing the default sensor model"); the last test keeps that contrast, the measurement the default was
switched on.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest
from target_bags import TargetBag, cloud_scores, corridor_bag, ptz_room_bag

from rescuemap.cli import main
from rescuemap.io.ply import read_ply

pytestmark = pytest.mark.slow


def _scores(bag: TargetBag, tmp_path: Path, *options: str, export: tuple[str, ...] = ()) -> tuple[float, float]:
    m, ply = tmp_path / "m.npz", tmp_path / "m.ply"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["map-bag", str(bag.path), "--out", str(m), "--no-progress", "--force", *options]) == 0
        assert main(["export", str(m), "--format", "ply", "--out", str(ply), "--force", *export]) == 0
    return cloud_scores(read_ply(ply).points, bag.surfaces, bag.hits)


@pytest.fixture(scope="module")
def room(tmp_path_factory: pytest.TempPathFactory) -> tuple[TargetBag, Path]:
    tmp = tmp_path_factory.mktemp("room")
    return ptz_room_bag(tmp / "a"), tmp  # the thesis-like raster: a stop every half beam


def test_a_ptz_raster_bag_maps_onto_the_walls(room: tuple[TargetBag, Path]) -> None:
    # Measured (tools/bag_targets.py): 0.979 / 1.000; 0.962 / 1.000 with Region II's angular fall-off (session 7).
    on_surface, covered = _scores(*room)
    assert on_surface >= 0.95
    assert covered >= 0.90


@pytest.fixture(scope="module")
def corridor(tmp_path_factory: pytest.TempPathFactory) -> tuple[TargetBag, Path]:
    tmp = tmp_path_factory.mktemp("corridor")
    bag = corridor_bag(tmp / "b.bag", seed=0)
    assert bag.misses > 0  # the specular misses are in the bag
    return bag, tmp


@pytest.fixture(scope="module")
def corridor_scores(corridor: tuple[TargetBag, Path]) -> tuple[float, float]:
    return _scores(*corridor)


def test_a_sonar_ring_bag_covers_its_hits_and_lies_on_the_walls(corridor_scores: tuple[float, float]) -> None:
    # Measured (tools/bag_targets.py): 0.996 / 1.000.
    on_surface, covered = corridor_scores
    assert covered >= 0.90
    assert on_surface >= 0.95


def test_the_bounded_model_misses_the_rings_precision_target(corridor: tuple[TargetBag, Path]) -> None:
    # Measured: 0.931 / 0.985 (the README's bag table): the arcs of 15-degree beams stay where one reading put them.
    # At the default preset's threshold, 0.7 (no preset pairs log-odds with bounded now, so export would say 0.5).
    on_surface, covered = _scores(*corridor, "--model", "bounded", export=("--threshold", "0.7"))
    assert covered >= 0.90
    assert 0.85 <= on_surface < 0.95
