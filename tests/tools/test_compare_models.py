"""``tools/compare_models.py`` on hand-made rows: what a rerun skips and refuses, the issue's per-cell verdict for
each candidate default, and its targets."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import pytest

_PATH = Path(__file__).resolve().parents[2] / "tools" / "compare_models.py"


@pytest.fixture(scope="module")
def tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location("compare_models", _PATH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["compare_models"] = module
    spec.loader.exec_module(module)
    return module


def _row(tool: ModuleType, variant: str, seed: int, f1_own: float, sensor: str = "ir") -> dict[str, object]:
    fusion, model = tool.VARIANTS[variant]
    return {"arena": "yellow", "position": "1", "seed": seed, "sensor": sensor, "variant": variant,
            "sensor_model": model, "step_factor": 1.0, "resolution_m": 0.02,
            "visibility_version": tool.VISIBILITY_VERSION, "threshold": tool.occupied_threshold(fusion.name, model),
            **dict.fromkeys(tool.TRUTH_KEYS, 0.5), "f1_own": f1_own, "false_free_rate": 0.0,
            "f1_at_0.5": 0.5, "f1_own_at_0.5": f1_own - 0.1,
            "heldout_for_learned": False}  # fmt: skip


def test_a_cut_last_line_is_dropped_and_an_older_default_is_not_taken(tool: ModuleType, tmp_path: Path) -> None:
    out = tmp_path / "m.jsonl"
    old = {**_row(tool, "default", 0, 0.9), "sensor_model": "an older default"}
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
    thresholds = {v: tool.occupied_threshold(f.name, m) for v, (f, m) in tool.VARIANTS.items()}
    assert thresholds["default"] == thresholds["spread"] == 0.7
    assert thresholds["dumb"] == thresholds["thesis"] == thresholds["constant"] == 0.5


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
