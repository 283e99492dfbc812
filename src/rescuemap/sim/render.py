"""Offscreen pictures of an arena with the robot and its named positions (top view and perspective).

Rendering is headless: MuJoCo's EGL backend (Mesa's llvmpipe without a GPU), or OSMesa when
``MUJOCO_GL=osmesa``. ``MUJOCO_GL`` is set to ``egl`` here only if it is unset; the OpenGL context is made
from the backend's own module so that it works even if ``mujoco`` was imported before the variable was set.
Positions are drawn as discs with an arrow along their heading and labelled with their names; the labels
and the title are drawn with Pillow after MuJoCo renders.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFont

from rescuemap.arenas import Arena
from rescuemap.atomic import write_atomic
from rescuemap.checks import check_int
from rescuemap.errors import ConfigError, SimulationError

from .backend import MujocoBackend, PlaceTarget
from .settings import SimConfig

__all__ = [
    "OUTLINE_HEIGHT_M",
    "VIEWS",
    "ViewFrame",
    "arena_outline",
    "render_arena",
    "render_backend",
    "render_view",
    "save_png",
]

View = Literal["top", "perspective", "both"]
VIEWS = ("top", "perspective", "both")
_U8 = NDArray[np.uint8]
_POSITION_RGBA = np.array([0.1, 0.45, 0.95, 0.85], dtype=np.float32)
_LABEL_HEIGHT_M = 1.35
_POLE_RGBA = np.array([0.08, 0.2, 0.55, 1.0], dtype=np.float32)
_ROBOT_POSITION_RGBA = np.array([0.1, 0.75, 0.2, 0.85], dtype=np.float32)


def _gl_error(backend: str, err: Exception) -> SimulationError:
    return SimulationError(
        f"cannot open an offscreen OpenGL context with MUJOCO_GL={backend!r}: {err} "
        "(EGL needs libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1; OSMesa needs libosmesa6)"
    )


def _open_gl(model: Any, width: int, height: int) -> tuple[Any, Any]:
    """An OpenGL context of the backend named by ``MUJOCO_GL`` (default EGL), current, and MuJoCo's
    rendering context on it."""
    backend = os.environ.get("MUJOCO_GL", "egl").strip().lower() or "egl"
    ctx = None
    try:
        if backend == "osmesa":
            from mujoco.osmesa import GLContext
        elif backend == "egl":
            from mujoco.egl import GLContext
        else:
            from mujoco.glfw import GLContext
        ctx = GLContext(width, height)
        ctx.make_current()
        return ctx, mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
    except Exception as err:  # the GL stacks raise many kinds (ImportError, OSError, GLError, FatalError)
        if ctx is not None:
            ctx.free()
        raise _gl_error(backend, err) from err


class _Renderer:
    """A minimal offscreen renderer that owns its GL context (closed explicitly, as OSMesa needs)."""

    def __init__(self, model: Any, width: int, height: int) -> None:
        self.model, self.width, self.height = model, width, height
        self.ctx, self.mjr = _open_gl(model, width, height)
        self.scene = mujoco.MjvScene(model, maxgeom=20000)
        self.option = mujoco.MjvOption()
        self.option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = False
        self.option.geomgroup[:4] = 1  # the world (0-2) and the robot (3)
        self.option.sitegroup[:] = 0
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.mjr)
        self.rect = mujoco.MjrRect(0, 0, width, height)

    def render(self, data: Any, camera: Any, extra: list[tuple[int, _F32, _F32, _F32, _F32]]) -> _U8:
        self.ctx.make_current()
        mujoco.mjv_updateScene(self.model, data, self.option, None, camera, mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        for gtype, size, pos, mat, rgba in extra:
            if self.scene.ngeom >= self.scene.maxgeom:
                break
            g = self.scene.geoms[self.scene.ngeom]
            mujoco.mjv_initGeom(g, gtype, size, pos, mat, rgba)
            self.scene.ngeom += 1
        mujoco.mjr_render(self.rect, self.scene, self.mjr)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self.rect, self.mjr)
        return np.ascontiguousarray(np.flipud(rgb))

    def close(self) -> None:
        self.mjr.free()
        self.ctx.free()


_F32 = NDArray[np.float32]


def _markers(backend: MujocoBackend, robot_at: str | None) -> list[tuple[int, _F32, _F32, _F32, _F32]]:
    """Discs, heading arrows and label poles at the named positions (decor only: they are not in the model)."""
    out = []
    z = backend.arena.floor_z + 0.004
    for p in backend.arena.positions.values():
        rgba = _ROBOT_POSITION_RGBA if p.name == robot_at else _POSITION_RGBA
        out.append(
            (
                int(mujoco.mjtGeom.mjGEOM_CYLINDER),
                np.array([0.33, 0.002, 0], np.float32),
                np.array([p.x, p.y, z], np.float32),
                np.eye(3, dtype=np.float32).ravel(),
                rgba,
            )
        )
        out.append(
            (
                int(mujoco.mjtGeom.mjGEOM_CYLINDER),
                np.array([0.02, _LABEL_HEIGHT_M / 2, 0], np.float32),
                np.array([p.x, p.y, z + _LABEL_HEIGHT_M / 2], np.float32),
                np.eye(3, dtype=np.float32).ravel(),
                _POLE_RGBA,
            )
        )
        c, s = math.cos(p.yaw), math.sin(p.yaw)
        # An arrow's axis is its local z: columns (x, y, z) of its frame with z along the heading.
        mat = np.array([[0, -s, c], [0, c, s], [-1, 0, 0]], dtype=np.float32)
        out.append(
            (
                int(mujoco.mjtGeom.mjGEOM_ARROW),
                np.array([0.03, 0.03, 0.6], np.float32),
                np.array([p.x, p.y, z + 0.45], np.float32),
                mat.ravel(),
                rgba,
            )
        )
    return out


#: Share of the frame the arena spans in the top view (a margin around it on the tighter axis).
_TOP_MARGIN = 1.08
#: Camera distance of the top view (metres above the look-at point; orthographic, so only clipping depends on it).
_TOP_DISTANCE_M = 12.0


def _camera(backend: MujocoBackend, view: str, aspect: float) -> tuple[Any, float]:
    """The free camera of a view, and for the top view the half-height (metres) its frame must show."""
    arena = backend.arena
    x0, y0, x1, y1 = arena.extent
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (cx, cy, 0.3)
    m = backend.model
    if view == "top":
        span = max((y1 - y0) * _TOP_MARGIN, (x1 - x0) * _TOP_MARGIN / aspect)
        cam.orthographic = 1
        cam.azimuth, cam.elevation, cam.distance = 90.0, -90.0, _TOP_DISTANCE_M
        return cam, span / 2
    cam.orthographic = 0
    m.vis.global_.fovy = 40.0
    cam.lookat[:] = (cx, cy + 0.05 * (y1 - y0), 0.0)
    cam.azimuth, cam.elevation = 62.0, -45.0
    cam.distance = 1.05 * math.hypot(x1 - x0, y1 - y0)
    return cam, 0.0


def _ortho_fovy_candidates(half_height_m: float, distance_m: float) -> tuple[float, float]:
    """``vis.global_.fovy`` values that give an orthographic half-height, under the two conventions MuJoCo has
    used for a free orthographic camera: fovy as the frame's full height in metres (MuJoCo 3.x, 4.0), and fovy
    as an angle in degrees whose frustum is cut at the camera distance (MuJoCo 4.1: half-height =
    distance * tan(fovy / 2))."""
    return 2.0 * half_height_m, 2.0 * math.degrees(math.atan2(half_height_m, distance_m))


def _frame_top_view(backend: MujocoBackend, renderer: _Renderer, cam: Any, half_height_m: float) -> None:
    """Set ``fovy`` so that the top view's orthographic frame is ``half_height_m`` tall (half), whatever
    convention the installed MuJoCo uses; the scene's own camera is read back to tell, so an upstream change
    fails here with the numbers rather than as a zoomed picture."""
    got = []
    for fovy in _ortho_fovy_candidates(half_height_m, cam.distance):
        backend.model.vis.global_.fovy = fovy
        mujoco.mjv_updateCamera(backend.model, backend.data, cam, renderer.scene)
        top = float(renderer.scene.camera[0].frustum_top)
        if abs(top - half_height_m) <= 1e-3 * half_height_m:
            return
        got.append(f"fovy {fovy:.4g} gives {top:.4g} m")
    raise SimulationError(
        f"the top view cannot frame the arena with MuJoCo {mujoco.__version__}: it needs an orthographic "
        f"half-height of {half_height_m:.4g} m, but {'; '.join(got)} (did MuJoCo change its orthographic camera?)"
    )


#: Height of the arena's outline box (metres above the floor) that the views keep in frame: the walls' tops.
OUTLINE_HEIGHT_M = 1.0


def arena_outline(arena: Arena, height_m: float = OUTLINE_HEIGHT_M) -> NDArray[np.float64]:
    """The eight corners (8, 3) of the arena's outline box, world frame, metres: its extent from the floor up."""
    x0, y0, x1, y1 = arena.extent
    z0, z1 = arena.floor_z, arena.floor_z + height_m
    return np.array([(x, y, z) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)], dtype=np.float64)


