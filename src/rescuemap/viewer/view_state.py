"""What the page is asked to show, and the Python mirror of its two filters.

A :class:`ViewState` is the page's setting: colour scheme, accessibility, the probability filter
``[p_min, p_max]`` (inclusive), the window function (an axis-aligned box in ``world``, metres, that
either keeps only what lies inside, ``box_mode="inside"``, or hides it, ``"outside"``), the camera view,
the layout of two maps and whether the panels are drawn. It travels to the page as URL query parameters
(:meth:`ViewState.to_query`), so a snapshot and a person's browser show the same thing.

:func:`visible_mask` is the rule the page applies to each point, written the same way (float32 values of
the wire form, compared in double precision, all bounds inclusive), so counts computed here equal the page's.
"""

from __future__ import annotations

from dataclasses import dataclass
from urllib.parse import urlencode

import numpy as np
from numpy.typing import NDArray

from rescuemap.checks import check_choice, check_finite, check_range
from rescuemap.errors import ConfigError
from rescuemap.viewer.colours import SCHEMES
from rescuemap.viewer.layers import MapLayer, decimation_indices

__all__ = ["BOX_MODES", "LAYOUTS", "VIEWS", "ViewState", "visible_mask", "window_detail"]

#: Named camera views: an isometric view from +x +y above, straight down, from -x (front), from +y (side).
VIEWS = ("iso", "top", "front", "side")
LAYOUTS = ("overlay", "beside")
BOX_MODES = ("inside", "outside")


@dataclass(frozen=True)
class ViewState:
    """A setting of the page; ``box`` is ``(x_min, x_max, y_min, y_max, z_min, z_max)`` metres or ``None``.

    Raises:
        ConfigError: a name is not one of its choices, ``p_min`` or ``p_max`` is outside [0, 1] or
            ``p_min > p_max``, or ``box`` is not six finite numbers with each minimum <= its maximum.
    """

    scheme: str = "four"
    accessible: bool = False
    p_min: float = 0.0
    p_max: float = 1.0
    box: tuple[float, float, float, float, float, float] | None = None
    box_mode: str = "inside"
    view: str = "iso"
    layout: str = "overlay"
    panels: bool = True

    def __post_init__(self) -> None:
        check_choice("scheme", self.scheme, SCHEMES)
        check_choice("view", self.view, VIEWS)
        check_choice("layout", self.layout, LAYOUTS)
        check_choice("box_mode", self.box_mode, BOX_MODES)
        lo = check_range("p_min", self.p_min, 0.0, 1.0)
        hi = check_range("p_max", self.p_max, 0.0, 1.0)
        if lo > hi:
            raise ConfigError(f"p_min ({lo}) must not exceed p_max ({hi})")
        object.__setattr__(self, "p_min", lo)
        object.__setattr__(self, "p_max", hi)
        if self.box is not None:
            if len(self.box) != 6:
                raise ConfigError(f"box must have 6 numbers (x_min x_max y_min y_max z_min z_max), got {self.box!r}")
            b = tuple(check_finite(f"box[{i}]", v) for i, v in enumerate(self.box))
            for axis, (a, c) in zip("xyz", (b[0:2], b[2:4], b[4:6]), strict=True):
                if a > c:
                    raise ConfigError(f"box {axis}_min ({a}) must not exceed {axis}_max ({c})")
            object.__setattr__(self, "box", b)

    def to_query(self) -> str:
        """URL query string (without ``?``) that sets the page to this state."""
        q: dict[str, str] = {
            "scheme": self.scheme,
            "accessible": "1" if self.accessible else "0",
            "pmin": repr(self.p_min),
            "pmax": repr(self.p_max),
            "view": self.view,
            "layout": self.layout,
            "panels": "1" if self.panels else "0",
        }
        if self.box is not None:
            q["box"] = ",".join(repr(v) for v in self.box)
            q["boxmode"] = self.box_mode
        return urlencode(q)


def visible_mask(
    positions: NDArray[np.float32], probabilities: NDArray[np.float32], state: ViewState
) -> NDArray[np.bool_]:
    """Which of the sent points (m,) the page draws: positions (m, 3) float32 metres in ``world``, P (m,)."""
    p = np.asarray(probabilities, dtype=np.float32).astype(np.float64)
    keep = (p >= state.p_min) & (p <= state.p_max)
    if state.box is not None:
        x = np.asarray(positions, dtype=np.float32).astype(np.float64)
        b = state.box
        inside = (
            (x[:, 0] >= b[0])
            & (x[:, 0] <= b[1])
            & (x[:, 1] >= b[2])
            & (x[:, 1] <= b[3])
            & (x[:, 2] >= b[4])
            & (x[:, 2] <= b[5])
        )
        keep &= inside if state.box_mode == "inside" else ~inside
    return keep


def window_detail(
    layer: MapLayer,
    box: tuple[float, float, float, float, float, float],
    box_mode: str,
    budget: int,
    positions32: NDArray[np.float32] | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.float32], int]:
    """The voxels of the whole map that the window keeps, decimated under ``budget`` by the same rule.

    What the page fetches when a decimated map is cut by the window: positions (m, 3) float32 metres in
    ``world``, P (m,) float32, and the number of voxels the window keeps before decimation. ``positions32``:
    the layer's centres as float32, if the caller keeps them (the server does).

    Raises:
        ConfigError: ``box`` or ``box_mode`` is not valid for :class:`ViewState`, or ``budget`` is not an
            integer within [1, 2**32 - 1].
    """
    state = ViewState(box=box, box_mode=box_mode)
    pos = layer.centers.astype(np.float32) if positions32 is None else positions32
    prob = layer.probabilities.astype(np.float32)
    selected = np.flatnonzero(visible_mask(pos, prob, state))
    keep = selected[decimation_indices(int(selected.size), budget)]
    return pos[keep], prob[keep], int(selected.size)
