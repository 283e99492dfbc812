"""The map viewer: a web page (three.js, shipped with the package) served from Python, and headless snapshots.

Start with :class:`ViewerServer` (``rescuemap view``) or :func:`snapshot` (``rescuemap snapshot``); the page's
colour schemes are in :mod:`rescuemap.viewer.colours`, its filters mirrored in
:mod:`rescuemap.viewer.view_state`, the point budget and wire form in :mod:`rescuemap.viewer.layers`.
"""

from __future__ import annotations

from rescuemap.viewer.colours import colour_of
from rescuemap.viewer.layers import DEFAULT_POINT_BUDGET, MapLayer, RobotPosition, layer_from_map, load_layer
from rescuemap.viewer.server import ViewerServer
from rescuemap.viewer.snapshot import snapshot
from rescuemap.viewer.view_state import ViewState, visible_mask

__all__ = [
    "DEFAULT_POINT_BUDGET",
    "MapLayer",
    "RobotPosition",
    "ViewState",
    "ViewerServer",
    "colour_of",
    "layer_from_map",
    "load_layer",
    "snapshot",
    "visible_mask",
]
