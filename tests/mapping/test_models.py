"""The inverse sensor models: one interface, each formula pinned by worked numbers, per-sensor choice, files."""

import json
import math
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ConfigError
from rescuemap.geometry.frames import transform_from
from rescuemap.mapping.models import (
    DEFAULT_MODEL,
    MODEL_NAMES,
    Bounded,
    Constant,
    Elfes,
    Murphy,
    Spread,
    choice_name,
    model_from_dict,
    models_from_json,
    models_to_json,
    resolve_model,
)
from rescuemap.mapping.presets import PRESETS
from rescuemap.mapping.sensor_model import occupancy, reading_voxels
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap

# Murphy's worked example: R = 10 m, beta = 15 deg, reading 6 m, tolerance 0.5 m; two beam elements.
BOOK: dict[str, Any] = {"reading": 6.0, "tolerance": 0.5, "max_range": 10.0, "half_angle": math.radians(15)}
R_ALPHA = ([3.5, 6.0], [0.0, math.radians(5)])


def _p(model: object, reading: float = 6.0) -> list[float]:
    p, region = occupancy(*R_ALPHA, **{**BOOK, "reading": reading}, model=model)  # type: ignore[arg-type]
    assert region.tolist() == [2, 1] or reading == math.inf
    return [float(v) for v in p]


def test_every_model_by_its_worked_numbers() -> None:
    # The mean of the terms: r = 3.5, alpha = 0 -> (0.65 + 1) / 2 = 0.825; r = 6, alpha = 5 deg -> (0.4 + 2/3) / 2.
    m2, m1 = 0.825, (0.4 + 2.0 / 3.0) / 2.0
    assert _p("murphy") == pytest.approx([1.0 - m2, m1 * 0.98])  # 0.175, 0.52267 (Murphy 11.3)
    assert _p("bounded") == pytest.approx([(1.0 - m2) / 2.0, 0.5 + m1 * 0.48])  # 0.0875, 0.756
    assert _p("constant") == pytest.approx([0.4, 0.7])  # OctoMap's prob_miss and prob_hit
    # Elfes: Region II E_r = 1 - (3.5 / 5.5)^2 on the axis; Region I O_r = 1 at the reading, A_a = 1 - (5/15)^2.
    e_r, a_a = 1.0 - (3.5 / 5.5) ** 2, 1.0 - (1.0 / 3.0) ** 2
    assert _p("elfes") == pytest.approx([0.5 - 0.2 * e_r, 0.5 + 0.4 * a_a])  # 0.380992, 0.855556
    assert _p("elfes") == pytest.approx([0.380992, 0.855556], abs=1e-6)
    # Spread: Region II is the bounded one; Region I keeps 1/n of the bounded odds' excess over 1, with the arc
    # of radius 6 sin 15 deg = 1.5529 m holding n = 1 + (1.5529 / 0.2)^2 = 61.289 patches of 0.2 m.
    n = 1.0 + (6.0 * math.sin(math.radians(15)) / 0.2) ** 2
    odds = 1.0 + (0.756 / 0.244 - 1.0) / n
    assert _p("spread") == pytest.approx([0.0875, odds / (1.0 + odds)])
    assert _p("spread") == pytest.approx([0.0875, 0.508415], abs=1e-6)


def test_elfes_range_profile_in_the_band_and_at_the_beam_edge() -> None:
    # Half way through the band O_r = 1 - 0.5^2 = 0.75; at the beam edge A_a = 0; just before the band E_r -> 0.
    p, region = occupancy([6.25, 6.0, 5.4999], [0.0, math.radians(15), 0.0], **BOOK, model=Elfes())
    assert region.tolist() == [1, 1, 2]
    assert p == pytest.approx([0.5 + 0.4 * 0.75, 0.5, 0.5 - 0.2 * (1.0 - (5.4999 / 5.5) ** 2)])
    # A line (half angle 0) has no angular fall-off; a zero band makes the whole Region I the peak.
    p, _ = occupancy([2.0, 1.0], 0.0, reading=2.0, tolerance=0.0, max_range=5.0, half_angle=0.0, model="elfes")
    assert p == pytest.approx([0.9, 0.5 - 0.2 * 0.75])


