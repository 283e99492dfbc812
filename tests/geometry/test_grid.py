"""Voxel keys: the sort-based unique and union agree with numpy's set routines on any keys."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from rescuemap.geometry.grid import union_keys, unique_keys

keys = st.lists(st.integers(-(1 << 63), (1 << 63) - 1), max_size=200)


@given(keys)
def test_unique_keys_is_numpys_unique(a: list[int]) -> None:
    got = unique_keys(np.array(a, dtype=np.int64))
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, np.unique(np.array(a, dtype=np.int64)))


@given(keys, keys)
def test_union_keys_is_numpys_union(a: list[int], b: list[int]) -> None:
    expected = np.union1d(np.array(a, dtype=np.int64), np.array(b, dtype=np.int64))
    np.testing.assert_array_equal(union_keys(a, b), expected)


def test_unique_keys_of_nothing_and_of_a_grid() -> None:
    assert unique_keys(np.empty(0, np.int64)).size == 0
    k = np.repeat(np.arange(0, 1 << 40, 1 << 20, dtype=np.int64)[::-1], 3)
    np.testing.assert_array_equal(unique_keys(k), np.arange(0, 1 << 40, 1 << 20, dtype=np.int64))
