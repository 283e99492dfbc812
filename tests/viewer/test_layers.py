"""Layers: validation, the adapter from a map object, decimation, the wire form, the statistics."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ArrayError, ConfigError, MapFormatError
from rescuemap.mapping.models import SensorModel, resolve_model
from rescuemap.viewer.layers import (
    HEADER_SIZE,
    MapLayer,
    RobotPosition,
    decimate,
    decimation_indices,
    encode_layer,
    layer_from_map,
    layer_stats,
    load_layer,
)

from .maps import POSITIONS, sample_arrays, sample_layer, save_as_map


def test_layer_validation_messages() -> None:
    c, p = sample_arrays()
    with pytest.raises(ArrayError, match=r"centers must have shape \(n, 3\), got \(868, 2\)"):
        MapLayer(c[:, :2], p, 0.1)
    with pytest.raises(ArrayError, match="868 centers but 867 probabilities"):
        MapLayer(c, p[:-1], 0.1)
    bad = c.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ArrayError, match="centers must be finite"):
        MapLayer(bad, p, 0.1)
    with pytest.raises(ArrayError, match=r"probabilities must lie in \[0, 1\]"):
        MapLayer(c, p + 0.5, 0.1)
    with pytest.raises(ConfigError, match="method must be one of dumb, bayes, logodds, unknown; got 'mean'"):
        MapLayer(c, p, 0.1, "mean")
    with pytest.raises(ConfigError, match="resolution_m must be > 0"):
        MapLayer(c, p, 0.0)


def test_a_layer_beyond_the_wire_count_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    # The real bound is 2**32 - 1 voxels (the uint32 count of the wire form); lowered so the test stays small.
    monkeypatch.setattr("rescuemap.viewer.layers.MAX_POINTS", 867)
    c, p = sample_arrays()
    with pytest.raises(ArrayError, match="layer 'map': 868 voxels exceed 867"):
        MapLayer(c, p, 0.1)
    assert len(MapLayer(c[:-1], p[:-1], 0.1)) == 867


def test_layer_arrays_are_read_only_copies() -> None:
    c, p = sample_arrays()
    layer = MapLayer(c, p, 0.1)
    c[0, 0] = 99.0  # the caller's array stays writable, and the layer does not see the change
    assert layer.centers[0, 0] == pytest.approx(0.05)
    with pytest.raises(ValueError, match="read-only"):
        layer.centers[0, 0] = 1.0
    assert len(layer) == 868


def test_robot_position_from_dict_and_errors() -> None:
    r = RobotPosition.from_dict({"name": "P1", "x": 1, "y": 2, "z": 0.2, "yaw": 0.5})
    assert r == RobotPosition("P1", 1.0, 2.0, 0.2, 0.5)
    assert r.to_json() == {"name": "P1", "x": 1.0, "y": 2.0, "z": 0.2, "yaw": 0.5}
    with pytest.raises(ConfigError, match="lacks y, yaw"):
        RobotPosition.from_dict({"name": "P1", "x": 1, "z": 0})
    with pytest.raises(ConfigError, match="robot position 'P1' x must be finite"):
        RobotPosition("P1", float("inf"), 0, 0, 0)
    with pytest.raises(ConfigError, match="name must be a non-empty string"):
        RobotPosition("", 0, 0, 0, 0)


@dataclass
class FakeMap:
    """The interface of the map store, with fixed arrays."""

    c: np.ndarray
    p: np.ndarray
    resolution_m: float = 0.1
    method: str = "logodds"
    metadata: dict[str, Any] = field(default_factory=dict)
    model: SensorModel = field(default_factory=lambda: resolve_model("default"))

    def __len__(self) -> int:
        return len(self.p)

    def centers(self) -> np.ndarray:
        return self.c

    def probabilities(self) -> np.ndarray:
        return self.p


def test_layer_from_map_reads_positions_and_method() -> None:
    c, p = sample_arrays()
    meta = {"robot_positions": [pos.to_json() for pos in POSITIONS]}
    layer = layer_from_map(FakeMap(c, p, metadata=meta), name="m")
    assert layer.method == "logodds"
    assert layer.positions == POSITIONS
    assert layer.name == "m"
    np.testing.assert_array_equal(layer.probabilities, p)
    assert layer_from_map(FakeMap(c, p, method="octomap")).method == "unknown"
    # The occupied count at the map's preset's export threshold: the default's 0.7, the thesis's 0.5.
    assert layer.occupied_threshold == 0.7
    assert layer_from_map(FakeMap(c, p, method="bayes", model=resolve_model("murphy"))).occupied_threshold == 0.5
    with pytest.raises(ConfigError, match="robot_positions must be a list, got str"):
        layer_from_map(FakeMap(c, p, metadata={"robot_positions": "A"}))


def test_load_layer_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MapFormatError, match="does not exist"):
        load_layer(tmp_path / "nope.npz")


def test_decimation_keeps_all_under_budget_and_exactly_budget_above() -> None:
    np.testing.assert_array_equal(decimation_indices(5, 5), np.arange(5))
    keep = decimation_indices(1000, 100)
    assert keep.shape == (100,)
    assert np.all(np.diff(keep) > 0)
    assert keep[0] >= 0
    assert keep[-1] < 1000
    np.testing.assert_array_equal(keep, decimation_indices(1000, 100))  # deterministic
    with pytest.raises(ConfigError, match="budget must be within"):
        decimation_indices(10, 0)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(0, 5000), budget=st.integers(1, 5000))
def test_decimation_is_a_sorted_subset(n: int, budget: int) -> None:
    keep = decimation_indices(n, budget)
    assert keep.shape == (min(n, budget),)
    assert np.all(np.diff(keep) > 0)
    assert np.all((keep >= 0) & (keep < max(n, 1)))


def test_decimate_spreads_over_the_map() -> None:
    """A seeded subset, not a prefix: the kept voxels of a line of 10,000 cover each tenth about equally."""
    x = np.arange(10_000, dtype=np.float64)
    layer = MapLayer(np.stack([x, 0 * x, 0 * x], axis=1), np.full(x.size, 0.5), 1.0)
    pos, prob = decimate(layer, 1000)
    assert pos.dtype == np.float32
    assert prob.dtype == np.float32
    counts = np.histogram(pos[:, 0], bins=10, range=(0, 10_000))[0]
    assert np.all(np.abs(counts - 100) < 40)


def test_wire_form_round_trip() -> None:
    layer = sample_layer()
    pos, prob = decimate(layer, 500)
    blob = encode_layer(pos, prob, len(layer))
    assert blob[:4] == b"RMV1"
    count, total, zero = struct.unpack("<III", blob[4:HEADER_SIZE])
    assert (count, total, zero) == (500, 868, 0)
    assert len(blob) == HEADER_SIZE + 500 * 16
    back_pos = np.frombuffer(blob, "<f4", 1500, HEADER_SIZE).reshape(500, 3)
    back_p = np.frombuffer(blob, "<f4", 500, HEADER_SIZE + 6000)
    np.testing.assert_array_equal(back_pos, pos)
    np.testing.assert_array_equal(back_p, prob)
    with pytest.raises(ArrayError, match=r"positions must have shape \(500, 3\)"):
        encode_layer(pos[:10], prob, 868)


def test_layer_stats_known_numbers() -> None:
    c = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [-1.0, 0.5, 0.2]])
    s = layer_stats(MapLayer(c, np.array([0.2, 0.6, 1.0]), 0.05))
    assert s["total"] == 3
    assert s["occupied"] == 2 and s["occupied_threshold"] == 0.5
    at = layer_stats(MapLayer(c, np.array([0.2, 0.6, 1.0]), 0.05, occupied_threshold=0.7))
    assert at["occupied"] == 1 and at["occupied_threshold"] == 0.7
    with pytest.raises(ConfigError, match=r"occupied_threshold must lie in \[0, 1\), got 1\.0"):
        MapLayer(c, np.array([0.2, 0.6, 1.0]), 0.05, occupied_threshold=1.0)
    assert s["p"]["min"] == 0.2
    assert s["p"]["max"] == 1.0
    assert s["p"]["mean"] == pytest.approx(0.6)
    assert s["p"]["std"] == pytest.approx(np.sqrt(((0.4**2) + 0 + 0.4**2) / 3))
    assert s["bounds_min"] == [-1.0, 0.0, 0.0]
    assert s["bounds_max"] == [1.0, 2.0, 3.0]
    empty = layer_stats(MapLayer(np.zeros((0, 3)), np.zeros(0), 0.05))
    assert empty["total"] == 0
    assert empty["p"]["mean"] is None


def test_layer_from_a_real_map_store(tmp_path: Path) -> None:
    """The adapter on the map store: same voxels, P within the store's float32 rounding, positions kept."""
    layer = sample_layer()
    path = save_as_map(layer, tmp_path / "m.npz")
    loaded = load_layer(path)
    assert loaded.name == "m"
    assert loaded.method == "bayes"
    assert loaded.resolution_m == 0.1
    assert loaded.positions == POSITIONS
    assert len(loaded) == len(layer)
    order_in = np.lexsort(layer.centers.T)
    order_out = np.lexsort(loaded.centers.T)
    np.testing.assert_allclose(loaded.centers[order_out], layer.centers[order_in], atol=1e-9)
    np.testing.assert_allclose(loaded.probabilities[order_out], layer.probabilities[order_in], atol=2e-6)


def test_load_layer_of_a_file_that_is_not_a_map(tmp_path: Path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(MapFormatError, match=r"bad\.npz"):
        load_layer(bad)