def test_spread_leaves_a_line_and_a_certain_voxel_alone_and_halves_at_one_footprint() -> None:
    # A line (half angle 0): the arc is one voxel, n = 1, the bounded values (0.5 + 0.8 * 0.48 at 2 m of 5).
    kw: dict[str, Any] = {"reading": 2.0, "tolerance": 0.0, "max_range": 5.0, "half_angle": 0.0}
    assert occupancy(2.0, 0.0, **kw, model="spread")[0] == occupancy(2.0, 0.0, **kw, model="bounded")[0] == 0.884
    # max_occupied 1 on the axis at r = 0 gives p = 1, which stays 1 (no division by 1 - p).
    one = occupancy(0.0, 0.0, reading=0.0, tolerance=0.1, max_range=5.0, half_angle=0.5, model=Spread(max_occupied=1.0))
    assert float(one[0]) == 1.0
    # An arc of radius A sin(beta) equal to the footprint: n = 2, the odds' excess halves (0.7: 7/3 - 1 -> 2/3).
    beta = math.asin(0.1 / 2.0)
    p_b = float(occupancy(2.0, 0.0, reading=2.0, tolerance=0.0, max_range=5.0, half_angle=beta, model="bounded")[0])
    p_s = float(occupancy(2.0, 0.0, reading=2.0, tolerance=0.0, max_range=5.0, half_angle=beta,
                          model=Spread(footprint_m=0.1))[0])  # fmt: skip
    assert p_s / (1.0 - p_s) - 1.0 == pytest.approx((p_b / (1.0 - p_b) - 1.0) / 2.0)


def test_spread_free_falloff_by_worked_numbers() -> None:
    # Murphy's book cone (R = 10, beta = 15 deg, reading 6, tolerance 0.5); Region II at r = 3.5: range term 0.65.
    # At alpha = 5 deg the angular term is 2/3 with the fall-off, m = (0.65 + 2/3) / 2 = 0.658333, P = (1 - m) / 2
    # = 0.170833; without it the term is 1 at every angle, m = 0.825, P = 0.0875, the axis's value.
    r, alpha = [3.5, 3.5, 3.5, 6.0], [0.0, math.radians(5), math.radians(15), math.radians(5)]
    kept, region = occupancy(r, alpha, **BOOK, model=Spread(free_falloff=True))
    flat, region_flat = occupancy(r, alpha, **BOOK, model=Spread())
    assert region.tolist() == region_flat.tolist() == [2, 2, 2, 1]
    # At the beam's edge (alpha = beta) the fall-off leaves only the range term: m = 0.325, P = 0.3375.
    assert kept.tolist() == pytest.approx([0.0875, 0.170833, 0.3375, 0.508415], abs=1e-6)
    # Region I (r = 6, the reading) is untouched: the fall-off parameter is about free space only.
    assert flat.tolist() == pytest.approx([0.0875, 0.0875, 0.0875, 0.508415], abs=1e-6)
    # The default (session 8, measured: the README) is without the fall-off.
    assert not Spread().free_falloff and Spread().row()[2] == 0.0 and Spread(free_falloff=True).row()[2] == 1.0
    # A no-return's Region II takes the flat value too, then its weight: 0.5 - 0.25 (0.5 - 0.0875) = 0.396875.
    nr, _ = occupancy(3.5, math.radians(5), **{**BOOK, "reading": math.inf}, model=Spread())
    assert float(nr) == pytest.approx(0.396875)
    # A line has no fall-off to drop: both values give the bounded model's (1 - (0.8 + 1) / 2) / 2 = 0.05 at 1 m of 5.
    kw: dict[str, Any] = {"reading": 2.0, "tolerance": 0.0, "max_range": 5.0, "half_angle": 0.0}
    assert occupancy(1.0, 0.0, **kw, model=Spread(free_falloff=True))[0] == pytest.approx(0.05)
    assert occupancy(1.0, 0.0, **kw, model=Spread())[0] == pytest.approx(0.05)


