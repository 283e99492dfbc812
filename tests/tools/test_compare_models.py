"""``tools/compare_models.py`` on hand-made rows: what a rerun skips and refuses, the issue's per-cell verdict for
each candidate default, and its targets."""

from __future__ import annotations

import json
import re
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from tool_modules import load_tool


@pytest.fixture(scope="module")
def tool() -> ModuleType:
    return load_tool("compare_models")


def _row(tool: ModuleType, variant: str, seed: int, f1_own: float, sensor: str = "ir") -> dict[str, Any]:
    fusion, model = tool.VARIANTS[variant]
    return {"arena": "yellow", "position": "1", "seed": seed, "sensor": sensor, "variant": variant,
            "sensor_model": tool.model_name(model), **tool.built_with(fusion, model), "step_factor": 1.0,
            "resolution_m": 0.02,
            "raster": tool.raster_of(tool.raster_config("yellow", step_factor=1.0, resolution_m=0.02, seeds=1)),
            "visibility_version": tool.VISIBILITY_VERSION, "threshold": tool.variant_threshold(fusion, model),
            **({"deconvolve": tool.DECONVOLVED[variant].to_dict()} if variant in tool.DECONVOLVED else {}),
            **dict.fromkeys(tool.TRUTH_KEYS, 0.5), "f1_own": f1_own, "false_free_rate": 0.0,
            "f1_at_0.5": 0.5, "f1_own_at_0.5": f1_own - 0.1,
            "heldout_for_learned": False}  # fmt: skip


def test_a_cut_last_line_is_dropped_and_an_older_default_is_not_taken(tool: ModuleType, tmp_path: Path) -> None:
    out = tmp_path / "m.jsonl"
    old = {**_row(tool, "default", 0, 0.9), "sensor_model": "murphy", "model": {"name": "murphy"}}
    out.write_text(json.dumps(_row(tool, "dumb", 0, 0.8)) + "\n" + json.dumps(old) + "\n" + '{"arena": "yel')
    rows = tool._read(out)
    assert len(rows) == 2 and [tool._current(r) for r in rows] == [True, False]
    out.write_text('{"arena": \n' + json.dumps(old) + "\n")
    with pytest.raises(SystemExit, match="line 1 is not JSON"):
        tool._read(out)


def test_a_rerun_on_another_raster_is_refused(tool: ModuleType, tmp_path: Path) -> None:
    out = tmp_path / "m.jsonl"
    out.write_text(json.dumps(_row(tool, "dumb", 0, 0.8)) + "\n")
    with pytest.raises(SystemExit, match="another raster or grid"):
        tool.run(out, arenas=["yellow"], positions=["1"], variants=["dumb"], seeds=1, resolution_m=0.02,
                 step_factor=2.0)  # fmt: skip


def test_rows_judged_against_older_masks_are_refused(tool: ModuleType, tmp_path: Path) -> None:
    # Rows of the tool before the masks of the mapped stops (no visibility_version, or version 3) judged an
    # ideal map against what only the held-out stops saw, and rows of version 4 a sonar map against surface
    # beyond its readings' first echoes: not mixed with the new ones.
    out = tmp_path / "m.jsonl"
    for old in ({k: v for k, v in _row(tool, "dumb", 0, 0.8).items() if k != "visibility_version"},
                {**_row(tool, "dumb", 0, 0.8), "visibility_version": 3},
                {**_row(tool, "dumb", 0, 0.8), "visibility_version": 4}):  # fmt: skip
        out.write_text(json.dumps(old) + "\n")
        with pytest.raises(SystemExit, match=r"judged against visibility versions \['(3|4|None)'\], not 5"):
            tool.run(out, arenas=["yellow"], positions=["1"], variants=["dumb"], seeds=1, resolution_m=0.02,
                     step_factor=1.0)  # fmt: skip


def test_the_candidates_are_judged_at_their_presets_threshold(tool: ModuleType) -> None:
    fusion, model = tool.VARIANTS["spread"]
    assert (fusion.name, model) == ("logodds", "spread")
    thresholds = {v: tool.variant_threshold(f, m) for v, (f, m) in tool.VARIANTS.items()}
    assert thresholds["default"] == tool.preset("default").occupied_threshold == 0.7
    assert thresholds["spread"] == thresholds["deconv"] == 0.7
    assert thresholds["dumb"] == thresholds["thesis"] == thresholds["constant"] == 0.5
    # A model object is judged at the threshold of the preset its fusion and model's name are.
    assert tool.variant_threshold(tool.LogOdds(), tool.resolve_model("default")) == 0.7


