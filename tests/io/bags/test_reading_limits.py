"""map-bag's bound per reading: implausible variances and range limits skipped and counted, huge cones never
allocated, a bag of adversarial messages mapped under a 2 GB address-space limit (issue 16, item 1)."""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest
from bag_scenes import T0_S, tf_msg

from rescuemap.agent.replay import map_bag
from rescuemap.cli import main
from rescuemap.errors import ConfigError
from rescuemap.io.bags import INFRARED, RANGE_TYPE, ULTRASOUND, open_bag, read_bag
from rescuemap.mapping.voxelmap import VoxelMap

T0 = int(T0_S * 1e9)
IDENT = (0.0, 0.0, 0.0, 1.0)

#: (radiation_type, field_of_view rad, max_range m, range m, variance m^2, the reason it is skipped or None).
ADVERSARIAL = [
    (ULTRASOUND, 0.0873, 5.0, 1.0, 900.0, "implausible_error"),  # E = 60 m: 60.6 M voxels for three, before
    (ULTRASOUND, 0.0873, 5.0, 1.5, 900.0, "implausible_error"),
    (ULTRASOUND, 0.0873, 5.0, 2.0, 900.0, "implausible_error"),
    (ULTRASOUND, 0.0873, 5.0, 1.0, 1e6, "implausible_error"),  # E = 2 km: a MemoryError, before
    (ULTRASOUND, 0.0873, 1000.0, 100.0, 0.0, "implausible_range"),  # a 100 m cone: a MemoryError, before
    (INFRARED, 0.0, 1e9, 2.0, 0.0, "implausible_range"),  # a range no grid holds
    (ULTRASOUND, 2.0, 50.0, 49.0, 0.0, "too_large"),  # within the limits, a 57-degree cone of 49 m: 1.6e10 voxels
    (ULTRASOUND, 2.0, 50.0, math.inf, 0.0, "too_large"),  # its no-return
    (ULTRASOUND, 0.0873, 5.0, 2.0, 0.01, None),  # E = 0.2 m: fused with its own error
    (ULTRASOUND, 0.0873, 5.0, 2.5, 0.0, None),  # the error curve
    (INFRARED, 0.0, 5.0, 3.0, 0.0, None),
]


Message = tuple[int, float, float, float, float, str | None]


def adversarial_bag(path: Path, messages: list[Message] = ADVERSARIAL) -> Path:
    """A Jazzy bag of one sensor frame on a robot standing at (1, 1, 0) and ``messages`` (as ADVERSARIAL's)."""
    with open_bag(path, distro="jazzy") as bw:
        bw.write("/tf_static", "tf2_msgs/msg/TFMessage", tf_msg(bw, [(T0, "base_link", "sonar", (0.1, 0, 0.2), IDENT)]),
                 T0, latched=True)  # fmt: skip
        for k in range(2):
            t = T0 + k * 10**10
            bw.write("/tf", "tf2_msgs/msg/TFMessage", tf_msg(bw, [(t, "world", "base_link", (1, 1, 0), IDENT)]), t)
        for k, (rad, fov, rmax, value, var, _) in enumerate(messages):
            stamp = T0 + (k + 1) * 10**8
            msg = bw.typestore.types[RANGE_TYPE](header=bw.header(stamp, "sonar"), radiation_type=rad,
                                                 field_of_view=fov, min_range=0.0, max_range=rmax, range=value,
                                                 variance=var)  # fmt: skip
            bw.write("/range", RANGE_TYPE, msg, stamp)
    return path


def expected_skips() -> dict[str, int]:
    out: dict[str, int] = {}
    for *_, why in ADVERSARIAL:
        if why:
            out[why] = out.get(why, 0) + 1
    return out


def test_each_adversarial_message_is_skipped_by_its_reason(tmp_path: Path) -> None:
    m = VoxelMap(0.02, "logodds")
    report = map_bag(read_bag(adversarial_bag(tmp_path / "b")), m)
    assert report.skipped == expected_skips() == {"implausible_error": 4, "implausible_range": 2, "too_large": 2}
    assert report.fused == 3 and report.variance_used == 1
    (topic,) = report.topics
    assert topic.to_dict()["first_skipped"] == {"implausible_error": 0, "implausible_range": 4, "too_large": 6}
    assert report.to_dict()["limits"] == {"max_range_m": 50.0, "max_error_m": 1.0, "max_reading_voxels": 4194304}
    assert 0 < len(m) < 20_000  # the three good readings only


