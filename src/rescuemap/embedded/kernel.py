"""The host side of the embedded mapping kernel (``kernel.asm``): configure it, feed it readings, read its
map.

:class:`KernelConfig` turns sensor specs and a resolution into the ``.const`` values of the assembly (every
real rounded once to Q16.16); :class:`EmbeddedMapper` is the robot's hardware abstraction layer: it writes a
reading, the pose and the PTZ angles into the peripheral words, runs the kernel's entry point on the emulated
CPU, and reads the point store back as voxel indices and probabilities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from typing import Literal

import numba as nb
import numpy as np
from numpy.typing import NDArray

from rescuemap.config import check_int, check_range
from rescuemap.embedded.assembler import Program, assemble
from rescuemap.embedded.fixedpoint import ONE, from_fixed, to_fixed
from rescuemap.embedded.machine import Machine, RunStats
from rescuemap.embedded.peripherals import pose_words
from rescuemap.errors import ConfigError, MachineError
from rescuemap.frames import PtzGeometry
from rescuemap.grid import check_resolution
from rescuemap.sensors import IR, SONAR, SensorSpec

__all__ = ["KEY_RANGE", "EmbeddedMapper", "KernelConfig", "decode_keys", "kernel_source"]

#: Voxel index ranges the kernel's 31-bit keys hold: i and j in [-1024, 1023], k in [-256, 254].
KEY_RANGE = ((-1024, 1023), (-1024, 1023), (-256, 254))
#: Points per index entry: the index lists every 16th point of the list.
INDEX_STEP = 16
#: Words of data memory per stored point: key, probability, next, previous, and 1/16 of an index entry.
WORDS_PER_POINT = 4 + 1 / INDEX_STEP


@nb.njit(cache=True, nogil=True)
def _list_order(next_slot: NDArray[np.int64], n: int) -> NDArray[np.int64]:
    """The first ``n`` slots of the list from the head (slot 0), following ``next_slot``."""
    out = np.empty(n, np.int64)
    s = next_slot[0]
    for i in range(n):
        out[i] = s
        s = next_slot[s]
    return out


def kernel_source() -> str:
    """The text of ``kernel.asm``, the kernel's commented assembly."""
    return resources.files("rescuemap.embedded").joinpath("kernel.asm").read_text(encoding="utf-8")


def _q(x: float) -> int:
    """The Q16.16 word of a real."""
    return int(to_fixed(x))


def decode_keys(keys: NDArray[np.int64]) -> NDArray[np.int64]:
    """Voxel indices (n, 3) of kernel keys (n,): ``(i + 1024) << 20 | (j + 1024) << 9 | (k + 256)``."""
    k = np.asarray(keys, dtype=np.int64)
    return np.stack([(k >> 20) - 1024, ((k >> 9) & 2047) - 1024, (k & 511) - 256], axis=1)


@dataclass(frozen=True)
class KernelConfig:
    """Parameters of the kernel, as the assembly's constants.

    Attributes:
        resolution_m: voxel edge (m); its inverse is held in Q16.16 (exact for 0.02 and 0.01 m).
        capacity: points the store can hold (4 1/16 words each).
        sonar, ir: the sensors (max range, error at max range, half angle, mount): both must have the same
            max range and error (one model constant each in the kernel, as in the thesis's Table 10).
        max_occupied: cap of Region I; prior: P_-1 of a voxel never seen (thesis: max_occupied).
        ptz: where the pan-tilt unit sits on the robot.
    """

    resolution_m: float = 0.02
    capacity: int = 65536
    sonar: SensorSpec = SONAR
    ir: SensorSpec = IR
    max_occupied: float = 0.98
    prior: float = 0.98
    ptz: PtzGeometry = field(default_factory=PtzGeometry)

    def __post_init__(self) -> None:
        check_resolution(self.resolution_m)
        if not (self.resolution_m >= 0.005):
            raise ConfigError(f"resolution_m must be >= 0.005 for the kernel, got {self.resolution_m}")
        check_int("capacity", self.capacity, 1, 1 << 24)
        check_range("max_occupied", self.max_occupied, 0.0, 1.0)
        check_range("prior", self.prior, 1e-4, 1.0 - 1e-4)
        if self.sonar.kind != "cone" or self.ir.kind != "line":
            raise ConfigError("sonar must be a cone sensor and ir a line sensor")
        if (self.sonar.max_range_m, self.sonar.max_error_m) != (self.ir.max_range_m, self.ir.max_error_m):
            raise ConfigError("sonar and ir must share max_range_m and max_error_m in the kernel")
        if self.ir.mount_xyz_m[1] != 0.0 or self.sonar.mount_xyz_m[1] != 0.0:
            raise ConfigError("the kernel assumes sensors mounted at y = 0 on the tilt link")
        if self.ptz.ptz_xyz_m[1] != 0.0:
            raise ConfigError("the kernel assumes the PTZ at y = 0 on base_link")
        if not self.ir.angular_term:
            raise ConfigError("the kernel implements the IR's angular term as 1 (angular_term=True)")

    def spec(self, sensor: str) -> SensorSpec:
        """The spec of ``sensor`` (``sonar`` or ``ir``)."""
        if sensor == "sonar":
            return self.sonar
        if sensor == "ir":
            return self.ir
        raise ConfigError(f"sensor must be sonar or ir, got {sensor!r}")

    @property
    def column_shift(self) -> int:
        """log2 of the length unit of the column quadratic, so that lengths / 2^shift stay below 128."""
        longest = (self.sonar.max_range_m * 1.02 + self.resolution_m) / self.resolution_m
        return max(0, math.ceil(math.log2(longest / 128.0)))

    def defines(self) -> dict[str, int]:
        """The ``.const`` values of ``kernel.asm`` for this configuration (Q16.16 words)."""
        beta = self.sonar.half_angle_rad
        return {
            "CAP": self.capacity,
            "IDXCAP": self.capacity // INDEX_STEP + 2,
            "INVRES": _q(1.0 / self.resolution_m),
            "RMAX": _q(self.sonar.max_range_m),
            "EMAX": _q(self.sonar.max_error_m),
            "COTB": _q(1.0 / math.tan(beta)),
            "INVB": _q(1.0 / beta),
            "TANB": _q(math.tan(beta)),
            "SINB": _q(math.sin(beta)),
            "COSB": _q(math.cos(beta)),
            "MAXOCC": _q(self.max_occupied),
            "PRIOR": _q(self.prior),
            "NPRIOR": ONE - _q(self.prior),
            "PTZX": _q(self.ptz.ptz_xyz_m[0]),
            "PTZZ": _q(self.ptz.ptz_xyz_m[2]),
            "SONAR_MX": _q(self.sonar.mount_xyz_m[0]),
            "SONAR_MZ": _q(self.sonar.mount_xyz_m[2]),
            "IR_MX": _q(self.ir.mount_xyz_m[0]),
            "IR_MZ": _q(self.ir.mount_xyz_m[2]),
            "QSH": self.column_shift,
        }

    def program(self) -> Program:
        """The kernel assembled for this configuration."""
        return assemble(kernel_source(), source="kernel.asm", defines=self.defines())


