"""The kernel's line against the desktop's at readings that end exactly on a voxel face: the desktop makes the
end point's voxel Region I (``mapping.sensor_model``'s line rule); the kernel has the crossing's rule alone,
which agrees wherever E > 0, and the kernel refuses sensors without an error."""

from __future__ import annotations

import math

import pytest

from rescuemap.embedded.assembler import Program
from rescuemap.embedded.crosscheck import check_reading
from rescuemap.embedded.kernel import EmbeddedMapper, KernelConfig
from rescuemap.errors import ConfigError
from rescuemap.mapping.sensors import IR, SONAR

RES = 0.25  # a power of two: the machine's sensor origin and the faces are exact in binary for the desktop too
Pose = tuple[tuple[float, float, float], tuple[float, float, float], float, float]
POSES: list[Pose] = [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0), ((0.1, 0.3, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)]


CONFIG = KernelConfig(resolution_m=RES, capacity=4096)


@pytest.fixture(scope="module")
def program() -> Program:
    return CONFIG.program()


@pytest.mark.parametrize("pose", POSES)
def test_readings_ending_on_a_face_give_the_same_voxels_on_both(program: Program, pose: Pose) -> None:
    """The IR along +x (level robot, PTZ at 0: the axis exact), its reading ending 1, 3 and 8 faces beyond the
    origin's voxel: the same voxels in the same regions on both, within the tolerance."""
    em = EmbeddedMapper(CONFIG, program=program)
    em.reading("ir", 1.0, *pose)
    s, d = em.sensor_frame()
    assert list(d) == [1.0, 0.0, 0.0]
    for faces in (1, 3, 8):
        reading = (math.floor(s[0] / RES) + faces) * RES - s[0]
        c = check_reading(CONFIG, "ir", reading, *pose, mapper=EmbeddedMapper(CONFIG, program=program))
        assert c.passed and c.n_common == c.n_desktop == c.n_machine == faces + 1
        assert c.only_desktop == c.only_machine == 0


def test_the_kernel_refuses_sensors_without_an_error() -> None:
    with pytest.raises(ConfigError, match=r"the kernel needs sensors with an error \(max_error_m > 0, got 0.0\)"):
        KernelConfig(resolution_m=RES, sonar=SONAR.ideal(), ir=IR.ideal())
