"""The plane cone (:mod:`rescuemap.mapping.planecone`): one deconvolved echo fused as one reading over its cone's
voxels, checked against a brute-force reading of the shared definition over every voxel of a box, and by worked
numbers."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ArrayError, ConfigError
from rescuemap.geometry.grid import centers_of, pack_keys, unpack_keys
from rescuemap.mapping.deconvolve import THIN_BAND, Deconvolution, echo_band, line_poses
from rescuemap.mapping.models import resolve_model
from rescuemap.mapping.planecone import carve_reach, insert_deconvolved, plane_cone_voxels
from rescuemap.mapping.sensor_model import occupancy
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec
from rescuemap.mapping.voxelmap import VoxelMap

RES = 0.02
BETA = SONAR.half_angle_rad
WIDE = SensorSpec(name="sonar", kind="cone", half_angle_rad=math.radians(15.0))


def unit(v: list[float] | np.ndarray) -> np.ndarray:
    a = np.asarray(v, np.float64)
    out: np.ndarray = a / np.linalg.norm(a)
    return out


def brute(o: np.ndarray, u: np.ndarray, A: float, n: np.ndarray, d: float, spec: SensorSpec,
          settings_: Deconvolution = THIN_BAND,
          carved: Callable[[np.ndarray], np.ndarray] | None = None
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The definition evaluated voxel by voxel over the ball's bounding box, in numpy: (keys, region, h, tie)
    of the voxels it touches, and the keys of the voxels whose height lies within 1e-9 m of a region's bound
    (ties, where rounding may decide).
    ``carved``: a function of the hit points (m, 3) -> (m,) bool (None: nothing carved)."""
    band = float(echo_band(spec, A, RES))
    L = A + band + 2.5 * RES
    # The cone up to L lies in the hull of its apex and the disc of radius L tan(beta) at L along the axis.
    rim = L * math.tan(spec.half_angle_rad) * np.sqrt(np.maximum(0.0, 1.0 - u * u))
    lo = np.floor((np.minimum(o, o + L * u - rim) - RES) / RES).astype(int)
    hi = np.floor((np.maximum(o, o + L * u + rim) + RES) / RES).astype(int)
    ijk = np.stack(np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)], indexing="ij"), -1)
    ijk = ijk.reshape(-1, 3)
    c = centers_of(ijk, RES)
    q = c - o
    r = np.linalg.norm(q, axis=1)
    keep = (r > 0) & (r <= L)
    keep &= q @ u >= r * math.cos(spec.half_angle_rad)
    ijk, q, r = ijk[keep], q[keep], r[keep]
    v = q / r[:, None]
    cos_psi = v @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        dp = np.maximum(d / cos_psi, A)
    keep = (cos_psi > 1e-9) & (dp - A <= band) & (dp < spec.max_range_m)
    ijk, q, r, v, cos_psi, dp = ijk[keep], q[keep], r[keep], v[keep], cos_psi[keep], dp[keep]
    h = d - q @ n
    w = RES * np.abs(n).max() / 2
    tol = np.maximum(settings_.error_scale * spec.error_at(dp), settings_.grazing_voxels * RES
                     / np.maximum(cos_psi, 0.2))  # fmt: skip
    big_h = tol * cos_psi
    in_plane = (-w < h) & (h <= w)
    hit = o + dp[:, None] * v
    ok = in_plane & ~(carved(hit) if carved is not None else np.zeros(len(h), bool))
    region = np.where(ok, 1, np.where(~in_plane & (h >= big_h), 2, 3))
    tie = (np.abs(h + w) < 1e-9) | (np.abs(h - w) < 1e-9) | (np.abs(h - big_h) < 1e-9)
    touched = region < 3
    return pack_keys(ijk[touched]), region[touched], h[touched], pack_keys(ijk[tie])


