"""Snapshots: the stored reference image, the Python function's arguments, and the two CLI commands."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from rescuemap.cli import main
from rescuemap.errors import ConfigError
from rescuemap.viewer import ViewState, snapshot

from .maps import REFERENCE_SIZE, REFERENCE_VIEW, noisy_layer, sample_layer

pytestmark = pytest.mark.slow
DATA = Path(__file__).parent / "data"


def image(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def test_snapshot_matches_the_stored_reference(
    private_home: Path, map_files: tuple[Path, Path], tmp_path: Path
) -> None:
    out = snapshot(
        map_files[0],
        tmp_path / "view.png",
        view=REFERENCE_VIEW,
        width=REFERENCE_SIZE[0],
        height=REFERENCE_SIZE[1],
    )
    got = image(out)
    ref = image(DATA / "reference.png")
    assert got.shape == ref.shape == (REFERENCE_SIZE[1], REFERENCE_SIZE[0], 3)
    diff = np.abs(got - ref).max(axis=2)
    # tolerance: software rendering and font hinting may move a few edge pixels, not the picture
    bad = (diff > 40).mean()
    if diff.mean() > 2.0 or bad > 0.01:
        Image.fromarray((diff * 4).clip(0, 255).astype(np.uint8)).save(tmp_path / "diff.png")
        pytest.fail(
            f"snapshot differs from tests/viewer/data/reference.png: mean {diff.mean():.2f}, {bad:.2%} "
            f"pixels > 40 (see {tmp_path}); if the change is intended, run tests/viewer/make_reference.py"
        )


def test_snapshot_applies_the_state(private_home: Path, tmp_path: Path) -> None:
    """Grey scale with everything below P = 0.5 filtered out: only greys of P >= 0.5 on the map."""
    state = ViewState(scheme="grey", p_min=0.5, box=(0.0, 3.0, 0.0, 2.0, 0.0, 2.0))
    out = snapshot(sample_layer(), tmp_path / "grey.png", view="top", width=500, height=400, state=state)
    img = image(out)
    assert img.shape == (400, 500, 3)
    img = img[:350]  # above the legend, whose ramp shows every grey
    grey = (img[..., 0] == img[..., 1]) & (img[..., 1] == img[..., 2])
    level = img[..., 0]
    assert np.sum(grey & (level >= 150) & (level <= 255)) > 2000  # grey of P >= 0.5 is 152 .. 255
    assert np.sum(grey & (level >= 60) & (level <= 140)) < 50  # greys of P < 0.5 are gone


def test_snapshot_of_two_maps_beside(private_home: Path, tmp_path: Path) -> None:
    out = snapshot(
        [sample_layer(), noisy_layer()],
        tmp_path / "two.png",
        width=600,
        height=300,
        state=ViewState(layout="beside"),
    )
    img = image(out)
    left, right = img[:, :300], img[:, 300:]
    assert np.any(np.abs(left - [230, 0, 0]).max(axis=2) <= 2)
    assert np.any(np.abs(right - [230, 0, 0]).max(axis=2) <= 2)
    assert not np.array_equal(left, right)


def test_snapshot_argument_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"must be a \.png file"):
        snapshot(sample_layer(), tmp_path / "view.jpg")
    with pytest.raises(ConfigError, match=r"folder .* does not exist"):
        snapshot(sample_layer(), tmp_path / "no" / "view.png")
    with pytest.raises(ConfigError, match="view must be one of"):
        snapshot(sample_layer(), tmp_path / "view.png", view="below")
    with pytest.raises(ConfigError, match="width must be within"):
        snapshot(sample_layer(), tmp_path / "view.png", width=4)


def test_cli_snapshot_of_map_files(private_home: Path, map_files: tuple[Path, Path], tmp_path: Path) -> None:
    out = tmp_path / "cli.png"
    code = main(["snapshot", str(map_files[0]), str(map_files[1]), "--out", str(out), "--view", "top",
                 "--width", "640", "--height", "400", "--layout", "beside", "--scheme", "grey"])  # fmt: skip
    assert code == 0
    assert Image.open(out).size == (640, 400)


def test_cli_snapshot_errors(map_files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["snapshot", str(map_files[0]), "--out", str(tmp_path / "x.gif")]) == 1
    assert "must be a .png file" in capsys.readouterr().err
    assert main(["snapshot", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "x.png")]) == 1
    assert "does not exist" in capsys.readouterr().err
    assert (
        main(
            [
                "snapshot",
                str(map_files[0]),
                "--out",
                str(tmp_path / "x.png"),
                "--p-min",
                "0.9",
                "--p-max",
                "0.1",
            ]
        )
        == 1
    )
    assert "must not exceed p_max" in capsys.readouterr().err


def _start_view(args: list[str], home: Path) -> tuple[subprocess.Popen[str], str]:
    env = dict(os.environ, HOME=str(home))
    proc = subprocess.Popen(
        [sys.executable, "-m", "rescuemap.cli", "view", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    return proc, line


def _stop(proc: subprocess.Popen[str]) -> tuple[int, str]:
    proc.send_signal(signal.SIGINT)
    try:  # a loaded machine (two test workers and more) can take tens of seconds to wind a server down
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return proc.returncode, err


def test_cli_view_serves_the_maps_on_loopback(private_home: Path, map_files: tuple[Path, Path]) -> None:
    proc, line = _start_view([str(map_files[0]), str(map_files[1]), "--port", "0"], private_home)
    try:
        assert line.startswith("serving test, noisy at http://127.0.0.1:")
        url = line.split(" at ")[1].split()[0]
        assert proc.stdout is not None
        port = url.rsplit(":", 1)[1].rstrip("/")
        assert proc.stdout.readline().startswith(f"from another machine: ssh -L {port}:127.0.0.1:{port} ")
        with urllib.request.urlopen(url + "api/meta.json", timeout=10) as res:
            body = res.read()
        assert b'"name": "noisy"' in body or b'"name":"noisy"' in body
        assert b'"method":"dumb"' in body.replace(b" ", b"")
    finally:
        code, err = _stop(proc)
    assert code == 0
    assert "warning" not in err


def test_cli_view_refuses_a_public_address_without_the_flag(
    map_files: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["view", str(map_files[0]), "--host", "0.0.0.0", "--port", "0"]) == 1
    assert "not a loopback address" in capsys.readouterr().err


def test_cli_view_warns_when_binding_a_public_address(private_home: Path, map_files: tuple[Path, Path]) -> None:
    proc, line = _start_view([str(map_files[0]), "--host", "0.0.0.0", "--allow-remote", "--port", "0"], private_home)
    try:
        assert line.startswith("serving test at http://127.0.0.1:")
        time.sleep(0.2)
    finally:
        code, err = _stop(proc)
    assert code == 0
    assert "warning: serving on 0.0.0.0, reachable from other machines" in err


def test_snapshot_of_a_loaded_map_object(private_home: Path, map_files: tuple[Path, Path], tmp_path: Path) -> None:
    """What the experiment report calls: a map store object goes through the adapter."""
    from rescuemap.mapping.voxelmap import VoxelMap

    out = snapshot(VoxelMap.load(map_files[0]), tmp_path / "obj.png", view="front", width=320, height=240)
    img = image(out)
    assert img.shape == (240, 320, 3)
    assert np.any(np.abs(img - [230, 0, 0]).max(axis=2) <= 2)
