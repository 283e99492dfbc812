"""nav2's map format: a YAML file beside an image, exactly as ``nav2_map_server`` reads them (``map_io.cpp``),
and the same grid as a ``nav_msgs/OccupancyGrid`` message.

**The YAML** (written by hand, no YAML library: it is seven keys, in this order): ``image`` (the image's file
name, beside the YAML), ``mode`` (``trinary`` or ``scale``), ``resolution`` (metres per pixel), ``origin``
``[x, y, yaw]`` (metres, radians: the lower-left corner of the lower-left pixel in ``world``; yaw 0),
``negate: 0``, ``occupied_thresh``, ``free_thresh``.

**How nav2 reads a pixel**: its shade ``s`` is the mean of its colour channels over 255 and ``p = 1 - s``
(``negate: 0``), i.e. ``p = (255 - value) / 255``; the image's top row is the grid's last (highest y).

* ``trinary``: ``p > occupied_thresh`` is occupied (100), ``p < free_thresh`` free (0), anything else unknown
  (-1). Pixels are written as nav2's map_saver writes them: 0 occupied, 254 free, 205 unknown, in an 8-bit
  PGM (``map.pgm``). The thresholds are 0.65 and **0.196**, the fixed pair map_saver writes for trinary maps
  since ros-navigation/navigation2#5278: 205 gives ``p = 0.196``, so with the ``free_thresh`` of 0.25 that older
  nav2 releases wrote, their own unknown pixels read back as free (slam_toolbox#587).
* ``scale``: a transparent pixel is unknown; otherwise ``p > occupied_thresh`` gives 100, ``p < free_thresh``
  0, and anything between ``rint((p - free) / (occupied - free) * 100)``. Thresholds 0.65 and 0.25. A PGM holds
  no transparency, so scale maps are grey-and-alpha PNGs (``map.png``; map_saver's own choice for scale mode),
  and each value v is written as the grey nav2 reads back as v (:func:`pixel_of`; tested for all 101 values).

A grid (:class:`~rescuemap.analysis.projection.Grid2D`) holds OccupancyGrid values: -1 unknown, 0 to 100. A
trinary write turns a value into a pixel as map_saver does (below 0: unknown; up to 25: free; 65 and above:
occupied; between: unknown). :func:`read_nav2` applies nav2's reading rules and gives the grid nav2 would publish.
Both files are written atomically, the image first: the YAML, which makes the pair a map, comes last.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap.analysis.projection import MODES, UNKNOWN_CELL, Grid2D
from rescuemap.atomic import write_atomic, write_text_atomic
from rescuemap.checks import check_choice
from rescuemap.errors import ArrayError, ConfigError, MapFormatError

__all__ = [
    "OCCUPANCY_GRID_TYPE",
    "THRESHOLDS",
    "Nav2Files",
    "nav2_value",
    "occupancy_grid_message",
    "pixel_of",
    "read_nav2",
    "write_nav2",
]

OCCUPANCY_GRID_TYPE = "nav_msgs/msg/OccupancyGrid"
#: (occupied_thresh, free_thresh) written for each mode (module docstring).
THRESHOLDS = {"trinary": (0.65, 0.196), "scale": (0.65, 0.25)}
#: The pixels of a trinary map, as nav2's map_saver writes them.
OCCUPIED_PIXEL, FREE_PIXEL, UNKNOWN_PIXEL = 0, 254, 205
#: map_saver's thresholds for turning a value into a trinary pixel (its defaults 0.25 and 0.65, in percent).
_SAVE_FREE, _SAVE_OCCUPIED = 25, 65
_KEYS = ("image", "mode", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")


@dataclass(frozen=True)
class Nav2Files:
    """The two files of a nav2 map."""

    yaml: Path
    image: Path


def nav2_value(grey: NDArray[Any], alpha: NDArray[Any] | None, mode: str, occupied: float, free: float,
               negate: bool = False) -> NDArray[np.int8]:  # fmt: skip
    """The OccupancyGrid values (same shape, int8) nav2 gives pixels of ``grey`` (0-255) and ``alpha``
    (0-255, or None for an opaque image) in ``mode`` with the thresholds ``occupied`` and ``free``."""
    g = np.asarray(grey, dtype=np.float64)
    if mode == "trinary" and alpha is not None:
        # As map_io: in trinary mode, alpha is averaged in with the (equal) colour channels.
        shade = (3.0 * g + np.asarray(alpha, dtype=np.float64)) / 4.0 / 255.0
    else:
        shade = g / 255.0
    p = shade if negate else 1.0 - shade
    out = np.full(g.shape, UNKNOWN_CELL, dtype=np.int8)
    if mode == "trinary":
        out[p > occupied] = 100
        out[p < free] = 0
    else:
        mid = np.rint((p - free) / (occupied - free) * 100.0)
        out[:] = np.where(p > occupied, 100, np.where(p < free, 0, mid)).astype(np.int8)
        if alpha is not None:
            out[np.asarray(alpha) != 255] = UNKNOWN_CELL
    return out


def pixel_of(values: NDArray[Any], mode: str) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
    """The grey (and, for ``scale``, alpha) pixels (same shape, uint8) that nav2 reads as ``values`` (-1 to 100;
    for ``trinary`` turned to three values as map_saver does, module docstring)."""
    v = np.asarray(values, dtype=np.int64)
    if mode == "trinary":
        grey = np.full(v.shape, UNKNOWN_PIXEL, dtype=np.uint8)
        grey[(v >= 0) & (v <= _SAVE_FREE)] = FREE_PIXEL
        grey[v >= _SAVE_OCCUPIED] = OCCUPIED_PIXEL
        return grey, None
    occupied, free = THRESHOLDS["scale"]
    p = np.where(v >= 100, 1.0, np.where(v <= 0, 0.0, free + (occupied - free) * v / 100.0))
    grey = np.rint(255.0 * (1.0 - p)).astype(np.uint8)
    alpha = np.where(v < 0, 0, 255).astype(np.uint8)
    grey[v < 0] = 128
    return grey, alpha


def write_nav2(folder: str | os.PathLike[str], grid: Grid2D, *, mode: str = "trinary", name: str = "map") -> Nav2Files:
    """Write ``grid`` as ``FOLDER/NAME.yaml`` and its image (``NAME.pgm`` for trinary, ``NAME.png`` for scale).

    Raises:
        ConfigError: ``mode`` is not ``trinary`` or ``scale``, or ``folder`` is an existing file.
        ArrayError: ``name`` is not a plain file name (no folder, no spaces or quotes).
    """
    from PIL import Image

    mode = check_choice("mode", mode, MODES)
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or name.startswith("."):
        raise ArrayError(f"map name {name!r} must be a plain file name (letters, digits, '_', '-', '.')")
    out = Path(folder)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} is a file: a nav2 map is written into a folder")
    image = out / f"{name}.{'pgm' if mode == 'trinary' else 'png'}"
    grey, alpha = pixel_of(grid.data[::-1], mode)  # the image's top row is the grid's highest y
    if alpha is None:
        picture, fmt = Image.fromarray(np.ascontiguousarray(grey), mode="L"), "PPM"
    else:
        picture, fmt = Image.fromarray(np.ascontiguousarray(np.stack([grey, alpha], axis=-1)), mode="LA"), "PNG"
    write_atomic(image, lambda f: picture.save(f, format=fmt))
    occupied, free = THRESHOLDS[mode]
    x0, y0 = grid.origin_xy_m
    text = (
        f"image: {image.name}\n"
        f"mode: {mode}\n"
        f"resolution: {float(grid.resolution_m)!r}\n"
        f"origin: [{float(x0)!r}, {float(y0)!r}, 0.0]\n"
        "negate: 0\n"
        f"occupied_thresh: {occupied}\n"
        f"free_thresh: {free}\n"
    )
    yaml = out / f"{name}.yaml"
    write_text_atomic(yaml, text)
    return Nav2Files(yaml, image)


def _parse_yaml(path: Path) -> dict[str, str]:
    """The ``key: value`` lines of a nav2 map YAML (comments and blank lines skipped)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError as err:
        raise MapFormatError(f"{path}: no such map YAML") from err
    except (OSError, UnicodeDecodeError) as err:
        raise MapFormatError(f"{path}: cannot read the map YAML ({err})") from err
    out: dict[str, str] = {}
    for n, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        key, sep, value = text.partition(":")
        if not sep or not key.strip():
            raise MapFormatError(f"{path}:{n}: expected 'key: value', got {line!r}")
        out[key.strip()] = value.strip().strip("'\"")
    return out