def test_spread_free_falloff_reaches_the_kernel_and_the_map_file(tmp_path: Path) -> None:
    spec = replace(SONAR, half_angle_rad=math.radians(15))
    kept = reading_voxels(spec, _pose(), 2.0, 0.05, model=Spread(free_falloff=True))
    flat = reading_voxels(spec, _pose(), 2.0, 0.05, model=Spread())
    assert np.array_equal(kept.keys, flat.keys) and np.array_equal(kept.region, flat.region)
    free = kept.region == 2
    # Off the axis the flat Region II is the emptier; in Region I nothing changes.
    assert np.all(flat.p_occupied[free] <= kept.p_occupied[free] + 1e-12)
    assert np.any(flat.p_occupied[free] < kept.p_occupied[free] - 0.01)
    assert np.array_equal(flat.p_occupied[~free], kept.p_occupied[~free])
    for value in (True, False):  # the value that is not the default survives too
        m = VoxelMap(0.05, "logodds", model=Spread(free_falloff=value))
        m.insert_reading(spec, _pose(), 2.0)
        back = VoxelMap.load(m.save(tmp_path / f"{value}.npz"))
        assert back == m and back.model == Spread(free_falloff=value)
        assert _header(tmp_path / f"{value}.npz")["sensor_model"]["free_falloff"] is value  # type: ignore[index]
    # A table written before the parameter existed (session 7's maps) was made with the fall-off: it reads so.
    old = {k: v for k, v in Spread().to_dict().items() if k != "free_falloff"}
    assert model_from_dict(old) == Spread(free_falloff=True)


@settings(max_examples=60, deadline=None)
@given(
    r_frac=st.floats(0.0, 1.0),
    alpha_frac=st.floats(0.0, 1.0),
    reading=st.floats(0.2, 5.0),
    beam_deg=st.floats(2.0, 30.0),
    footprint=st.floats(0.01, 1.0),
)
def test_spread_evidence_lies_between_one_half_and_the_bounded_models(
    r_frac: float, alpha_frac: float, reading: float, beam_deg: float, footprint: float
) -> None:
    beta = math.radians(beam_deg) / 2
    kw: dict[str, Any] = {"reading": reading, "tolerance": 0.05, "max_range": 5.0, "half_angle": beta}
    # In the band, inside the cone: r within [A - 0.05, A + 0.05], clipped so that rounding (A - 0.05) + 0.1 cannot
    # step past the band's end (3.05 + 1 ulp is outside it, and rightly so).
    r, alpha = min((reading - 0.05) + 0.1 * r_frac, reading + 0.05), alpha_frac * beta
    p_b, reg = occupancy(r, alpha, **kw, model="bounded")
    p_s, _ = occupancy(r, alpha, **kw, model=Spread(footprint_m=footprint))
    assert int(reg) == 1 and 0.5 <= float(p_s) <= float(p_b) + 1e-12
    # The wider the arc (a farther reading, a smaller footprint), the less each voxel is told.
    p_wider, _ = occupancy(r, alpha, **kw, model=Spread(footprint_m=footprint / 2))
    assert float(p_wider) <= float(p_s) + 1e-12
    # Region II is the bounded model's with the fall-off kept, whatever the footprint; without it (the default),
    # the bounded model's value on the axis at every angle.
    before = max(reading - 0.06, 0.0) * r_frac
    assert occupancy(before, alpha, **kw, model=Spread(footprint_m=footprint, free_falloff=True))[0] == pytest.approx(
        occupancy(before, alpha, **kw, model="bounded")[0]
    )
    assert occupancy(before, alpha, **kw, model=Spread(footprint_m=footprint))[0] == pytest.approx(
        occupancy(before, 0.0, **kw, model="bounded")[0]
    )


