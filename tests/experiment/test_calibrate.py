"""Calibration's labels: a voxel on the true surface is occupied, one beyond the tolerance free, the ones between
left out; pinned on a wall whose voxels are known. The choice of the fusion offsets, and the progress file a run
resumes from."""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from rescuemap.errors import ConfigError
from rescuemap.experiment.calibrate import (
    MAX_FALSE_FREE_RATE,
    MAX_OFFSET,
    OFFSETS,
    PROGRESS_FORMAT,
    PROGRESS_VERSION,
    Progress,
    Samples,
    Trial,
    _fit,
    choose_offset,
    progress_path,
    scene_samples,
    search_offset,
)
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.truth import Truth
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensor_model import reading_voxels

RES = 0.02
#: A wall: the voxels i = 50 (x in [1.00, 1.02) m) of a 60 x 20 x 20 grid from voxel (0, 0, 0).
WALL = np.stack(np.meshgrid([50], np.arange(20), np.arange(20), indexing="ij"), axis=-1).reshape(-1, 3)


@dataclass
class _Scan:
    """What labelling reads of a scan: one reading per sensor."""

    poses: dict[str, np.ndarray]
    distance_m: float

    def batch(self, sensor: str, *, ideal: bool) -> ReadingBatch:
        T = self.poses[sensor][None]
        return ReadingBatch(sensor, np.zeros(1), np.array([self.distance_m]), T, T, np.zeros(1), np.zeros(1))