def voxels(o: np.ndarray, u: np.ndarray, A: float, n: np.ndarray, d: float, spec: SensorSpec = SONAR,
           **kw: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    return plane_cone_voxels(o, u, A, n, d, spec, RES, **kw)  # type: ignore[arg-type]


def test_a_facing_plane_is_the_digital_plane_inside_the_cone_and_the_air_before_it() -> None:
    # The thesis's sonar 1 m from a wall facing it: the wall's voxel layer is x index 50 (centres at 1.01 m, the
    # plane at 1.011 m), Region II stops two voxels (0.04 m, k = 2 at psi = 0) above the plane.
    o = np.array([0.011, 0.003, 0.007])
    u = np.array([1.0, 0.0, 0.0])
    keys, p, region = voxels(o, u, 1.0, u, 1.0)
    ijk = unpack_keys(keys)
    assert np.all(np.diff(keys) > 0)
    occ = ijk[region == 1]
    assert set(occ[:, 0].tolist()) == {50}
    # Every voxel of layer 50 whose centre lies in the cone (the band: D - A <= 0.0255 m holds there).
    jk = np.stack(np.meshgrid(np.arange(-5, 6), np.arange(-5, 6), indexing="ij"), -1).reshape(-1, 2)
    c = centers_of(np.concatenate([np.full((len(jk), 1), 50), jk], axis=1), RES) - o
    inside = c @ u >= np.linalg.norm(c, axis=1) * math.cos(BETA)
    assert sorted(map(tuple, occ[:, 1:].tolist())) == sorted(map(tuple, jk[inside].tolist()))
    assert len(occ) == 15
    free = centers_of(ijk[region == 2], RES)
    assert free[:, 0].max() == pytest.approx(0.97)  # h = 0.041 >= 0.04; at 0.99 h = 0.021: untouched
    # P: Region I the line model's end voxel at D, Region II its free P at r (the default model's).
    model = resolve_model("default")
    D = 1.0 / ((centers_of(occ, RES) - o) @ u / np.linalg.norm(centers_of(occ, RES) - o, axis=1))
    want, _ = occupancy(D, 0.0 * D, reading=1.0, tolerance=0.04, max_range=5.0, half_angle=0.0, model=model)
    # (Region I's P at r = D for a line of range D: the same formula, one reading per voxel.)
    for i, dd in enumerate(D):
        got, _ = occupancy([dd], [0.0], reading=dd, tolerance=0.04, max_range=5.0, half_angle=0.0, model=model)
        assert p[region == 1][i] == pytest.approx(float(got[0]), abs=1e-12)
    assert p[region == 1] == pytest.approx(0.932, abs=1e-3)
    r = np.linalg.norm(free - o, axis=1)
    assert p[region == 2] == pytest.approx(r / 20.0, abs=1e-12)  # bounded free P at alpha 0: r / (4 R) * 2
    assert want.shape == D.shape
    bk, breg, _, _ = brute(o, u, 1.0, u, 1.0, SONAR)
    assert np.array_equal(keys, np.sort(bk)) and np.array_equal(region, breg[np.argsort(bk)])


def test_a_60_degree_plane_has_one_voxel_a_column_within_half_a_voxel_of_it() -> None:
    # The wide beam on a plane turned 60 degrees about z: n = (cos 60, sin 60, 0), its dominant axis y.
    o = np.array([0.004, -0.009, 0.013])
    u = np.array([1.0, 0.0, 0.0])
    n = np.array([0.5, math.sqrt(3.0) / 2, 0.0])
    d = 0.6
    A = d / math.cos(math.radians(60.0) - WIDE.half_angle_rad)  # the echo: the cone's edge nearest the normal
    keys, _, region = voxels(o, u, A, n, d, WIDE)
    ijk = unpack_keys(keys[region == 1])
    h = d - (centers_of(ijk, RES) - o) @ n
    w = RES * math.sqrt(3.0) / 4
    assert np.all((-w < h) & (h <= w))
    # One voxel per (x, z) column along y, the dominant axis.
    cols = {(int(i), int(k)) for i, _, k in ijk}
    assert len(cols) == len(ijk) == 22
    bk, breg, _, tie = brute(o, u, A, n, d, WIDE)
    assert tie.size == 0
    assert np.array_equal(keys, np.sort(bk)) and np.array_equal(region, breg[np.argsort(bk)])


def test_region_two_stops_at_the_rays_end_as_a_height() -> None:
    # psi = 30 degrees at 2 m on the thesis's sonar: E(D) ~ 0.023 m, so s_e E = 0.0115 m < k res / cos(psi) =
    # 0.0462 m, and H = k res = 0.04 m whatever psi (above 0.2 of cos): the free part stops 2 voxels above.
    n = unit([math.cos(math.radians(30.0)), math.sin(math.radians(30.0)), 0.0])
    u = unit([math.cos(math.radians(28.0)), math.sin(math.radians(28.0)), 0.0])
    o = np.array([0.001, 0.002, 0.003])
    d = 2.0
    A = d / math.cos(max(math.radians(2.0) - BETA, 0.0))
    keys, _, region = voxels(o, u, A, n, d)
    h = d - (centers_of(unpack_keys(keys), RES) - o) @ n
    assert h[region == 2].min() >= 0.04 - 1e-12
    assert h[region == 2].min() < 0.04 + 0.02  # the next layer of voxels is free
    # With k = 0 the error term binds: H = 0.5 E(D) cos(psi).
    loose = Deconvolution(grazing_voxels=0.0)
    keys0, _, region0 = voxels(o, u, A, n, d, settings=loose)
    h0 = d - (centers_of(unpack_keys(keys0), RES) - o) @ n
    e = 0.5 * SONAR.max_error_m * d / SONAR.max_range_m  # ~0.01 m at ~2 m; cos_psi ~ 0.99 here
    assert h0[region0 == 2].min() >= 0.0 and h0[region0 == 2].min() < e + 0.02
    assert (region0 == 2).sum() > (region == 2).sum()
    bk, breg, _, tie = brute(o, u, A, n, d, SONAR, loose)
    assert tie.size == 0 and np.array_equal(keys0, np.sort(bk)) and np.array_equal(region0, breg[np.argsort(bk)])


def test_a_carved_hit_point_is_left_untouched_but_the_air_is_still_fused() -> None:
    o = np.zeros(3) + 0.005
    u = np.array([1.0, 0.0, 0.0])
    keys, p, region = voxels(o, u, 1.5, u, 1.5)
    # A neighbour of the same cone whose echo (3 m) lies beyond every hit point: it carves them all.
    nb_o = o[None].copy()
    nb_u = np.array([[1.0, 0.0, 0.0]])
    k2, p2, r2 = voxels(o, u, 1.5, u, 1.5, neighbour_origins=nb_o, neighbour_axes=nb_u, neighbour_ranges=[3.0])
    assert (region == 1).sum() == 35 and (r2 == 1).sum() == 0
    assert np.array_equal(k2, keys[region == 2]) and np.array_equal(p2, p[region == 2])
    # A neighbour whose echo is nearer than the plane less its error and margin carves nothing of it...
    k3, _, r3 = voxels(o, u, 1.5, u, 1.5, neighbour_origins=nb_o, neighbour_axes=nb_u, neighbour_ranges=[1.2])
    assert np.array_equal(k3, keys) and np.array_equal(r3, region)
    # ...and a no-return carves to the sensor's range; an invalid reading carves nothing.
    _, _, r4 = voxels(o, u, 1.5, u, 1.5, neighbour_origins=nb_o, neighbour_axes=nb_u, neighbour_ranges=[np.inf])
    assert (r4 == 1).sum() == 0
    k5, _, r5 = voxels(o, u, 1.5, u, 1.5, neighbour_origins=nb_o, neighbour_axes=nb_u, neighbour_ranges=[np.nan])
    assert np.array_equal(k5, keys) and np.array_equal(r5, region)
    # The reach is the echo less E(r) and the margin, as the virtual rays' carving.
    assert carve_reach([3.0, np.inf, np.nan], SONAR, 0.01) == pytest.approx([3.0 - 0.03 - 0.01, 4.99, -np.inf])


@settings(max_examples=40, deadline=None)
@given(
    psi=st.floats(0.0, 65.0),
    az=st.floats(0.0, 360.0),
    off=st.floats(0.0, 1.0),
    d=st.floats(0.3, 3.0),
    wide=st.booleans(),
    shift=st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3),
    tilt=st.floats(-40.0, 40.0),
)
def test_every_voxel_once_keys_ascending_and_the_definition_voxel_by_voxel(
    psi: float, az: float, off: float, d: float, wide: bool, shift: list[float], tilt: float
) -> None:
    spec = WIDE if wide else SONAR
    beta = spec.half_angle_rad
    t = math.radians(tilt)
    u = np.array([math.cos(t), 0.0, math.sin(t)])
    e1 = unit(np.cross(u, [0.0, 1.0, 0.0]))
    e2 = np.cross(u, e1)
    a, p_ = math.radians(psi), math.radians(az)
    n = unit(math.cos(a) * u + math.sin(a) * (math.cos(p_) * e1 + math.sin(p_) * e2))
    o = np.asarray(shift)
    # The echo: the cone direction nearest the normal (at most beta away); off moves A within the band.
    A = d / math.cos(max(a - beta, 0.0))
    A = min(A + off * 0.3 * float(echo_band(spec, A, RES)), 4.9)
    keys, p, region = voxels(o, u, A, n, d, spec)
    assert np.all(np.diff(keys) > 0)
    assert np.all((p >= 0.0) & (p <= 1.0)) and set(np.unique(region).tolist()) <= {1, 2}
    bk, breg, _, tie = brute(o, u, A, n, d, spec)
    got = set(zip(keys.tolist(), region.tolist(), strict=True))
    want = set(zip(bk.tolist(), breg.tolist(), strict=True))
    # Only a voxel on a region's bound (rounding decides) may differ.
    assert {k for k, _ in got ^ want} <= set(tie.tolist())
    # (near the apex a thin cone may hold no voxel centre; near the range the plane lies beyond it)
    assert len(want) > 0 or d < 1.0 or d / math.cos(max(a - beta, 0.0)) > 4.0


