"""The viewer's colour schemes: the thesis's four colours and grey scale, each with an accessible variant.

The thesis's band edges and colours are lost; these are **project defaults**. Python is the single source of
truth: :func:`schemes_json` is sent to the page, whose shader reads the same tables, and the browser tests
check the drawn pixels against :func:`colour_of`.

Four-colour bands on ``P(occupied)`` (lower edge inclusive, the last band includes 1):

====================  ===============  ==================  ==========================
band                  range            standard            accessible (viridis 0.25-1)
====================  ===============  ==================  ==========================
probably free         [0, 0.25)        blue   (0, 90, 255)   (59, 82, 139)
leaning free          [0.25, 0.5)      green  (0, 176, 80)   (33, 145, 140)
leaning occupied      [0.5, 0.75)      yellow (255, 204, 0)  (94, 201, 98)
probably occupied     [0.75, 1]        red    (230, 0, 0)    (253, 231, 37)
====================  ===============  ==================  ==========================

Grey scale: level ``round(48 + 207 * P)`` on all three channels (free dark, occupied white; never pure
black, so free voxels stay visible on the dark background).

Accessibility mode (our reading of the thesis's switch: the map must be readable without colour vision):
the four colours become four samples of viridis, whose lightness rises with the band, so they are told apart
by people with any colour-vision deficiency and even in grey; points are drawn
:data:`ACCESSIBLE_SIZE_FACTOR` times larger; and the shape carries the free/occupied split: voxels with
``P < 0.5`` are round, voxels with ``P >= 0.5`` square.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_choice

__all__ = [
    "ACCESSIBLE_SIZE_FACTOR",
    "BACKGROUND",
    "BAND_EDGES",
    "BAND_NAMES",
    "FOUR_ACCESSIBLE",
    "FOUR_STANDARD",
    "GREY_OFFSET",
    "GREY_SPAN",
    "SCHEMES",
    "band_of",
    "colour_of",
    "schemes_json",
]

SCHEMES = ("four", "grey")
#: Upper edges of the first three bands (lower edge inclusive).
BAND_EDGES = (0.25, 0.5, 0.75)
BAND_NAMES = ("probably free", "leaning free", "leaning occupied", "probably occupied")
FOUR_STANDARD = ((0, 90, 255), (0, 176, 80), (255, 204, 0), (230, 0, 0))
FOUR_ACCESSIBLE = ((59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37))
GREY_OFFSET = 48
GREY_SPAN = 207
ACCESSIBLE_SIZE_FACTOR = 1.5
#: Page background (sRGB), not on any scheme's ramp.
BACKGROUND = (27, 34, 51)


def band_of(p: ArrayLike) -> NDArray[np.int64]:
    """Band index 0..3 (n,) of probabilities ``p`` (n,), compared in float32 as the page's shader does."""
    q = np.asarray(p, dtype=np.float32).astype(np.float64).reshape(-1)
    return np.searchsorted(np.asarray(BAND_EDGES), q, side="right").astype(np.int64)


def colour_of(p: ArrayLike, scheme: str = "four", *, accessible: bool = False) -> NDArray[np.uint8]:
    """sRGB colours (n, 3) uint8 that the page draws for probabilities ``p`` (n,) under ``scheme``.

    Raises:
        ConfigError: ``scheme`` is not one of :data:`SCHEMES`.
    """
    check_choice("scheme", scheme, SCHEMES)
    q = np.asarray(p, dtype=np.float32).astype(np.float64).reshape(-1)
    if scheme == "grey":
        level = np.round(GREY_OFFSET + GREY_SPAN * q).astype(np.uint8)
        return np.repeat(level[:, None], 3, axis=1)
    table = np.asarray(FOUR_ACCESSIBLE if accessible else FOUR_STANDARD, dtype=np.uint8)
    return table[band_of(q)]


def schemes_json() -> dict[str, Any]:
    """The tables the page's shader and legend use."""
    return {
        "band_edges": list(BAND_EDGES),
        "band_names": list(BAND_NAMES),
        "four_standard": [list(c) for c in FOUR_STANDARD],
        "four_accessible": [list(c) for c in FOUR_ACCESSIBLE],
        "grey_offset": GREY_OFFSET,
        "grey_span": GREY_SPAN,
        "accessible_size_factor": ACCESSIBLE_SIZE_FACTOR,
        "background": list(BACKGROUND),
    }
