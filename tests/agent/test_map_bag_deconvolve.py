"""``map_bag(..., deconvolve=True)`` and ``rescuemap map-bag --deconvolve`` (the default preset's default,
``--no-deconvolve`` to turn it off) on a small PTZ raster of the box room
(ideal first echoes, a few sonar readings turned into no-returns): the sonar's echoes with a fitted local plane
are fused as their virtual rays in the echo's place, the others and the no-returns as cones, in topic or stamp
order; the report counts them."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from bag_scenes import T0_S
from scipy.spatial import cKDTree
from target_bags import first_echoes, surface_points

from rescuemap.agent.replay import map_bag, recorded_spec
from rescuemap.arenas.synthetic import BoxRoom, raster_angles
from rescuemap.cli import main
from rescuemap.errors import ConfigError
from rescuemap.geometry.frames import PtzGeometry, pose_to_transform, sensor2world
from rescuemap.io.bags import read_bag, write_readings_bag
from rescuemap.mapping.deconvolve import FIRST_ORDER, Deconvolution, line_poses, line_spec
from rescuemap.mapping.presets import DEFAULT_DECONVOLUTION
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import IR, SONAR, ReadingStatus, SensorSpec, classify_readings
from rescuemap.mapping.voxelmap import VoxelMap

RES = 0.05
#: Every NO_RETURN_EVERY-th sonar reading is a no-return (its max range, as a specular miss reports it).
NO_RETURN_EVERY = 17
_SONAR = SensorSpec("sonar", "cone", half_angle_rad=math.radians(2.5), mount_xyz_m=SONAR.mount_xyz_m)


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2.5 degree raster over pan +-25, tilt -10..+30 degrees (21 x 17 stops) in the box room, ideal echoes."""
    ptz = PtzGeometry(pan_limits_rad=(math.radians(-25), math.radians(25)),
                      tilt_limits_rad=(math.radians(-10), math.radians(30)))  # fmt: skip
    angles = raster_angles(math.radians(2.5), ptz)
    base = pose_to_transform(1.0, 1.2, 0.0, yaw=0.3)
    n = len(angles)
    stamps = T0_S + 0.05 * np.arange(1, n + 1, dtype=np.float64)
    batches = []
    for spec in (_SONAR, IR):
        poses = sensor2world(base, angles[:, 0], angles[:, 1], spec.mount_xyz_m, ptz)
        dist, _ = first_echoes(BoxRoom(), spec, poses)
        if spec.kind == "cone":
            dist[::NO_RETURN_EVERY] = spec.max_range_m
        bases = np.repeat(base[None], n, axis=0)
        batches.append(ReadingBatch(spec.name, stamps, dist.astype(np.float64), poses, bases, angles[:, 0],
                                    angles[:, 1]))  # fmt: skip
    path = tmp_path_factory.mktemp("deconv") / "raster"
    return write_readings_bag(path, batches, specs={"sonar": _SONAR, "ir": IR}, ptz=ptz)