def test_the_dumb_methods_values_and_an_own_error() -> None:
    o = np.zeros(3) + 0.005
    u = np.array([1.0, 0.0, 0.0])
    _, p, region = voxels(o, u, 1.5, u, 1.5, binary=True)
    assert set(p[region == 1].tolist()) == {1.0} and set(p[region == 2].tolist()) == {0.0}
    # An own error of 0.2 m: H = 0.5 * 0.2 = 0.1 m, five voxels above the plane.
    k2, _, r2 = voxels(o, u, 1.5, u, 1.5, error_m=0.2)
    h = 1.5 - (centers_of(unpack_keys(k2[r2 == 2]), RES) - o) @ u
    assert h.min() >= 0.1 - 1e-12 and h.min() < 0.12


def test_bad_input_is_refused_with_its_name() -> None:
    o, u = np.zeros(3), np.array([1.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match="cone sensor"):
        plane_cone_voxels(o, u, 1.0, u, 1.0, IR, RES)
    with pytest.raises(ArrayError, match="normal must be a unit"):
        plane_cone_voxels(o, u, 1.0, 2 * u, 1.0, SONAR, RES)
    with pytest.raises(ArrayError, match="face away"):
        plane_cone_voxels(o, u, 1.0, -u, 1.0, SONAR, RES)
    with pytest.raises(ArrayError, match="valid echo"):
        plane_cone_voxels(o, u, 5.0, u, 1.0, SONAR, RES)
    with pytest.raises(ArrayError, match="distance_m"):
        plane_cone_voxels(o, u, 1.0, u, 0.0, SONAR, RES)
    with pytest.raises(ArrayError, match="neighbour_axes"):
        plane_cone_voxels(o, u, 1.0, u, 1.0, SONAR, RES, neighbour_origins=[o], neighbour_axes=[u, u],
                          neighbour_ranges=[1.0])  # fmt: skip
    with pytest.raises(ArrayError, match="error_m"):
        plane_cone_voxels(o, u, 1.0, u, 1.0, SONAR, RES, error_m=-1.0)


def test_the_form_is_a_setting_checked_and_recorded() -> None:
    assert Deconvolution().form == "rays" and THIN_BAND.form == "rays"
    cone = Deconvolution(grazing_voxels=2.0, form="plane_cone")
    assert cone.to_dict()["form"] == "plane_cone"
    assert Deconvolution.from_dict(cone.to_dict()) == cone
    with pytest.raises(ConfigError, match="form must be one of rays, plane_cone"):
        Deconvolution(form="cone")


def raster_sweep(spec: SensorSpec, d: float = 1.2, half: int = 6, misses: bool = True
                 ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Poses (n, 4, 4) of a square raster about +x a half angle apart from one origin, and the first echoes of
    the wall ``x = d`` turned 20 degrees about z (with ``misses``, every seventh a no-return and one NaN)."""
    step = spec.half_angle_rad
    a = np.arange(-half, half + 1) * step
    pan, tilt = (g.ravel() for g in np.meshgrid(a, a, indexing="ij"))
    axes = np.stack([np.cos(tilt) * np.cos(pan), np.cos(tilt) * np.sin(pan), -np.sin(tilt)], axis=1)
    origins = np.zeros_like(axes) + np.array([0.013, -0.004, 0.021])
    n = unit([math.cos(math.radians(20.0)), math.sin(math.radians(20.0)), 0.0])
    gamma = np.arccos(np.clip(axes @ n, -1.0, 1.0))
    dist = d / np.cos(np.maximum(gamma - spec.half_angle_rad, 0.0))
    if misses:
        dist[::7] = spec.max_range_m
        dist[5] = np.nan
    return line_poses(origins, axes), dist


@pytest.mark.parametrize("fusion", ["logodds", "dumb"])
def test_a_plane_cone_sweep_is_its_echoes_fused_one_by_one_in_reading_order(fusion: str) -> None:
    settings_ = Deconvolution(grazing_voxels=2.0, form="plane_cone")
    poses, dist = raster_sweep(SONAR)
    ir_poses = poses.copy()
    ir_dist = np.where(np.isfinite(dist), np.minimum(dist, 4.0), 1.0)
    # Stop by stop, the sonar's reading then the IR's, as build_map interleaves them.
    specs = [SONAR, IR]
    which = np.tile([0, 1], dist.size)
    all_poses = np.stack([poses, ir_poses], axis=1).reshape(-1, 4, 4)
    all_dist = np.stack([dist, ir_dist], axis=1).reshape(-1)
    got = VoxelMap(RES, fusion, model="default", deconvolve=None)
    done = insert_deconvolved(got, specs, which, all_poses, all_dist, settings_)
    # By hand: each fitted echo's plane cone, every other sonar reading as its cone, then the IR reading.
    planes = settings_.planes(poses[:, :3, 3], poses[:, :3, 0], dist, SONAR)
    want = VoxelMap(RES, fusion, model="default", deconvolve=None)
    binary = fusion == "dumb"
    cones = 0
    for i in range(dist.size):
        if planes.valid[i] and planes.fitted[i]:
            nb = planes.neighbours[i][planes.neighbours[i] >= 0]
            keys, p, _ = plane_cone_voxels(
                poses[i, :3, 3], poses[i, :3, 0], planes.range_m[i], planes.normal[i], planes.distance_m[i], SONAR,
                RES, settings=settings_, neighbour_origins=poses[nb, :3, 3], neighbour_axes=poses[nb, :3, 0],
                neighbour_ranges=dist[nb], binary=binary,
            )  # fmt: skip
            want.update_voxels(keys, p)
            assert done.echo_voxels[2 * i] == keys.size > 0
        else:
            want.insert_readings(SONAR, poses[i : i + 1], dist[i : i + 1])
            cones += 1
        want.insert_readings(IR, ir_poses[i : i + 1], ir_dist[i : i + 1])
    assert got == want
    assert done.deconvolved[::2].sum() == dist.size - cones and not done.deconvolved[1::2].any()
    assert 0 < cones < dist.size
    # The counts: every reading offered (a plane cone one valid reading), the updates those the map made.
    assert done.stats.readings == all_dist.size and done.stats.by_status["invalid"] == 1
    assert done.stats.voxel_updates == got.stats.voxel_updates == want.stats.voxel_updates
    # insert_sweep of the sonar alone, with the settings as the map's: the same as the sweep inserted here.
    alone = VoxelMap(RES, fusion, model="default", deconvolve=settings_)
    alone.insert_sweep(SONAR, poses, dist)
    by_hand = VoxelMap(RES, fusion, model="default", deconvolve=None)
    insert_deconvolved(by_hand, [SONAR], np.zeros(dist.size, np.int64), poses, dist, settings_)
    assert alone == by_hand and alone.deconvolved == settings_


def test_the_plane_cone_updates_each_voxel_once_an_echo_far_fewer_than_the_rays() -> None:
    poses, dist = raster_sweep(SONAR, misses=False)
    counts = {}
    for form in ("rays", "plane_cone"):
        m = VoxelMap(RES, "logodds", model="default", deconvolve=None)
        done = insert_deconvolved(m, [SONAR], np.zeros(dist.size, np.int64), poses, dist,
                                  Deconvolution(grazing_voxels=2.0, form=form))  # fmt: skip
        counts[form] = m.stats.voxel_updates
        assert done.deconvolved.sum() > 100
    assert counts["plane_cone"] < counts["rays"] / 2
