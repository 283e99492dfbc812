"""The experiment's TOML configuration: defaults, provenance marks, round trip, errors that name the key."""

from __future__ import annotations

import math
import tomllib
from dataclasses import fields, replace
from pathlib import Path

import pytest

from rescuemap.errors import ConfigError
from rescuemap.experiment.config import (
    PROVENANCE,
    ExperimentConfig,
    FusionConfig,
    MapConfig,
    ScanConfig,
    config_from_dict,
    default_toml,
    load_config,
    parse_config,
)
from rescuemap.mapping.fusion import Bayes, LogOdds
from rescuemap.mapping.models import DEFAULT_MODEL
from rescuemap.mapping.sensors import IR, SONAR


def test_defaults_are_the_thesis_values_where_it_gives_them() -> None:
    c = ExperimentConfig()
    assert c.scan.pan_min_rad == -math.pi / 2 and c.scan.tilt_max_rad == math.pi / 2
    assert c.scan.step_rad == pytest.approx(0.0873 / 2)  # half the full beam angle
    assert c.sonar == SONAR and c.ir == IR  # the mapping core's specs of the thesis's sensors, no copy of them
    assert c.sonar.max_range_m == 5.0 and c.sonar.max_error_m == 0.05
    assert c.sonar.half_angle_rad == 0.0873 / 2
    assert c.ir.kind == "line" and c.ir.half_angle_rad == 0.0
    assert c.specs == {"sonar": SONAR, "ir": IR}
    assert c.fusion.fusion("bayes") == Bayes(prior=0.98)
    assert c.fusion.fusion("logodds") == LogOdds(0.1192, 0.971, 0.5)
    assert c.positions == ("1", "2", "3") and c.sensors == ("sonar", "ir", "both")


def test_default_toml_marks_every_key_and_parses_back_to_the_defaults() -> None:
    text = default_toml()
    assert parse_config(text) == ExperimentConfig()
    data = tomllib.loads(text)
    lines = [ln for ln in text.splitlines() if "=" in ln and not ln.startswith("#")]
    # The one unset key (TOML has no null), commented out with its provenance: each map at its preset's.
    unset = [ln for ln in text.splitlines() if ln.startswith("# threshold = 0.5")]
    assert len(unset) == 1 and "preset's export threshold" in unset[0]
    assert len(lines) == sum(len(t) for t in data.values()) == len(PROVENANCE) - 1
    for ln in lines + unset:
        assert "# thesis:" in ln or "# ours:" in ln, ln
    assert "step_rad = 0.043" in text and "# ours: half the sonar beam" in text
    assert "max_range_m = 5.0" in text and "# thesis: Table 10" in text


def test_every_field_has_a_provenance() -> None:
    c = ExperimentConfig()
    for section, table in c.to_dict().items():
        for key in table:
            assert (section, key) in PROVENANCE


