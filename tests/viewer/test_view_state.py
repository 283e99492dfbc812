"""ViewState validation, its URL form, and the Python mirror of the page's filters."""

from __future__ import annotations

from urllib.parse import parse_qs

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ConfigError
from rescuemap.viewer.layers import MapLayer
from rescuemap.viewer.view_state import ViewState, visible_mask, window_detail


def test_validation_messages() -> None:
    with pytest.raises(ConfigError, match="p_min must be within"):
        ViewState(p_min=-0.1)
    with pytest.raises(ConfigError, match=r"p_min \(0.8\) must not exceed p_max \(0.2\)"):
        ViewState(p_min=0.8, p_max=0.2)
    with pytest.raises(ConfigError, match="box must have 6 numbers"):
        ViewState(box=(0, 1, 0, 1))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"box y_min \(2.0\) must not exceed y_max \(1.0\)"):
        ViewState(box=(0, 1, 2, 1, 0, 1))
    with pytest.raises(ConfigError, match=r"box\[5\] must be finite"):
        ViewState(box=(0, 1, 0, 1, 0, float("nan")))
    with pytest.raises(ConfigError, match="view must be one of iso, top, front, side"):
        ViewState(view="diagonal")
    with pytest.raises(ConfigError, match="box_mode must be one of inside, outside"):
        ViewState(box_mode="around")
    with pytest.raises(ConfigError, match="layout must be one of overlay, beside"):
        ViewState(layout="stacked")


def test_query_string() -> None:
    q = parse_qs(ViewState("grey", True, 0.25, 0.75, (0, 1, 0, 2, 0, 3), "outside", "top").to_query())
    assert q["scheme"] == ["grey"]
    assert q["accessible"] == ["1"]
    assert q["pmin"] == ["0.25"]
    assert q["pmax"] == ["0.75"]
    assert q["box"] == ["0.0,1.0,0.0,2.0,0.0,3.0"]
    assert q["boxmode"] == ["outside"]
    assert q["view"] == ["top"]
    assert q["panels"] == ["1"]
    assert "box" not in parse_qs(ViewState().to_query())


def test_visible_mask_known_counts() -> None:
    """A 10 x 10 x 10 grid of unit cubes with P = x / 10: counts follow from the geometry."""
    i, j, k = np.meshgrid(np.arange(10), np.arange(10), np.arange(10), indexing="ij")
    pos = np.stack([i, j, k], axis=-1).reshape(-1, 3).astype(np.float32) + 0.5
    p = ((pos[:, 0] - 0.5) / 10).astype(np.float32)  # 0.0 .. 0.9, float32 as the page has them
    assert visible_mask(pos, p, ViewState()).sum() == 1000
    # float32(0.3) > 0.3 and float32(0.6) > 0.6: x = 3, 4, 5 pass [0.3, 0.6], x = 6 does not
    assert visible_mask(pos, p, ViewState(p_min=0.3, p_max=0.6)).sum() == 300
    box = (0, 5, 0, 5, 0, 5)
    assert visible_mask(pos, p, ViewState(box=box)).sum() == 125
    assert visible_mask(pos, p, ViewState(box=box, box_mode="outside")).sum() == 875
    both = ViewState(p_min=0.3, p_max=1.0, box=box)
    assert visible_mask(pos, p, both).sum() == 2 * 25  # x in {3, 4} inside the box


def test_bounds_compare_float32_values_in_double() -> None:
    """As the page does: float32(0.3) = 0.30000001192... is >= 0.3, and float32(0.7) < 0.7."""
    p = np.array([0.3, 0.7], dtype=np.float32)
    pos = np.zeros((2, 3), dtype=np.float32)
    np.testing.assert_array_equal(visible_mask(pos, p, ViewState(p_min=0.0, p_max=0.3)), [False, False])
    np.testing.assert_array_equal(visible_mask(pos, p, ViewState(p_min=0.3, p_max=0.7)), [True, True])
    np.testing.assert_array_equal(visible_mask(pos, p, ViewState(p_min=0.7, p_max=1.0)), [False, False])


@settings(max_examples=50, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    lo=st.floats(0, 1),
    width=st.floats(0, 1),
    corner=st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2)),
    size=st.floats(0, 3),
)
def test_inside_and_outside_partition_the_filtered_points(
    seed: int, lo: float, width: float, corner: tuple[float, float, float], size: float
) -> None:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-3, 3, (300, 3)).astype(np.float32)
    p = rng.uniform(0, 1, 300).astype(np.float32)
    hi = min(1.0, lo + width)
    box = (corner[0], corner[0] + size, corner[1], corner[1] + size, corner[2], corner[2] + size)
    only_p = visible_mask(pos, p, ViewState(p_min=lo, p_max=hi))
    inside = visible_mask(pos, p, ViewState(p_min=lo, p_max=hi, box=box))
    outside = visible_mask(pos, p, ViewState(p_min=lo, p_max=hi, box=box, box_mode="outside"))
    assert not np.any(inside & outside)
    np.testing.assert_array_equal(inside | outside, only_p)


def test_window_detail_keeps_all_inside_under_the_budget_and_decimates_above() -> None:
    """A line of 1000 unit voxels on x; the window x in [100, 399.9] keeps exactly 300 of them."""
    x = np.arange(1000, dtype=np.float64) + 0.5
    layer = MapLayer(np.stack([x, 0 * x, 0 * x], axis=1), np.linspace(0, 1, 1000), 1.0)
    box = (100.0, 399.9, -1.0, 1.0, -1.0, 1.0)
    pos, prob, selected = window_detail(layer, box, "inside", 1000)
    assert selected == 300
    np.testing.assert_array_equal(pos[:, 0], x[100:400].astype(np.float32))
    np.testing.assert_array_equal(prob, layer.probabilities[100:400].astype(np.float32))
    pos, prob, selected = window_detail(layer, box, "inside", 50)
    assert selected == 300
    assert pos.shape == (50, 3)
    assert np.all((pos[:, 0] >= 100) & (pos[:, 0] <= 399.9))
    _, prob_out, selected_out = window_detail(layer, box, "outside", 1000)
    assert selected_out == 700
    assert prob_out.shape == (700,)