def _readings(path: Path, topic: str, spec: SensorSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A topic's poses from the bag's tf (as map-bag looks them up), distances and stamps."""
    contents = read_bag(path)
    s = contents.ranges[topic]
    poses, ok = contents.tf.lookup("world", spec.name, s.stamp_ns)
    assert ok.all()
    return poses, s.range.astype(np.float64), s.stamp_ns


def _expected(
    path: Path, method: str, order: str, settings: Deconvolution | None = None
) -> tuple[VoxelMap, dict[str, int]]:
    """The map the deconvolution should make, built by hand: each sonar echo with a fitted plane replaced by its
    virtual rays (with the errors of ``settings``), the rest (no-returns above all) as cones with the sonar's
    curve, then the IR (``order="topics"``), or every reading in stamp order, a sonar's before the IR's of the
    same stamp (``"stamp"``); and the counts."""
    settings = settings or Deconvolution()
    cone, ir = recorded_spec(_SONAR), recorded_spec(IR)
    sp, sd, ss = _readings(path, "/sonar", _SONAR)
    ip, idist, istamp = _readings(path, "/ir", IR)
    rays = settings.rays(sp[:, :3, 3], sp[:, :3, 0], sd, cone, RES)
    ray_err = settings.line_errors(rays, cone, RES)
    valid = classify_readings(sd, cone) == ReadingStatus.VALID
    deconv = rays.planes.fitted & valid
    keep = deconv[rays.source]
    # One row per fused reading: (stamp, topic, reading, ray) sorted; a ray of -1 is the reading itself.
    rows = [(int(ss[i]), 0, int(i), -1) for i in np.flatnonzero(~deconv)]
    rows += [(int(ss[rays.source[j]]), 0, int(rays.source[j]), int(j)) for j in np.flatnonzero(keep)]
    rows += [(int(istamp[i]), 1, i, -1) for i in range(idist.size)]
    rows.sort(key=(lambda r: (r[1], r[2], r[3])) if order == "topics" else (lambda r: (r[0], r[1], r[2], r[3])))
    specs = [cone, line_spec(cone), ir]
    which = np.array([2 if t else (0 if j < 0 else 1) for _, t, _, j in rows])
    ray = np.array([j for *_, j in rows])
    at = np.array([i for _, _, i, _ in rows])
    topic = np.array([t for _, t, _, _ in rows])
    poses = np.where((topic == 1)[:, None, None], ip[at], sp[at])
    dist = np.where(topic == 1, idist[at], sd[at])
    r = ray >= 0
    poses[r] = line_poses(rays.origins[ray[r]], rays.directions[ray[r]])
    dist[r] = rays.ranges_m[ray[r]]
    err = np.full(dist.size, np.nan)  # the sensor's curve, for the cones and the IR
    err[r] = ray_err[ray[r]]
    m = VoxelMap(RES, method, model="default")
    m.insert_mixed(specs, which, poses, dist, error_m=err)
    counts = {"echoes": int(valid.sum()), "deconvolved": int(deconv.sum()), "cones": int((valid & ~deconv).sum()),
              "no_return": int((~valid).sum()), "rays": int(keep.sum())}  # fmt: skip
    return m, counts


@pytest.mark.parametrize("order", ["topics", "stamp"])
def test_deconvolved_bag_is_the_virtual_rays_in_their_echos_place(bag: Path, order: str) -> None:
    # The dumb mean is order-dependent: the two orders make different maps, each the one built by hand.
    expected, counts = _expected(bag, "dumb", order)
    m = VoxelMap(RES, "dumb", model="default")
    report = map_bag(read_bag(bag), m, order=order, deconvolve=True)  # type: ignore[arg-type]
    assert m == expected
    d = report.to_dict()["deconvolve"]
    assert {k: d[k] for k in counts} == counts
    assert d["sensors"] == [{"sensor": "sonar", **counts}]
    n = 21 * 17
    assert counts["no_return"] == len(range(0, n, NO_RETURN_EVERY)) == 21  # every no-return stayed a cone
    assert counts["echoes"] + counts["no_return"] == n
    # An ideal raster of a room: nearly every echo has a plane; the raster's corners and edges may not.
    assert counts["deconvolved"] >= 0.9 * counts["echoes"] and counts["rays"] > 5 * counts["deconvolved"]
    # The report counts messages, as without deconvolving: every one fused, none skipped.
    assert report.fused == 2 * n and report.skipped == {}


def test_the_orders_differ_and_the_option_changes_the_map(bag: Path) -> None:
    maps = {}
    for order in ("topics", "stamp"):
        for deconvolve in (False, True):
            maps[order, deconvolve] = m = VoxelMap(RES, "dumb", model="default")
            report = map_bag(read_bag(bag), m, order=order, deconvolve=deconvolve)
            assert (report.to_dict().get("deconvolve") is None) is not deconvolve
    assert maps["topics", True] != maps["topics", False]
    assert maps["stamp", True] != maps["topics", True]
    # A map of no preset that deconvolves (the dumb method) is, without the option, the one map_bag always made,
    # its report without counts; the default preset's map (VoxelMap()) is deconvolved unless told not to.
    plain = VoxelMap(RES, "dumb", model="default")
    assert "deconvolve" not in map_bag(read_bag(bag), plain).to_dict()
    assert plain == maps["topics", False] and plain.deconvolved is None
    default = VoxelMap(RES)
    assert map_bag(read_bag(bag), default).to_dict()["deconvolve"]["settings"] == DEFAULT_DECONVOLUTION.to_dict()
    explicit = VoxelMap(RES)
    map_bag(read_bag(bag), explicit, deconvolve=DEFAULT_DECONVOLUTION)
    assert default == explicit and default.deconvolved is DEFAULT_DECONVOLUTION
    cones = VoxelMap(RES)
    assert "deconvolve" not in map_bag(read_bag(bag), cones, deconvolve=False).to_dict()
    assert cones != default and cones.deconvolved is None
    # An IR-only bag has no sweep to deconvolve: the default maps it as it always did (True would refuse it).
    ir = VoxelMap(RES)
    assert "deconvolve" not in map_bag(read_bag(bag, topics=["/ir"]), ir).to_dict()
    assert ir.deconvolved is None


def test_the_rays_fit_the_room_better_than_the_cones(bag: Path) -> None:
    """The reason for the option: the cones' arcs stand off the walls, the rays' hits lie on them (the share of
    the occupied voxels within the bag targets' 0.10 m of a face: 0.973 as cones, 0.993 deconvolved)."""
    surfaces = surface_points(BoxRoom())
    share = {}
    for deconvolve in (False, True):
        m = VoxelMap(RES)
        map_bag(read_bag(bag), m, deconvolve=deconvolve)
        cloud = m.occupied(0.7)
        near, _ = cKDTree(surfaces).query(cloud)
        share[deconvolve] = float(np.mean(near <= 0.10))
    assert share[False] < 0.98 and share[True] > 0.99


def test_deconvolve_without_a_sonar_topic_is_refused(bag: Path) -> None:
    contents = read_bag(bag, topics=["/ir"])
    with pytest.raises(ConfigError, match=r"deconvolve needs a sonar \(cone\) topic.*\(/ir\)"):
        map_bag(contents, VoxelMap(RES), deconvolve=True)
    with pytest.raises(ConfigError, match=r"deconvolve needs a sonar"):  # a sonar topic mapped as a line
        map_bag(read_bag(bag), VoxelMap(RES), kinds={"/sonar": "line"}, deconvolve=True)


def test_map_bag_takes_the_settings_of_a_deconvolution(bag: Path) -> None:
    # The lead's first-order method (no refinement, the sonar's whole error): its own map, its settings reported.
    expected, counts = _expected(bag, "logodds", "topics", FIRST_ORDER)
    m = VoxelMap(RES, "logodds", model="default")
    report = map_bag(read_bag(bag), m, deconvolve=FIRST_ORDER)
    assert m == expected
    d = report.to_dict()["deconvolve"]
    assert d["settings"] == FIRST_ORDER.to_dict() and d["rays"] == counts["rays"]
    default = VoxelMap(RES, "logodds", model="default")
    assert map_bag(read_bag(bag), default, deconvolve=True).to_dict()["deconvolve"]["settings"] == (
        DEFAULT_DECONVOLUTION.to_dict()  # True on a map of the default preset: its settings
    )
    assert default != m


def test_map_bag_deconvolve_on_the_command_line(bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, counts = _expected(bag, "logodds", "topics")
    out = tmp_path / "m.npz"
    args = ["map-bag", str(bag), "--out", str(out), "--resolution", str(RES), "--no-progress"]
    assert main([*args, "--deconvolve"]) == 0
    text = capsys.readouterr().out
    assert (f"deconvolved {counts['deconvolved']} of {counts['echoes']} sonar echoes into {counts['rays']} virtual "
            f"rays; stayed cones: {counts['cones']} echoes without a local plane, 21 no-returns") in text  # fmt: skip
    m = VoxelMap.load(out)
    assert m.metadata["deconvolve"]["rays"] == counts["rays"]
    assert main([*args, "--deconvolve", "--json", "--force"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["deconvolve"]["deconvolved"] == counts["deconvolved"]
    assert m.deconvolved == DEFAULT_DECONVOLUTION  # the header records the settings
    # The default preset deconvolves without being asked: the same map, the same counts.
    assert main([*args, "--force"]) == 0
    assert f"deconvolved {counts['deconvolved']} of {counts['echoes']} sonar echoes" in capsys.readouterr().out
    assert VoxelMap.load(out) == m and VoxelMap.load(out).metadata["deconvolve"] == m.metadata["deconvolve"]
    assert main([*args, "--no-deconvolve", "--force"]) == 0  # without it: no counts, no key, another map
    assert "deconvolved" not in capsys.readouterr().out
    plain = VoxelMap.load(out)
    assert "deconvolve" not in plain.metadata and "deconvolve" not in plain.header() and plain != m
    # The spread preset fuses cones unless asked; the thesis's method deconvolves when asked.
    assert main([*args, "--preset", "spread", "--force"]) == 0
    assert "deconvolved" not in capsys.readouterr().out and VoxelMap.load(out).deconvolved is None
    assert main([*args, "--preset", "thesis", "--deconvolve", "--force"]) == 0
    assert "deconvolved" in capsys.readouterr().out
    thesis = VoxelMap.load(out)
    assert thesis.method == "bayes" and thesis.deconvolved == Deconvolution()  # the whole line band's settings
    with pytest.raises(SystemExit) as exc:  # one or the other
        main([*args, "--deconvolve", "--no-deconvolve", "--force"])
    assert exc.value.code == 2 and "not allowed with argument --deconvolve" in capsys.readouterr().err
    assert main([*args, "--deconvolve", "--force", "--ir-topic", "/ir"]) == 1
    assert "deconvolve needs a sonar (cone) topic" in capsys.readouterr().err
    assert main([*args, "--force", "--ir-topic", "/ir"]) == 0  # the default: an IR-only map, as cones were
    assert "deconvolved" not in capsys.readouterr().out