def _pose(y: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (0.005, y, 0.21)  # looking along +x at the wall, 0.995 m away
    return T


@pytest.fixture
def labelled() -> tuple[ExperimentConfig, _Scan, Samples]:
    truth = Truth.from_surface("wall", 0, RES, (0, 0, 0), (60, 20, 20), np.sort(pack_keys(WALL)))
    config = ExperimentConfig()
    scan = _Scan({"ir": _pose(0.21), "sonar": _pose(0.19)}, 0.995)
    out = Samples.empty()
    scene_samples(config, scan, truth, out)  # type: ignore[arg-type]  # a scan of one reading per sensor
    return config, scan, out


def test_a_line_labels_its_hit_occupied_and_what_it_crossed_free(
    labelled: tuple[ExperimentConfig, _Scan, Samples],
) -> None:
    _, _, out = labelled
    # E(0.995) = 0.01: Region I is t in [0.985, 1.005], the voxels i = 49 and 50. Voxel 50 holds the wall:
    # occupied; voxel 49 is one voxel (the tolerance) from it: left out. Region II is i = 0..48, all farther.
    X, y = out.stacked(("line", 1))
    assert y.tolist() == [True]
    assert X[0, 1] == pytest.approx((1.01 - 0.005 - 0.995) / 0.01)  # f of the voxel's centre, clipped to the band
    X, y = out.stacked(("line", 2))
    assert y.size == 49 and not y.any()


def test_a_cone_labels_the_wall_in_its_band_and_leaves_out_the_voxels_beside_it(
    labelled: tuple[ExperimentConfig, _Scan, Samples],
) -> None:
    config, scan, out = labelled
    rv = reading_voxels(config.sonar, scan.poses["sonar"], 0.995, RES)
    band_i = rv.ijk[rv.region == 1, 0]
    _, y = out.stacked(("cone", 1))
    assert int(y.sum()) == int(np.sum(band_i == 50)) > 0
    assert int((~y).sum()) == int(np.sum(np.abs(band_i - 50) > 1))  # i = 49 and 51 are within the tolerance
    _, y = out.stacked(("cone", 2))
    assert y.size == min(int(np.sum(rv.region == 2)), 256) and not y.any()


def test_a_set_of_one_class_gets_the_rule_of_successions_rate() -> None:
    # 998 free samples and no occupied one (a wide cone's Region II on a coarse grid): P = 1 / 1000 everywhere.
    c = _fit(np.ones((998, 5)), np.zeros(998, bool), ("cone", 2))
    assert c.tolist()[1:] == [0.0] * 4 and 1.0 / (1.0 + np.exp(-c[0])) == pytest.approx(1e-3, rel=1e-12)
    with pytest.raises(ConfigError, match="no cone voxel in Region II of any training reading"):
        _fit(np.empty((0, 5)), np.empty(0, bool), ("cone", 2))


# Fusion calibration's choice under the false-free bound, on the cone offsets the shipped file's calibration tried
# (training scenes yellow 1-2 and orange 1-2 at the experiment's raster: mean sonar f1_own, then the higher of the
# sonar's and the fused maps' mean false-free rate): the best F1, at +1, calls 13 % of the held-out hits free.
TRIED = {1.0: Trial(0.5738, 0.1302), 2.0: Trial(0.568, 0.0285), 3.0: Trial(0.5138, 0.0108),
         3.25: Trial(0.5014, 0.0088), 3.5: Trial(0.4907, 0.0076), 4.0: Trial(0.4727, 0.0068)}  # fmt: skip


def test_the_choice_is_the_best_f1_whose_false_free_rate_meets_the_bound() -> None:
    assert max(TRIED, key=lambda b: TRIED[b].f1_own) == 1.0  # unbounded, the best F1 breaks the bound
    assert choose_offset(TRIED) == 3.25 and TRIED[3.25].false_free_rate <= MAX_FALSE_FREE_RATE
    assert choose_offset(TRIED, 0.03) == 2.0  # a looser bound lets +2 in
    assert choose_offset(TRIED, 0.005) is None
    # equals: the smallest offset
    assert choose_offset({1.0: Trial(0.5, 0.0), 2.0: Trial(0.5, 0.0)}) == 1.0


def _judge(b: float) -> Trial:
    """F1 that peaks at +0.5 and a false-free rate that falls 0.012 an offset step, 0.009 at +1.75."""
    return Trial(1.0 - (b - 0.5) ** 2 / 10.0, max(0.0, 0.03 - 0.012 * b))


def test_the_search_refines_to_the_boundary_of_the_bound() -> None:
    best, met, tried = search_offset(_judge)
    # The grid's best allowed is +2 (+1: 0.018); half a step below, +1.5, is not allowed (0.012), a quarter, +1.75,
    # is (0.009), with the better F1 of the two allowed neighbours.
    assert (best, met) == (1.75, True)
    assert sorted(tried) == sorted({*OFFSETS, 1.5, 2.5, 1.75, 2.25})
    assert tried[1.75].f1_own == pytest.approx(1.0 - 1.25**2 / 10.0)
    unbounded, _, _ = search_offset(_judge, max_false_free_rate=1.0)
    assert unbounded == 0.5  # without the bound, the F1 peak


def test_the_search_goes_upwards_until_the_bound_is_met_or_reports_it_is_not() -> None:
    best, met, tried = search_offset(lambda b: Trial(1.0 / (1.0 + b * b), 0.1 if b < 7.0 else 0.0))
    # +6 and +7 tried past the grid, +8 (allowed, a lower F1) ends the way up; +6.5 and +6.75 are not allowed
    assert (best, met) == (7.0, True)
    assert sorted(tried) == sorted({*OFFSETS, 6.0, 7.0, 8.0, 6.5, 7.5, 6.75, 7.25})
    best, met, tried = search_offset(lambda b: Trial(0.5, 0.2 - 0.01 * b))  # never within 0.01 up to +10
    assert (best, met) == (MAX_OFFSET, False) and max(tried) == MAX_OFFSET


def _progress_file(tmp_path: Path, **change: object) -> Path:
    table: dict[str, object] = {"format": PROGRESS_FORMAT, "version": PROGRESS_VERSION, "run": RUN, "fit": None,
                                "trials": {"line": [[-1.0, 0.9, 0.02]], "cone": []}}  # fmt: skip
    table.update(change)
    path = tmp_path / "m.json.progress.json"
    path.write_text(json.dumps(table))
    return path


RUN = {"train": [["yellow", "1"]], "max_false_free_rate": 0.01}


def test_progress_round_trips_its_trials_at_full_precision(tmp_path: Path) -> None:
    p = Progress(progress_path(tmp_path / "m.json"), RUN)
    assert p.path == tmp_path / "m.json.progress.json" and not p.path.exists()  # nothing written until a step
    p.record_fit({"cone_occupied": [0.1] * 5, "cone_free": [0.2] * 5, "line_occupied": [0.3] * 5,
                  "line_free": [0.4] * 5}, {"cone_free": {"train": {"samples": 3}}})  # fmt: skip
    p.record_trial("cone", 3.25, Trial(0.1 + 0.2, 1.0 / 3.0))
    q = Progress.load(p.path, RUN)
    assert q.trials == {"line": {}, "cone": {3.25: Trial(0.30000000000000004, 0.3333333333333333)}}
    assert q.fitted is not None and q.fitted["coefficients"]["line_free"] == [0.4] * 5


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"format": "x"}, "not a calibration's progress .format is not 'rescuemap-calibrate-progress'"),
        ({"version": 9}, "progress version 9, this release resumes version 1: start afresh"),
        ({"run": {**RUN, "train": [["red", "1"]]}}, r"with other settings \(train differ\)"),
        ({"run": {"train": [["yellow", "1"]]}}, r"with other settings \(max_false_free_rate differ\)"),
        ({"trials": {"line": [[-1.0, 0.9]]}}, r"trials.line holds \[-1.0, 0.9\], not \[offset, f1_own"),
        ({"trials": {"cone": [[1.0, float("nan"), 0.0]]}}, r"trials.cone holds \[1.0, nan, 0.0\]"),
        ({"trials": {"cone": {}}}, "trials.cone must be a list"),
        ({"fit": {"coefficients": {"cone_free": [1.0] * 5}, "scores": {}}}, "its 'fit' must hold 'coefficients'"),
    ],
)
def test_a_bad_progress_file_is_refused_with_its_name(tmp_path: Path, change: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=rf"m\.json\.progress\.json: .*{match}"):
        Progress.load(_progress_file(tmp_path, **change), RUN)
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ConfigError, match=r"bad\.json: not a calibration's progress \(JSONDecodeError"):
        Progress.load(tmp_path / "bad.json", RUN)
