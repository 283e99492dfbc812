"""The output folder: records written and read back, the manifest's checks, errors that name the file."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from rescuemap.errors import ConfigError, MapFormatError
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.folder import ExperimentFolder, config_digest, map_file
from rescuemap.experiment.records import ScanRecord
from rescuemap.experiment.runner import collect_results

from ._records import run_record

CONFIG = replace(ExperimentConfig(), positions=("1",), sensors=("ir",))


def test_records_go_where_the_layout_says_and_come_back(tmp_path: Path) -> None:
    folder = ExperimentFolder(tmp_path / "out")
    folder.create()
    assert sorted(p.name for p in folder.root.iterdir()) == ["maps", "runs", "scans"]
    record = run_record("1", "ir", "dumb", 0.01, 0.5)
    folder.write_run(record)
    scan = ScanRecord("1", "place", 0.0, 361, 30.0, 1, 2, 1.0)
    folder.write_scan(scan)
    assert folder.run_record("p1_ir_dumb") == tmp_path / "out" / "runs" / "p1_ir_dumb.json"
    assert json.loads(folder.run_record("p1_ir_dumb").read_text())["name"] == "p1_ir_dumb"
    assert folder.read_run("p1_ir_dumb") == record and folder.read_scan("1") == scan
    assert map_file("p1_ir_dumb", "noisy") == "maps/p1_ir_dumb_noisy.npz"
    assert folder.scan("1") == tmp_path / "out" / "scans" / "position_1.npz"


def test_results_are_collected_from_the_records_and_read_back(tmp_path: Path) -> None:
    config = replace(CONFIG, fusion=replace(CONFIG.fusion, methods=("dumb", "bayes"), extra_variants=False))
    folder = ExperimentFolder(tmp_path)
    folder.create()
    for m in ("dumb", "bayes"):
        folder.write_run(run_record("1", "ir", m, 0.01, 0.5))
    folder.write_scan(ScanRecord("1", "place", 0.0, 361, 30.0, 1, 2, 1.0))
    results = collect_results(config, tmp_path)
    assert [r.method for r in results.runs] == ["dumb", "bayes"] and len(results.dumb_minus_bayes) == 1
    folder.write_results(results)
    assert folder.read_results() == results
    data = json.loads(folder.results.read_text())
    data["version"] = 2
    folder.results.write_text(json.dumps(data))
    with pytest.raises(MapFormatError, match=r"results.json: format 'rescuemap-experiment' version 2 is not"):
        folder.read_results()


def test_a_missing_or_broken_record_is_named(tmp_path: Path) -> None:
    folder = ExperimentFolder(tmp_path)
    folder.create()
    with pytest.raises(MapFormatError, match=r"runs/p1_ir_dumb.json: no such file"):
        folder.read_run("p1_ir_dumb")
    folder.run_record("p1_ir_dumb").write_text("{")
    with pytest.raises(MapFormatError, match=r"p1_ir_dumb.json: not readable JSON"):
        folder.read_run("p1_ir_dumb")
    folder.run_record("p1_ir_dumb").write_text("[]")
    with pytest.raises(MapFormatError, match=r"p1_ir_dumb.json: not a RunRecord \(a JSON list, not an object\)"):
        folder.read_run("p1_ir_dumb")
    folder.scan_record("1").write_text('{"position": 1}')
    with pytest.raises(MapFormatError, match=r"position_1.json: not a ScanRecord: missing key 'moved_by'"):
        folder.read_scan("1")


def test_the_manifest_is_written_first_and_checked_on_resume(tmp_path: Path) -> None:
    folder = ExperimentFolder(tmp_path)
    folder.start(CONFIG, ["p1_ir_dumb"], resume=False)
    manifest = json.loads(folder.manifest.read_text())
    assert manifest["format"] == "rescuemap-experiment" and manifest["version"] == 1
    assert manifest["config_sha256"] == config_digest(CONFIG) and manifest["runs"] == ["p1_ir_dumb"]
    folder.start(CONFIG, ["p1_ir_dumb"], resume=True)  # the same experiment: goes on
    with pytest.raises(ConfigError, match="already holds an experiment: pass --resume"):
        folder.start(CONFIG, [], resume=False)
    with pytest.raises(ConfigError, match="run with another configuration"):
        folder.start(replace(CONFIG, arena_seed=1), [], resume=True)
    folder.manifest.write_text("{")
    with pytest.raises(ConfigError, match=r"manifest\.json: unreadable manifest"):
        folder.start(CONFIG, [], resume=True)
