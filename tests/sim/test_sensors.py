"""Readings against analytic distances, the sonar's min-over-cone, specular echoes, min range, frame chain."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rescuemap.arenas import Arena, Box
from rescuemap.geometry.frames import sensor2world, transform_points
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.sim import MujocoBackend, SimConfig

from ._helpers import post, sensor_ray_distance_to_wall, wall_arena

IDEAL = SimConfig(error_scale=0.0)


def test_ir_and_sonar_facing_a_wall_read_the_analytic_distance(wall: Arena) -> None:
    b = MujocoBackend(wall, config=IDEAL)
    b.set_ptz(0.0, 0.0)
    b.settle()
    ir = sensor_ray_distance_to_wall(b.site_pose("ir"))
    sonar = sensor_ray_distance_to_wall(b.site_pose("sonar"))
    assert ir == pytest.approx(2.99 - 0.36, abs=2e-3)  # the sensors are 0.36 m ahead of base_link
    assert b.read_ir() == pytest.approx(ir, abs=1e-9)
    assert b.read_sonar() == pytest.approx(sonar, abs=1e-9)  # a square-on wall: the axis is the shortest ray


@pytest.mark.parametrize("pan", [0.0, 0.3, -0.25])
def test_noise_bounds_hold_over_many_draws(wall: Arena, pan: float) -> None:
    b = MujocoBackend(wall, config=SimConfig(noise_seed=5))
    b.set_ptz(pan, 0.05)
    b.settle()
    for read, true, spec in ((b.read_ir, b.true_ir(), IR), (b.read_sonar, b.true_sonar(), SONAR)):
        e = float(spec.error_at(true))
        r = np.array([read() for _ in range(3000)])
        assert np.all(np.abs(r - true) <= e + 1e-12)
        assert r.min() < true - 0.9 * e
        assert r.max() > true + 0.9 * e
        assert abs(r.mean() - true) < 0.1 * e


def test_nothing_within_range_reads_max_range() -> None:
    b = MujocoBackend(wall_arena(), config=SimConfig(noise_seed=1))
    b.set_ptz(0.0, -math.pi / 2 + 0.05)  # looking almost straight up
    b.settle()
    assert b.read_ir() == IR.max_range_m
    assert b.read_sonar() == SONAR.max_range_m


def test_sonar_returns_the_shortest_hit_in_its_cone() -> None:
    # A thin post 1.5 m ahead, 0.03 rad off the axis: inside the sonar's cone (beta 0.0437), off the IR line.
    x, off = 1.86, 0.03
    arena = wall_arena(post("post_0", x, 1.5 * math.tan(off) + 0.0, radius=0.01))
    b = MujocoBackend(arena, config=IDEAL)
    b.set_ptz(0.0, 0.0)
    b.settle()
    o = b.site_pose("sonar")[:3, 3]
    nearest = math.hypot(x - o[0], 1.5 * math.tan(off) - o[1]) - 0.01
    assert b.read_ir() == pytest.approx(sensor_ray_distance_to_wall(b.site_pose("ir")), abs=1e-9)
    s = b.read_sonar()
    assert nearest - 1e-9 <= s <= nearest + 0.002
    # Turned away by more than the half beam, the sonar no longer sees the post.
    b.set_ptz(-0.08, 0.0)
    b.settle()
    assert b.read_sonar() > 2.5


def test_sonar_sees_an_edge_off_axis() -> None:
    # A box to the left whose right edge is 0.025 rad off the sonar's axis, 1.2 m ahead.
    o_x, d = 0.36, 1.2
    edge_y = d * math.tan(0.025)
    box = Box("box_0", center=(o_x + d + 0.1, edge_y + 0.5, 0.5), half_size=(0.1, 0.5, 0.5))
    b = MujocoBackend(wall_arena(box), config=IDEAL)
    b.set_ptz(0.0, 0.0)
    b.settle()
    o = b.site_pose("sonar")[:3, 3]
    nearest = math.hypot(o_x + d - o[0], max(0.0, edge_y - o[1]))
    assert b.read_ir() > 2.5  # the IR passes beside the edge
    assert nearest - 1e-9 <= b.read_sonar() <= nearest / math.cos(SONAR.half_angle_rad) + 1e-6


def test_specular_sonar_loses_oblique_echoes() -> None:
    arena = wall_arena(wall_yaw=math.radians(60.0))  # the wall's normal is 60 degrees off the sonar's axis
    plain = MujocoBackend(arena, config=IDEAL)
    strict = MujocoBackend(arena, config=dataclasses.replace(IDEAL, sonar_max_incidence_rad=math.radians(45)))
    loose = MujocoBackend(arena, config=dataclasses.replace(IDEAL, sonar_max_incidence_rad=math.radians(75)))
    for b in (plain, strict, loose):
        b.set_ptz(0.0, 0.0)
        b.settle()
    assert plain.read_sonar() < 3.0
    assert strict.read_sonar() == SONAR.max_range_m
    assert loose.read_sonar() == pytest.approx(plain.read_sonar(), abs=1e-9)
    assert strict.read_ir() == pytest.approx(plain.read_ir())  # the IR has no specular model


def test_minimum_range_gives_too_close(wall: Arena) -> None:
    near = dataclasses.replace(IR, min_range_m=3.0)
    b = MujocoBackend(wall, ir=near, config=SimConfig(noise_seed=3))
    b.set_ptz(0.0, 0.0)
    b.settle()
    assert b.read_ir() == -math.inf
    ok = MujocoBackend(wall, ir=dataclasses.replace(IR, min_range_m=1.0), config=SimConfig(noise_seed=3))
    ok.set_ptz(0.0, 0.0)
    ok.settle()
    assert 1.0 <= ok.read_ir() < 5.0


def test_sensor_sites_sit_where_the_frame_chain_says() -> None:
    b = MujocoBackend("yellow", config=IDEAL)
    rng = np.random.default_rng(0)
    for pan, tilt in rng.uniform(-math.pi / 2, math.pi / 2, (12, 2)):
        b.set_ptz(float(pan), float(tilt))
        b.settle()
        p, t, settled = b.ptz_state()
        assert settled
        assert abs(p - pan) < 2e-4
        assert abs(t - tilt) < 2e-4
        for spec in (SONAR, IR):
            np.testing.assert_allclose(
                b.site_pose(spec.name), sensor2world(b.pose(), p, t, spec.mount_xyz_m), atol=1e-9
            )
            np.testing.assert_allclose(
                b.site_pose(spec.name), sensor2world(b.pose(), pan, tilt, spec.mount_xyz_m), atol=2e-4
            )


def test_positive_tilt_points_down() -> None:
    b = MujocoBackend("yellow", config=IDEAL)
    b.set_ptz(0.0, 0.5)
    b.settle()
    assert b.site_pose("ir")[2, 0] == pytest.approx(-math.sin(0.5), abs=1e-3)
    b.set_ptz(0.5, 0.0)
    b.settle()
    yaw = math.atan2(b.pose()[1, 0], b.pose()[0, 0])
    heading = math.atan2(b.site_pose("ir")[1, 0], b.site_pose("ir")[0, 0])
    turn = (heading - yaw + math.pi) % (2 * math.pi) - math.pi
    assert turn == pytest.approx(0.5, abs=1e-3)  # positive pan turns left


@pytest.mark.parametrize("name", ["yellow", "red"])
def test_reading_end_points_land_on_the_true_surface(name: str) -> None:
    b = MujocoBackend(name, config=IDEAL)
    arena = b.arena
    rng = np.random.default_rng(1)
    ir_ends, sonar_ends, sonar_slack = [], [], []
    for pan, tilt in rng.uniform((-math.pi / 2, -0.6), (math.pi / 2, math.pi / 2), (40, 2)):
        b.set_ptz(float(pan), float(tilt))
        b.settle()
        p, t, _ = b.ptz_state()
        ir, sonar = b.read_ir(), b.read_sonar()
        if ir < IR.max_range_m:
            ir_ends.append(transform_points(sensor2world(b.pose(), p, t, IR.mount_xyz_m), [ir, 0, 0]))
        if sonar < SONAR.max_range_m:
            sonar_ends.append(transform_points(sensor2world(b.pose(), p, t, SONAR.mount_xyz_m), [sonar, 0, 0]))
            sonar_slack.append(2 * sonar * math.sin(SONAR.half_angle_rad / 2))
    assert len(ir_ends) > 30
    assert len(sonar_ends) > 30
    np.testing.assert_array_less(arena.surface_distance(np.array(ir_ends)), 1e-6)
    # The sonar's shortest hit is somewhere in the cone, at the reading's distance: the axis end point is
    # within the chord 2 r sin(beta / 2) of it.
    assert np.all(arena.surface_distance(np.array(sonar_ends)) <= np.array(sonar_slack) + 1e-6)


def test_every_sonar_ray_hit_lies_on_the_true_surface() -> None:
    b = MujocoBackend("orange", config=IDEAL)
    b.set_ptz(0.4, 0.3)
    b.settle()
    b.read_sonar()
    dist, _, dirs = b.sonar_rangefinder.cast()
    hit = np.isfinite(dist)
    origin = b.site_pose("sonar")[:3, 3]
    ends = origin + dirs[hit] * dist[hit, None]
    assert hit.sum() > 100
    np.testing.assert_array_less(b.arena.surface_distance(ends), 1e-6)
