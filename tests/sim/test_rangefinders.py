"""Ray patterns and the noise model, without physics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rescuemap.errors import ConfigError
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.sim import RangeNoise, SonarPattern, cone_directions


def test_usarsim_pattern_161_rays_inside_the_cone() -> None:
    pattern = SonarPattern()
    d = cone_directions(SONAR.half_angle_rad, pattern)
    assert d.shape == (161, 3)
    assert pattern.n_rays == 161
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_array_equal(d[0], (1.0, 0.0, 0.0))
    angles = np.arccos(np.clip(d[:, 0], -1, 1))
    assert angles.max() == pytest.approx(SONAR.half_angle_rad)
    rings = np.round(angles[1:] / (SONAR.half_angle_rad / 10)).astype(int)
    assert sorted(set(rings.tolist())) == list(range(1, 11))
    assert all((rings == k).sum() == 16 for k in range(1, 11))


def test_stagger_turns_odd_rings_by_half_a_step() -> None:
    a = cone_directions(0.1, SonarPattern(rings=2, rays_per_ring=4, stagger=False))
    b = cone_directions(0.1, SonarPattern(rings=2, rays_per_ring=4, stagger=True))
    np.testing.assert_allclose(a[5:], b[5:])  # ring 2 unchanged
    phi = np.degrees(np.arctan2(b[1:5, 2], b[1:5, 1]))
    np.testing.assert_allclose(np.sort(np.mod(phi, 360)), [45, 135, 225, 315])


def test_uniform_noise_bounds_and_spread() -> None:
    noise = RangeNoise(IR, np.random.default_rng(0))
    true = 2.5
    e = IR.error_at(true)
    r = np.array([noise.apply(true) for _ in range(20000)])
    assert np.all(np.abs(r - true) <= e + 1e-12)
    assert r.min() < true - 0.95 * e
    assert r.max() > true + 0.95 * e
    assert abs(r.mean() - true) < 4 * e / math.sqrt(3) / math.sqrt(len(r))
    assert r.std() == pytest.approx(e / math.sqrt(3), rel=0.03)


def test_gaussian_noise_is_clipped_to_the_error_bound() -> None:
    noise = RangeNoise(SONAR, np.random.default_rng(1), kind="gaussian")
    r = np.array([noise.apply(4.0) for _ in range(20000)])
    e = SONAR.error_at(4.0)
    assert np.all(np.abs(r - 4.0) <= e + 1e-12)
    assert r.std() == pytest.approx(e / 3, rel=0.05)


def test_ideal_sensors_and_saturation() -> None:
    rng = np.random.default_rng(2)
    state = rng.bit_generator.state
    assert RangeNoise(IR, rng, error_scale=0.0).apply(1.2345) == 1.2345
    assert RangeNoise(IR.ideal(), rng).apply(1.2345) == 1.2345
    assert rng.bit_generator.state == state  # ideal sensors draw nothing
    noise = RangeNoise(IR, rng)
    assert noise.apply(IR.max_range_m) == IR.max_range_m  # no echo stays "no echo"
    assert noise.apply(-math.inf) == -math.inf
    near_max = [noise.apply(4.999) for _ in range(200)]
    assert max(near_max) < IR.max_range_m  # an echo is never turned into a no-return
    with pytest.raises(ConfigError, match="noise"):
        RangeNoise(IR, rng, kind="pink")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="sonar rings"):
        SonarPattern(rings=-1)
