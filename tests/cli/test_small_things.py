"""Issue 16, item 9: the small things, each pinned."""

import subprocess
import sys
from pathlib import Path

import pytest

from rescuemap.cli import main
from rescuemap.io.bags import open_bag


def test_a_closed_pipe_is_not_a_traceback(tmp_path: Path) -> None:
    # `rescuemap arena --list | head -1`: the reader goes away after one line.
    code = "import sys; from rescuemap.cli import main; sys.exit(main(['arena', '--list']))"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) in (0, 141)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err


@pytest.mark.parametrize("storage", ["sqlite3", "ros1"])
def test_a_bag_without_range_or_tf_topics_lists_what_it_has(
    tmp_path: Path, storage: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / ("b.bag" if storage == "ros1" else "b")
    with open_bag(path, storage=storage) as bw:  # type: ignore[arg-type]
        bw.write("/scan", "std_msgs/msg/String", bw.typestore.types["std_msgs/msg/String"](data="x"), 10)
    assert main(["map-bag", str(path), "--out", str(tmp_path / "m.npz")]) == 1
    err = capsys.readouterr().err
    assert f"{path}: no sensor_msgs/Range topics (topics: /scan (std_msgs/msg/String))" in err
    assert "KeyError" not in err
    assert main(["map-bag", str(path), "--out", str(tmp_path / "m.npz"), "--sonar-topic", "/scan"]) == 1
    assert "topic(s) /scan (std_msgs/msg/String) not in the bag as sensor_msgs/Range" in capsys.readouterr().err


def test_import_resolution_0_is_refused_not_replaced(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "c.ply"
    src.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                    b"property float z\nend_header\n0 0 0\n")  # fmt: skip
    assert main(["import", str(src), "--out", str(tmp_path / "m.npz"), "--resolution", "0"]) == 1
    assert "resolution_m must be within [0.001, 1.0], got 0.0" in capsys.readouterr().err
    assert not (tmp_path / "m.npz").exists()


def test_record_checks_its_map_settings_before_writing_the_bag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "run"
    args = ["record", "--out", str(bag), "--step-deg", "30", "--map-out", str(tmp_path / "m.npz"), "--no-progress"]
    assert main([*args, "--resolution", "0"]) == 1
    assert "resolution_m must be within" in capsys.readouterr().err
    assert not bag.exists() and not (tmp_path / "m.npz").exists()


@pytest.mark.parametrize(
    ("toml", "match"),
    [
        ('arena = "purple"\n', "purple"),
        ('positions = ["1", "9"]\n', "has no position '9'"),
    ],
)
def test_config_check_refuses_an_unknown_arena_or_position(
    tmp_path: Path, toml: str, match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "c.toml"
    path.write_text("[experiment]\n" + toml)
    assert main(["config", "--check", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"rescuemap: error: {path}") and match in err and err.count("\n") == 1
