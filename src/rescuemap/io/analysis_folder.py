"""The folder ``rescuemap analyze`` writes, and reads back for the viewer (:func:`write_analysis_folder`,
:func:`read_analysis_folder`).

Files, by name (:data:`FILES`): ``map.yaml`` with ``map.pgm`` (or ``map.png`` in scale mode), the 2D map for
nav2 (:mod:`rescuemap.io.nav2`); ``costmap.yaml`` with ``costmap.png``, the nav2 costmap of where the robot can
drive (scale mode); ``terrain.npz``, the 2.5D layer with the obstacles, cost and traversable mask
(:meth:`~rescuemap.analysis.traversability.Traversability.save`); ``voids.json``
(:func:`~rescuemap.analysis.voids.write_voids`); the figures ``traversability.png`` and ``voids.png``; and
``analysis.json``, a summary: the map, every parameter, the counts of columns and voids, and these names. Each
file is written atomically; the summary comes last.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rescuemap.analysis.analyze import MapAnalysis
from rescuemap.analysis.projection import Grid2D
from rescuemap.analysis.traversability import Traversability
from rescuemap.analysis.voids import Void, read_voids, write_voids
from rescuemap.atomic import write_text_atomic
from rescuemap.errors import ConfigError, MapFormatError

from .nav2 import read_nav2, write_nav2

__all__ = ["FILES", "AnalysisFolder", "read_analysis_folder", "write_analysis_folder"]

#: The folder's files by role.
FILES = {
    "map": "map.yaml",
    "costmap": "costmap.yaml",
    "terrain": "terrain.npz",
    "voids": "voids.json",
    "traversability_figure": "traversability.png",
    "voids_figure": "voids.png",
    "summary": "analysis.json",
}


@dataclass(frozen=True, eq=False)
class AnalysisFolder:
    """What an analysis folder holds, read back (the figures are not read)."""

    grid: Grid2D
    costmap: Grid2D
    traversability: Traversability
    voids: tuple[Void, ...]
    summary: dict[str, Any]


def write_analysis_folder(
    folder: str | os.PathLike[str], analysis: MapAnalysis, *, mode: str = "trinary", source: str = "", title: str = ""
) -> dict[str, Path]:
    """Write every file of :data:`FILES` for ``analysis`` into ``folder``; the 2D map in ``mode``. ``source``
    names the map in the summary; ``title`` heads the figures. Returns the paths by role.

    Raises:
        ConfigError: ``mode`` is not ``trinary`` or ``scale``, or ``folder`` is an existing file.
    """
    from rescuemap.analysis.figures import traversability_figure, voids_figure

    out = Path(folder)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} is a file: the analysis is written into a folder")
    out.mkdir(parents=True, exist_ok=True)
    files = write_nav2(out, analysis.grid, mode=mode, name="map")
    cost = write_nav2(out, analysis.traversability.costmap(), mode="scale", name="costmap")
    trav = analysis.traversability.save(out / FILES["terrain"])
    voids = write_voids(out / FILES["voids"], analysis.voids, map=source, **analysis.parameters)
    fig_t = traversability_figure(analysis, out / FILES["traversability_figure"], title=title)
    fig_v = voids_figure(analysis, out / FILES["voids_figure"], title=title)
    paths = {
        "map": files.yaml,
        "map_image": files.image,
        "costmap": cost.yaml,
        "costmap_image": cost.image,
        "terrain": trav,
        "voids": voids,
        "traversability_figure": fig_t,
        "voids_figure": fig_v,
    }
    summary = {
        "map": source,
        "parameters": analysis.parameters,
        "columns": analysis.traversability.counts(),
        "voids": len(analysis.voids),
        "void_volume_m3": sum(v.volume_m3 for v in analysis.voids),
        "files": {k: p.name for k, p in paths.items()},
    }
    paths["summary"] = out / FILES["summary"]
    write_text_atomic(paths["summary"], json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return paths


def read_analysis_folder(folder: str | os.PathLike[str]) -> AnalysisFolder:
    """The 2D map, costmap, terrain and voids of a folder written by :func:`write_analysis_folder`.

    Raises:
        MapFormatError: ``folder`` is not a folder, or one of its files is missing or unreadable (the message
            names it).
    """
    p = Path(folder)
    if not p.is_dir():
        raise MapFormatError(f"{p}: no such analysis folder (write one with rescuemap analyze MAP --out {p})")
    try:
        summary = json.loads((p / FILES["summary"]).read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise MapFormatError(f"{p}: not an analysis folder (no {FILES['summary']})") from err
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise MapFormatError(f"{p / FILES['summary']}: unreadable ({type(err).__name__}: {err})") from err
    if not isinstance(summary, dict):
        raise MapFormatError(f"{p / FILES['summary']}: not an analysis summary")
    voids, _ = read_voids(p / FILES["voids"])
    return AnalysisFolder(
        grid=read_nav2(p / FILES["map"]),
        costmap=read_nav2(p / FILES["costmap"]),
        traversability=Traversability.load(p / FILES["terrain"]),
        voids=voids,
        summary=summary,
    )