class EmbeddedMapper:
    """The kernel running on the emulated CPU, with its point store kept between readings."""

    def __init__(self, config: KernelConfig | None = None, *, program: Program | None = None) -> None:
        self.config = config if config is not None else KernelConfig()
        self.program = program if program is not None else self.config.program()
        self.machine = Machine(self.program)
        self.init_stats = self.machine.run("store_init")

    def reading(
        self,
        sensor: Literal["sonar", "ir"],
        distance_m: float,
        xyz_m: tuple[float, float, float],
        rpy_rad: tuple[float, float, float],
        pan_rad: float,
        tilt_rad: float,
        *,
        engine: Literal["numba", "python"] = "numba",
    ) -> RunStats:
        """Fuse one reading (metres; >= max range is a no-return) taken at a robot pose and PTZ angles.

        The caller classifies readings first (REP 117): NaN, -Inf and out-of-range values have no place here.
        Raises :class:`MachineError` if the store is full or the beam leaves the key range.
        """
        spec = self.config.spec(sensor)
        if not (0.0 <= distance_m <= spec.max_range_m):
            raise ConfigError(f"{sensor} reading must be within [0, {spec.max_range_m}] m, got {distance_m!r}")
        m = self.machine
        for name, value in pose_words(xyz_m, rpy_rad, pan_rad, tilt_rad).items():
            m.poke(name, value)
        m.poke(sensor, int(to_fixed(distance_m)))
        stats = m.run(f"{sensor}_reading", engine=engine)
        if m.peek("st_range"):
            m.poke("st_range", 0)
            raise MachineError(
                f"the {sensor} beam from {xyz_m} leaves the store's key range "
                f"(i, j within +-1024, k within -256..254 voxels of {self.config.resolution_m} m)"
            )
        if m.peek("st_full"):
            raise MachineError(f"the point store is full ({self.config.capacity} points)")
        return stats

    @property
    def size(self) -> int:
        """Points in the store."""
        return self.machine.peek("st_n") - 2

    def slots(self) -> NDArray[np.int64]:
        """Store slots (n,) of the points in list order (ascending keys)."""
        return _list_order(self.machine.array("st_next"), self.size)

    def points(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Voxel indices (n, 3) int64 and P(occupied) (n,) float64 of the stored points, in key order."""
        m = self.machine
        slots = self.slots()
        keys = m.array("st_key")[slots]
        p = from_fixed(m.array("st_p")[slots])
        return decode_keys(keys), p

    def sensor_frame(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The last reading's sensor origin (3,) in metres and unit axis (3,), as the kernel computed them."""
        m = self.machine
        origin = from_fixed([m.peek(n) for n in ("sx", "sy", "sz")]) * self.config.resolution_m
        axis = np.array([m.peek(n) for n in ("dx", "dy", "dz")], dtype=np.float64) / ONE
        return origin, axis

    @property
    def data_words(self) -> int:
        """Data memory the kernel and its store occupy (words), the store at its full capacity."""
        return self.program.data_words

    def words_in_use(self) -> int:
        """Data words in use: everything but the store's free slots and free index entries."""
        free = self.config.capacity - self.size
        free_index = self.program.sizes["st_idx"] - self.machine.peek("nidx")
        return self.program.data_words - 4 * free - free_index
