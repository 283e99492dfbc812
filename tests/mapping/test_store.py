import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.fusion import make_fusion
from rescuemap.mapping.store import (
    COMPACT_FROM,
    DENSE_FROM,
    MAX_SEGMENT,
    POOL_GROWTH,
    S_END,
    S_GARBAGE,
    VoxelStore,
)

DUMB = make_fusion("dumb")
DUMB_PARAMS = (DUMB.code, *DUMB.params)


def _replay(batches: list[tuple[np.ndarray, np.ndarray]]) -> dict[int, float]:
    ref: dict[int, float] = {}
    for keys, p in batches:
        for k, v in zip(keys.tolist(), p.tolist(), strict=True):
            ref[k] = float(np.float32(0.5 * (ref[k] + v) if k in ref else v))
    return ref


def _check(store: VoxelStore, ref: dict[int, float]) -> None:
    keys, vals = store.sorted_items()
    want = np.array(sorted(ref), np.int64)
    np.testing.assert_array_equal(keys, want)
    np.testing.assert_allclose(vals, [ref[k] for k in want.tolist()], rtol=1e-6)
    assert len(store) == len(ref)
    np.testing.assert_allclose(store.lookup(want), vals, rtol=0)


ijk = st.tuples(*[st.integers(-40, 40)] * 3)
# Within 2 x 2 x 1 bricks: bricks fill up and turn dense.
ijk_dense = st.tuples(st.integers(-8, 7), st.integers(0, 15), st.integers(0, 7))


@settings(max_examples=60, deadline=None)
@given(
    batches=st.one_of(
        st.lists(st.lists(st.tuples(ijk, st.floats(0.0, 1.0)), max_size=300), min_size=1, max_size=6),
        st.lists(st.lists(st.tuples(ijk_dense, st.floats(0.0, 1.0)), min_size=200, max_size=900), min_size=1,
                 max_size=6),
    )
)  # fmt: skip
def test_store_equals_a_dict_replay(batches: list[list[tuple[tuple[int, int, int], float]]]) -> None:
    """Any updates, in any order and batching, give what a dict gives; growth never loses one."""
    store = VoxelStore(bricks=2, pool=8)  # tiny, so that hash, bricks and pool all grow
    arrays = []
    for batch in batches:
        keys = pack_keys([b[0] for b in batch]) if batch else np.empty(0, np.int64)
        p = np.array([b[1] for b in batch], np.float64)
        arrays.append((keys, p))
        updates, _ = store.apply(keys, p, DUMB_PARAMS, None)
        assert updates == keys.size
    _check(store, _replay(arrays))


def test_a_brick_turns_dense_past_dense_from_voxels() -> None:
    """192 voxels fill a sparse segment of 192; the 193rd turns the brick dense (512 values at their local
    indices), with every value where it was, also after a compaction and a copy."""
    local = np.argwhere(np.ones((8, 8, 8), bool))[np.random.default_rng(5).permutation(512)]
    store = VoxelStore()
    ref: dict[int, float] = {}
    for n, p in ((DENSE_FROM, 0.25), (1, 0.75), (20, 0.5)):
        keys = pack_keys(local[len(ref) : len(ref) + n])
        store.apply(keys, np.full(n, p), DUMB_PARAMS, None)
        ref.update(dict.fromkeys(keys.tolist(), p))
        assert int(store.bsize[0]) == (DENSE_FROM if len(ref) == DENSE_FROM else MAX_SEGMENT)
        _check(store, ref)
    _check(store.copy(), ref)
    assert int(store.copy().bsize[0]) == MAX_SEGMENT


def test_sorted_order_across_bricks_and_negative_indices() -> None:
    # Voxels on both sides of zero in every axis: sorted by i, then j, then k, across brick borders.
    g = np.stack(np.meshgrid(*[np.arange(-9, 10, 3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    keys = pack_keys(g)[np.random.default_rng(0).permutation(len(g))]
    store = VoxelStore()
    store.apply(keys, np.full(keys.size, 0.25), DUMB_PARAMS, None)
    out, _ = store.sorted_items()
    np.testing.assert_array_equal(out, np.sort(pack_keys(g)))


def test_left_behind_segments_are_compacted() -> None:
    """Bricks that fill up one voxel at a time leave segments behind; the pool is laid out again."""
    rng = np.random.default_rng(3)
    cells = np.stack(np.meshgrid(*[np.arange(32)] * 3, indexing="ij"), -1).reshape(-1, 3)
    keys = pack_keys(cells[rng.permutation(len(cells))])
    store = VoxelStore(bricks=4, pool=64)
    compactions = 0
    last_end = 0
    ref: dict[int, float] = {}
    for chunk in np.array_split(keys, 64):
        store.apply(chunk, np.full(chunk.size, 0.75), DUMB_PARAMS, None)
        ref.update(dict.fromkeys(chunk.tolist(), 0.75))
        end = int(store.state[S_END])
        compactions += end < last_end
        last_end = end
        assert store.state[S_GARBAGE] <= max(end / 4, COMPACT_FROM)
    assert compactions >= 1
    _check(store, ref)
    # Full bricks: 4 bytes a voxel and the bookkeeping.
    assert store.nbytes / len(store) < 5.0


def test_round_trip_through_sorted_lists_and_copy() -> None:
    rng = np.random.default_rng(5)
    keys = np.unique(pack_keys(rng.integers(-200, 200, (5000, 3))))
    vals = rng.random(keys.size).astype(np.float32)
    store = VoxelStore.from_sorted(keys, vals)
    k2, v2 = store.sorted_items()
    np.testing.assert_array_equal(k2, keys)
    np.testing.assert_array_equal(v2, vals)
    other = store.copy()
    other.apply(keys[:1], np.array([1.0]), DUMB_PARAMS, None)
    assert store.sorted_items()[1][0] == vals[0]  # the copy is deep
    assert np.isnan(store.lookup(pack_keys([[1000, 1000, 1000]]))[0])


def test_bounds_skip_voxels_outside() -> None:
    keys = pack_keys([[0, 0, 0], [5, 0, 0], [0, 9, 0]])
    store = VoxelStore()
    updates, new = store.apply(keys, np.full(3, 0.5), DUMB_PARAMS, np.array([0, 0, 0, 5, 5, 5], np.int64))
    assert (updates, new) == (2, 2)
    np.testing.assert_array_equal(store.sorted_items()[0], np.sort(keys[:2]))


def test_a_full_pool_grows_pool_growth_times_or_twice_when_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """A full pool is copied into one POOL_GROWTH times its size, twice where that much memory is refused; the
    values survive either way."""
    keys = pack_keys(np.stack(np.meshgrid(*[np.arange(16)] * 3, indexing="ij"), -1).reshape(-1, 3))
    real_empty = np.empty
    for refuse in (False, True):
        store = VoxelStore(bricks=4, pool=4096)

        def empty(n: int, dtype: type[np.float32], refuse: bool = refuse) -> np.ndarray:
            if refuse and n > 2 * 4096:
                raise MemoryError("refused")
            return real_empty(n, dtype)

        monkeypatch.setattr(np, "empty", empty)
        store.apply(keys, np.full(keys.size, 0.75), DUMB_PARAMS, None)
        monkeypatch.setattr(np, "empty", real_empty)
        assert store.vals.size == (2 if refuse else POOL_GROWTH) * 4096
        _check(store, dict.fromkeys(keys.tolist(), 0.75))
