"""Offscreen pictures and the ``rescuemap arena`` command."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from rescuemap.cli import main
from rescuemap.errors import ConfigError, SimulationError
from rescuemap.sim import MujocoBackend
from rescuemap.sim.render import render_arena, render_backend, save_png


def _looks_like_a_picture(img: np.ndarray) -> None:
    assert img.dtype == np.uint8
    assert img.std() > 20
    colours = np.unique(img.reshape(-1, 3) // 16, axis=0)
    assert len(colours) > 40


@pytest.mark.parametrize("view", ["top", "perspective"])
def test_render_an_arena(view, tmp_path):
    img = render_arena("yellow", view, width=320, height=240)
    assert img.shape == (240, 320, 3)
    _looks_like_a_picture(img)
    path = save_png(img, tmp_path / "a.png")
    with Image.open(path) as im:
        assert im.size == (320, 240)
        assert im.mode == "RGB"


def test_the_robot_shows_in_the_top_view():
    b = MujocoBackend("yellow", start="1")
    with_robot = render_backend(b, "top", width=400, height=300, annotate=False)
    b.place((6.5, 2.8, 0.0))
    without = render_backend(b, "top", width=400, height=300, annotate=False)
    # The robot moved away from position 1: pixels there changed (its red chassis was there).
    diff = np.abs(with_robot.astype(int) - without.astype(int)).sum(axis=2)
    assert (diff > 60).sum() > 50


def test_both_views_side_by_side_and_bad_views():
    img = render_arena("red", "both", width=400, height=200)
    assert img.shape == (200, 400, 3)
    _looks_like_a_picture(img[:, :200])
    _looks_like_a_picture(img[:, 200:])
    with pytest.raises(ConfigError, match="view must be one of"):
        render_arena("red", "side")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"\.png"):
        save_png(img, "out.jpg")


def test_cli_list(capsys):
    assert main(["arena", "--list"]) == 0
    out = capsys.readouterr().out
    for name in ("yellow", "orange", "red"):
        assert name in out
    assert "positions: 1=(" in out


def test_cli_render(tmp_path, capsys):
    out = tmp_path / "arena.png"
    assert main(["arena", "orange", "--out", str(out), "--view", "top", "--size", "300x200", "--seed", "2"]) == 0
    with Image.open(out) as im:
        assert im.size == (300, 200)
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["arena", "purple", "--out", "x.png"], "unknown arena 'purple'"),
        (["arena", "yellow", "--out", "x.png", "--robot-at", "9"], "no position '9'"),
        (["arena", "yellow"], "--out FILE.png is required"),
        (["arena"], "give an arena name"),
        (["arena", "yellow", "--out", "x.png", "--size", "big"], "--size must look like"),
    ],
)
def test_cli_errors(argv, message, capsys):
    assert main(argv) == 1
    assert message in capsys.readouterr().err


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_bad_sizes_and_a_missing_gl_stack(monkeypatch):
    b = MujocoBackend("yellow")
    with pytest.raises(ConfigError, match="width must be within"):
        render_backend(b, "top", width=5000, height=100)
    monkeypatch.setenv("MUJOCO_GL", "glfw")  # no display here: the context cannot open
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(SimulationError, match="cannot open an offscreen OpenGL context with MUJOCO_GL='glfw'"):
        render_backend(b, "top", width=64, height=48)
