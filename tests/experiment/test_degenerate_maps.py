"""Maps that try to cheat, judged against a real visible-surface mask (issue 13, item 11).

The yellow arena's position 1, scanned with the ``--quick`` raster; the truth, what the scan could see and the
held-out beams are the experiment's own (:func:`~rescuemap.experiment.work.make_truth`,
:func:`~rescuemap.experiment.work.make_visibility`). Four degenerate maps:

* a handful (20) of correct voxels, copied from the ideal IR map: precision 1 and the old ``recall_seen`` 1,
  but completeness tiny;
* the maps' whole box at P = 0.99: completeness 1, but precision no better than the share of the box that lies
  within the tolerance of a true surface, and nearly every held-out free voxel called occupied;
* the mask itself: F1 1;
* free space only, the voxels the held-out rays cross at P = 0.1: no false free.

What the issue's bounds are measured against, and where they do not hold on this arena: every occupied voxel
counts as right within one voxel (26-neighbourhood) of a true surface voxel, and every mask voxel as covered
within one voxel of an occupied one. So one correct voxel covers about 9 mask voxels of a wall, and a band
three voxels thick around every surface is "right". At the ``--quick`` 0.04 m voxels the mask of position 1
has 2485 voxels, and 20 IR voxels cover 6 to 7.5 % of it (measured over three choices of the 20): the
issue's bound of 5 % holds at the experiment's 0.02 m (a mask of 6393 voxels: 2.4 to 2.9 %), which the test
checks. The yellow arena is cluttered: 10.2 % of its box (0.04 m; 5.1 % at 0.02 m) are true surface voxels,
23.9 % (13.3 %) lie within the tolerance of one, so a map of the whole box has precision 0.239 (0.133), not
the issue's < 0.1; the held-out beams are what give it away (96.6 % of them wrong).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rescuemap.agent.scan import Scan, build_map
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import Judgement, truth_metrics
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.visibility import Visibility
from rescuemap.experiment.work import make_truth, make_visibility, map_bounds, scan_position, seeded_scan
from rescuemap.geometry.grid import indices_of, pack_keys
from rescuemap.mapping.fusion import Dumb
from rescuemap.mapping.voxelmap import VoxelMap

pytestmark = pytest.mark.slow

QUICK = ExperimentConfig().quick()
Scene = tuple[ExperimentConfig, Scan, Truth, Visibility]


@pytest.fixture(scope="module")
def scan() -> Scan:
    return scan_position(QUICK, "1")


def _scene(config: ExperimentConfig, scan: Scan) -> Scene:
    truth = make_truth(config)
    return config, scan, truth, make_visibility(config, scan, truth)


@pytest.fixture(scope="module")
def quick(scan: Scan) -> Scene:
    """Position 1 as ``rescuemap experiment --quick`` sees it: its raster, its 0.04 m voxels."""
    return _scene(QUICK, scan)


@pytest.fixture(scope="module")
def fine(scan: Scan) -> Scene:
    """The same scan on the experiment's own 0.02 m grid."""
    return _scene(replace(QUICK, map=replace(QUICK.map, resolution_m=ExperimentConfig().map.resolution_m)), scan)


def _map(config: ExperimentConfig, keys: np.ndarray, p: float) -> VoxelMap:
    """A map of the experiment's box holding ``keys`` at P = ``p``."""
    m = VoxelMap(config.map.resolution_m, Dumb(), bounds_m=map_bounds(config))
    m.update_voxels(keys, np.full(keys.size, p))
    return m


def _judge(scene: Scene, m: VoxelMap) -> Judgement:
    config, _, truth, vis = scene
    return truth_metrics(m, truth, vis, tolerance_voxels=config.evaluation.tolerance_voxels)


def _ir_map(scene: Scene) -> VoxelMap:
    """The ideal IR map of the scan (the experiment's dumb IR reference: the held-out stops left out)."""
    config, scan, _, _ = scene
    return build_map(
        seeded_scan(config, scan, 0), "ir", ideal=True, fusion=Dumb(), specs=config.specs,
        resolution_m=config.map.resolution_m, max_occupied=config.map.max_occupied, bounds_m=map_bounds(config),
    )  # fmt: skip


def _handful(scene: Scene, n: int = 20) -> np.ndarray:
    """``n`` occupied voxels of the ideal IR map, spread evenly over its keys."""
    ir = _ir_map(scene)
    occupied = ir.keys[ir.probabilities() > 0.5]
    assert occupied.size > 5 * n
    return occupied[np.linspace(0, occupied.size - 1, n).astype(np.int64)]


def test_the_scene_is_the_quick_experiments(quick: Scene) -> None:
    config, scan, truth, vis = quick
    assert config.map.resolution_m == truth.resolution_m == vis.resolution_m == 0.04
    assert len(scan) == 361 and vis.heldout_every == 5  # 19 x 19 stops, every 5th held out
    assert vis.mask.size > 2000 and np.all(np.isin(vis.mask, truth.surface_keys))
    assert vis.occupied.size > 100 and vis.free.size > 10 * vis.occupied.size
    # Every held-out voxel is one a map of the experiment's box can hold.
    box = _map(config, np.concatenate((vis.free, vis.occupied)), 0.5)
    assert len(box) == vis.free.size + vis.occupied.size