#: Readings with a variance of their own (E = 2 sqrt(0.01) = 0.2 m, within --max-error) that the map skips:
#: too large (a 57-degree cone of 49 m, and its no-return), NaN (REP 117 invalid); two fused with it.
OWN_VARIANCE = [
    (ULTRASOUND, 0.0873, 5.0, 2.0, 0.01, None),
    (ULTRASOUND, 2.0, 50.0, 49.0, 0.01, "too_large"),
    (ULTRASOUND, 0.0873, 5.0, math.nan, 0.01, "invalid"),
    (ULTRASOUND, 2.0, 50.0, math.inf, 0.01, "too_large"),
    (INFRARED, 0.0, 5.0, 3.0, 0.01, None),
]


def test_a_skipped_reading_did_not_use_its_variance_and_is_named_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = adversarial_bag(tmp_path / "b", OWN_VARIANCE)
    report = map_bag(read_bag(bag), VoxelMap(0.02, "logodds"))
    assert report.skipped == {"too_large": 2, "invalid": 1} and report.fused == 2
    assert report.variance_used == 2  # the two fused, not the three skipped
    assert report.topics[0].first_skipped == {"too_large": 1, "invalid": 2}
    assert main(["map-bag", str(bag), "--out", str(tmp_path / "m.npz"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert (
        "/range: IR line (INFRARED) + sonar cone (ULTRASOUND), frame sonar: 5 messages, 2 fused (0 no return), "
        "skipped: invalid 1 (first: message 2), too_large 2 (first: message 1)\n"
    ) in out
    assert "  2 with their own error from the message's variance (E = 2 sqrt(variance))" in out


def test_the_limits_are_parameters(tmp_path: Path) -> None:
    contents = read_bag(adversarial_bag(tmp_path / "b"))
    # Looser limits let the 60 m error through: clipped at the sensor's reach, a 5 m cone, not 60 m.
    m = VoxelMap(0.05, "logodds")
    report = map_bag(contents, m, max_error_m=100.0, max_reading_voxels=10**6)
    assert report.skipped == {"implausible_error": 1, "implausible_range": 2, "too_large": 2}
    assert report.fused == 6
    assert float(m.centers()[:, 0].max()) < 1.1 + 5.0 + 0.05 + 0.025 + 0.05
    # A stricter voxel limit skips the good cones as well, counted the same way.
    report = map_bag(contents, VoxelMap(0.05, "logodds"), max_reading_voxels=200)  # the 3 m line: 186
    assert report.skipped["too_large"] == 4 and report.fused == 1
    for kw in ({"max_range_m": 0.0}, {"max_error_m": math.nan}, {"max_reading_voxels": 0}):
        with pytest.raises(ConfigError, match=next(iter(kw))):
            map_bag(contents, VoxelMap(0.05), **kw)


def test_map_bag_names_the_limits_in_its_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = adversarial_bag(tmp_path / "b")
    assert main(["map-bag", str(bag), "--out", str(tmp_path / "m.npz"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "limits per reading: --max-range 50 m, --max-error 1 m, --max-reading-voxels 4194304" in out
    assert "implausible_error: 4" in out and "implausible_range: 2" in out and "too_large: 2" in out
    assert main(["map-bag", str(bag), "--out", str(tmp_path / "n.npz"), "--no-progress", "--max-range", "2000",
                 "--max-error", "5000", "--json"]) == 0  # fmt: skip
    d = json.loads(capsys.readouterr().out)
    assert d["limits"] == {"max_range_m": 2000.0, "max_error_m": 5000.0, "max_reading_voxels": 4194304}
    # The 100 m cone of the 1000 m sonar is now too large, and the 1e9 m IR still implausible.
    assert d["skipped"] == {"implausible_range": 1, "too_large": 3}
    assert main(["map-bag", str(bag), "--out", str(tmp_path / "o.npz"), "--max-range", "-1"]) == 1
    assert "--max-range must be > 0" in capsys.readouterr().err
    assert not (tmp_path / "o.npz").exists()


_CHILD = """
import json, resource, sys
limit = 2 * 1024**3
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
from rescuemap.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_an_adversarial_bag_maps_under_a_2_gb_address_space(tmp_path: Path) -> None:
    bag = adversarial_bag(tmp_path / "b")
    out = tmp_path / "m.npz"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    res = subprocess.run(
        [sys.executable, "-c", _CHILD, "map-bag", str(bag), "--out", str(out), "--no-progress", "--json",
         "--resolution", "0.01"],
        capture_output=True, text=True, env=env, timeout=300, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    d = json.loads(res.stdout)
    assert d["skipped"] == expected_skips()
    assert d["fused"] == 3 and out.exists()
    # The child really ran under the limit: a process that asks for more than 2 GB fails there.
    probe = subprocess.run(
        [sys.executable, "-c", "import resource; l = 2 * 1024**3; resource.setrlimit(resource.RLIMIT_AS, (l, l));"
         "b = bytearray(3 * 1024**3)"], capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert probe.returncode != 0 and "MemoryError" in probe.stderr
    assert resource.getrlimit(resource.RLIMIT_AS)[0] != 2 * 1024**3  # the limit was the child's only
