"""The learned inverse model: kernel and numpy features agree, the fit recovers known coefficients, the file is
checked on load."""

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ConfigError, MapFormatError
from rescuemap.experiment.visibility import VISIBILITY_VERSION
from rescuemap.mapping.models import Learned, resolve_model
from rescuemap.mapping.models.learned import (
    FORMAT_NAME,
    FORMAT_VERSION,
    SHIPPED,
    features,
    fit_logistic,
    read_learned,
    shipped_model,
    write_learned,
)
from rescuemap.mapping.sensor_model import occupancy

MODEL = Learned(
    cone_occupied=(0.5, -0.2, -1.5, -2.0, 0.3),
    cone_free=(1.0, -4.0, 2.5, -0.5, 0.1),
    line_occupied=(2.0, 0.1, -0.4, 0.0, -0.2),
    line_free=(-1.5, -0.5, 0.3, 0.0, 0.4),
)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    out: np.ndarray = 1.0 / (1.0 + np.exp(-x))
    return out


@pytest.mark.parametrize("reading", [3.0, math.inf])
@pytest.mark.parametrize("half_angle", [math.radians(15), 0.0])
def test_the_kernel_evaluates_the_features_formula(reading: float, half_angle: float) -> None:
    r = np.linspace(0.1, 3.1, 31)
    alpha = np.linspace(0.0, half_angle, 31)
    p, region = occupancy(r, alpha, reading=reading, tolerance=0.1, max_range=5.0, half_angle=half_angle,
                          model=MODEL)  # fmt: skip
    inside = region < 3
    band = 0.0 if math.isinf(reading) else 0.1
    rows = features(r[inside], alpha[inside], region[inside], reading=reading, band=band, max_range=5.0,
                    half_angle=half_angle)  # fmt: skip
    kind = "cone" if half_angle > 0 else "line"
    c = {1: np.array(getattr(MODEL, f"{kind}_occupied")), 2: np.array(getattr(MODEL, f"{kind}_free"))}
    expected = np.array([_sigmoid(row @ c[int(g)]) for row, g in zip(rows, region[inside], strict=True)])
    if math.isinf(reading):  # a no-return is capped at 0.5 (models module doc)
        expected = np.minimum(expected, 0.5)
    assert np.allclose(p[inside], expected, rtol=1e-12, atol=1e-12)


def test_worked_features() -> None:
    # Region I at r = 3.05 of a reading 3 with band 0.1: f = 0.5; Region II at r = 1.45: f = 1.45 / 2.9 = 0.5.
    rows = features([3.05, 1.45], [math.radians(7.5), 0.0], [1, 2], reading=3.0, band=0.1, max_range=5.0,
                    half_angle=math.radians(15))  # fmt: skip
    assert rows == pytest.approx(np.array([[1.0, 0.5, 0.25, 0.25, 0.6], [1.0, 0.5, 0.25, 0.0, 0.6]]))


def test_the_fit_recovers_known_coefficients() -> None:
    rng = np.random.default_rng(7)
    f = rng.uniform(-1.0, 1.0, 40000)
    a2 = rng.uniform(0.0, 1.0, f.size)
    X = np.stack([np.ones_like(f), f, f * f, a2, np.full_like(f, 0.5)], axis=1)
    true = np.array([-1.0, 3.0, -2.0, -1.0, 0.0])
    y = rng.uniform(size=f.size) < _sigmoid(X @ true)
    c = fit_logistic(X, y, ridge=1e-6)
    # Every sample weighted alike: the intercept too is recovered (the last column is constant, so only the sum
    # of the two constant terms is determined).
    assert c[1:4] == pytest.approx(true[1:4], abs=0.15)
    assert c[0] + 0.5 * c[4] == pytest.approx(true[0], abs=0.1)
    with pytest.raises(ConfigError, match="need samples of both classes to fit, got 0 occupied of 3"):
        fit_logistic(np.ones((3, 5)), [False, False, False])


def test_a_rare_class_is_fitted_at_its_rate() -> None:
    # 1 occupied in 1000 with nothing to tell them apart: P = 0.001, not the 0.5 of balanced classes (which
    # put P > 0.5 wherever occupied voxels were denser than their share, the first release's failure).
    X = np.ones((1000, 1))
    y = np.zeros(1000, bool)
    y[0] = True
    (c,) = fit_logistic(X, y, ridge=0.0)
    assert _sigmoid(np.array(c)) == pytest.approx(0.001, rel=1e-6)


FIT: dict[str, Any] = {
    "fusion": {kind: {"offset": b, "false_free_rate": 0.008, "max_false_free_rate": 0.01}
               for kind, b in (("cone", 1.5), ("line", 0.0))},
    "visibility": {"format": "rescuemap-visibility", "version": 5, "masks": "first echoes"},
}  # fmt: skip


def _write(path: Path, **change: object) -> Path:
    table = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "model": MODEL.to_dict(), "sensor": {}, "fit": FIT}
    table.update(change)
    path.write_text(json.dumps(table))
    return path