def test_the_default_variant_is_the_default_preset(tool: ModuleType) -> None:
    """The ``default`` variant builds what a user gets: the preset's fusion, its model (the spread model with a
    line's Region I its end voxel alone since session 11, ``line_band_share`` 0), its sonar deconvolved with the
    preset's settings; its rows name the model by its own name, and a row of session 10's default (the whole band,
    cones) is stale."""
    from rescuemap.mapping.models import DEFAULT_LINE_BAND_SHARE, Spread, resolve_model
    from rescuemap.mapping.presets import preset_deconvolution
    from rescuemap.mapping.voxelmap import VoxelMap

    p = tool.preset("default")
    fusion, model = tool.VARIANTS["default"]
    assert fusion.to_dict() == tool.make_fusion(p.method).to_dict() and model == p.model == "default"
    m = VoxelMap(0.02, fusion, model=model)
    assert m.model == resolve_model(p.model)
    assert isinstance(m.model, Spread) and m.model.line_band_share == DEFAULT_LINE_BAND_SHARE
    assert tool.DECONVOLVED["default"] == p.deconvolve == preset_deconvolution(m.method, m.model)
    assert tool.model_name(model) == "spread" and _row(tool, "default", 0, 0.9)["sensor_model"] == "spread"
    # Session 10's default: the spread model's whole band with the sonar's cones.
    old = {**_row(tool, "spread", 0, 0.9), "variant": "default"}
    assert not tool._current(old)
    assert tool.stale(old, *tool.VARIANTS["default"], tool.DECONVOLVED["default"]).startswith("deconvolution: ")
    # The deconvolved cones of session 10 (deconv) are another map too: the band differs.
    assert tool.stale(
        {**_row(tool, "deconv", 0, 0.9), "deconvolve": p.deconvolve.to_dict()}, *tool.VARIANTS["default"], p.deconvolve
    ).startswith("sensor model spread: line_band_share ")


