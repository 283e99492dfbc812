"""Updates the batch kernels skip as exact no-ops (``store._unchanged``): a skipped update is one whose fused value
is the stored value again, bit for bit, and maps built with the skip are the one-by-one maps."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ray_poses import poses_along

from rescuemap.mapping import insert, store
from rescuemap.mapping.fusion import P_EPS, fuse, make_fusion
from rescuemap.mapping.sensors import IR
from rescuemap.mapping.voxelmap import VoxelMap

# P's where the sign of logit(p) is decided by rounding: 0.5 and its float64 neighbours, the clip at P_EPS.
_EDGE_P = [-0.0, 0.5, math.nextafter(0.5, 0.0), math.nextafter(0.5, 1.0), 0.5 - 2.0**-55, 0.0, 1.0, P_EPS, 1.0 - P_EPS]


def _stored(method: int, v: float, p: float, a: float, lo: float, hi: float) -> np.float32:
    return np.float32(fuse(method, v, True, p, a, lo, hi))


@settings(max_examples=300, deadline=None)
@given(
    spec=st.one_of(
        st.tuples(st.floats(1e-6, 0.5), st.floats(0.5, 1.0 - 1e-6)).map(
            lambda c: {"name": "logodds", "clamp_min": c[0], "clamp_max": c[1], "prior": 0.5}
        ),
        st.just("bayes"),
        st.just("dumb"),
        st.just("count"),
        st.just("carve"),
    ),
    p=st.one_of(st.floats(0.0, 1.0), st.sampled_from(_EDGE_P)),
    where=st.sampled_from(["lo", "hi", "any", "p"]),
    v_any=st.one_of(st.floats(-45.0, 45.0, width=32), st.sampled_from([0.0, -0.0, 1.0, 0.5])),
)
def test_a_skipped_update_leaves_the_stored_value_bit_for_bit(spec: object, p: float, where: str, v_any: float) -> None:
    """Whenever ``_unchanged`` says so, ``fuse`` stores the value it was given: at either clamp of any log-odds
    clamps and of Bayes, for the dumb mean's ``p == v``, and never for the tallies (count, carve)."""
    fusion = make_fusion(spec)  # type: ignore[arg-type]
    a, lo, hi = fusion.params
    lo32, hi32, stick_lo, stick_hi = store._sticks(fusion.code, lo, hi)
    v = {"lo": lo32, "hi": hi32, "any": v_any, "p": float(np.float32(p))}[where]
    if store._unchanged(fusion.code, v, p, lo32, hi32, stick_lo, stick_hi):
        assert fusion.name in ("logodds", "bayes", "dumb")
        assert _stored(fusion.code, v, p, a, lo, hi).tobytes() == np.float32(v).tobytes()


def test_the_default_clamps_stick_on_both_sides() -> None:
    """Known numbers: OctoMap's clamps (0.1192, 0.971) and Bayes's +-40 round outwards (or exactly) to float32,
    so an update of P <= 0.5 at the lower bound, and >= 0.5 at the upper, is skipped."""
    for spec in ("logodds", "bayes"):
        fusion = make_fusion(spec)
        _a, lo, hi = fusion.params
        lo32, hi32, stick_lo, stick_hi = store._sticks(fusion.code, lo, hi)
        assert stick_lo and stick_hi
        assert store._unchanged(fusion.code, lo32, 0.5, lo32, hi32, stick_lo, stick_hi)
        assert store._unchanged(fusion.code, hi32, 0.97, lo32, hi32, stick_lo, stick_hi)
        assert not store._unchanged(fusion.code, lo32, 0.6, lo32, hi32, stick_lo, stick_hi)
        assert not store._unchanged(fusion.code, hi32, 0.2, lo32, hi32, stick_lo, stick_hi)
    lo32, hi32, stick_lo, _ = store._sticks(make_fusion("logodds").code, *make_fusion("logodds").params[1:])
    assert lo32 == pytest.approx(-2.0000279, abs=1e-6) and stick_lo


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(64, 400),
    res=st.sampled_from([0.02, 0.05]),
    clamps=st.tuples(st.floats(0.05, 0.49), st.floats(0.51, 0.99)),
    method=st.sampled_from(["dumb", "bayes", "logodds"]),
    batch=st.sampled_from([500, 1 << 20]),
    threads=st.integers(1, 2),
)
def test_saturating_clouds_are_the_one_by_one_maps(
    monkeypatch: pytest.MonkeyPatch, seed: int, n: int, res: float, clamps: tuple[float, float], method: str,
    batch: int, threads: int,
) -> None:  # fmt: skip
    """Many rays from one point (the voxels near it reach the clamps after a few readings and take the skip, in
    dense bricks and in batched sparse ones) against each reading inserted on its own, which never skips."""
    rng = np.random.default_rng(seed)
    poses = poses_along(np.tile(rng.uniform(-0.1, 0.1, 3), (n, 1)), rng.normal(size=(n, 3)))
    dist = rng.uniform(0.1, 1.5, n)
    dist[rng.random(n) < 0.1] = np.inf
    fusion: object = (
        {"name": "logodds", "clamp_min": clamps[0], "clamp_max": clamps[1]} if method == "logodds" else method
    )
    monkeypatch.setattr(insert, "GROUPED_FROM", 1)
    monkeypatch.setattr(insert, "PARALLEL_FROM", 1)
    monkeypatch.setattr(insert, "BATCH_UPDATES", batch)
    got = VoxelMap(res, fusion, threads=threads)  # type: ignore[arg-type]
    got.insert_readings(IR, poses, dist)
    monkeypatch.setattr(insert, "GROUPED_FROM", 10**9)
    one = VoxelMap(res, fusion, threads=1)  # type: ignore[arg-type]
    for i in range(n):
        one.insert_readings(IR, poses[i : i + 1], dist[i : i + 1])
    np.testing.assert_array_equal(got.keys, one.keys)
    assert got.values.tobytes() == one.values.tobytes()
    assert got.stats.voxel_updates == one.stats.voxel_updates
