import numpy as np
import pytest

from rescuemap.errors import ArrayError, ConfigError
from rescuemap.mapping.readings import ReadingBatch


def _batch(n: int = 3, sensor: str = "ir", t0: float = 0.0) -> ReadingBatch:
    poses = np.repeat(np.eye(4)[None], n, axis=0)
    return ReadingBatch(sensor, t0 + np.arange(n, dtype=float), np.linspace(1.0, 2.0, n), poses, poses,
                        np.zeros(n), np.zeros(n))  # fmt: skip


def test_a_batch_is_canonical_and_concatenates_in_order() -> None:
    # Lists and a float32 array on purpose: the batch makes them float64 arrays.
    b = ReadingBatch("ir", [0, 1], np.float32([1.0, np.nan]), [np.eye(4)] * 2, [np.eye(4)] * 2, [0, 0], [0, 0])  # type: ignore[arg-type]
    assert b.stamp_s.dtype == np.float64 and b.sensor2world.shape == (2, 4, 4) and np.isnan(b.distance_m[1])
    both = ReadingBatch.concatenate([_batch(), _batch(2, t0=5.0)])
    assert len(both) == 5 and both.stamp_s.tolist() == [0, 1, 2, 5, 6]
    assert both.select(both.distance_m >= 1.5).stamp_s.tolist() == [1, 2, 6] and len(ReadingBatch.empty("sonar")) == 0


def test_bad_batches() -> None:
    b = _batch()
    with pytest.raises(ArrayError, match=r"ReadingBatch\.sensor2world must have shape \(3, 4, 4\), got \(2, 4, 4\)"):
        ReadingBatch("ir", b.stamp_s, b.distance_m, b.sensor2world[:2], b.base2world, b.pan_rad, b.tilt_rad)
    with pytest.raises(ArrayError, match=r"ReadingBatch\.tilt_rad must be an array of float64"):
        ReadingBatch("ir", b.stamp_s, b.distance_m, b.sensor2world, b.base2world, b.pan_rad, ["a", "b", "c"])  # type: ignore[arg-type]  # strings on purpose
    with pytest.raises(ArrayError, match=r"stamp_s must be non-decreasing; stamp 2 \(0.5 s\) comes before stamp 1"):
        ReadingBatch("ir", np.array([0.0, 1.0, 0.5]), b.distance_m, b.sensor2world, b.base2world, b.pan_rad, b.tilt_rad)
    with pytest.raises(ArrayError, match="non-decreasing"):
        ReadingBatch.concatenate([_batch(t0=5.0), _batch()])
    with pytest.raises(ConfigError, match="nothing to concatenate"):
        ReadingBatch.concatenate([])
    with pytest.raises(ConfigError, match=r"different sensors: \['ir', 'sonar'\]"):
        ReadingBatch.concatenate([_batch(), _batch(sensor="sonar", t0=9.0)])
