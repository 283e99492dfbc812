"""Offscreen pictures and the ``rescuemap arena`` command."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from PIL import Image

from rescuemap.cli import main
from rescuemap.errors import ConfigError, SimulationError
from rescuemap.sim import MujocoBackend
from rescuemap.sim.render import View, ViewFrame, arena_outline, render_arena, render_backend, render_view, save_png


def _looks_like_a_picture(img: np.ndarray) -> None:
    assert img.dtype == np.uint8
    assert img.std() > 20
    colours = np.unique(img.reshape(-1, 3) // 16, axis=0)
    assert len(colours) > 40


@pytest.mark.parametrize("view", ["top", "perspective"])
def test_render_an_arena(view: View, tmp_path: Path) -> None:
    img = render_arena("yellow", view, width=320, height=240)
    assert img.shape == (240, 320, 3)
    _looks_like_a_picture(img)
    path = save_png(img, tmp_path / "a.png")
    with Image.open(path) as im:
        assert im.size == (320, 240)
        assert im.mode == "RGB"


def _out_of_frame(view: str, frame: ViewFrame, pts: np.ndarray, what: str) -> str:
    px = frame.pixels(pts)
    bad = ~frame.inside(pts)
    listed = "; ".join(
        f"{tuple(np.round(p, 2))} at pixel ({u:.0f}, {v:.0f})" for p, (u, v) in zip(pts[bad], px[bad], strict=True)
    )
    return (
        f"{view} view: {bad.sum()} of {len(pts)} {what} fall outside the {frame.width}x{frame.height} frame: "
        f"{listed} (camera half-height {frame.half_height:.3g} m, orthographic={frame.orthographic})"
    )


@pytest.mark.parametrize("arena", ["yellow", "orange", "red"])
def test_the_top_view_frames_the_whole_arena(arena: str) -> None:
    b = MujocoBackend(arena, start="1")
    _, frame = render_view(b, "top", width=400, height=300, annotate=False)
    corners = arena_outline(b.arena)
    assert frame.inside(corners).all(), _out_of_frame("top", frame, corners, "corners of the arena's outline")
    # Not zoomed out either: the arena spans the frame on its tighter axis, with the view's margin only.
    px = frame.pixels(corners)
    span = (px.max(axis=0) - px.min(axis=0)) / (frame.width, frame.height)
    assert span.max() > 0.85, f"top view: the arena spans only {span.round(2)} of the frame (zoomed out)"


def test_the_perspective_view_frames_the_whole_arena() -> None:
    b = MujocoBackend("yellow", start="1")
    _, frame = render_view(b, "perspective", width=400, height=300, annotate=False)
    corners = arena_outline(b.arena)
    assert frame.inside(corners).all(), _out_of_frame("perspective", frame, corners, "corners of the arena's outline")


@pytest.mark.parametrize("view", ["top", "perspective"])
def test_the_robot_is_drawn_at_its_position(view: Literal["top", "perspective"]) -> None:
    """Moving the robot away changes the pixels where the view's camera says the robot stands, and only there
    (within the robot's size): the projection and the picture agree, so the frame checks above are real."""
    b = MujocoBackend("yellow", start="1")
    with_robot, frame = render_view(b, view, width=400, height=300, annotate=False)
    robot = b.pose()[:3, 3] + (0.0, 0.0, 0.15)  # the chassis, above the base frame's origin
    assert frame.inside(robot[None]).all(), _out_of_frame(view, frame, robot[None], "points of the robot")
    b.place((6.5, 2.8, 0.0))
    without, _ = render_view(b, view, width=400, height=300, annotate=False)
    changed = np.abs(with_robot.astype(int) - without.astype(int)).sum(axis=2) > 60
    u, v = frame.pixels(robot[None])[0]
    # The robot is about 0.6 m long: a disc of that radius around it, in this view's pixels.
    edge = frame.pixels((robot + frame.right * 0.6)[None])[0]
    radius = max(8.0, float(np.hypot(*(edge - (u, v)))))
    rows, cols = np.nonzero(changed)
    near = np.hypot(cols - u, rows - v) <= radius
    assert near.sum() > 30, (
        f"{view} view: the robot at {tuple(np.round(robot, 2))} should be drawn around pixel ({u:.0f}, {v:.0f}), "
        f"but only {near.sum()} pixels within {radius:.0f} px changed when it moved away ({changed.sum()} in all)"
    )


def test_both_views_side_by_side_and_bad_views() -> None:
    img = render_arena("red", "both", width=400, height=200)
    assert img.shape == (200, 400, 3)
    _looks_like_a_picture(img[:, :200])
    _looks_like_a_picture(img[:, 200:])
    with pytest.raises(ConfigError, match="view must be one of"):
        render_arena("red", "side")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"\.png"):
        save_png(img, "out.jpg")


def test_cli_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["arena", "--list"]) == 0
    out = capsys.readouterr().out
    for name in ("yellow", "orange", "red"):
        assert name in out
    assert "positions: 1=(" in out


def test_cli_render(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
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
def test_cli_errors(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 1
    assert message in capsys.readouterr().err


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_bad_sizes_and_a_missing_gl_stack(monkeypatch: pytest.MonkeyPatch) -> None:
    b = MujocoBackend("yellow")
    with pytest.raises(ConfigError, match="width must be within"):
        render_backend(b, "top", width=5000, height=100)
    monkeypatch.setenv("MUJOCO_GL", "glfw")  # no display here: the context cannot open
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(SimulationError, match="cannot open an offscreen OpenGL context with MUJOCO_GL='glfw'"):
        render_backend(b, "top", width=64, height=48)
