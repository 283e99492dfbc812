"""Deconvolving the sonar's beam with local planes (:mod:`rescuemap.mapping.deconvolve`), on readings computed
analytically: the first echo of a cone is the minimum of the surface's distance over the cone."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ArrayError, ConfigError
from rescuemap.experiment.visible import echo_band as mask_band
from rescuemap.geometry.grid import centers_of
from rescuemap.mapping.deconvolve import (
    FIRST_ORDER,
    THIN_BAND,
    Deconvolution,
    LocalPlanes,
    VirtualRays,
    echo_band,
    line_poses,
    line_spec,
    local_planes,
    min_spread,
    neighbours,
    tangent_basis,
    virtual_rays,
)
from rescuemap.mapping.models import Spread
from rescuemap.mapping.sensor_model import reading_voxels
from rescuemap.mapping.sensors import IR, SONAR

BETA = SONAR.half_angle_rad
RES = 0.02


def raster_axes(step: float, half: int) -> np.ndarray:
    """(n, 3) unit axes of a square pan x tilt raster about +x, ``2 half + 1`` stops a side, ``step`` apart."""
    a = np.arange(-half, half + 1) * step
    pan, tilt = (g.ravel() for g in np.meshgrid(a, a, indexing="ij"))
    return np.stack([np.cos(tilt) * np.cos(pan), np.cos(tilt) * np.sin(pan), -np.sin(tilt)], axis=1)


def plane_echo(axes: np.ndarray, normal: np.ndarray, d: float, beta: float) -> np.ndarray:
    """The first echo from the origin of the plane ``normal . x = d`` over each cone: at the cone's direction
    nearest the normal, ``angle - beta`` from it (the normal itself inside the cone: ``d``)."""
    gamma = np.arccos(np.clip(axes @ normal, -1.0, 1.0))
    echo: np.ndarray = d / np.cos(np.maximum(gamma - beta, 0.0))
    return echo


def turned(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([math.cos(a), math.sin(a), 0.0])


def test_a_facing_plane_puts_every_virtual_hit_on_it() -> None:
    u = raster_axes(BETA, 8)
    o = np.zeros_like(u)
    r = plane_echo(u, turned(0.0), 2.0, BETA)
    rays = virtual_rays(o, u, r, SONAR, RES, refine=5)
    assert len(rays) > 20 * len(u)  # rings a voxel apart at 2 m: 91 a cone, a few carved or beyond the band
    assert np.max(np.abs(rays.hits[:, 0] - 2.0)) < 1e-3
    # Every cone casts; its rays lie inside it and beyond its echo (clamped: never nearer).
    assert set(rays.source.tolist()) == set(range(len(u)))
    assert np.all(np.einsum("mi,mi->m", rays.directions, u[rays.source]) >= math.cos(BETA) - 1e-12)
    assert np.all(rays.ranges_m >= r[rays.source])
    assert np.all(np.diff(rays.source) >= 0)


@pytest.mark.parametrize("incidence_deg", [30.0, 45.0, 60.0])
def test_an_oblique_plane_is_recovered_from_a_raster_of_ideal_readings(incidence_deg: float) -> None:
    u = raster_axes(BETA, 10)
    o = np.zeros_like(u)
    normal = turned(incidence_deg)
    d = 1.5 * math.cos(math.radians(incidence_deg))
    r = plane_echo(u, normal, d, BETA)
    planes = local_planes(o, u, r, SONAR, refine=5)
    gamma = np.arccos(u @ normal)
    # psi is the incidence at the touch point: the axis's angle from the normal less the half angle.
    fitted = planes.fitted
    assert fitted.mean() > 0.9
    err = np.abs(np.degrees(planes.incidence_rad[fitted] - (gamma[fitted] - BETA)))
    assert err.max() < 1.0
    assert np.max(np.degrees(np.arccos(np.clip(planes.normal[fitted] @ normal, -1, 1)))) < 1.0
    rays = virtual_rays(o, u, r, SONAR, RES, planes=planes)
    assert len(rays) > 0
    assert np.max(np.abs(rays.hits @ normal - d)) < 1e-3
    # Only the part of each cone within the echo band casts: the steeper the plane, the fewer rays.
    assert np.all(rays.ranges_m - r[rays.source] <= echo_band(SONAR, r[rays.source], RES) + 1e-12)


def test_the_first_order_plane_is_within_a_degree_away_from_the_raster_border() -> None:
    # The lead's first-order plane (no refinement): exact to first order where the fit is two-sided.
    u = raster_axes(BETA, 10)
    normal = turned(30.0)
    r = plane_echo(u, normal, 1.3, BETA)
    planes = local_planes(np.zeros_like(u), u, r, SONAR)
    inner = planes.used.sum(axis=1) == planes.used.sum(axis=1).max()
    gamma = np.arccos(u[inner] @ normal)
    assert np.max(np.abs(np.degrees(planes.incidence_rad[inner] - (gamma - BETA)))) < 1.0


def test_a_30_degree_cone_recovers_its_plane() -> None:
    wide = replace(SONAR, half_angle_rad=math.radians(15.0))
    # Axes up to 85 deg from the normal (incidence 70 deg); nearer grazing the refinement can stall.
    u = raster_axes(wide.half_angle_rad / 2, 6)
    normal = turned(40.0)
    d = 1.0
    r = plane_echo(u, normal, d, wide.half_angle_rad)
    planes = local_planes(np.zeros_like(u), u, r, wide, refine=8)
    rays = virtual_rays(np.zeros_like(u), u, r, wide, RES, planes=planes)
    assert len(rays) > 0
    assert np.max(np.abs(rays.hits @ normal - d)) < 1e-3
    # Capped: no cone casts more than max_rays.
    assert np.bincount(rays.source).max() <= 400


def cone_bundle(axes: np.ndarray, beta: float, rings: int = 24) -> np.ndarray:
    """(n, b, 3): a dense bundle of directions over each cone (the simulator's is 161 rays)."""
    e1, e2 = tangent_basis(axes)
    alpha = np.concatenate([[0.0], np.repeat(np.arange(1, rings + 1) / rings * beta, 12 * np.arange(1, rings + 1))])
    az = np.concatenate([[0.0], *[2 * np.pi * np.arange(12 * i) / (12 * i) for i in range(1, rings + 1)]])
    c, s = np.cos(alpha), np.sin(alpha)
    bundle: np.ndarray = (c[None, :, None] * axes[:, None] + (s * np.cos(az))[None, :, None] * e1[:, None]
                          + (s * np.sin(az))[None, :, None] * e2[:, None])  # fmt: skip
    return bundle


def step_scene(directions: np.ndarray) -> np.ndarray:
    """Ranges from the origin along ``directions`` (..., 3) to a box's face x = 1.5 for y < 0 before a wall
    x = 2.5: a step edge at y = 0."""
    dx = directions[..., 0]
    near = 1.5 / dx
    on_box = near * directions[..., 1] < 0.0
    return np.where(on_box, near, 2.5 / dx)


def test_a_step_edge_keeps_the_near_plane_out_of_the_air_beside_it() -> None:
    u = raster_axes(BETA, 12)
    o = np.zeros_like(u)
    r = step_scene(cone_bundle(u, BETA)).min(axis=1)
    rays = virtual_rays(o, u, r, SONAR, RES)
    hits = rays.hits
    on_box = np.abs(hits[:, 0] - 1.5) < RES
    on_wall = np.abs(hits[:, 0] - 2.5) < RES
    # No hit in the air between the two (the first-order planes are within a voxel of their surfaces): the far
    # neighbours are not part of the near plane.
    assert np.all(on_box | on_wall)
    assert on_box.sum() > 1000 and on_wall.sum() > 1000
    # The box's plane reaches past its edge by less than one raster step: the far readings' cones, a step apart,
    # carve the rest (the edge's place within a step is what the readings cannot tell).
    assert hits[on_box, 1].max() < 1.5 * BETA + RES
    # Without the carving of the neighbours' Region II, the plane would spill by up to a cone's width.
    planes = local_planes(o, u, r, SONAR)
    alone = np.full_like(planes.neighbours, -1)  # no neighbours: nothing carves
    loose = virtual_rays(o, u, r, SONAR, RES, planes=replace(planes, neighbours=alone))
    assert loose.hits[np.abs(loose.hits[:, 0] - 1.5) < 0.005, 1].max() > 1.8 * BETA * 1.5


def test_readings_that_are_no_echo_are_no_planes_and_a_no_return_carves() -> None:
    u = raster_axes(BETA, 6)
    o = np.zeros_like(u)
    r = plane_echo(u, turned(0.0), 2.0, BETA)
    r[5], r[7], r[9] = np.nan, -np.inf, np.inf
    planes = local_planes(o, u, r, SONAR)
    assert not planes.valid[[5, 7, 9]].any() and planes.valid.sum() == len(u) - 3
    assert np.isnan(planes.normal[[5, 7, 9]]).all()
    rays = virtual_rays(o, u, r, SONAR, RES)
    assert not np.isin(rays.source, [5, 7, 9]).any()
    # A neighbour that saw nothing within range carves its whole cone: the rays inside it are dropped.
    inside_9 = rays.directions @ u[9] >= math.cos(BETA)
    assert not inside_9.any()


@pytest.mark.parametrize("fit_offset", [False, True])
def test_a_sensor_that_never_moves_has_no_plane_and_no_error(fit_offset: bool) -> None:
    # Every reading from one pose along one axis (a bag mapped in the sensor's own frame): the neighbours'
    # offsets are all zero, so the normal equations are singular; such readings get no plane, and stay cones.
    u = np.tile([[1.0, 0.0, 0.0]], (40, 1))
    o = np.zeros_like(u)
    r = np.full(40, 2.0)
    planes = local_planes(o, u, r, SONAR, fit_offset=fit_offset)
    assert planes.valid.all() and not planes.fitted.any()
    assert np.allclose(planes.normal, [1.0, 0.0, 0.0]) and np.allclose(planes.distance_m, 2.0)  # facing
    settings = Deconvolution(fit_offset=fit_offset)
    as_rays, ray_kept = settings.split(settings.rays(o, u, r, SONAR, RES))
    assert not as_rays.any() and not ray_kept.any()  # every reading fused as its cone


@settings(max_examples=15, deadline=None)
@given(
    q=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1),
    shift=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
)
def test_moving_the_scene_moves_the_planes_and_the_virtual_rays(q: list[float], shift: list[float]) -> None:
    w, x, y, z = np.asarray(q) / np.linalg.norm(q)
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip
    u = raster_axes(BETA, 5)
    o = np.zeros_like(u)
    r = plane_echo(u, turned(35.0), 1.2, BETA)
    before = virtual_rays(o, u, r, SONAR, RES)
    after = virtual_rays(o @ rot.T + np.asarray(shift), u @ rot.T, r, SONAR, RES)
    assert np.allclose(after.planes.normal, before.planes.normal @ rot.T, atol=1e-9)
    assert np.allclose(after.planes.distance_m, before.planes.distance_m)
    assert np.array_equal(after.source, before.source)
    assert np.allclose(after.directions, before.directions @ rot.T, atol=1e-9)
    assert np.allclose(after.hits, before.hits @ rot.T + np.asarray(shift), atol=1e-9)


