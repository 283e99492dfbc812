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
    record = run_record("1", "ir", "dumb", 0.01, 0.5, curve=True)
    folder.write_run(record)
    scan = ScanRecord(0, "1", "place", 0.0, 361, 30.0, 1, 2, 1.0)
    folder.write_scan(scan)
    assert folder.run_record("a0_p1_ir_dumb_s0") == tmp_path / "out" / "runs" / "a0_p1_ir_dumb_s0.json"
    assert json.loads(folder.run_record("a0_p1_ir_dumb_s0").read_text())["name"] == "a0_p1_ir_dumb_s0"
    assert folder.read_run("a0_p1_ir_dumb_s0") == record and folder.read_scan(0, "1") == scan
    # A cell's reference map and its record, shared by the cell's noise seeds.
    folder.write_reference("a0_p1_ir_dumb", record.reference)
    assert folder.reference_record("a0_p1_ir_dumb") == tmp_path / "out" / "runs" / "a0_p1_ir_dumb_reference.json"
    assert folder.read_reference("a0_p1_ir_dumb") == record.reference
    assert map_file("a0_p1_ir_dumb_s0", "noisy") == "maps/a0_p1_ir_dumb_s0_noisy.npz"
    assert map_file("a0_p1_ir_dumb", "reference") == "maps/a0_p1_ir_dumb_reference.npz"
    # One scan, truth and visibility per arena seed (and position).
    assert folder.scan(0, "1") == tmp_path / "out" / "scans" / "a0_position_1.npz"
    assert folder.scan_record(3, "2") == tmp_path / "out" / "scans" / "a3_position_2.json"
    assert folder.visibility(1, "1") == tmp_path / "out" / "scans" / "a1_position_1_visible.npz"
    assert folder.truth(2) == tmp_path / "out" / "truth_a2.npz"
    other = ScanRecord(1, "1", "place", 0.0, 361, 30.0, 1, 2, 1.0)
    folder.write_scan(other)
    assert folder.read_scan(1, "1") == other and folder.read_scan(0, "1") == scan


def test_results_are_collected_from_the_records_and_read_back(tmp_path: Path) -> None:
    config = replace(CONFIG, fusion=replace(CONFIG.fusion, methods=("dumb", "bayes"), extra_variants=False))
    config = replace(config, noise=replace(config.noise, seeds=2))
    folder = ExperimentFolder(tmp_path)
    folder.create()
    for m in ("dumb", "bayes"):
        for seed in (0, 1):
            folder.write_run(run_record("1", "ir", m, 0.01, 0.5 + 0.1 * seed, seed=seed, curve=True))
    folder.write_scan(ScanRecord(0, "1", "place", 0.0, 361, 30.0, 1, 2, 1.0))
    results = collect_results(config, tmp_path)
    assert [(r.method, r.seed) for r in results.runs] == [("dumb", 0), ("dumb", 1), ("bayes", 0), ("bayes", 1)]
    assert len(results.dumb_minus_bayes) == 1 and results.dumb_minus_bayes[0].f1 == pytest.approx(0.0)
    f1 = next(s for s in results.summaries if (s.variant, s.metric) == ("dumb", "f1"))
    assert (f1.n, f1.mean) == pytest.approx((2, 0.55))  # two seeds
    folder.write_results(results)
    assert folder.read_results() == results
    data = json.loads(folder.results.read_text())
    data["version"] = 1  # before the honest metrics and the seeds: not read
    folder.results.write_text(json.dumps(data))
    with pytest.raises(MapFormatError, match=r"results.json: format 'rescuemap-experiment' version 1 is not"):
        folder.read_results()


def test_a_missing_or_broken_record_is_named(tmp_path: Path) -> None:
    folder = ExperimentFolder(tmp_path)
    folder.create()
    with pytest.raises(MapFormatError, match=r"runs/a0_p1_ir_dumb_s0.json: no such file"):
        folder.read_run("a0_p1_ir_dumb_s0")
    folder.run_record("a0_p1_ir_dumb_s0").write_text("{")
    with pytest.raises(MapFormatError, match=r"a0_p1_ir_dumb_s0.json: not readable JSON"):
        folder.read_run("a0_p1_ir_dumb_s0")
    folder.run_record("a0_p1_ir_dumb_s0").write_text("[]")
    with pytest.raises(MapFormatError, match=r"a0_p1_ir_dumb_s0.json: not a RunRecord \(a JSON list, not an object\)"):
        folder.read_run("a0_p1_ir_dumb_s0")
    folder.scan_record(0, "1").write_text('{"arena_seed": 0, "position": 1}')
    with pytest.raises(MapFormatError, match=r"a0_position_1.json: not a ScanRecord: missing key 'moved_by'"):
        folder.read_scan(0, "1")
    folder.reference_record("a0_p1_ir_dumb").write_text('{"f1": 1.0}')
    with pytest.raises(MapFormatError, match=r"a0_p1_ir_dumb_reference.json: not a MapRecord: missing key"):
        folder.read_reference("a0_p1_ir_dumb")


def test_the_manifest_is_written_first_and_checked_on_resume(tmp_path: Path) -> None:
    folder = ExperimentFolder(tmp_path)
    folder.start(CONFIG, ["a0_p1_ir_dumb_s0"], resume=False)
    manifest = json.loads(folder.manifest.read_text())
    assert manifest["format"] == "rescuemap-experiment" and manifest["version"] == 4
    assert manifest["config_sha256"] == config_digest(CONFIG) and manifest["runs"] == ["a0_p1_ir_dumb_s0"]
    folder.start(CONFIG, ["a0_p1_ir_dumb_s0"], resume=True)  # the same experiment: goes on
    with pytest.raises(ConfigError, match="already holds an experiment: pass --resume"):
        folder.start(CONFIG, [], resume=False)
    with pytest.raises(ConfigError, match="run with another configuration"):
        folder.start(replace(CONFIG, arena_seed=1), [], resume=True)
    with pytest.raises(ConfigError, match="run with another configuration"):  # more seeds: another experiment
        folder.start(replace(CONFIG, noise=replace(CONFIG.noise, seeds=3)), [], resume=True)
    # The same configuration in an older format (its records lack keys this version writes): refused first.
    folder.manifest.write_text(json.dumps({**manifest, "version": 3}))
    with pytest.raises(ConfigError, match="written in format version 3, this is version 4; use another --out"):
        folder.start(CONFIG, ["a0_p1_ir_dumb_s0"], resume=True)
    folder.manifest.write_text("{")
    with pytest.raises(ConfigError, match=r"manifest\.json: unreadable manifest"):
        folder.start(CONFIG, [], resume=True)