def test_no_return_weight_moves_free_evidence_towards_one_half() -> None:
    inf = math.inf
    # Murphy's Region II at r = 3.5 is 0.175 for any reading (the terms do not depend on A); a no-return keeps it.
    assert _p("murphy", inf)[0] == pytest.approx(0.175)
    assert _p(Constant(no_return_weight=0.25), inf)[0] == pytest.approx(0.5 - 0.25 * 0.1)
    assert _p(Constant(no_return_weight=0.0), inf)[0] == 0.5
    # Elfes carves a no-return to R: E_r = 1 - (3.5 / 10)^2.
    assert _p(Elfes(no_return_weight=0.5), inf)[0] == pytest.approx(0.5 - 0.5 * 0.2 * (1.0 - 0.35**2))
    # Spread carves a no-return as the bounded model does, weighted by its measured 1/4 unless told otherwise.
    assert _p("spread", inf)[0] == _p(Spread(no_return_weight=0.25), inf)[0] == pytest.approx(0.5 - 0.25 * 0.4125)
    assert _p(Spread(no_return_weight=1.0), inf)[0] == pytest.approx(0.0875)
    # Murphy's free evidence above 0.5 (near the range and beam edge) is capped at 0.5 for a no-return.
    p, region = occupancy(9.9, math.radians(14.9), **{**BOOK, "reading": inf})
    assert region.tolist() == 2 and float(p) == 0.5


def test_models_are_validated_with_the_field_named() -> None:
    with pytest.raises(ConfigError, match=r"'constant': p_hit must be within \[0.5, 1.0\], got 0.3"):
        Constant(p_hit=0.3)
    with pytest.raises(ConfigError, match=r"'elfes': p_free must be within \[0.0, 0.5\]"):
        Elfes(p_free=0.6)
    with pytest.raises(ConfigError, match=r"'murphy': no_return_weight must be within \[0.0, 1.0\], got nan"):
        Murphy(no_return_weight=math.nan)
    with pytest.raises(ConfigError, match=r"'bounded': max_occupied must be within \(0.0, 1.0\]"):
        Bounded(max_occupied=0.0)
    with pytest.raises(ConfigError, match=r"'spread': footprint_m must be a finite number > 0 metres, got 0.0"):
        Spread(footprint_m=0.0)
    with pytest.raises(ConfigError, match=r"'spread': max_occupied must be within \(0.0, 1.0\]"):
        Spread(max_occupied=1.5)
    with pytest.raises(ConfigError, match=r"'spread': free_falloff must be true or false, got 'false'"):
        Spread(free_falloff="false")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"'spread': free_falloff must be true or false, got 0"):
        model_from_dict({"name": "spread", "free_falloff": 0})
    with pytest.raises(ConfigError, match=r"unknown sensor model 'octomap' \(known: murphy, bounded"):
        resolve_model("octomap")
    with pytest.raises(ConfigError, match="unknown parameter"):
        model_from_dict({"name": "elfes", "p_hit": 0.7})
    with pytest.raises(ConfigError, match="unknown sensor model"):
        VoxelMap(model="nope")


def test_names_and_tables_round_trip() -> None:
    assert set(MODEL_NAMES) >= {"murphy", "bounded", "constant", "elfes"}
    assert resolve_model("murphy", max_occupied=0.9) == Murphy(max_occupied=0.9)
    assert resolve_model("spread", max_occupied=0.9) == Spread(max_occupied=0.9)
    for name in MODEL_NAMES:
        m = resolve_model(name)
        assert model_from_dict(json.loads(json.dumps(m.to_dict()))) == m
    per = {"sonar": Elfes(p_free=0.25), "line": Constant()}
    assert models_from_json(json.loads(json.dumps(models_to_json(per)))) == per