def read_nav2(yaml_path: str | os.PathLike[str]) -> Grid2D:
    """The grid nav2's map_server publishes for the map of ``yaml_path`` (its reading rules, module docstring).

    Raises:
        MapFormatError: the YAML lacks a key nav2 needs or holds a bad value, or the image is missing or
            unreadable; the message names the file.
    """
    from PIL import Image

    path = Path(yaml_path)
    doc = _parse_yaml(path)
    missing = [k for k in ("image", "resolution", "origin", "occupied_thresh", "free_thresh") if k not in doc]
    if missing:
        raise MapFormatError(f"{path}: the map YAML lacks {', '.join(missing)}")
    try:
        resolution = float(doc["resolution"])
        origin = [float(v) for v in doc["origin"].strip("[]").split(",")]
        occupied = float(doc["occupied_thresh"])
        free = float(doc["free_thresh"])
        negate = doc.get("negate", "0").lower() in ("1", "true")
    except ValueError as err:
        raise MapFormatError(f"{path}: bad number in the map YAML ({err})") from err
    mode = doc.get("mode", "trinary")
    if mode not in MODES:
        raise MapFormatError(f"{path}: mode {mode!r} is not one of {', '.join(MODES)}")
    if len(origin) != 3:
        raise MapFormatError(f"{path}: origin must have 3 elements (x, y, yaw), got {len(origin)}")
    if not resolution > 0:
        raise MapFormatError(f"{path}: resolution must be > 0, got {resolution}")
    image = Path(doc["image"]) if Path(doc["image"]).is_absolute() else path.parent / doc["image"]
    try:
        with Image.open(image) as img:
            bands = img.getbands()
            rgba = np.asarray(img.convert("RGBA"))
    except FileNotFoundError as err:
        raise MapFormatError(f"{path}: its image {image.name} does not exist") from err
    except OSError as err:
        raise MapFormatError(f"{path}: cannot read its image {image.name} ({err})") from err
    grey = rgba[..., :3].astype(np.float64).mean(axis=-1)
    alpha = rgba[..., 3] if "A" in bands else None
    values = nav2_value(grey, alpha, mode, occupied, free, negate)
    try:
        return Grid2D(values[::-1], resolution, (origin[0], origin[1]))
    except ArrayError as err:  # pragma: no cover - nav2_value gives valid values
        raise MapFormatError(f"{path}: {err}") from err


def occupancy_grid_message(types: Any, grid: Grid2D, header: Any) -> Any:
    """A ``nav_msgs/msg/OccupancyGrid`` of ``grid`` (row 0 first, as the message orders its data) from the
    typestore's ``types`` and a ``std_msgs/Header``; the map loaded at the header's stamp, origin at z = 0."""
    pose = types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=float(grid.origin_xy_m[0]), y=float(grid.origin_xy_m[1]), z=0.0),
        orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    info = types["nav_msgs/msg/MapMetaData"](
        map_load_time=header.stamp, resolution=float(grid.resolution_m), width=grid.width, height=grid.height,
        origin=pose,
    )  # fmt: skip
    return types[OCCUPANCY_GRID_TYPE](header=header, info=info, data=np.ascontiguousarray(grid.data.reshape(-1)))