def test_a_handful_of_correct_voxels_is_far_from_complete(quick: Scene, fine: Scene) -> None:
    config, _, _, vis = quick
    t = _judge(quick, _map(config, _handful(quick), 0.99)).truth
    assert t.occupied == 20 and t.precision == 1.0
    assert t.recall_seen == 1.0  # the old recall is fooled: it counts only the surface the map holds
    # Each voxel covers at most the mask voxels of its 27-neighbourhood, about 9 on a wall: 6 % at 0.04 m.
    assert t.completeness < 0.08 and t.f1 < 0.15 and t.pr_auc < 0.08
    assert t.completeness * vis.mask.size <= 27 * 20
    assert t.f1_best < 0.15  # no threshold helps
    # On the experiment's own 0.02 m grid, the bound: completeness < 0.05.
    f = _judge(fine, _map(fine[0], _handful(fine), 0.99)).truth
    assert f.occupied == 20 and f.precision == 1.0 and f.recall_seen == 1.0
    assert f.completeness < 0.05 and f.f1 < 0.1
    # The whole ideal IR map, for scale: the same precision, several times the completeness.
    whole = _judge(quick, _ir_map(quick)).truth
    assert whole.precision > 0.99 and whole.completeness > 4 * t.completeness


def test_a_map_filling_the_box_is_imprecise_and_fails_the_heldout_beams(quick: Scene) -> None:
    config, _, truth, vis = quick
    res = config.map.resolution_m
    lo, hi = map_bounds(config)
    # Every voxel whose centre lies in the maps' box (the maps' own rule: the box drops the rest).
    i0, i1 = indices_of(np.array([lo, hi]), res)
    axes = [np.arange(a - 1, b + 2) for a, b in zip(i0, i1, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    box = _map(config, pack_keys(grid), 0.99)
    j = _judge(quick, box)
    t = j.truth
    assert t.occupied == len(box) > 10**6
    assert t.completeness == 1.0 and t.recall_seen == 1.0
    # Precision is the share of the box within the tolerance of a true surface: 23.9 % on this cluttered arena
    # (10.2 % of the box are true surface voxels), not the 10 % (module docstring).
    tol = math.sqrt(3.0) * res * (1 + 1e-6) + 1e-9
    assert t.precision == pytest.approx(float(np.mean(truth.distance_at(box.keys) <= tol)))
    assert 0.2 < t.precision < 0.25 and t.f1 < 0.4 and t.pr_auc < 0.25
    # The held-out beams: the map knows every voxel they judge, and calls nearly all of them occupied.
    h = j.heldout
    share_free = vis.free.size / (vis.free.size + vis.occupied.size)
    assert h.unknown == 0.0 and h.false_free_rate == 0.0
    assert h.wrong == pytest.approx(share_free) and h.wrong > 0.9 and h.correct < 0.1


def test_the_mask_itself_as_a_map_is_perfect(quick: Scene) -> None:
    config, _, _, vis = quick
    j = _judge(quick, _map(config, vis.mask, 0.99))
    t = j.truth
    assert (t.precision, t.completeness, t.f1) == (1.0, 1.0, 1.0)
    assert t.pr_auc == 1.0 and t.f1_best == 1.0 and t.chamfer_mean_m == 0.0
    assert t.occupied == t.mask == vis.mask.size
    # Every threshold below the map's P gives F1 1 (0.99 is held as the float32 0.99000001: occupied at
    # t = 0.99); above it nothing is occupied.
    assert j.curve.at(0.99)["f1"] == 1.0 and j.curve.at(0.9925)["f1"] == 0.0


def test_a_map_of_free_space_only_has_no_false_free(quick: Scene) -> None:
    config, _, _, vis = quick
    j = _judge(quick, _map(config, vis.free, 0.1))
    h = j.heldout
    # Where the space is truly free, calling it free is right; the hit voxels the map does not hold.
    assert h.false_free_rate == 0.0 and h.wrong == 0.0
    assert h.correct == pytest.approx(vis.free.size / h.voxels)
    assert h.unknown == pytest.approx(vis.occupied.size / h.voxels) and h.voxels == vis.free.size + vis.occupied.size
    # It claims no surface: precision, completeness and F1 0.
    t = j.truth
    assert t.occupied == 0 and (t.precision, t.completeness, t.f1) == (0.0, 0.0, 0.0)
    # The same voxels called occupied are all wrong; the hit voxels called free are all false free.
    assert _judge(quick, _map(config, vis.free, 0.9)).heldout.wrong == pytest.approx(h.correct)
    hits_free = _judge(quick, _map(config, vis.occupied, 0.1)).heldout
    assert hits_free.false_free_rate == 1.0 and hits_free.wrong == pytest.approx(h.unknown)