def test_the_default_beats_a_rival_in_a_cell_where_its_interval_is_above_zero(
    tool: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Over 5 seeds the default is ahead of dumb by 0.05 to 0.09 (interval above zero) and level with constant.
    rows = [_row(tool, "default", s, 0.9 + s / 100) for s in range(5)]
    rows += [_row(tool, "dumb", s, 0.85) for s in range(5)] + [
        _row(tool, "constant", s, 0.9 + s / 100) for s in range(5)
    ]
    out = tmp_path / "m.jsonl"
    out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    tool.summarise(out, False, list(tool.VARIANTS))
    text = capsys.readouterr().out
    assert "| yellow | 1 | ir | 5 | 0.920 |" in text
    # f1_own: default − dumb is 0.05..0.09, mean 0.07, its bootstrap interval (resampling the 5 seeds) above zero.
    assert "+0.0700 [+0.0580, +0.0820] ✓" in text
    assert "default beats dumb in f1_own with the interval above zero in 1 of 1 cells" in text
    assert "default beats constant in f1_own with the interval above zero in 0 of 1 cells" in text
    assert "default beats dumb in f1 with the interval above zero in 0 of 1 cells" in text  # f1 0.5 = 0.5
    # The summary: each figure with its interval over the cells; the default at 0.7 beside its F1 at 0.5.
    assert "| default | ir | 0.7 | 0.920 [0.908, 0.932] | 0.500 [0.500, 0.500] |" in text
    assert "| dumb | ir | 0.5 | 0.850 [0.850, 0.850] |" in text
    # The targets, arena by arena: 0.920 is short of the IR's 0.95; no false free voxel.
    assert "| yellow | ir | 5 | 0.920 [0.908, 0.932] | not met | 0.0000 [0.0000, 0.0000] | met |" in text
    assert "spread against" not in text  # no spread rows: no verdict for it
    # One seed is no interval: the same lead over dumb claims nothing.
    out.write_text("".join(json.dumps(r) + "\n" for r in rows if r["seed"] == 0))
    tool.summarise(out, False, list(tool.VARIANTS))
    assert "default beats dumb in f1_own with the interval above zero in 0 of 1 cells" in capsys.readouterr().out


def test_a_default_row_of_an_older_spread_is_measured_again(
    tool: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A row of the name ``default`` (``spread``) measured with session 7's Spread (the Region II fall-off) is not
    today's default: not skipped, not summarised, and the resume names it with the parameter that differs."""
    falloff = {**_row(tool, "default", 0, 0.9), "model": {**tool.built_with(*tool.VARIANTS["default"])["model"],
                                                          "free_falloff": True}}  # fmt: skip
    assert tool.VARIANTS["default"][1] == "default" and falloff["sensor_model"] == "spread"
    assert not tool._current(falloff)
    assert tool.stale(falloff, *tool.VARIANTS["default"], tool.DECONVOLVED["default"]) == (
        "sensor model spread: free_falloff True -> False"
    )
    out = tmp_path / "m.jsonl"
    out.write_text(json.dumps(_row(tool, "dumb", 0, 0.8)) + "\n" + json.dumps(falloff) + "\n")
    have = tool.current_cells(out, tool._read(out), tool.VARIANTS)
    assert have == {("yellow", "1", 0, "ir", "dumb")}
    assert capsys.readouterr().out == (
        f"1 rows of {out} measured another map than this run builds are measured again; the first, {out} line 2 "
        "(default yellow 1 seed 0 ir): sensor model spread: free_falloff True -> False\n"
    )
    tool.summarise(out, False, list(tool.VARIANTS))
    text = capsys.readouterr().out
    assert "| default |" not in text
    assert text.startswith(f"1 rows of {out} measured another map than this run builds are left out; the first, ")


def test_rows_without_the_model_s_table_count_only_where_the_name_s_model_is_unchanged(tool: ModuleType) -> None:
    """A row written before rows carried tables is read as a map file of then: ``spread`` by name alone is the
    fall-off's (``free_falloff`` true), not today's; the learned model by name has no shipped coefficients; the
    models whose parameters never changed still count."""

    def old(variant: str) -> dict[str, Any]:
        return {k: v for k, v in _row(tool, variant, 0, 0.5).items() if k not in ("model", "fusion", "raster")}

    assert [tool._current(old(v)) for v in ("dumb", "thesis", "logodds_murphy", "logodds_bounded", "constant",
                                            "logodds_elfes")] == [True] * 6  # fmt: skip
    assert not tool._current(old("default")) and not tool._current(old("spread"))
    assert tool.stale(old("default"), *tool.VARIANTS["default"], tool.DECONVOLVED["default"]) == (
        "sensor model spread: free_falloff True -> False, line_band_share '(none)' -> 0.0 (a row without"
        " its model's table)"
    )
    assert not tool._current(old("logodds_learned"))
    # A row of another name than its variant's model (an older default) is stale too.
    assert not tool._current({**old("default"), "sensor_model": "bounded"})


def test_a_row_of_another_fusion_is_stale(tool: ModuleType) -> None:
    row = _row(tool, "default", 0, 0.9)
    row["fusion"] = {**row["fusion"], "clamp_max": 0.99}
    assert tool.stale(row, *tool.VARIANTS["default"], tool.DECONVOLVED["default"]).startswith(
        "fusion: clamp_max 0.99 -> "
    )
    assert not tool._current(row)


def test_the_rows_tables_are_what_the_map_is_built_with(tool: ModuleType) -> None:
    """``judge`` writes the map's own model and fusion; a variant's expected tables are those of the map that
    ``build_map`` makes from its name (the shipped default, every parameter)."""
    from rescuemap.mapping.models import models_to_json
    from rescuemap.mapping.voxelmap import VoxelMap

    for variant, (fusion, model) in tool.VARIANTS.items():
        m = VoxelMap(0.02, fusion, model=model)
        assert tool.built_with(fusion, model) == {"model": models_to_json(m.model), "fusion": m.fusion.to_dict()}, (
            variant
        )
    assert tool.built_with(*tool.VARIANTS["default"])["model"]["free_falloff"] is False
    assert tool.built_with(*tool.VARIANTS["default"])["model"]["line_band_share"] == 0.0


def test_a_row_of_another_raster_is_refused_by_name(tool: ModuleType, tmp_path: Path) -> None:
    out = tmp_path / "m.jsonl"
    row = _row(tool, "dumb", 0, 0.8)
    step = row["raster"]["step_rad"]
    out.write_text(json.dumps(row) + "\n" + json.dumps({**row, "raster": {**row["raster"], "step_rad": step / 2}}))
    why = f"line 2 (dumb yellow 1 seed 0 ir) was measured on another raster than this run's: step_rad {step / 2!r} -> "
    with pytest.raises(SystemExit, match=re.escape(f"{why}{step!r}; use another --out")):
        tool.run(out, arenas=["yellow"], positions=["1"], variants=["dumb"], seeds=1, resolution_m=0.02,
                 step_factor=1.0)  # fmt: skip


def test_a_resume_rewrites_a_cut_line_without_the_line_numbers(tool: ModuleType, tmp_path: Path) -> None:
    """Every cell already measured: the run measures nothing, and the line cut by a kill is dropped from the file,
    the rows kept as they were written."""
    out = tmp_path / "m.jsonl"
    rows = [_row(tool, "dumb", 0, 0.8, sensor) for sensor in tool.SENSORS]
    out.write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"arena": "yel')
    tool.run(out, arenas=["yellow"], positions=["1"], variants=["dumb"], seeds=1, resolution_m=0.02, step_factor=1.0)
    assert [json.loads(line) for line in out.read_text().splitlines()] == rows


def test_a_deconvolved_row_records_its_settings_and_another_s_is_stale(tool: ModuleType) -> None:
    from rescuemap.mapping.deconvolve import FIRST_ORDER

    assert "deconv" in tool.CANDIDATES and tool.DECONVOLVED["deconv"] == tool.Deconvolution()
    row = {**_row(tool, "deconv", 0, 0.8, "sonar"), "deconvolve": tool.Deconvolution().to_dict()}
    assert tool._current(row)
    older = {**row, "deconvolve": FIRST_ORDER.to_dict()}
    assert tool.stale(older, *tool.VARIANTS["deconv"], tool.DECONVOLVED["deconv"]).startswith(
        "deconvolution: refine 0 -> 5"
    )
    # A row of the same fusion and model without the deconvolution is another map (the spread variant's).
    assert not tool._current({**row, "deconvolve": None})
    assert tool.stale({**row, "deconvolve": None}, *tool.VARIANTS["spread"]) == ""
    assert tool.stale(_row(tool, "default", 0, 0.8), *tool.VARIANTS["default"], tool.DECONVOLVED["default"]) == ""