def test_neighbours_are_within_the_angle_and_the_origin_tolerance() -> None:
    u = raster_axes(0.05, 3)
    o = np.zeros_like(u)
    o[len(u) // 2] = [0.0, 0.0, 0.2]  # the middle reading from elsewhere: nobody's neighbour
    nb = neighbours(o, u, radius_rad=0.051 * 1.5, origin_tol_m=0.05)
    mid = len(u) // 2
    assert np.all(nb[mid] == -1)
    assert not np.any(nb == mid)
    # A corner's: the next stop along each axis (0.05 rad) and the diagonal one (0.071 rad).
    assert sorted(nb[0][nb[0] >= 0].tolist()) == [1, 7, 8]


def test_the_echo_band_is_the_own_masks() -> None:
    r = np.array([0.3, 1.0, 2.5, 4.9])
    assert mask_band is echo_band  # one band for the masks and the rays (mapping.sensors.echo_band)
    # A 5 deg cone at 2 m, 0.02 m voxels: E(2) = 0.02, half a voxel (a cone's voxels by their centres) and the
    # voxel's half diagonal; a line the same without the half voxel.
    assert echo_band(SONAR, np.array([2.0]), 0.02)[0] == pytest.approx(0.02 + 0.01 + 0.02 * np.sqrt(3) / 2)
    assert echo_band(IR, np.array([2.0]), 0.02)[0] == pytest.approx(0.02 + 0.02 * np.sqrt(3) / 2)
    assert np.all(np.diff(echo_band(SONAR, r, RES)) > 0)


def test_line_poses_are_rigid_and_look_along_the_rays() -> None:
    dirs = np.array([[1.0, 0, 0], [0, 0, -1.0], [0.6, 0.8, 0]])
    poses = line_poses(np.ones((3, 3)), dirs)
    assert np.allclose(poses[:, :3, 0], dirs)
    assert np.allclose(np.einsum("nij,nik->njk", poses[:, :3, :3], poses[:, :3, :3]), np.eye(3))
    assert np.allclose(np.linalg.det(poses[:, :3, :3]), 1.0)
    spec = line_spec(SONAR)
    assert (spec.kind, spec.half_angle_rad, spec.name, spec.max_error_m) == ("line", 0.0, "sonar", SONAR.max_error_m)


def test_bad_input_is_refused_with_its_name() -> None:
    u = raster_axes(BETA, 1)
    o = np.zeros_like(u)
    r = np.full(len(u), 2.0)
    with pytest.raises(ConfigError, match="cone sensor"):
        local_planes(o, u, r, IR)
    with pytest.raises(ArrayError, match="origins"):
        local_planes(o[:-1], u, r, SONAR)
    with pytest.raises(ArrayError, match="unit vectors; row 2"):
        local_planes(o, np.where(np.arange(len(u))[:, None] == 2, 2 * u, u), r, SONAR)
    with pytest.raises(ArrayError, match="axes"):
        local_planes(o, np.full_like(u, np.nan), r, SONAR)
    with pytest.raises(ConfigError, match="max_rays"):
        virtual_rays(o, u, r, SONAR, RES, max_rays=0)
    with pytest.raises(ConfigError, match="resolution_m"):
        virtual_rays(o, u, r, SONAR, -1.0)


def test_settings_are_checked_and_round_trip() -> None:
    d = Deconvolution(refine=3, max_incidence_deg=65.0)
    assert Deconvolution.from_dict(d.to_dict()) == d
    assert Deconvolution.from_dict({}) == Deconvolution()
    with pytest.raises(ConfigError, match=r"unknown deconvolution setting.*refin"):
        Deconvolution.from_dict({"refin": 1})
    with pytest.raises(ConfigError, match="refine must be a whole number"):
        Deconvolution(refine=-1)
    with pytest.raises(ConfigError, match="max_incidence_deg"):
        Deconvolution(max_incidence_deg=95.0)
    with pytest.raises(ConfigError, match="fit_offset"):
        Deconvolution(fit_offset=1)  # type: ignore[arg-type]


def test_a_ray_is_fused_with_a_voxel_across_its_surface_at_least() -> None:
    # Facing its plane a ray keeps a share of the sonar's error; grazing it, a voxel over the incidence's cosine,
    # so that its free part ends before the surface's voxels.
    u = raster_axes(BETA, 6)
    r = plane_echo(u, turned(60.0), 1.0, BETA)
    d = Deconvolution()
    rays = d.rays(np.zeros_like(u), u, r, SONAR, RES)
    err = d.line_errors(rays, SONAR, RES)
    cos = rays.cos_incidence
    assert np.all(cos > 0) and cos.min() < 0.6
    assert np.allclose(err, np.maximum(0.5 * SONAR.error_at(rays.ranges_m), RES / np.maximum(cos, 0.2)))
    assert FIRST_ORDER.refine == 0 and FIRST_ORDER.grazing_voxels == 0.0
    assert np.allclose(FIRST_ORDER.line_errors(rays, SONAR, RES), SONAR.error_at(rays.ranges_m))


def _one_ray(direction: np.ndarray, normal: np.ndarray, reach: float) -> VirtualRays:
    """One virtual ray from the origin along unit ``direction`` to the plane of unit ``normal`` at ``reach``."""
    planes = LocalPlanes(
        valid=np.ones(1, bool), fitted=np.ones(1, bool), range_m=np.array([reach]), gradient=np.zeros((1, 2)),
        incidence_rad=np.array([math.acos(min(1.0, float(direction @ normal)))]), touch=direction[None],
        tangent=np.zeros((1, 3)), normal=normal[None], distance_m=np.array([reach * float(direction @ normal)]),
        neighbours=np.zeros((1, 0), np.int64), used=np.zeros((1, 0), bool),
    )  # fmt: skip
    return VirtualRays(np.zeros((1, 3)), direction[None], np.array([reach]), np.zeros(1, np.int64), planes)


THIN = Spread(line_band_share=0.0)


def _free_voxels(rays: VirtualRays, settings: Deconvolution) -> tuple[np.ndarray, np.ndarray]:
    """Ray 0's Region II and Region I voxel indices, fused as build_map fuses it under the thin band."""
    err = settings.line_errors(rays, SONAR, RES)[0]
    got = reading_voxels(line_spec(SONAR), line_poses(rays.origins, rays.directions)[0], float(rays.ranges_m[0]), RES,
                         error_m=err, model=THIN)  # fmt: skip
    return got.ijk[got.region == 2], got.ijk[got.region == 1]


@pytest.mark.parametrize(
    ("incidence_deg", "trim_m", "free"),
    [
        # Facing: max(E(1.01) / 2, 2 voxels) = 0.04 m; Region II ends at 0.97, so voxels 0-47 (the 48th ends at
        # 0.98). The end voxel 50 is Region I, 48 and 49 untouched.
        (0.0, 0.04, 48),
        # At 60 deg the ray runs 2 voxels above the plane 0.08 m before its end: Region II ends at 0.93 (0-45).
        (60.0, 0.08, 46),
        # At 75 deg, 0.04 / cos 75 = 0.155 m: Region II ends at 0.855 (voxels 0-41).
        (75.0, 0.04 / math.cos(math.radians(75.0)), 42),
    ],
)
def test_a_rays_free_part_stops_two_voxels_above_its_plane(incidence_deg: float, trim_m: float, free: int) -> None:
    # A ray along +x from just off a voxel corner (no ties), its plane turned about z by the incidence.
    normal = turned(incidence_deg)
    rays = _one_ray(np.array([1.0, 0.0, 0.0]), normal, 1.01)
    rays = replace(rays, origins=np.array([[0.0, 0.005, 0.005]]))
    settings = THIN_BAND
    assert settings == Deconvolution(grazing_voxels=2.0)
    assert settings.line_errors(rays, SONAR, RES)[0] == pytest.approx(trim_m)
    ii, i1 = _free_voxels(rays, settings)
    assert ii[:, 0].tolist() == list(range(free))
    assert i1[:, 0].tolist() == [50]
    # The height of the ray above the plane where its free part ends: (A - r) cos(psi) >= 2 voxels.
    assert (1.01 - free * RES) * math.cos(math.radians(incidence_deg)) >= 2 * RES - 1e-12
    # Session 10's trim of one voxel carved further: to 0.99, 0.97 and 0.933.
    before, _ = _free_voxels(rays, replace(settings, grazing_voxels=1.0))
    assert len(before) == {0.0: 49, 60.0: 48, 75.0: 46}[incidence_deg]


@settings(max_examples=40, deadline=None)
@given(
    psi=st.floats(0.0, 75.0),
    azimuth=st.floats(0.0, 2 * math.pi),
    k=st.floats(0.0, 4.0),
    reach=st.floats(0.5, 4.0),
    tilt=st.floats(-0.6, 0.6),
)
def test_no_free_voxel_lies_within_the_trim_of_the_plane(psi: float, azimuth: float, k: float, reach: float,
                                                         tilt: float) -> None:  # fmt: skip
    # Each voxel of a ray's Region II holds a stretch of the ray at least k voxels above the plane (it ends
    # before (A - r) cos(psi) = k * res), so its centre lies within (res / 2) |n|_1 of a point that high.
    d = np.array([math.cos(tilt), 0.3 * math.sin(tilt), math.sin(tilt)])
    d /= np.linalg.norm(d)
    e1, e2 = tangent_basis(d[None])
    p = math.radians(psi)
    normal = math.cos(p) * d + math.sin(p) * (math.cos(azimuth) * e1[0] + math.sin(azimuth) * e2[0])
    rays = replace(_one_ray(d, normal, reach), origins=np.array([[0.0013, 0.0071, 0.0037]]))
    settings = Deconvolution(grazing_voxels=k)
    ii, _ = _free_voxels(rays, settings)
    hit = rays.hits[0]
    centres = centers_of(ii, RES)
    height = (hit - centres) @ normal  # the plane faces the ray: its points are at (hit - x) . n >= 0 before it
    assert np.all(height >= k * RES - 0.5 * RES * np.abs(normal).sum() - 1e-9)


def test_a_readings_least_spread_scales_with_the_neighbours_found() -> None:
    # Four neighbours a step h away on the axes: the cap of 4 was hit, so the reach is h and the least spread
    # (h / 8)^2; with room for more the search radius's (radius / 8)^2 as before.
    h, radius = 0.01, 0.05
    delta = np.array([[[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]]])
    has = np.ones((1, 4), bool)
    assert min_spread(delta, has, radius, 4)[0] == pytest.approx((h / 8) ** 2)
    assert min_spread(delta, has, radius, 32)[0] == pytest.approx((radius / 8) ** 2)
    # Their spread, h^2 / 2 across any direction, clears either.
    assert 0.5 * h * h > (radius / 8) ** 2


def test_a_wide_beam_on_a_fine_raster_gets_planes() -> None:
    # A 15 deg beam on a 2 deg PTZ raster looking down at a floor (issue 15's wide beams; the audit's kind-A
    # room): at tilts of 40-76 deg the pan steps shrink to 0.5-1.5 deg, so the 32 nearest readings are a few rows
    # of the 19 deg search radius. An eighth of the radius (2.3 deg) as their least spread refuses many; an
    # eighth of their own reach fits all.
    wide = replace(SONAR, half_angle_rad=math.radians(7.5))
    pan, tilt = (g.ravel() for g in np.meshgrid(np.radians(np.arange(-20, 21, 2.0)), np.radians(np.arange(40, 78, 2.0)),
                                                indexing="ij"))  # fmt: skip
    u = np.stack([np.cos(tilt) * np.cos(pan), np.cos(tilt) * np.sin(pan), -np.sin(tilt)], axis=1)
    floor = np.array([0.0, 0.0, -1.0])
    r = plane_echo(u, floor, 1.2, wide.half_angle_rad)
    radius = 2.5 * wide.half_angle_rad
    planes = local_planes(np.zeros_like(u), u, r, wide, radius_rad=radius, refine=5)
    assert planes.fitted.all()
    assert np.max(np.degrees(np.arccos(np.clip(planes.normal @ floor, -1, 1)))) < 1.0
    # Across their narrowest direction the neighbours found spread less than the radius's eighth at many.
    e1, e2 = tangent_basis(u)
    j = np.where(planes.used, planes.neighbours, 0)
    delta = np.stack([np.einsum("nkj,nj->nk", u[j], e1), np.einsum("nkj,nj->nk", u[j], e2)], axis=-1)
    spread = [np.linalg.eigvalsh(np.cov(delta[i][planes.used[i]].T, bias=True))[0] for i in range(len(u))]
    assert np.mean(np.sqrt(np.maximum(spread, 0.0)) < radius / 8) > 0.3
    # Neighbours all along one line (a pan sweep at tilt 0: a great circle) are still no plane, however many.
    a = np.radians(np.arange(-20, 21) * 0.5)
    line = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    flat = local_planes(np.zeros_like(line), line, plane_echo(line, turned(30.0), 1.2, wide.half_angle_rad), wide)
    assert flat.used.sum(axis=1).max() >= 30 and not flat.fitted.any()


def test_split_fuses_the_fitted_echoes_as_rays_and_the_rest_as_cones() -> None:
    u = raster_axes(BETA, 4)
    r = plane_echo(u, turned(20.0), 1.5, BETA)
    r[3] = np.inf  # a no-return: no plane
    d = Deconvolution()
    rays = d.rays(np.zeros_like(u), u, r, SONAR, RES)
    lonely = rays.planes.valid & ~rays.planes.fitted
    mine, keep = d.split(rays)
    assert np.array_equal(mine, rays.planes.valid & rays.planes.fitted)
    assert not mine[3] and not mine[lonely].any()
    assert np.array_equal(keep, mine[rays.source])
    usable = np.ones(len(u), bool)
    usable[5] = False  # the caller's own refusal (map_bag: a reading over the voxel limit)
    mine2, keep2 = d.split(rays, usable)
    assert not mine2[5] and np.array_equal(mine2, mine & usable)
    assert not np.isin(rays.source[keep2], [3, 5]).any()
    with pytest.raises(ArrayError, match=r"usable must be \(81,\) bool"):
        d.split(rays, usable[:-1])
    with pytest.raises(ArrayError, match="usable"):
        d.split(rays, usable.astype(int))
