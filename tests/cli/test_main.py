"""The command line's contract: exit codes 0 / 1 (user error, one line) / 2 (usage), no traceback."""

import argparse
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from rescuemap.cli import COMMANDS, build_parser, command_modules, main


def _registered(parser: argparse.ArgumentParser) -> set[str]:
    sub = next(a for a in parser._actions if a.dest == "command")
    return set(sub.choices)  # type: ignore[arg-type]


def test_every_command_group_registers() -> None:
    names = _registered(build_parser())
    assert {"arena", "cpu", "experiment", "evaluate", "config", "view", "snapshot", "export", "map-bag"} <= names


def test_the_command_table_is_what_each_module_registers() -> None:
    for module in command_modules():
        parser = argparse.ArgumentParser()
        importlib.import_module(f"rescuemap.cli.{module}").register(parser.add_subparsers(dest="command"))
        assert _registered(parser) == {c for c, m in COMMANDS.items() if m == module}, module
    assert set(COMMANDS.values()) == set(command_modules())


def test_a_command_registers_its_own_module_only() -> None:
    assert _registered(build_parser("map-bag")) == {"map-bag", "record"}
    assert _registered(build_parser("no-such-command")) == set(COMMANDS)  # argparse then names the choices


def test_a_command_does_not_load_the_simulator_or_the_plots(tmp_path: Path) -> None:
    code = (
        "import sys; from rescuemap.cli import main; code = main(sys.argv[1:]); "
        "print(sorted(m for m in ('mujoco', 'matplotlib', 'aiohttp') if m in sys.modules)); sys.exit(code)"
    )
    args = ["export", str(tmp_path / "missing.npz"), "--format", "ply", "--out", str(tmp_path / "m.ply")]
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=False)
    assert proc.returncode == 1 and "missing.npz" in proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]", proc.stdout[-300:]


def test_an_unknown_command_is_a_usage_error_naming_the_choices(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["no-such-command"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice" in err and "map-bag" in err and "export" in err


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


@pytest.mark.parametrize("module", ["rescuemap.cli", "rescuemap"])
def test_version(module: str) -> None:
    proc = subprocess.run([sys.executable, "-m", module, "--version"], capture_output=True, text=True, check=False)
    assert proc.returncode == 0 and proc.stdout.startswith("rescuemap ")