def _pose(yaw_deg: float = 0.0) -> np.ndarray:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return transform_from(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), [0.01, 0.01, 0.01])


@pytest.mark.parametrize("full_deg", [2.0, 15.0, 30.0])
@pytest.mark.parametrize("model", ["murphy", "constant", "elfes", "spread"])
def test_wide_and_narrow_cones_stay_in_their_beam(full_deg: float, model: str) -> None:
    spec = replace(SONAR, half_angle_rad=math.radians(full_deg / 2))
    rv = reading_voxels(spec, _pose(), 2.0, 0.05, model=model)
    centres = rv.ijk * 0.05 + 0.025 - np.array([0.01, 0.01, 0.01])
    r = np.linalg.norm(centres, axis=1)
    alpha = np.arccos(np.clip(centres[:, 0] / r, -1.0, 1.0))
    assert np.all(alpha <= spec.half_angle_rad + 1e-9) and np.all(r <= 2.0 + spec.error_at(2.0) + 0.025 + 1e-9)
    assert np.all((rv.p_occupied >= 0.0) & (rv.p_occupied <= 1.0))
    # Each voxel's value is the point-wise formula at its centre.
    p, region = occupancy(r, alpha, reading=2.0, tolerance=float(spec.error_at(2.0)) + 0.025, max_range=5.0,
                          half_angle=spec.half_angle_rad, model=model)  # fmt: skip
    assert np.array_equal(region, rv.region) and np.allclose(p, rv.p_occupied, atol=1e-7)
    # A 30-degree cone at 2 m holds a spherical cap of radius 2 m: 2 pi r^2 (1 - cos beta) r/3 of volume.
    if full_deg == 30.0:
        volume = 2.0 * math.pi * 2.025**3 * (1.0 - math.cos(spec.half_angle_rad)) / 3.0
        assert len(rv.keys) == pytest.approx(volume / 0.05**3, rel=0.05)


def test_a_map_takes_one_model_per_sensor() -> None:
    poses = np.stack([_pose(), _pose(40.0)])
    per = VoxelMap(0.05, "logodds", model={"sonar": "elfes", "line": Constant()})
    per.insert_mixed([SONAR, IR], [0, 1], poses, [2.0, 1.5])
    sonar = VoxelMap(0.05, "logodds", model="elfes")
    sonar.insert_reading(SONAR, poses[0], 2.0)
    ir = VoxelMap(0.05, "logodds", model="constant")
    ir.insert_reading(IR, poses[1], 1.5)
    both = dict(zip(sonar.keys.tolist(), sonar.values.tolist(), strict=True))
    for k, v in zip(ir.keys.tolist(), ir.values.tolist(), strict=True):
        both[k] = both.get(k, 0.0) + v
    assert dict(zip(per.keys.tolist(), per.values.tolist(), strict=True)) == pytest.approx(both)
    # The IR's voxels carry OctoMap's log-odds, log(0.7/0.3) at the hit and log(0.4/0.6) before it.
    expected = [math.log(0.4 / 0.6), math.log(0.7 / 0.3)]
    assert sorted(set(np.round(ir.values, 4).tolist())) == pytest.approx(expected, abs=1e-4)
    with pytest.raises(ConfigError, match=r"no sensor model for sensor 'ir' \(line\); models are given for \['sonar"):
        VoxelMap(0.05, model={"sonar": "elfes"}).insert_reading(IR, poses[1], 1.5)


def test_bounded_model_keyword_is_an_alias() -> None:
    assert VoxelMap(bounded_model=True) == VoxelMap(model="bounded")
    assert VoxelMap(bounded_model=True).model == Bounded()
    assert VoxelMap(model=None).model == Murphy() and not VoxelMap(model=None).bounded_model


