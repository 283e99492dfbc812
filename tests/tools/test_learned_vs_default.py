"""``tools/learned_vs_default.py`` on hand-made rows: held-out cells only, paired learned − default."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tool_modules import load_tool


def test_the_paired_differences_over_the_heldout_cells(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    compare = load_tool("compare_models")
    tool = load_tool("learned_vs_default")
    rows = []
    # Seeds 0 and 1 of a held-out scene: the learned model's F1 own 0.5 and 0.7 against the default's 0.4 and
    # dumb's 0.45 and 0.5; a trained-on scene, where it is far behind, is left out.
    rivals = {"default": (0.4, 0.4), "dumb": (0.45, 0.5), "constant": (0.3, 0.3)}
    for arena, position, held, f1s in (("red", "1", True, (0.5, 0.7)), ("yellow", "1", False, (0.0, 0.0))):
        for seed, f1 in enumerate(f1s):
            for variant, value in (("logodds_learned", f1), *((v, x[seed]) for v, x in rivals.items())):
                rows.append({"arena": arena, "position": position, "seed": seed, "sensor": "sonar",
                             "variant": variant, "sensor_model": compare.model_name(compare.VARIANTS[variant][1]),
                             **compare.built_with(*compare.VARIANTS[variant]), "step_factor": 1.0,
                             **({"deconvolve": compare.DECONVOLVED[variant].to_dict()}
                                if variant in compare.DECONVOLVED else {}),
                             "resolution_m": 0.02, **dict.fromkeys(compare.TRUTH_KEYS, 0.5), "f1_own": value,
                             "false_free_rate": 0.002 if variant == "logodds_learned" else 0.0,
                             "heldout_for_learned": held})  # fmt: skip
    out = tmp_path / "m.jsonl"
    out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    tool.main(out)
    lines = capsys.readouterr().out.splitlines()
    row = next(line for line in lines if line.startswith("| sonar | 2 | f1_own |"))
    # the means, then learned − default (+0.1, +0.3) and learned − dumb (+0.05, +0.2)
    assert row.startswith("| sonar | 2 | f1_own | 0.6000 | 0.4000 | 0.4750 | +0.2000 [")
    assert "| +0.1250 [" in row
    assert "| sonar | 2 | precision | 0.5000 | 0.5000 | 0.5000 | +0.0000 [+0.0000, +0.0000] | +0.0000 [" in "\n".join(
        lines
    )
    ffr = next(line for line in lines if line.startswith("| sonar | 2 | false_free_rate |"))
    assert "| +0.0020 [+0.0020, +0.0020] | +0.0020 [+0.0020, +0.0020] |" in ffr  # learned − rival: higher is worse
    # the per-cell verdict against the default, dumb and constant, over the two held-out seeds, and the targets
    cell = next(line for line in lines if line.startswith("| red | 1 | sonar | 2 |"))
    assert cell.startswith("| red | 1 | sonar | 2 | 0.600 | +0.2000 [+0.1000, +0.3000] ✓ | +0.0000 [") and (
        "| +0.1250 [+0.0500, +0.2000] ✓ |" in cell
    )
    for rival in ("default", "dumb", "constant"):
        assert f"logodds_learned beats {rival} in f1_own with the interval above zero in 1 of 1 cells" in lines
    assert any(line.startswith("| red | sonar | 2 |") and line.endswith("| met |") for line in lines)
