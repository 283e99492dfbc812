"""tools/same_results.py: two results.json files compared, timings aside (the check that a speed-up changed no
result)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import ModuleType

from tool_modules import load_tool


def _tool() -> ModuleType:
    return load_tool("same_results")


RESULTS = {
    "runs": [{"name": "a0_p1_ir_bayes_s0", "noisy": {"f1": 0.25, "seconds": 1.5, "kl": math.nan}}],
    "scans": [{"position": "1", "scan_seconds": 8.2}],
    "timing": {"experiment_seconds": 500.0, "resumed": False},
}


def test_results_that_differ_only_in_their_timings_are_the_same(tmp_path: Path) -> None:
    other = json.loads(json.dumps(RESULTS))
    other["runs"][0]["noisy"]["seconds"] = 0.7
    other["scans"][0]["scan_seconds"] = 3.0
    other["timing"] = {"experiment_seconds": 90.0, "resumed": True}
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(RESULTS))
    b.write_text(json.dumps(other))
    assert _tool().main([str(a), str(b)]) == 0


def test_a_value_one_bit_off_is_named_by_its_path(tmp_path: Path) -> None:
    tool = _tool()
    other = json.loads(json.dumps(RESULTS))
    other["runs"][0]["noisy"]["f1"] = math.nextafter(0.25, 1.0)
    assert tool.differences(tool.strip_times(RESULTS), tool.strip_times(other)) == [
        f"/runs[0]/noisy/f1: 0.25 != {math.nextafter(0.25, 1.0)!r}"
    ]
    other["runs"].append(other["runs"][0])
    assert tool.differences(RESULTS["runs"], other["runs"], "/runs")[0] == "/runs: 1 items != 2"
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(RESULTS))
    b.write_text(json.dumps(other))
    assert tool.main([str(a), str(b)]) == 1
