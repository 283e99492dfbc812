"""A batch of range readings with where they were taken from: what the agent records, what bags carry.

Columnar (one array per field) so that a whole scan moves through numpy at once; validated at construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_array
from rescuemap.errors import ArrayError, ConfigError

__all__ = ["ReadingBatch"]


@dataclass(frozen=True, eq=False)
class ReadingBatch:
    """Readings of one sensor, in time order.

    Attributes:
        sensor: frame name of the sensor (``sonar`` or ``ir``).
        stamp_s: (n,) float64 seconds (simulation or ROS time), non-decreasing.
        distance_m: (n,) float64 readings in metres, REP 117 values allowed (NaN, +-Inf).
        sensor2world: (n, 4, 4) float64 pose of the sensor frame in ``world`` at each reading.
        base2world: (n, 4, 4) float64 pose of ``base_link`` in ``world`` (the ground-truth pose).
        pan_rad, tilt_rad: (n,) float64 PTZ angles at each reading.

    Raises:
        ArrayError: a field is not numeric or not of its shape (``n`` is the number of distances), or the stamps
            decrease.
    """

    sensor: str
    stamp_s: NDArray[np.float64]
    distance_m: NDArray[np.float64]
    sensor2world: NDArray[np.float64]
    base2world: NDArray[np.float64]
    pan_rad: NDArray[np.float64]
    tilt_rad: NDArray[np.float64]

    def __post_init__(self) -> None:
        n = np.asarray(self.distance_m).reshape(-1).size
        for name, shape in (
            ("stamp_s", (n,)),
            ("distance_m", (n,)),
            ("sensor2world", (n, 4, 4)),
            ("base2world", (n, 4, 4)),
            ("pan_rad", (n,)),
            ("tilt_rad", (n,)),
        ):
            # Non-finite values are the readers' business: REP 117 readings, poses checked where they are used.
            arr = check_array(f"ReadingBatch.{name}", getattr(self, name), shape, finite=False)
            object.__setattr__(self, name, arr)
        if n > 1 and not np.all(np.diff(self.stamp_s) >= 0):
            i = int(np.argmin(np.diff(self.stamp_s) >= 0))
            raise ArrayError(
                f"ReadingBatch.stamp_s must be non-decreasing; stamp {i + 1} ({self.stamp_s[i + 1]} s) comes before "
                f"stamp {i} ({self.stamp_s[i]} s)"
            )

    def __len__(self) -> int:
        return int(self.distance_m.size)

    @classmethod
    def empty(cls, sensor: str) -> ReadingBatch:
        """A batch with no readings."""
        z = np.empty(0)
        return cls(sensor, z, z, np.empty((0, 4, 4)), np.empty((0, 4, 4)), z, z)

    @classmethod
    def concatenate(cls, batches: list[ReadingBatch]) -> ReadingBatch:
        """One batch of several of the same sensor, in the given order.

        Raises:
            ConfigError: ``batches`` is empty or holds readings of different sensors.
            ArrayError: the stamps decrease from one batch to the next.
        """
        if not batches:
            raise ConfigError("nothing to concatenate")
        names = {b.sensor for b in batches}
        if len(names) != 1:
            raise ConfigError(f"cannot concatenate readings of different sensors: {sorted(names)}")
        cat = {
            f: np.concatenate([getattr(b, f) for b in batches])
            for f in ("stamp_s", "distance_m", "sensor2world", "base2world", "pan_rad", "tilt_rad")
        }
        return cls(batches[0].sensor, **cat)

    def select(self, mask: ArrayLike) -> ReadingBatch:
        """The readings where ``mask`` (n,) is true (or at the given indices)."""
        m = np.asarray(mask)
        return ReadingBatch(
            self.sensor,
            self.stamp_s[m],
            self.distance_m[m],
            self.sensor2world[m],
            self.base2world[m],
            self.pan_rad[m],
            self.tilt_rad[m],
        )
