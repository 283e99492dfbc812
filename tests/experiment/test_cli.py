"""The ``config``, ``experiment`` and ``evaluate`` commands: output and one-line errors with exit code 1."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rescuemap.cli import main
from rescuemap.experiment.config import ExperimentConfig, parse_config
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.voxelmap import VoxelMap


def test_config_default_prints_the_marked_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "--default"]) == 0
    text = capsys.readouterr().out
    assert parse_config(text) == ExperimentConfig()
    assert "# thesis: Table 10" in text and "# ours:" in text


def test_config_check_names_the_bad_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[map]\nresolution_m = 0.02\nvoxel = 3\n")
    assert main(["config", "--check", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "bad.toml:3: unknown key 'voxel' in [map]" in err and err.count("\n") == 1
    good = tmp_path / "good.toml"
    good.write_text("[scan]\nstep_rad = 0.2\n")
    assert main(["config", "--check", str(good)]) == 0
    assert "step_rad = 0.2" in capsys.readouterr().out


def test_experiment_refuses_a_bad_config_and_bad_workers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[fusion]\nmethods = []\n")
    assert main(["experiment", "--config", str(bad), "--out", str(tmp_path / "o")]) == 1
    assert "[fusion] methods must name at least one method" in capsys.readouterr().err
    assert main(["experiment", "--out", str(tmp_path / "o"), "--workers", "0"]) == 1
    assert "--workers must be within" in capsys.readouterr().err


def test_experiment_refuses_a_folder_of_another_configuration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"config_sha256": "0" * 64}))
    assert main(["experiment", "--quick", "--out", str(out), "--resume", "--no-progress"]) == 1
    assert "run with another configuration" in capsys.readouterr().err


def test_evaluate_counts_and_missing_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    m = VoxelMap(0.1, "dumb")
    m.update_voxels(pack_keys(np.array([[0, 0, 0], [1, 0, 0]])), np.array([1.0, 0.0]))
    path = m.save(tmp_path / "m.npz")
    assert main(["evaluate", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    got = json.loads(captured.out)
    assert got["voxels"] == 2 and got["occupied_voxels_at_0.5"] == 1 and got["threshold_operator"] == "P > 0.5"
    assert "give --reference and/or --truth" in captured.err
    # Without --json: one "key: value" a line, the same figures.
    assert main(["evaluate", str(path), "--threshold", "0.25"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "voxels: 2" in lines and "occupied_voxels_at_0.5: 1" in lines and "threshold_operator: P > 0.25" in lines
    assert main(["evaluate", str(tmp_path / "none.npz")]) == 1
    assert "no such map file" in capsys.readouterr().err


def test_evaluate_judges_a_map_at_its_presets_threshold(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A map of the default preset is judged at 0.7, as ``export`` exports it; ``--threshold`` overrides."""
    path = VoxelMap(0.1).save(tmp_path / "default.npz")
    assert main(["evaluate", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["threshold_operator"] == "P > 0.7"
    assert main(["evaluate", str(path), "--json", "--threshold", "0.5"]) == 0
    assert json.loads(capsys.readouterr().out)["threshold_operator"] == "P > 0.5"


def test_evaluate_needs_a_position_it_can_find(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    m = VoxelMap(0.1, "dumb")
    m.update_voxels(pack_keys(np.array([[0, 0, 0]])), np.array([1.0]))
    path = m.save(tmp_path / "m.npz")
    # A map that does not say where it was scanned from: the position must be given.
    assert main(["evaluate", str(path), "--truth", "yellow"]) == 1
    err = capsys.readouterr().err
    assert "--position N is needed: the map does not say which position it was scanned from" in err
    assert err.count("\n") == 1
    # An unknown position is refused before any scan is cast.
    assert main(["evaluate", str(path), "--truth", "yellow", "--position", "9"]) == 1
    assert "arena 'yellow' has no position '9'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("option", "match"),
    [("--seeds", "--seeds must be within [1, 1000], got 0"), ("--arena-seeds", "--arena-seeds must be within")],
)
def test_experiment_refuses_no_seeds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, match: str
) -> None:
    assert main(["experiment", "--out", str(tmp_path / "o"), option, "0", "--no-progress"]) == 1
    assert match in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused before anything is written