def test_voxelmap_defaults_are_the_default_preset() -> None:
    """``VoxelMap()`` is the ``default`` preset: its fusion and the model chosen by measurement; the thesis's
    method is the ``thesis`` preset, named."""
    chosen = PRESETS["default"]
    assert VoxelMap().method == chosen.method == "logodds"
    assert VoxelMap().model == resolve_model(chosen.model) and choice_name(VoxelMap().model) == DEFAULT_MODEL
    thesis = PRESETS["thesis"]
    assert (VoxelMap(fusion=thesis.method, model=thesis.model).method, VoxelMap(model="murphy").model) == (
        "bayes",
        Murphy(),
    )
    with pytest.raises(ConfigError, match="bounded_model=True asks for the bounded model"):
        VoxelMap(bounded_model=True, model="elfes")


def _header(path: Path) -> dict[str, object]:
    with zipfile.ZipFile(path) as z, z.open("header.npy") as f:
        header: dict[str, object] = json.loads(np.lib.format.read_array(f).tobytes())
    return header


def test_map_files_keep_the_models(tmp_path: Path) -> None:
    m = VoxelMap(0.05, "logodds", model={"sonar": Elfes(no_return_weight=0.3), "ir": "constant"})
    m.insert_reading(SONAR, _pose(), 2.0)
    back = VoxelMap.load(m.save(tmp_path / "m.npz"))
    assert back == m and back.model == m.model
    assert _header(tmp_path / "m.npz")["sensor_model"] == models_to_json(m.model)
    # Murphy's model with the map's max_occupied is what files said before models: the header stays as it was.
    plain = VoxelMap(0.05, max_occupied=0.9, model=None)
    assert "sensor_model" not in _header(plain.save(tmp_path / "p.npz"))
    assert VoxelMap.load(tmp_path / "p.npz").model == Murphy(max_occupied=0.9)


def test_default_names_the_measured_model_and_the_presets_pair_it_with_a_method() -> None:
    from rescuemap.mapping.models import DEFAULT_LINE_BAND_SHARE, DEFAULT_MODEL
    from rescuemap.mapping.presets import DEFAULT_DECONVOLUTION, Preset, preset

    # The spread model with a line's Region I the end point's voxel alone (session 11: the deconvolution's rays).
    assert DEFAULT_MODEL == "spread" and DEFAULT_LINE_BAND_SHARE == 0.0
    thin = Spread(line_band_share=0.0)
    assert resolve_model("default") == thin and resolve_model("spread") == Spread()
    assert VoxelMap(model="default").model == thin and VoxelMap().model == thin
    assert preset("thesis") == Preset("bayes", "murphy") and preset("spread") == Preset("logodds", "spread", 0.7)
    assert preset("default") == Preset("logodds", "default", 0.7, DEFAULT_DECONVOLUTION)
    with pytest.raises(ConfigError, match=r"unknown preset 'octomap' \(known: default, thesis, spread\)"):
        preset("octomap")


def test_presets_carry_their_occupied_threshold() -> None:
    """The default preset's maps count as occupied above 0.7 (measured, README), the thesis's above 0.5, as does
    a map of neither."""
    from rescuemap.mapping.presets import Preset, occupied_threshold

    assert occupied_threshold("logodds", DEFAULT_MODEL) == PRESETS["default"].occupied_threshold == 0.7
    # The default preset's model by its own name (tools' rows name it so): not the 0.5 of a map of no preset.
    assert occupied_threshold("logodds", "default") == 0.7
    assert occupied_threshold("bayes", "murphy") == PRESETS["thesis"].occupied_threshold == 0.5
    assert occupied_threshold("logodds", "spread") == PRESETS["spread"].occupied_threshold == 0.7
    assert occupied_threshold("logodds", "elfes") == occupied_threshold("logodds", "murphy") == 0.5
    with pytest.raises(ConfigError, match=r"occupied_threshold must be within \[0\.5, 1\), got 1\.0"):
        Preset("logodds", "default", occupied_threshold=1.0)
