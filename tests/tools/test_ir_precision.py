"""``tools/ir_precision.py`` on hand-made rows: its variants are the default model at each share of a line's band,
a resume skips only the maps of those models, and the summary's per-cell verdict against ``dumb`` (paired over the
seeds, fit and held-out cells apart) is the one its numbers give."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from tool_modules import load_tool

from rescuemap.mapping.models import Spread, resolve_model


@pytest.fixture(scope="module")
def tool() -> ModuleType:
    load_tool("compare_models")
    return load_tool("ir_precision")


def _row(tool: ModuleType, variant: str, seed: int, f1_own: float, arena: str = "yellow") -> dict[str, Any]:
    compare = sys.modules["compare_models"]
    fusion, model = tool.variants([1.0, 0.0])[variant]
    cfg = compare.raster_config(arena, step_factor=1.0, resolution_m=0.02, seeds=1)
    return {"arena": arena, "position": "1", "seed": seed, "sensor": "ir", "variant": variant,
            "sensor_model": model.name, **compare.built_with(fusion, model), "raster": compare.raster_of(cfg),
            "step_factor": 1.0, "resolution_m": 0.02, "visibility_version": compare.VISIBILITY_VERSION,
            "threshold": 0.7, **dict.fromkeys(compare.TRUTH_KEYS, 0.5), "f1_own": f1_own,
            "false_free_rate": 0.004, "f1_at_0.5": 0.5, "f1_own_at_0.5": 0.5}  # fmt: skip


def test_the_variants_are_the_default_model_at_each_share(tool: ModuleType) -> None:
    chosen = tool.variants([1.0, 0.25, 0.0])
    assert list(chosen) == ["dumb", "constant", "band_1", "band_0.25", "band_0"]
    assert chosen["band_1"][1] == Spread() == resolve_model("spread")  # the whole band: the spread preset's
    assert chosen["band_0"][1] == resolve_model("default")  # the default's thin band
    assert chosen["band_0.25"][1] == Spread(line_band_share=0.25)
    assert chosen["band_0"][0].name == "logodds" and chosen["dumb"][0].name == "dumb"


def test_a_resume_skips_the_maps_of_its_models_and_measures_another_share_again(
    tool: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    compare = sys.modules["compare_models"]
    good = _row(tool, "band_0", 0, 0.99)
    wrong = {**good, "seed": 1, "model": Spread(line_band_share=0.5).to_dict()}
    out = tmp_path / "irp.jsonl"
    out.write_text(json.dumps(good) + "\n" + json.dumps(wrong) + "\n")
    have = compare.current_cells(out, compare._read(out), tool.variants([0.0]))
    assert have == {("yellow", "1", 0, "ir", "band_0")}
    assert "sensor model spread: line_band_share 0.5 -> 0.0" in capsys.readouterr().out


def test_the_summary_gives_each_cell_its_paired_verdict_fit_and_held_out_apart(
    tool: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = []
    # yellow (fit): band_0 ahead of dumb by 0.01 on each of 3 seeds; orange (held out): by +0.01, -0.01, +0.01,
    # an interval across zero; band_1 behind dumb by 0.03 everywhere.
    for seed, lead in enumerate((0.01, -0.01, 0.01)):
        rows += [_row(tool, "dumb", seed, 0.98), _row(tool, "band_0", seed, 0.99), _row(tool, "band_1", seed, 0.95)]
        rows += [_row(tool, "dumb", seed, 0.98, "orange"), _row(tool, "band_0", seed, 0.98 + lead, "orange"),
                 _row(tool, "band_1", seed, 0.95, "orange")]  # fmt: skip
    out = tmp_path / "irp.jsonl"
    out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    tool.summarise([out], shares=[1.0, 0.0], fit_arenas={"yellow"})
    text = capsys.readouterr().out
    assert "| band_0 | ir | 0.7 | 0.987 [" in text  # (0.99 * 3 + 0.99 + 0.97 + 0.99) / 6
    behind = "-0.0300 [-0.0300, -0.0300] | 0.0040"
    assert f"| yellow | 1 | ir | fit | 3 | 0.980 | {behind} | +0.0100 [+0.0100, +0.0100] ✓ | 0.0040 |" in text
    assert f"| orange | 1 | ir | held out | 3 | 0.980 | {behind} | +0.0033 [" in text
    assert "band_0 beats dumb in F1 own with the interval above zero in 0 of 1 held-out cells, 1 of 1 fit cells" in text
    assert "band_1 beats dumb in F1 own with the interval above zero in 0 of 1 held-out cells, 0 of 1 fit cells" in text


def test_bad_shares_are_refused(tool: ModuleType) -> None:
    for bad in ("1.5", "a", ""):
        with pytest.raises(Exception, match="--shares must be numbers in"):
            tool._shares(bad)
    assert tool._shares("1,0.25,0") == [1.0, 0.25, 0.0]
