"""``snapshot``: render maps with the viewer's own page in headless Chromium and save a PNG."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from rescuemap.atomic import write_bytes_atomic
from rescuemap.errors import ConfigError
from rescuemap.viewer.browser import headless_page, wait_until_ready
from rescuemap.viewer.layers import DEFAULT_POINT_BUDGET, MapLayer, MapLike, layer_from_map, load_layer
from rescuemap.viewer.overlays import KINDS, AnalysisOverlay
from rescuemap.viewer.server import ViewerServer
from rescuemap.viewer.view_state import ViewState

__all__ = ["as_layers", "snapshot"]


def as_layers(maps: Sequence[MapLayer | MapLike | str | os.PathLike[str]]) -> list[MapLayer]:
    """Layers of ``maps``: layers as they are, map objects through :func:`layer_from_map`, paths loaded.

    Raises:
        MapFormatError: a path is not a readable map file.
        ConfigError: a map's ``robot_positions`` metadata is not a list of valid positions.
        ArrayError: a map's centres or probabilities are not valid for a layer.
    """
    out: list[MapLayer] = []
    for i, m in enumerate(maps):
        if isinstance(m, MapLayer):
            out.append(m)
        elif isinstance(m, str | os.PathLike):
            out.append(load_layer(m))
        else:
            out.append(layer_from_map(m, name=f"map{i + 1}"))
    return out


def snapshot(
    maps: MapLayer | MapLike | str | os.PathLike[str] | Sequence[MapLayer | MapLike | str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    view: str = "iso",
    width: int = 1280,
    height: int = 800,
    state: ViewState | None = None,
    panels: bool = False,
    budget: int = DEFAULT_POINT_BUDGET,
    timeout_s: float = 120.0,
    analysis: AnalysisOverlay | None = None,
    overlays: Sequence[str] = (*KINDS, "voids"),
) -> Path:
    """Render one or two maps exactly as ``rescuemap view`` shows them and write a PNG; returns its path.

    ``maps``: a map file path (``.npz``), a loaded map (``rescuemap.mapping.voxelmap.VoxelMap``), a
    :class:`~rescuemap.viewer.layers.MapLayer`, or a list of one or two of these (two are drawn over each
    other, or side by side with ``state=ViewState(layout="beside")``). ``view``: ``iso``, ``top``, ``front``
    (from -x) or ``side`` (from +y). ``width`` x ``height``: the image in pixels. ``state``: colour scheme,
    accessibility, probability filter, window cut and layout (its ``view`` and ``panels`` are replaced by
    the arguments). ``panels``: also draw the control and state panels (the legend is always drawn).
    ``analysis``: an analysis drawn over the maps, with its layers named in ``overlays`` (``map2d``,
    ``traversability``, ``voids``; all by default) switched on. The page is served on an ephemeral port of
    127.0.0.1 for the time of the call. The PNG is written atomically.

    Raises:
        ConfigError: ``out`` is not a ``.png`` file in an existing folder, an argument is out of range, there
            are more than two maps, an overlay is unknown, Chromium or Playwright is missing, or the page failed
            to load.
        MapFormatError: a map file is missing or unreadable.
        ArrayError: a map's centres or probabilities are not valid for a layer.
    """
    if isinstance(maps, MapLayer | str | os.PathLike) or not isinstance(maps, Sequence):
        items: Sequence[MapLayer | MapLike | str | os.PathLike[str]] = [maps]
    else:
        items = maps
    target = Path(out)
    if target.suffix.lower() != ".png":
        raise ConfigError(f"snapshot output must be a .png file, got {str(target)!r}")
    if not target.parent.is_dir():
        raise ConfigError(f"snapshot output folder {str(target.parent)!r} does not exist")
    layers = as_layers(items)
    settings = replace(state or ViewState(), view=view, panels=panels)
    unknown = sorted(set(overlays) - {*KINDS, "voids"})
    if unknown:
        raise ConfigError(f"unknown overlay {', '.join(unknown)}; known: {', '.join((*KINDS, 'voids'))}")
    query = settings.to_query() + (f"&overlays={','.join(overlays)}" if analysis is not None else "")
    with ViewerServer(layers, budget=budget, analysis=analysis) as server, headless_page(width, height) as page:
        page.goto(f"{server.url}?{query}", timeout=timeout_s * 1000)
        wait_until_ready(page, timeout_s)
        png: bytes = page.screenshot(type="png", full_page=False)
    write_bytes_atomic(target, png)
    return target