def test_a_file_overrides_some_keys(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('[scan]\nstep_rad = 0.1\n[map]\nresolution_m = 0.05\n[experiment]\npositions = ["2"]\n')
    c = load_config(path)
    assert c.scan.step_rad == 0.1 and c.map.resolution_m == 0.05 and c.positions == ("2",)
    assert c.scan.pan_max_rad == math.pi / 2  # the rest keeps its default


def test_quick_is_coarser_in_step_and_voxels() -> None:
    q = ExperimentConfig().quick()
    assert q.scan.step_rad == pytest.approx(4 * ExperimentConfig().scan.step_rad)
    assert q.map.resolution_m == 0.04
    # Two noise seeds (of the default five): an interval, quickly; fewer if the configuration asks for fewer.
    assert ExperimentConfig().noise.seeds == 5 and q.noise.seeds == 2
    one = replace(ExperimentConfig(), noise=replace(ExperimentConfig().noise, seeds=1))
    assert one.quick().noise.seeds == 1


def test_seeds_arena_seeds_and_heldout_stops_from_a_file(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(
        "[experiment]\narena_seed = 3\narena_seeds = 2\n[noise]\nseeds = 7\n[evaluation]\nheldout_every = 4\n"
        "threshold = 0.6\n"
    )
    c = load_config(path)
    assert (c.arena_seed, c.arena_seeds, c.arena_seed_list) == (3, 2, (3, 4))
    assert c.noise.seeds == 7 and c.evaluation.heldout_every == 4 and c.evaluation.threshold == 0.6
    assert config_from_dict(c.to_dict()) == c
    defaults = ExperimentConfig()
    assert defaults.arena_seeds == 1 and defaults.arena_seed_list == (0,) and defaults.evaluation.heldout_every == 5
    for key in (("noise", "seeds"), ("experiment", "arena_seeds"), ("evaluation", "heldout_every")):
        assert PROVENANCE[key][0] == "ours"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[scan]\nstepp = 0.1\n", r"c\.toml:2: unknown key 'stepp' in \[scan\]"),
        ("[scan]\n\nstep_rad = -1.0\n", r"c\.toml:3: \[scan\] step_rad must be within"),
        ("[scann]\nx = 1\n", r"c\.toml:1: unknown section \[scann\]"),
        ('[map]\nresolution_m = "fine"\n', r"c\.toml:2: \[map\] resolution_m must be a number"),
        ('[fusion]\nmethods = ["dumb", "smart"]\n', r"c\.toml:2: \[fusion\] methods must be one of"),
        ("[fusion]\nbayes_prior = 1.5\n", r"c\.toml:2: \[fusion\] bayes.prior must be within"),
        ('[experiment]\nsensors = ["sonar", "lidar"]\n', r"c\.toml:2: \[experiment\] sensors must be one of"),
        ("[experiment]\nworkers = 0\n", r"c\.toml:2: \[experiment\] workers must be within"),
        ("[sonar]\nbeam_angle_rad = 0.0\n", r"\[sonar\] beam_angle_rad must be > 0 for a cone"),
        ("[ir]\nbeam_angle_rad = 0.1\n", r"\[ir\] beam_angle_rad must be 0 for a line"),
        ("[scan]\npan_min_rad = 1.0\npan_max_rad = 0.5\n", r"pan_min_rad 1.0 is above pan_max_rad"),
        ('[noise]\nkind = "pink"\n', r"c\.toml:2: \[noise\] kind must be one of uniform, gaussian"),
        ("[evaluation]\ntolerance_voxels = 1.5\n", r"c\.toml:2: \[evaluation\] tolerance_voxels must be an integer"),
        ("[fusion]\nextra_variants = 1\n", r"\[fusion\] extra_variants must be a bool"),
        ("scan = 3\n", r"\[scan\] must be a table"),
        ("[scan\n", r"c\.toml: not valid TOML"),
        ('[experiment]\nmove = "fly"\n', r"c\.toml:2: \[experiment\] move must be one of place, drive"),
        ("[experiment]\nroutes = [[[1.0]]]\n", r"c\.toml:2: \[experiment\] routes\[0\]\[0\] must be \[x, y\]"),
        ("[experiment]\nroutes = [3]\n", r"c\.toml:2: \[experiment\] routes\[0\] must be a list of"),
        ('[experiment]\nmove = "drive"\nroutes = [[]]\n', r"routes must give one route .* 2 for 3 positions, got 1"),
        ("[noise]\nseeds = 0\n", r"c\.toml:2: \[noise\] seeds must be within \[1, 1000\], got 0"),
        ("[noise]\nseeds = 2.5\n", r"c\.toml:2: \[noise\] seeds must be an integer"),
        ("[experiment]\narena_seeds = 0\n", r"c\.toml:2: \[experiment\] arena_seeds must be within"),
        ("[evaluation]\nheldout_every = 1\n", r"c\.toml:2: \[evaluation\] heldout_every must be within \[2, 1000\]"),
        ("[evaluation]\nthreshold = 0.501\n", r"c\.toml:2: \[evaluation\] threshold must be a multiple of 0\.0025"),
        ('[evaluation]\nthreshold = "preset"\n', r"c\.toml:2: \[evaluation\] threshold must be a number"),
        ("[evaluation]\nthreshold = 1.0\n", r"c\.toml:2: \[evaluation\] threshold must be within \[0\.01, 0\.99\]"),
    ],
)
def test_bad_files_name_the_line_and_the_key(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_config(path)


def test_unreadable_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read the configuration"):
        load_config(tmp_path / "missing.toml")


def test_dataclasses_validate_at_construction() -> None:
    with pytest.raises(ConfigError, match=r"\[map\] resolution_m must be within"):
        MapConfig(resolution_m=0.0)
    with pytest.raises(ConfigError, match="lists a method twice"):
        FusionConfig(methods=("dumb", "dumb"))
    with pytest.raises(ConfigError, match="at least one method"):
        FusionConfig(methods=())
    with pytest.raises(ConfigError, match="lists a position twice"):
        ExperimentConfig(positions=("1", "1"))
    with pytest.raises(ConfigError, match=r"\[scan\] settle_timeout_s must be > 0"):
        ScanConfig(settle_timeout_s=0.0)
    assert {f.name for f in fields(ExperimentConfig())} >= {"scan", "map", "fusion", "noise", "evaluation"}


def test_routes_parse_into_waypoints() -> None:
    c = parse_config('[experiment]\nmove = "drive"\nroutes = [[[1, 2.5]], []]\n')
    assert c.move == "drive" and c.routes == (((1.0, 2.5),), ())
    assert c.route_to(1) == ((1.0, 2.5),) and c.route_to(2) == ()


def test_routes_are_the_arenas_unless_given() -> None:
    # The yellow arena's routes, between the configured positions in their order.
    assert ExperimentConfig().routes == (((3.25, 1.45), (3.95, 1.45)), ((4.3, 3.6),))
    assert ExperimentConfig(positions=("3", "2")).routes == (((4.3, 3.6),),)
    assert parse_config('[experiment]\npositions = ["2", "1"]\n').routes == (((3.95, 1.45), (3.25, 1.45)),)
    # An arena without routes: none when the robot is placed, a clear error when it must drive.
    assert ExperimentConfig(arena="orange").routes == ()
    with pytest.raises(ConfigError, match="arena 'orange' gives no route from position '1' to '2'"):
        ExperimentConfig(arena="orange", move="drive")
    assert ExperimentConfig(arena="orange", move="drive", routes=((), ())).routes == ((), ())
    # A file that changes the arena does not keep the default arena's routes.
    assert parse_config('[experiment]\narena = "red"\n').routes == ()
    assert replace(ExperimentConfig(), arena="red", routes=None).routes == ()


def test_unknown_arena_and_foreign_sensors_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"c\.toml:2: \[experiment\] arena must be one of yellow, orange, red"):
        parse_config('[experiment]\narena = "purple"\n', "c.toml")
    with pytest.raises(ConfigError, match=r"\[sonar\] must be the sonar \(cone\) sensor"):
        ExperimentConfig(sonar=IR)
    with pytest.raises(ConfigError, match=r"\[ir\] max_range_m must be within \[0.1, 100.0\], got 0.05"):
        ExperimentConfig(ir=replace(IR, max_range_m=0.05, max_error_m=0.0))