def _frame_perspective_view(backend: MujocoBackend, renderer: _Renderer, cam: Any) -> None:
    """Step the perspective camera back until the arena's outline is inside the frame with a small margin."""
    corners = arena_outline(backend.arena)
    for _ in range(40):
        mujoco.mjv_updateCamera(backend.model, backend.data, cam, renderer.scene)
        px = ViewFrame.of(renderer).pixels(corners)
        margin = 0.02 * np.array([renderer.width, renderer.height])
        if (px >= margin).all() and (px <= np.array([renderer.width, renderer.height]) - margin).all():
            return
        cam.distance *= 1.05


@dataclass(frozen=True)
class ViewFrame:
    """How a rendered view maps world points to its pixels (read from the scene's camera after rendering).

    ``pos``, ``right``, ``up``, ``forward``: the camera's position (metres) and axes in the world frame;
    ``half_height``: the frustum's half-height at the near plane (orthographic: of the whole view), metres.
    """

    width: int
    height: int
    orthographic: bool
    pos: NDArray[np.float64]
    right: NDArray[np.float64]
    up: NDArray[np.float64]
    forward: NDArray[np.float64]
    half_height: float
    near: float
    center: float

    @classmethod
    def of(cls, renderer: _Renderer) -> ViewFrame:
        glcam = renderer.scene.camera[0]
        fwd, up = np.array(glcam.forward, np.float64), np.array(glcam.up, np.float64)
        return cls(
            width=renderer.width,
            height=renderer.height,
            orthographic=bool(glcam.orthographic),
            pos=np.array(glcam.pos, np.float64),
            right=np.cross(fwd, up),
            up=up,
            forward=fwd,
            half_height=float(glcam.frustum_top),
            near=float(glcam.frustum_near),
            center=float(glcam.frustum_center),
        )

    def pixels(self, points_world: NDArray[np.float64]) -> NDArray[np.float64]:
        """Pixel coordinates (n, 2): column u from the left, row v from the top, of world points (n, 3) in m."""
        rel = np.atleast_2d(np.asarray(points_world, np.float64)) - self.pos
        xc, yc, zc = rel @ self.right, rel @ self.up, rel @ self.forward
        if self.orthographic:
            u, v = xc / self.half_height, yc / self.half_height
        else:
            u, v = xc * self.near / (zc * self.half_height), yc * self.near / (zc * self.half_height)
        u = u - self.center / self.half_height
        w, h = self.width, self.height
        return np.column_stack((w / 2 + u * h / 2, h / 2 - v * h / 2))

    def inside(self, points_world: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether each world point (n, 3) falls inside the frame (and, in perspective, in front of the camera)."""
        px = self.pixels(points_world)
        ok = (px[:, 0] >= 0) & (px[:, 0] < self.width) & (px[:, 1] >= 0) & (px[:, 1] < self.height)
        if not self.orthographic:
            ok &= (np.atleast_2d(points_world) - self.pos) @ self.forward > self.near
        return np.asarray(ok)


def _font(size: int) -> Any:
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # pragma: no cover - Pillow without FreeType
        return ImageFont.load_default()


def _annotate(image: _U8, backend: MujocoBackend, frame: ViewFrame, title: str, *, top: bool) -> _U8:
    img = Image.fromarray(image)
    draw = ImageDraw.Draw(img)
    size = max(12, frame.height // 36)
    font = _font(size)
    names = list(backend.arena.positions.values())
    if top:
        # Behind each position (opposite its heading), so that the label does not hide the robot.
        pts = np.array([[p.x - 0.5 * math.cos(p.yaw), p.y - 0.5 * math.sin(p.yaw), 0.0] for p in names])
    else:
        # On top of each position's pole, above the walls.
        pts = np.array([[p.x, p.y, backend.arena.floor_z + _LABEL_HEIGHT_M + 0.08] for p in names])
    px = frame.pixels(pts)
    for p, (u, v) in zip(names, px, strict=True):
        label = p.name
        box = draw.textbbox((u, v), label, font=font, anchor="mm")
        pad = size // 5
        draw.rounded_rectangle(
            (box[0] - pad, box[1] - pad, box[2] + pad, box[3] + pad),
            radius=pad,
            fill=(255, 255, 255),
            outline=(20, 60, 160),
        )
        draw.text((u, v), label, fill=(10, 30, 110), font=font, anchor="mm")
    tfont = _font(int(size * 1.1))
    box = draw.textbbox((10, 8), title, font=tfont)
    draw.rectangle((box[0] - 6, box[1] - 4, box[2] + 6, box[3] + 4), fill=(255, 255, 255))
    draw.text((10, 8), title, fill=(0, 0, 0), font=tfont)
    return np.asarray(img, dtype=np.uint8)


def render_backend(
    backend: MujocoBackend,
    view: View = "top",
    *,
    width: int = 1200,
    height: int = 900,
    robot_at: str | None = None,
    annotate: bool = True,
) -> _U8:
    """An RGB image (height, width, 3) uint8 of the backend's current state.

    ``view`` is ``top`` (orthographic, from above, the whole arena in the frame), ``perspective`` (from the
    south-west corner, above), or ``both`` (side by side, each ``width // 2`` wide). ``robot_at`` names the
    position the robot stands on, drawn in green.

    Raises:
        ConfigError: an unknown view or a size out of range.
        SimulationError: no offscreen OpenGL context, or a top view that cannot frame the arena.
    """
    if view == "both":
        check_int("width", width, 16, 2560)
        left = render_backend(backend, "top", width=width // 2, height=height, robot_at=robot_at, annotate=annotate)
        right = render_backend(
            backend,
            "perspective",
            width=width - width // 2,
            height=height,
            robot_at=robot_at,
            annotate=annotate,
        )
        return np.ascontiguousarray(np.hstack((left, right)))
    return render_view(backend, view, width=width, height=height, robot_at=robot_at, annotate=annotate)[0]


def render_view(
    backend: MujocoBackend,
    view: Literal["top", "perspective"],
    *,
    width: int = 1200,
    height: int = 900,
    robot_at: str | None = None,
    annotate: bool = True,
) -> tuple[_U8, ViewFrame]:
    """One view as :func:`render_backend` draws it, with the :class:`ViewFrame` that maps world points to its
    pixels (what the render tests use to check that the arena and the robot are in the picture).

    Raises:
        ConfigError: an unknown view, or a width or height out of range.
        SimulationError: no offscreen OpenGL context can be opened.
    """
    if view not in ("top", "perspective"):
        raise ConfigError(f"view must be one of {', '.join(VIEWS)}, got {view!r}")
    check_int("width", width, 16, 2560)
    check_int("height", height, 16, 1600)
    backend.pose()  # brings the kinematics up to date
    renderer = _Renderer(backend.model, width, height)
    try:
        cam, half_height = _camera(backend, view, width / height)
        if view == "top":
            _frame_top_view(backend, renderer, cam, half_height)
        else:
            _frame_perspective_view(backend, renderer, cam)
        image = renderer.render(backend.data, cam, _markers(backend, robot_at))
        frame = ViewFrame.of(renderer)
        if annotate:
            a = backend.arena
            where = f", robot at {robot_at}" if robot_at else ""
            title = f"{a.name} arena (seed {a.seed}), {view} view{where}"
            image = _annotate(image, backend, frame, title, top=view == "top")
        return image, frame
    finally:
        renderer.close()


def render_arena(
    arena: Arena | str,
    view: View = "top",
    *,
    seed: int = 0,
    robot_at: PlaceTarget = "1",
    width: int = 1200,
    height: int = 900,
    annotate: bool = True,
) -> _U8:
    """An RGB image (height, width, 3) uint8 of an arena with the robot settled at ``robot_at``.

    Raises:
        ConfigError: an unknown arena, view or position, or a size out of range.
        SimulationError: the robot cannot be placed at ``robot_at``, or no OpenGL context can be opened.
    """
    backend = MujocoBackend(arena, arena_seed=seed, config=SimConfig(), start=robot_at)
    return render_backend(
        backend,
        view,
        width=width,
        height=height,
        robot_at=robot_at if isinstance(robot_at, str) else None,
        annotate=annotate,
    )


def save_png(image: _U8, path: str | Path) -> Path:
    """Write an RGB image as PNG, atomically (:func:`rescuemap.atomic.write_atomic`: an unnamed temporary, then a
    rename).

    Raises:
        ConfigError: ``path`` does not end in ``.png``.
    """
    out = Path(path)
    if out.suffix.lower() != ".png":
        raise ConfigError(f"the output must be a .png file, got {str(out)!r}")
    out.parent.mkdir(parents=True, exist_ok=True)
    picture = Image.fromarray(np.asarray(image, dtype=np.uint8))
    write_atomic(out, lambda f: picture.save(f, format="PNG"))
    return out
