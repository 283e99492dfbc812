"""The command line's contract: exit codes 0 / 1 (user error, one line) / 2 (usage), no traceback."""

import subprocess
import sys
from pathlib import Path

import pytest

from rescuemap.cli import build_parser, main


def test_every_command_group_registers() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    names = set(sub.choices)  # type: ignore[arg-type]
    assert {"arena", "cpu", "experiment", "evaluate", "config", "view", "snapshot", "export", "map-bag"} <= names


def test_no_command_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "usage" in capsys.readouterr().err


def test_user_error_is_one_line_and_exit_1(tmp_path: Path) -> None:
    missing = tmp_path / "missing.npz"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "rescuemap.cli",
            "export",
            str(missing),
            "--format",
            "ply",
            "--out",
            str(tmp_path / "x.ply"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rescuemap: error:") and "missing.npz" in lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "x.ply").exists()


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "rescuemap.cli",
            "--debug",
            "export",
            str(tmp_path / "m.npz"),
            "--format",
            "ply",
            "--out",
            str(tmp_path / "x.ply"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode != 0 and "Traceback" in proc.stderr


def test_version() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "rescuemap.cli", "--version"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0 and proc.stdout.startswith("rescuemap ")