def test_files_round_trip_and_the_shipped_one_loads(tmp_path: Path) -> None:
    p = write_learned(tmp_path / "m.json", MODEL, sensor={"sonar": {}}, fit=FIT)
    model, table = read_learned(p)
    assert model == MODEL and table["version"] == FORMAT_VERSION
    shipped, table = read_learned(SHIPPED)
    assert shipped == shipped_model() == resolve_model("learned")
    assert (
        table["fit"]["train"]
        and table["fit"]["heldout"]
        and not set(map(tuple, table["fit"]["train"])) & set(map(tuple, table["fit"]["heldout"]))
    )


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"format": "other"}, "format is not 'rescuemap-learned-model'"),
        ({"version": 1}, "version 1, this release reads 2, 3 and 4; refit it with rescuemap calibrate"),
        ({"version": True}, "version True, this release reads 2, 3 and 4"),
        ({"fit": {"fusion": {"cone": FIT["fusion"]["cone"]}}}, "fit.fusion.line.offset must be a finite number"),
        (
            {"fit": {"fusion": {**FIT["fusion"], "cone": {**FIT["fusion"]["cone"], "offset": "1"}}}},
            "fit.fusion.cone.offset",
        ),
        # version 3 records the false-free figures the offsets were chosen under
        (
            {"fit": {"fusion": {**FIT["fusion"], "line": {"offset": 0.0}}}},
            "fit.fusion.line.false_free_rate must be a finite number .* got None",
        ),
        (
            {"fit": {"fusion": {**FIT["fusion"], "cone": {**FIT["fusion"]["cone"], "max_false_free_rate": math.inf}}}},
            "fit.fusion.cone.max_false_free_rate must be a finite number",
        ),
        # version 4 records the masks the offsets were judged against
        (
            {"fit": {"fusion": FIT["fusion"]}},
            "fit.visibility must name the masks it was calibrated against .* got None",
        ),
        (
            {"fit": {**FIT, "visibility": {**FIT["visibility"], "version": "5"}}},
            "fit.visibility must name the masks .* 'version': '5'",
        ),
        ({"fit": {**FIT, "visibility": {"format": "rescuemap-visibility", "version": 5}}}, "fit.visibility must name"),
        ({"model": {"name": "elfes"}}, "its 'model' is not a learned model's table"),
        ({"model": {**MODEL.to_dict(), "cone_free": [1.0, 2.0]}}, r"cone_free must hold 5 numbers, got \[1.0, 2.0\]"),
        ({"model": {**MODEL.to_dict(), "line_free": [1.0, 2.0, math.nan, 0.0, 0.0]}}, "not a finite number"),
        ({"model": {**MODEL.to_dict(), "no_return_weight": 2.0}}, r"no_return_weight must be within \[0.0, 1.0\]"),
    ],
)
def test_a_bad_file_is_refused_with_its_name(tmp_path: Path, change: dict[str, object], match: str) -> None:
    with pytest.raises(MapFormatError, match=rf"m\.json: not a valid learned sensor model \(.*{match}"):
        read_learned(_write(tmp_path / "m.json", **change))


def test_versions_2_and_3_are_read_without_what_they_did_not_record(tmp_path: Path) -> None:
    # Version 2 (offsets chosen on F1 alone) and 3 (no record of the masks: visibility version 4's) hold a model
    # of the same form: they are read, their calibration as it is.
    fit = {"fusion": {"cone": {"offset": 1.5}, "line": {"offset": -1.5}}}
    model, table = read_learned(_write(tmp_path / "m.json", version=2, fit=fit))
    assert model == MODEL and table["version"] == 2
    with pytest.raises(MapFormatError, match=r"fit\.fusion\.cone\.false_free_rate must be a finite number"):
        read_learned(_write(tmp_path / "m.json", version=3, fit=fit))
    model, table = read_learned(_write(tmp_path / "m.json", version=3, fit={"fusion": FIT["fusion"]}))
    assert model == MODEL and table["version"] == 3 and "visibility" not in table["fit"]


def test_the_shipped_calibration_met_its_false_free_bound_at_the_experiments_raster() -> None:
    _, table = read_learned(SHIPPED)
    assert table["version"] == FORMAT_VERSION == 4 and table["sensor"]["step_factor"] == 1.0
    # chosen against the experiment's masks of today (first echoes): refit it when they change
    assert table["fit"]["visibility"]["version"] == VISIBILITY_VERSION == 5
    for kind in ("cone", "line"):
        f = table["fit"]["fusion"][kind]
        assert f["bound_met"] and f["false_free_rate"] <= f["max_false_free_rate"] == 0.01
        tried = {b: (f1, ffr) for b, f1, ffr in f["tried"]}
        assert tried[f["offset"]] == (f["f1_own"], f["false_free_rate"])
        # the chosen offset has the best F1 of those within the bound
        assert f["f1_own"] == max(f1 for f1, ffr in tried.values() if ffr <= f["max_false_free_rate"])


def test_a_file_that_is_not_json(tmp_path: Path) -> None:
    (tmp_path / "m.json").write_text("{")
    with pytest.raises(MapFormatError, match=r"m\.json: not a valid learned sensor model \(JSONDecodeError"):
        read_learned(tmp_path / "m.json")
    with pytest.raises(MapFormatError, match="FileNotFoundError"):
        read_learned(tmp_path / "missing.json")


@settings(max_examples=200, deadline=None)
@given(
    reading=st.one_of(st.floats(0.2, 5.0), st.just(math.inf)),
    u=st.floats(0.0, 1.0),
    v=st.floats(0.0, 1.0),
    cone=st.booleans(),
)
def test_the_shipped_model_never_rates_region_ii_occupied(reading: float, u: float, v: float, cone: bool) -> None:
    # The first release's failure: its balanced fit put 16 % of a cone's Region II voxels above 0.5.
    half_angle = math.radians(2.5) if cone else 0.0
    tol = 0.0 if math.isinf(reading) else 0.02
    far = 5.0 if math.isinf(reading) else reading - tol
    p, region = occupancy(u * far, v * half_angle, reading=reading, tolerance=tol, max_range=5.0,
                          half_angle=half_angle, model=shipped_model())  # fmt: skip
    assert region.item() in (1, 2)
    if region.item() == 2:
        assert p.item() < 0.5