def test_sensor_sections_set_the_specs_in_their_own_keys() -> None:
    c = parse_config("[sonar]\nmax_range_m = 3\nbeam_angle_rad = 0.2\n[ir]\nmax_error_m = 0.02\n")
    assert c.sonar == replace(SONAR, max_range_m=3.0, half_angle_rad=0.1)
    assert c.ir == replace(IR, max_error_m=0.02)
    assert c.to_dict()["sonar"] == {"max_range_m": 3.0, "max_error_m": 0.05, "beam_angle_rad": 0.2}
    with pytest.raises(ConfigError, match=r"c.toml:2: \[sonar\] max_error_m must be within \[0.0, 1.5\]"):
        parse_config("[sonar]\nmax_error_m = 2.0\nmax_range_m = 3.0\n", "c.toml")


def test_tables_round_trip_to_the_same_configuration() -> None:
    c = parse_config('[experiment]\npositions = ["2", "3"]\nmove = "drive"\n[sonar]\nbeam_angle_rad = 0.1\n')
    assert config_from_dict(c.to_dict()) == c
    assert config_from_dict(ExperimentConfig().quick().to_dict()) == ExperimentConfig().quick()
    with pytest.raises(ConfigError, match=r"results\.json: unknown key 'voxel' in \[map\]"):
        config_from_dict({"map": {"voxel": 1}}, "results.json")


def test_each_map_is_judged_at_its_presets_threshold_unless_the_file_sets_one() -> None:
    unset = ExperimentConfig().evaluation
    assert unset.threshold is None
    # The thesis's methods and the maps of no preset at 0.5; the default's and spread's maps at 0.7.
    assert unset.threshold_for("bayes", "murphy") == unset.threshold_for("dumb", "murphy") == 0.5
    assert unset.threshold_for("logodds", "constant") == 0.5
    assert unset.threshold_for("logodds", DEFAULT_MODEL) == unset.threshold_for("logodds", "spread") == 0.7
    fixed = parse_config("[evaluation]\nthreshold = 0.6\n").evaluation
    assert fixed.threshold_for("bayes", "murphy") == fixed.threshold_for("logodds", DEFAULT_MODEL) == 0.6
    # Unset survives the tables results.json holds (JSON null), and a set one too.
    for c in (ExperimentConfig(), parse_config("[evaluation]\nthreshold = 0.6\n")):
        assert config_from_dict(c.to_dict()) == c
