"""Issue 15's bag targets, end to end: a bag of each kind (``target_bags``) through ``rescuemap map-bag BAG --out
m.npz`` and ``rescuemap export m.npz --format ply --out m.ply`` with every default, the cloud judged against the
bag's true surfaces and hit points (within 0.10 m).

Bag A (a thesis-like PTZ raster, 5-degree sonar and IR, ideal readings, ROS 2) meets both targets: >= 95 % of
the exported points on a surface and >= 90 % of the true hits covered. Bag B (the ring of eight 15-degree sonars
driving the L corridor, noise and specular misses, ROS 1) covers its hits but puts about 93 % of its points on a
surface (``tools/bag_targets.py``; the README's "Choosing the default sensor model"): the remaining points are
Region I arcs of wide beams that no later reading carves. Its precision target is kept as a strict expected
failure, so that the day the default meets it this test says so. The ``spread`` preset (log-odds, the bounded
model with its Region I evidence spread over the arc, threshold 0.7) meets both targets on both bags; it is not
the default because the embedded kernel does not run it.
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


def _scores(bag: TargetBag, tmp_path: Path, *options: str) -> tuple[float, float]:
    m, ply = tmp_path / "m.npz", tmp_path / "m.ply"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["map-bag", str(bag.path), "--out", str(m), "--no-progress", "--force", *options]) == 0
        assert main(["export", str(m), "--format", "ply", "--out", str(ply), "--force"]) == 0
    return cloud_scores(read_ply(ply).points, bag.surfaces, bag.hits)


@pytest.fixture(scope="module")
def room(tmp_path_factory: pytest.TempPathFactory) -> tuple[TargetBag, Path]:
    tmp = tmp_path_factory.mktemp("room")
    return ptz_room_bag(tmp / "a"), tmp  # the thesis-like raster: a stop every half beam


def test_a_ptz_raster_bag_maps_onto_the_walls(room: tuple[TargetBag, Path]) -> None:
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


def test_a_sonar_ring_bag_covers_its_hits_and_lies_mostly_on_the_walls(corridor_scores: tuple[float, float]) -> None:
    on_surface, covered = corridor_scores
    assert covered >= 0.90
    assert on_surface >= 0.90  # what the default does today (0.93 measured); the target is below


@pytest.mark.xfail(strict=True, reason="issue 15: the default puts ~93 % of a wide sonar ring's points on a surface")
def test_a_sonar_ring_bag_meets_the_precision_target(corridor_scores: tuple[float, float]) -> None:
    assert corridor_scores[0] >= 0.95


@pytest.mark.parametrize("kind", ["room", "corridor"])
def test_the_spread_preset_maps_both_kinds_of_bag_onto_the_walls(kind: str, request: pytest.FixtureRequest) -> None:
    # Measured (tools/bag_targets.py, threshold 0.7): A 0.962 / 1.000, B seed 0 0.996 / 1.000.
    bag, tmp = request.getfixturevalue(kind)
    on_surface, covered = _scores(bag, tmp, "--preset", "spread")
    assert on_surface >= 0.95
    assert covered >= 0.90
