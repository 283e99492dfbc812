"""``tools/free_falloff.py`` on hand-made rows: a resume skips only the maps of its variants' models and fusions,
and refuses rows of another raster, grid or visibility version, as ``compare_models.py`` does."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from tool_modules import load_tool


@pytest.fixture(scope="module")
def tool() -> ModuleType:
    load_tool("compare_models")
    return load_tool("free_falloff")


def _row(tool: ModuleType, variant: str, seed: int, sensor: str) -> dict[str, Any]:
    compare = sys.modules["compare_models"]
    fusion, model = tool.VARIANTS[variant]
    cfg = compare.raster_config("yellow", step_factor=1.0, resolution_m=0.02, seeds=1)
    return {"arena": "yellow", "position": "1", "seed": seed, "sensor": sensor, "variant": variant,
            "sensor_model": model.name, **compare.built_with(fusion, model), "raster": compare.raster_of(cfg),
            "step_factor": 1.0, "resolution_m": 0.02, "visibility_version": compare.VISIBILITY_VERSION,
            "threshold": 0.7, **dict.fromkeys(compare.TRUTH_KEYS, 0.5), "false_free_rate": 0.0, "f1_at_0.5": 0.5,
            "f1_own_at_0.5": 0.5}  # fmt: skip


def test_a_row_of_another_model_or_fusion_is_neither_skipped_nor_summarised(
    tool: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    compare = sys.modules["compare_models"]
    flat = _row(tool, "spread_flat", 0, "sonar")
    # spread_flat's line with the fall-off's table (a row of before the variant's model was fixed), and dumb's with
    # another fusion: both measured again.
    wrong = {**flat, "model": {**flat["model"], "free_falloff": True}}
    other = {**_row(tool, "dumb", 0, "sonar"), "fusion": {"name": "bayes", "prior": 0.5}}
    out = tmp_path / "ff.jsonl"
    out.write_text("".join(json.dumps(r) + "\n" for r in (flat, wrong, other)))
    assert compare.current_cells(out, compare._read(out), tool.VARIANTS) == {("yellow", "1", 0, "sonar", "spread_flat")}
    assert "2 rows of" in capsys.readouterr().out
    tool.summarise([out])
    text = capsys.readouterr().out
    assert text.startswith(f"2 rows of {out} measured another map than this run builds are left out; the first, ")
    assert "line 2 (spread_flat yellow 1 seed 0 sonar): sensor model spread: free_falloff True -> False" in text
    assert "| spread_flat | sonar | 0.7 |" in text
    assert "| dumb | sonar |" not in text and "| spread | sonar |" not in text


def test_rows_of_another_visibility_version_are_refused(tool: ModuleType, tmp_path: Path) -> None:
    out = tmp_path / "ff.jsonl"
    out.write_text(json.dumps({**_row(tool, "dumb", 0, "ir"), "visibility_version": 4}) + "\n")
    with pytest.raises(SystemExit, match=r"judged against visibility versions \['4'\], not 5"):
        tool.run(out, share=(0, 1), seeds=1, resolution_m=0.02, step_factor=1.0)
