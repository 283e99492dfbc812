"""The default preset is the sonar's deconvolution with the thin line band, wherever a sweep is fused at once."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rescuemap.agent.build import build_map
from rescuemap.agent.scan import Scan, ScanConfig, raster, run_scan
from rescuemap.errors import ConfigError, MapFormatError
from rescuemap.mapping.deconvolve import THIN_BAND, Deconvolution
from rescuemap.mapping.fusion import Bayes, LogOdds, make_fusion
from rescuemap.mapping.mapfile import write_map
from rescuemap.mapping.models import DEFAULT_LINE_BAND_SHARE, Spread, resolve_model
from rescuemap.mapping.presets import DEFAULT_DECONVOLUTION, PRESETS, preset_deconvolution
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap

from .test_agent import WALL_X, FakeBackend

SPECS = {"sonar": SONAR, "ir": IR}
RES = 0.02


@pytest.fixture(scope="module")
def scan() -> Scan:
    """A small raster of the fake wall, a half angle apart (the experiment's step): 13 x 9 stops."""
    pans, tilts = raster(ScanConfig(pan_min_rad=-0.26, pan_max_rad=0.26, tilt_min_rad=-0.17, tilt_max_rad=0.17,
                                    step_rad=SONAR.half_angle_rad))  # fmt: skip
    return run_scan(FakeBackend(), pans, tilts, position="1")


def test_the_default_preset_names_its_deconvolution_and_model_once() -> None:
    d = PRESETS["default"]
    assert (
        d.deconvolve
        is DEFAULT_DECONVOLUTION
        == replace(THIN_BAND, max_rays=61)
        == Deconvolution(grazing_voxels=2.0, max_rays=61)
    )
    assert PRESETS["thesis"].deconvolve is None and PRESETS["spread"].deconvolve is None
    assert DEFAULT_LINE_BAND_SHARE == 0.0
    assert resolve_model("default") == Spread(line_band_share=0.0)
    assert resolve_model("default", max_occupied=0.9) == Spread(max_occupied=0.9, line_band_share=0.0)
    assert resolve_model("spread") == Spread()  # the spread preset keeps its whole band
    # The preset's deconvolution applies to a map of the preset's fusion and model only.
    assert preset_deconvolution("logodds", resolve_model("default")) is DEFAULT_DECONVOLUTION
    assert preset_deconvolution("bayes", resolve_model("default")) is None
    assert preset_deconvolution("logodds", resolve_model("spread")) is None
    assert preset_deconvolution("logodds", {"cone": resolve_model("default")}) is None
    assert VoxelMap().deconvolve is DEFAULT_DECONVOLUTION
    assert VoxelMap(fusion=Bayes(), model="murphy").deconvolve is None
    assert VoxelMap(model="spread").deconvolve is None
    with pytest.raises(ConfigError, match="deconvolve must be a Deconvolution, None or 'default', got True"):
        VoxelMap(deconvolve=True)  # type: ignore[arg-type]


def test_the_default_presets_map_is_the_deconvolution_with_the_thin_line_band(scan: Scan) -> None:
    d = PRESETS["default"]
    fusion = make_fusion(d.method)
    for sensor in ("sonar", "both"):
        default = build_map(scan, sensor, ideal=False, fusion=fusion, specs=SPECS, resolution_m=RES, model=d.model)
        explicit = build_map(scan, sensor, ideal=False, fusion=LogOdds(), specs=SPECS, resolution_m=RES,
                             model=Spread(line_band_share=DEFAULT_LINE_BAND_SHARE),
                             deconvolve=DEFAULT_DECONVOLUTION)  # fmt: skip
        assert default == explicit and np.array_equal(default.values, explicit.values)
        assert default.deconvolved is DEFAULT_DECONVOLUTION
        cones = build_map(scan, sensor, ideal=False, fusion=fusion, specs=SPECS, resolution_m=RES, model=d.model,
                          deconvolve=False)  # fmt: skip
        assert cones != default and cones.deconvolved is None
        # The cones' occupied voxels make a layer 5 voxels thick about the wall (x from 1.97 to 2.05 m, the sonar
        # reading 1 cm long); the virtual rays' a layer of at most 3 (the fake reads along the axis, not at the
        # cone's first echo, so a plane may lie a little behind the wall).
        x = default.occupied(d.occupied_threshold)[:, 0]
        x_cones = cones.occupied(d.occupied_threshold)[:, 0]
        assert np.ptp(x) <= 2 * RES + 1e-9 < 4 * RES - 1e-9 <= np.ptp(x_cones)
        assert np.all(np.abs(x - WALL_X) <= 2 * RES + 1e-9) and x.size < x_cones.size
    # The IR alone has no sweep to deconvolve: its readings as lines, and nothing recorded.
    ir = build_map(scan, "ir", ideal=False, fusion=fusion, specs=SPECS, resolution_m=RES, model=d.model)
    assert ir.deconvolved is None and ir == build_map(scan, "ir", ideal=False, fusion=fusion, specs=SPECS,
                                                      resolution_m=RES, model=d.model, deconvolve=False)  # fmt: skip


def test_the_thesis_preset_does_not_deconvolve(scan: Scan) -> None:
    t = PRESETS["thesis"]
    m = build_map(scan, "both", ideal=False, fusion=Bayes(), specs=SPECS, resolution_m=RES, model=t.model)
    assert m.deconvolve is None and m.deconvolved is None
    assert "deconvolve" not in m.header()
    assert m == build_map(scan, "both", ideal=False, fusion=Bayes(), specs=SPECS, resolution_m=RES, model=t.model,
                          deconvolve=False)  # fmt: skip


def test_insert_sweep_fuses_an_echo_without_a_plane_as_its_cone(scan: Scan) -> None:
    # One pose, ten times (a sensor that never moves): no echo has neighbours to fit a plane with, so each is its
    # cone, as build_map and map_bag fuse such echoes (Deconvolution.split), not the rays of a facing plane.
    b = scan.batch("sonar", ideal=False)
    poses, dist = np.repeat(b.sensor2world[:1], 10, axis=0), np.repeat(b.distance_m[:1], 10)
    m = VoxelMap(RES)
    m.insert_sweep(SONAR, poses, dist)
    cones = VoxelMap(RES, deconvolve=None)
    cones.insert_readings(SONAR, poses, dist)
    assert m == cones


def test_insert_sweep_fuses_a_sonar_sweep_as_build_map_does(scan: Scan) -> None:
    b = scan.batch("sonar", ideal=False)
    m = VoxelMap(RES)  # the default preset's settings
    stats = m.insert_sweep(SONAR, b.sensor2world, b.distance_m)
    assert m == build_map(scan, "sonar", ideal=False, fusion=LogOdds(), specs=SPECS, resolution_m=RES,
                          model="default")  # fmt: skip
    assert stats.readings > len(scan)  # the virtual rays, each a reading fused
    # One reading at a time stays a cone: insert_readings is what it always was.
    one = VoxelMap(RES)
    one.insert_readings(SONAR, b.sensor2world, b.distance_m)
    assert one.deconvolved is None and one != m
    assert one == build_map(scan, "sonar", ideal=False, fusion=LogOdds(), specs=SPECS, resolution_m=RES,
                            model="default", deconvolve=False)  # fmt: skip
    # A line's sweep, or a map that does not deconvolve, is insert_readings's.
    ir = scan.batch("ir", ideal=False)
    lines = VoxelMap(RES)
    lines.insert_sweep(IR, ir.sensor2world, ir.distance_m)
    assert lines.deconvolved is None
    cones = VoxelMap(RES, deconvolve=None)
    cones.insert_sweep(SONAR, b.sensor2world, b.distance_m)
    assert cones == one
    # Another map's own settings.
    mine = Deconvolution(refine=0, error_scale=1.0)
    other = VoxelMap(RES, "bayes", model="murphy", deconvolve=mine)
    other.insert_sweep(SONAR, b.sensor2world, b.distance_m)
    assert other == build_map(scan, "sonar", ideal=False, fusion=Bayes(), specs=SPECS, resolution_m=RES,
                              model="murphy", deconvolve=mine)  # fmt: skip


def test_a_deconvolved_map_records_its_settings_and_others_keep_their_bytes(scan: Scan, tmp_path: Path) -> None:
    b = scan.batch("sonar", ideal=False)
    m = VoxelMap(RES)
    m.insert_sweep(SONAR, b.sensor2world, b.distance_m)
    assert m.header()["deconvolve"] == DEFAULT_DECONVOLUTION.to_dict()
    back = VoxelMap.load(m.save(tmp_path / "m.npz"))
    assert back == m and back.deconvolved == DEFAULT_DECONVOLUTION and back.copy() == m
    # A map fused one reading at a time has no such key: its file is what it always was.
    plain = VoxelMap(RES)
    plain.insert_readings(SONAR, b.sensor2world, b.distance_m)
    assert "deconvolve" not in plain.header()
    assert VoxelMap.load(plain.save(tmp_path / "p.npz")).deconvolve is DEFAULT_DECONVOLUTION  # its preset's
    # A map's own settings go on with it when it is read back.
    mine = Deconvolution(refine=1)
    own = VoxelMap(RES, deconvolve=mine)
    own.insert_sweep(SONAR, b.sensor2world, b.distance_m)
    assert VoxelMap.load(own.save(tmp_path / "o.npz")).deconvolve == mine


def test_a_bad_deconvolve_header_names_the_file_and_the_setting(tmp_path: Path) -> None:
    good = VoxelMap(RES).contents()
    for table, why in (({"no_such_setting": 1}, r"unknown deconvolution setting\(s\) no_such_setting"),
                       ({"refine": -1}, "deconvolution refine must be a whole number >= 0"),
                       ([1, 2], r"deconvolve must be a table of settings, got \[1, 2\]")):  # fmt: skip
        path = write_map(tmp_path / "bad.npz", replace(good, deconvolve=table))  # type: ignore[arg-type]
        with pytest.raises(MapFormatError, match=rf"bad\.npz: bad header \({why}"):
            VoxelMap.load(path)
