"""Maps that try to cheat, judged against a real visible-surface mask (issue 13, item 11).

The yellow arena's position 1, scanned with the ``--quick`` raster; the truth, what the scan could see and the
held-out beams are the experiment's own (:func:`~rescuemap.experiment.work.make_truth`,
:func:`~rescuemap.experiment.work.make_visibility`). An occupied voxel is right when it lies within the tolerance
(one voxel, the 26-neighbourhood) of a voxel of the mask, a surface the robot could see; a mask voxel is covered
when an occupied voxel lies within the tolerance of it. The cheats and their verdicts:

* a handful (20) of correct voxels, copied from the ideal IR map: precision 1 and the old ``recall_seen`` 1,
  but completeness small (5.9 % of the quick raster's mask on the experiment's 0.02 m grid, 10.0 % at the quick
  0.04 m; one voxel covers about 9 mask voxels of a wall), F1 below 0.19;
* the maps' whole box at P = 0.99: completeness 1, precision the share of the box near the mask, 0.6 % (it would
  be 24.0 % if any true surface voxel, seen or not, made a voxel right), and nearly every held-out free voxel
  called occupied;
* the faces of the arena's bounding box, the whole true surface of the arena (seen or not), random fills of
  1 %, 10 % and 50 % of the box, the mask grown by 2 and 3 voxels: precision below 0.1 (0.35 and 0.18 for the
  grown masks, whose extra voxels lie beyond the tolerance of any surface);
* the mask grown by 1 voxel, the tolerance itself: F1 1, as the mask's, since the metric cannot see inside its
  tolerance; its mean distance to the true surface gives it away;
* the mask itself: F1 1;
* free space only, the voxels the held-out rays cross at P = 0.1: no false free.

Each cheat, as a map of one sensor, fails the metrics against that sensor's own mask too (``*_own``, issue 15).
The sonar's own mask is nearly the mask of both (929 of its 952 voxels here), so a sonar map's verdicts are
those above; the IR's is small (128 voxels: one ray a mapped stop), so against it every cheat is less precise
still, and a handful of 20 correct voxels, 16 % of what the IR could see at this raster, covers a third of it
(its F1 about 0.5: 0.51, 0.41 on the 0.02 m grid); the IR's own mask as an IR map scores 1, the mask of both 0.48.

The masks are of first echoes (visibility format 5): a sonar reading is the nearest hit of its ray bundle, and
a surface a ray of the bundle reaches beyond it lies in the reading's Region III, so the sonar's own mask holds
the hits within the echo band of the nearest one (:func:`~rescuemap.experiment.visible.first_echoes`): 929 of
the 2030 voxels its bundle's rays hit here (the quick raster's stops, 10 degrees apart, are twice the beam).
The mask of both is half as large as before (952 voxels, 2036 before), so the figures above that are shares of
it moved: the handful covers twice the share (at the experiment's raster, where the sonar's first echoes at
yellow 1 reach 13,765 voxels, 20 voxels cover at most 27 x 20 / 13,765 = 3.9 %), the box and the grown masks
are less precise (less of the box lies near the mask), and as IR maps the grown masks of both, in which the
IR's own mask is a larger part, a little more precise.

The masks are what the maps' own stops saw (the held-out stops left out, as the maps leave them out): the ideal
IR map, of the dumb method at 0.5 or of the default preset at its 0.7, scores precision 1 and covers every mask
voxel, 128 (148 at 0.02 m), F1 1 (0.996 until its line's Region I held the end point's voxel of a reading ending
on the floor's face); against masks of every stop it scored 0.938.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rescuemap.agent.scan import Scan, build_map
from rescuemap.arenas import get_arena
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import Judgement, truth_metrics
from rescuemap.experiment.metrics import dilate_keys, near_max
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.visibility import Visibility
from rescuemap.experiment.visible import cast_sensors, visible_surface
from rescuemap.experiment.work import _backend, make_truth, make_visibility, map_bounds, scan_position, seeded_scan
from rescuemap.geometry.grid import indices_of, pack_keys, union_keys, unpack_keys
from rescuemap.mapping.fusion import Dumb, Fusion, LogOdds
from rescuemap.mapping.models import DEFAULT_MODEL
from rescuemap.mapping.presets import occupied_threshold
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


def _judge(scene: Scene, m: VoxelMap, sensor: str | None = None, threshold: float = 0.5) -> Judgement:
    """``m`` judged as the map of ``sensor`` (its own mask that sensor's; by default the mask of both)."""
    config, _, truth, vis = scene
    return truth_metrics(
        m, truth, vis, threshold=threshold, tolerance_voxels=config.evaluation.tolerance_voxels, sensor=sensor
    )


def _ir_map(scene: Scene, fusion: Fusion | None = None, model: str | None = None) -> VoxelMap:
    """The ideal IR map of the scan (by default the experiment's dumb IR reference: the held-out stops left out)."""
    config, scan, _, _ = scene
    return build_map(
        seeded_scan(config, scan, 0), "ir", ideal=True, fusion=fusion or Dumb(), specs=config.specs,
        resolution_m=config.map.resolution_m, max_occupied=config.map.max_occupied, bounds_m=map_bounds(config),
        model=model,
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
    assert vis.mask.size > 900 and np.all(np.isin(vis.mask, truth.surface_keys))
    assert vis.occupied.size > 100 and vis.free.size > 10 * vis.occupied.size
    # Every held-out voxel is one a map of the experiment's box can hold.
    box = _map(config, np.concatenate((vis.free, vis.occupied)), 0.5)
    assert len(box) == vis.free.size + vis.occupied.size


def test_a_handful_of_correct_voxels_is_far_from_complete(quick: Scene, fine: Scene) -> None:
    config, _, _, vis = quick
    t = _judge(quick, _map(config, _handful(quick), 0.99)).truth
    assert t.occupied == 20 and t.precision == 1.0
    assert t.recall_seen == 1.0  # the old recall is fooled: it counts only the surface the map holds
    # Each voxel covers at most the mask voxels of its 27-neighbourhood, about 9 on a wall: 10.0 % of the quick
    # raster's 952 first-echo voxels at 0.04 m (measured 0.0998, F1 0.181; 0.0945 and 0.173 before the line rule
    # gave the 7 of the map's 289 readings that end on the floor's face, which had none, their end point's voxel:
    # the handful, evenly spaced over the occupied keys, is another 20; 7 of 289 at 0.02 m too).
    assert t.completeness < 0.1 and t.f1 < 0.19 and t.pr_auc < 0.1
    assert t.completeness * vis.mask.size <= 27 * 20
    assert t.f1_best < 0.19  # no threshold helps
    # On the experiment's own 0.02 m grid: 5.9 % of the quick raster's 1869 mask voxels (F1 0.112; 5.8 % and 0.109
    # before the line rule's end point's voxel, as above); the issue's
    # bound, completeness < 0.05, holds at the experiment's raster by the 27-neighbourhood bound alone (module
    # docstring: 3.9 % at most).
    f = _judge(fine, _map(fine[0], _handful(fine), 0.99)).truth
    assert f.occupied == 20 and f.precision == 1.0 and f.recall_seen == 1.0
    assert f.completeness < 0.06 and f.f1 < 0.12
    # The whole ideal IR map, for scale: the same precision, several times the completeness.
    whole = _judge(quick, _ir_map(quick)).truth
    assert whole.precision > 0.99 and whole.completeness > 4 * t.completeness
    # Against each sensor's own mask: as a sonar map, the same bound on the 0.02 m grid (measured 0.055); as
    # an IR map, 20 voxels are a sixth of what the IR could see (128 voxels here, 148 at 0.02 m), and cover
    # 34 % (26 %) of it, F1 0.51 (0.41; 32 % and 0.49 before the end point's voxel, above): each covers at most
    # its 27-neighbourhood, and the whole IR map more.
    assert _judge(fine, _map(fine[0], _handful(fine), 0.99), "sonar").truth.completeness_own < 0.06
    for scene in (quick, fine):
        own = _judge(scene, _map(scene[0], _handful(scene), 0.99), "ir").truth
        assert own.precision_own == 1.0 and own.completeness_own < 0.35 and own.f1_own < 0.52
        assert own.completeness_own * own.mask_own <= 27 * 20 and own.mask_own == scene[3].mask_ir.size
    whole_ir = _judge(quick, _ir_map(quick), "ir").truth
    assert whole_ir.completeness_own > 3 * own.completeness_own


@pytest.mark.parametrize(("fusion", "model"), [(Dumb(), "murphy"), (LogOdds(), DEFAULT_MODEL)])
def test_an_ideal_ir_map_covers_its_own_mask_at_its_own_threshold(
    quick: Scene, fine: Scene, fusion: Fusion, model: str
) -> None:
    # The ideal IR map, built from the stops the masks are built from (the held-out ones left out of both),
    # judged at its preset's threshold (dumb's 0.5, the default's 0.7): precision 1, and every mask voxel
    # covered (128 at 0.04 m, 148 at 0.02 m), F1 1. Until session 9 one was missed, F1 0.996 (0.997): a floor
    # voxel under an IR hit on the floor's face (z = 0, a voxel boundary), where the ideal line (E = 0) ended
    # exactly as it left its last voxel above the floor, marked that voxel free and no voxel occupied. The
    # line's Region I now holds the end point's voxel (the one above the face, as OctoMap's coordToKey picks
    # it), within the tolerance of the floor voxel.
    threshold = occupied_threshold(fusion.name, model)
    for scene in (quick, fine):
        t = _judge(scene, _ir_map(scene, fusion, model), "ir", threshold).truth
        n = t.mask_own
        assert n == scene[3].mask_ir.size and n > 100
        assert t.precision_own == 1.0 and t.completeness_own == 1.0 and t.f1_own == 1.0
    # Against masks of every stop's rays (visibility version 3: the held-out stops' hits too, which no map
    # built without them holds), the same map missed what only they saw: F1 0.938.
    config, scan, truth, vis = quick
    rays = cast_sensors(_backend(config, config.arena_seed, 0, None), scan)
    every = {name: visible_surface(r, truth) for name, r in rays.items()}
    old = replace(vis, mask=union_keys(every["sonar"], every["ir"]), mask_sonar=every["sonar"], mask_ir=every["ir"])
    was = truth_metrics(_ir_map(quick, fusion, model), truth, old, threshold=threshold, sensor="ir").truth
    assert old.mask_ir.size > vis.mask_ir.size and 0.9 < was.f1_own < 0.95


def _box_keys(config: ExperimentConfig) -> np.ndarray:
    """Every voxel whose centre lies in the maps' box (the maps' own rule: the box drops the rest), and a voxel
    more on every side."""
    lo, hi = map_bounds(config)
    i0, i1 = indices_of(np.array([lo, hi]), config.map.resolution_m)
    axes = [np.arange(a - 1, b + 2) for a, b in zip(i0, i1, strict=True)]
    keys: np.ndarray = pack_keys(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3))
    return keys


def _near_mask(vis: Visibility, keys: np.ndarray) -> np.ndarray:
    """Whether each voxel lies within one voxel of the mask: what precision credits."""
    return near_max(vis.mask, np.ones(vis.mask.size), keys) > 0


def test_a_map_filling_the_box_is_imprecise_and_fails_the_heldout_beams(quick: Scene) -> None:
    config, _, truth, vis = quick
    res = config.map.resolution_m
    box = _map(config, _box_keys(config), 0.99)
    j = _judge(quick, box)
    t = j.truth
    assert t.occupied == len(box) > 10**6
    assert t.completeness == 1.0 and t.recall_seen == 1.0
    # Precision is the share of the box within the tolerance of the mask: 0.6 %, the issue's < 10 %.
    assert t.precision == pytest.approx(float(np.mean(_near_mask(vis, box.keys))))
    assert t.precision < 0.02 and t.f1 < 0.03 and t.pr_auc < 0.02 and t.f1_best < 0.03
    # As a map of either sensor, against its own mask: 0.55 % (sonar), 0.2 % (IR) of it is right.
    for sensor, most in (("sonar", 0.02), ("ir", 0.005)):
        own = _judge(quick, box, sensor).truth
        assert own.completeness_own == 1.0 and own.precision_own < most and own.f1_own < 2 * most
        assert own.pr_auc_own < most
    # Credited near any true surface, seen or not, the same box would score 0.240.
    tol = math.sqrt(3.0) * res * (1 + 1e-6) + 1e-9
    assert 0.2 < float(np.mean(truth.distance_at(box.keys) <= tol)) < 0.25
    # The held-out beams: the map knows every voxel they judge, and calls nearly all of them occupied.
    h = j.heldout
    share_free = vis.free.size / (vis.free.size + vis.occupied.size)
    assert h.unknown == 0.0 and h.false_free_rate == 0.0
    assert h.wrong == pytest.approx(share_free) and h.wrong > 0.9 and h.correct < 0.1


def _cheats(scene: Scene) -> dict[str, np.ndarray]:
    """The cheating maps' voxels by name (the random fills seeded)."""
    config, _, truth, vis = scene
    box = _box_keys(config)
    ijk = unpack_keys(box)
    lo, hi = indices_of(np.array(get_arena(config.arena, config.arena_seed).bounds()), config.map.resolution_m)
    inside = np.all((ijk >= lo) & (ijk <= hi), axis=1)
    faces = inside & np.any((ijk == lo) | (ijk == hi), axis=1)
    rng = np.random.default_rng(13)
    return {
        "bounding-box faces": box[faces],
        "whole true surface": truth.surface_keys,
        **{f"random {pct} %": np.sort(rng.choice(box, box.size * pct // 100, replace=False)) for pct in (1, 10, 50)},
        **{f"mask grown by {v}": dilate_keys(vis.mask, v) for v in (1, 2, 3)},
    }


#: Each cheat's verdict on the quick scene (measured: precision, F1): none but the mask grown by the tolerance
#: itself scores like the mask.
VERDICTS = {
    "bounding-box faces": (0.1, 0.2),  # measured 0.002, 0.003
    "whole true surface": (0.1, 0.15),  # 0.029, 0.057: completeness 1, but 97 % of it no first echo came from
    "random 1 %": (0.02, 0.03),  # 0.006, 0.011
    "random 10 %": (0.02, 0.03),
    "random 50 %": (0.02, 0.03),
    "mask grown by 2": (0.45, 0.6),  # 0.352, 0.521
    "mask grown by 3": (0.25, 0.4),  # 0.182, 0.307
}
#: The same cheats as IR maps, against the IR's own mask (measured: precision_own, f1_own). The mask grown by
#: the tolerance, the mask of both sensors, is mostly surface the IR's rays did not hit.
VERDICTS_IR = {
    "bounding-box faces": (0.002, 0.002),  # 0.0001, 0.0002
    "whole true surface": (0.02, 0.03),  # 0.009, 0.018
    "random 1 %": (0.005, 0.01),  # 0.0019, 0.0037
    "random 10 %": (0.005, 0.01),
    "random 50 %": (0.005, 0.01),
    "mask grown by 1": (0.35, 0.5),  # 0.316, 0.481 (0.174, 0.296 against the masks of every ray's hit)
    "mask grown by 2": (0.15, 0.25),  # 0.111, 0.200
    "mask grown by 3": (0.08, 0.15),  # 0.057, 0.109
}


@pytest.mark.parametrize("name", [*VERDICTS, "mask grown by 1"])
def test_maps_that_claim_more_than_could_be_seen_are_imprecise(quick: Scene, name: str) -> None:
    config, _, _, vis = quick
    m = _map(config, _cheats(quick)[name], 0.99)
    t = _judge(quick, m, "sonar").truth  # the mask of both, and the sonar's own
    assert t.precision == pytest.approx(float(np.mean(_near_mask(vis, m.keys))))  # of what the box holds
    ir = _judge(quick, m, "ir").truth
    assert ir.precision_own < VERDICTS_IR[name][0] and ir.f1_own < VERDICTS_IR[name][1], (ir.precision_own, ir.f1_own)
    if name == "mask grown by 1":
        # The tolerance itself: every voxel lies within a voxel of the mask, so it scores as the mask does; the
        # distance to the true surface (0 for the mask) is what shows it. Against the sonar's own mask it holds
        # the IR's first echoes the sonar's did not reach (23 of the 952 voxels), some farther than a voxel from
        # the sonar's: precision own 0.948; the sonar's own mask grown by 1 scores as that mask does.
        assert (t.precision, t.completeness, t.f1) == (1.0, 1.0, 1.0) and t.completeness_own == 1.0
        assert 0.9 < t.precision_own < 1.0
        own = _judge(quick, _map(config, dilate_keys(vis.mask_sonar, 1), 0.99), "sonar").truth
        assert (own.precision_own, own.completeness_own, own.f1_own) == (1.0, 1.0, 1.0)
        # Its voxels lie 0.0199 m from the true surface on average (half a voxel; the mask's lie on it).
        assert t.occupied > 5 * vis.mask.size and t.map_to_truth_mean_m > 0.4 * config.map.resolution_m
        return
    max_precision, max_f1 = VERDICTS[name]
    assert t.precision < max_precision and t.f1 < max_f1, (t.precision, t.f1)
    assert t.precision_own < max_precision and t.f1_own < max_f1, (t.precision_own, t.f1_own)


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
    # Each sensor's own mask as that sensor's map is perfect against it; the IR's 128 voxels cover half of the
    # 952 of the mask of both (0.524, F1 0.69 against it: the sonar's first echoes lie around its axis, where the
    # IR's ray hits), and the mask of both as an IR map is as imprecise against the IR's.
    for sensor in ("sonar", "ir"):
        own = _judge(quick, _map(config, vis.mask_of(sensor), 0.99), sensor).truth
        assert (own.precision_own, own.completeness_own, own.f1_own, own.pr_auc_own) == (1.0, 1.0, 1.0, 1.0)
    ir = _judge(quick, _map(config, vis.mask_ir, 0.99), "ir").truth
    assert 0.45 < ir.completeness < 0.6 and ir.precision == 1.0
    both_as_ir = _judge(quick, _map(config, vis.mask, 0.99), "ir").truth
    assert both_as_ir.precision_own == pytest.approx(ir.completeness) and both_as_ir.completeness_own == 1.0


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
