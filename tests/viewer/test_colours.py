"""Colour schemes: the band edges, the colours of known probabilities, and what makes accessibility hold."""

from __future__ import annotations

import numpy as np
import pytest

from rescuemap.errors import ConfigError
from rescuemap.viewer.colours import (
    FOUR_ACCESSIBLE,
    FOUR_STANDARD,
    band_of,
    colour_of,
    schemes_json,
)


def test_band_edges_lower_inclusive() -> None:
    p = [0.0, 0.2499, 0.25, 0.4999, 0.5, 0.7499, 0.75, 1.0]
    np.testing.assert_array_equal(band_of(p), [0, 0, 1, 1, 2, 2, 3, 3])


def test_four_colour_of_known_values() -> None:
    got = colour_of([0.1, 0.3, 0.6, 0.9], "four")
    np.testing.assert_array_equal(got, [[0, 90, 255], [0, 176, 80], [255, 204, 0], [230, 0, 0]])
    acc = colour_of([0.1, 0.3, 0.6, 0.9], "four", accessible=True)
    np.testing.assert_array_equal(acc, np.array(FOUR_ACCESSIBLE))


def test_grey_ramp() -> None:
    got = colour_of([0.0, 0.5, 1.0], "grey")
    np.testing.assert_array_equal(got[:, 0], [48, 152, 255])
    assert np.all(got[:, 0] == got[:, 1])
    assert np.all(got[:, 1] == got[:, 2])
    np.testing.assert_array_equal(colour_of([0.3], "grey", accessible=True), colour_of([0.3], "grey"))


def _luminance(rgb: tuple[int, int, int]) -> float:
    """WCAG relative luminance of an sRGB colour."""
    c = np.asarray(rgb, dtype=np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return float(lin @ np.array([0.2126, 0.7152, 0.0722]))


def test_accessible_palette_is_ordered_by_lightness() -> None:
    """Told apart without colour vision: each band lighter than the last, contrast >= 1.4 to the next."""
    lum = [_luminance(c) for c in FOUR_ACCESSIBLE]
    ratios = [(lum[i + 1] + 0.05) / (lum[i] + 0.05) for i in range(3)]
    assert all(r >= 1.4 for r in ratios), ratios
    # the standard palette is not (its green and red are close in lightness): hence the switch
    std = [_luminance(c) for c in FOUR_STANDARD]
    assert not all(std[i + 1] > std[i] for i in range(3))


def test_scheme_errors_and_json() -> None:
    with pytest.raises(ConfigError, match="scheme must be one of four, grey; got 'rainbow'"):
        colour_of([0.5], "rainbow")
    j = schemes_json()
    assert j["band_edges"] == [0.25, 0.5, 0.75]
    assert j["four_standard"][3] == [230, 0, 0]
