"""``tools/sonar_deconvolve.py`` on hand-made rows: what a row is keyed by, how settings are named, and a summary
that counts a map found in two files once and pairs each deconvolved map with its rivals."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from tool_modules import load_tool

from rescuemap.mapping.deconvolve import FIRST_ORDER, Deconvolution


@pytest.fixture(scope="module")
def tool() -> ModuleType:
    return load_tool("sonar_deconvolve")


def _row(
    tool: ModuleType, method: str, seed: int, f1_own: float, settings: Deconvolution | None = None
) -> dict[str, Any]:
    row: dict[str, Any] = {"arena": "yellow", "position": "1", "seed": seed, "sensor": "sonar", "method": method,
                           "step_factor": 1.0, "resolution_m": 0.02, "visibility_version": tool.VISIBILITY_VERSION,
                           "f1_own": f1_own, "precision_own": 0.5, "completeness_own": 0.9, "pr_auc_own": 0.5,
                           "false_free_rate": 0.001, "f1_own_at_0.5": f1_own, "fp_on_surface_share": 0.1,
                           "fp_in_air_share": 0.2, "build_cpu_s": 3.0}  # fmt: skip
    if method in tool.DECONV:
        row["deconvolve"] = (settings or Deconvolution()).to_dict()
    else:
        fusion, model = tool.VARIANTS[method]
        row |= {"sensor_model": model, **load_tool("compare_models").built_with(fusion, model)}
        if method in tool.DECONVOLVED:  # the default preset's rival: its sonar deconvolved, as run() records it
            row["deconvolve"] = tool.DECONVOLVED[method].to_dict()
    return row


def test_rows_are_keyed_by_their_settings_and_named_by_what_differs(tool: ModuleType) -> None:
    now, first = _row(tool, "deconv", 0, 0.8), _row(tool, "deconv", 0, 0.7, FIRST_ORDER)
    assert tool._key(now) != tool._key(first)
    assert tool._label(now) == "deconv"
    assert tool._label(first) == 'deconv {"error_scale": 1.0, "grazing_voxels": 0.0, "refine": 0}'
    assert tool._label(_row(tool, "dumb", 0, 0.6)) == "dumb"


def test_a_row_of_before_the_form_is_of_the_rays_form_and_a_plane_cone_is_named(tool: ModuleType) -> None:
    now, old = _row(tool, "deconv", 0, 0.8), _row(tool, "deconv", 0, 0.8)
    del old["deconvolve"]["form"]
    assert tool._key(old) == tool._key(now) and tool._label(old) == "deconv"
    cone = _row(tool, "deconv", 0, 0.8, Deconvolution(grazing_voxels=2.0, form="plane_cone"))
    assert tool._key(cone) != tool._key(now)
    assert tool._label(cone) == 'deconv {"form": "plane_cone", "grazing_voxels": 2.0}'


def test_a_line_band_share_keys_and_names_its_rows_and_share_1_is_todays(tool: ModuleType) -> None:
    now, thin, one = (_row(tool, "deconv", 0, 0.87), _row(tool, "deconv", 0, 0.91), _row(tool, "deconv", 0, 0.87))
    thin["line_band_share"], one["line_band_share"] = 0.0, 1.0
    assert tool._key(thin) != tool._key(now)  # another map: measured, not skipped
    assert tool._key(one) == tool._key(now)  # share 1 is today's model, as a row without the key
    assert tool._label(thin) == "deconv line_band_share 0"
    assert tool._label(one) == tool._label(now) == "deconv"
    assert tool._tag({}, 1.0) == "{}" and json.loads(tool._tag({}, 0.5)) == {"line_band_share": 0.5}


def test_a_summary_counts_a_map_once_and_pairs_it_with_its_rivals(
    tool: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = [
        _row(tool, m, s, f) for s in (0, 1) for m, f in (("deconv", 0.80 + 0.01 * s), ("dumb", 0.65), ("default", 0.6))
    ]
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    a.write_text("".join(json.dumps(r) + "\n" for r in rows))
    b.write_text("".join(json.dumps(r) + "\n" for r in rows[:3]))  # seed 0 again, as a copy resumed elsewhere
    tool.summarise([a, b])
    out = capsys.readouterr().out
    line = next(t for t in out.splitlines() if t.startswith("| sonar | deconv | "))
    assert line.startswith("| sonar | deconv | 2 | 0.805 [")
    # deconv - default, - dumb over the two cells: +0.205 and +0.155 (both seeds ahead: the interval above zero).
    assert "+0.205 [+0.200, +0.210] ✓" in line and "+0.155 [+0.150, +0.160] ✓" in line
    cell = next(t for t in out.splitlines() if t.startswith("| yellow | 1 | sonar | 2 | 0.805 |"))
    assert "+0.2050" in cell and "+0.1550" in cell


def test_a_summary_of_the_held_out_cells_and_each_sensors_worst_cell(
    tool: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = []
    for arena, f1 in (("yellow", 0.95), ("red", 0.85)):
        for s in range(3):
            mine = _row(tool, "deconv", s, f1 + 0.01 * s)
            mine |= {"arena": arena, "false_free_rate": 0.004 if arena == "yellow" else 0.012}
            rival = _row(tool, "constant", s, 0.4) | {"arena": arena}
            rows += [mine, rival]
    path = tmp_path / "d.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    tool.summarise([path], arenas=["red"], min_seed=1)  # the cells a fit on yellow, seed 0 held out
    out = capsys.readouterr().out
    assert "means over 2 arena x position x seed cells" in out
    # Any rival the rows hold is paired, constant too: red's seeds 1 and 2, 0.86 and 0.87 against 0.4.
    assert "| sonar | deconv | 2 | 0.865 [" in out and "+0.465 [+0.460, +0.470] ✓" in out
    assert "| red | 1 | sonar | 2 | 0.865 | 0.0120 | +0.4650" in out
    assert ("sonar: lowest cell F1 own 0.865, highest cell false_free_rate 0.0120 (0 of 1 cells <= 0.01); "
            "beats constant in 1 of 1 with the interval above zero") in out  # fmt: skip
    tool.summarise([path])
    out = capsys.readouterr().out
    assert "lowest cell F1 own 0.860, highest cell false_free_rate 0.0120 (1 of 2 cells <= 0.01)" in out
