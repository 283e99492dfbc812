import math
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from bag_scenes import T0_S, TfRow, range_msg, scan_batches, tf_msg
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.agent.replay import map_bag, recorded_spec
from rescuemap.errors import ArrayError, BagError, ConfigError
from rescuemap.geometry.frames import invert_transform
from rescuemap.io.bags import (
    INFRARED,
    ULTRASOUND,
    Storage,
    _decode_ranges,
    _Decoder,
    _typestore,
    as_recorded,
    open_bag,
    read_bag,
    write_readings_bag,
)
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap

RES = 0.05
T0 = int(T0_S * 1e9)
SPECS = {"sonar": SONAR, "ir": IR}


def reference_map(batches: list[ReadingBatch], method: str) -> VoxelMap:
    """The readings as the bag carries them, fused straight into a map (sonar first, then IR)."""
    m = VoxelMap(RES, method)
    for b in sorted(batches, key=lambda b: b.sensor != "sonar"):
        r = as_recorded(b)
        m.insert_readings(recorded_spec(SPECS[b.sensor]), r.sensor2world, r.distance_m)
    return m


def bag_path(tmp_path: Path, storage: str, name: str = "scan") -> Path:
    return tmp_path / (f"{name}.bag" if storage == "ros1" else name)


@pytest.fixture(scope="module")
def batches() -> list[ReadingBatch]:
    return scan_batches(np.pi / 12)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1"])
@pytest.mark.parametrize("method", ["bayes", "dumb", "logodds"])
def test_replayed_bag_gives_the_same_map_as_the_readings(
    tmp_path: Path, batches: list[ReadingBatch], storage: str, method: str
) -> None:
    path = write_readings_bag(bag_path(tmp_path, storage), batches, storage=storage)  # type: ignore[arg-type]
    contents = read_bag(path)
    assert contents.storage == storage
    assert contents.range_topics == ["/ir", "/sonar"]
    if storage != "ros1":  # the storage file inside the bag folder names the bag too
        inner = next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
        assert read_bag(inner).storage == storage
    m = VoxelMap(RES, method)
    report = map_bag(contents, m)
    assert report.fixed_frame == "world"
    assert report.fused == 2 * len(batches[0]) and report.skipped == {}
    ref = reference_map(batches, method)
    assert len(ref) > 1000
    assert m == ref


def test_jazzy_messages_with_variance_map_the_same(tmp_path: Path, batches: list[ReadingBatch]) -> None:
    maps = []
    for distro in ("humble", "jazzy"):
        path = write_readings_bag(tmp_path / distro, batches, distro=distro)
        m = VoxelMap(RES, "bayes")
        map_bag(read_bag(path), m)
        maps.append(m)
    assert maps[0] == maps[1]


def test_fixed_frame_can_be_the_robot_base(tmp_path: Path, batches: list[ReadingBatch]) -> None:
    path = write_readings_bag(tmp_path / "b", batches)
    contents = read_bag(path)
    report = map_bag(contents, VoxelMap(RES, "bayes"), fixed_frame="base_link")
    assert report.fixed_frame == "base_link" and report.fused == 2 * len(batches[0])
    # The poses map-bag fuses in base_link are the readings' poses seen from the base (which does not move).
    # (The maps are not compared bit for bit: in base_link the beams at pan 0 run exactly along voxel faces.)
    for b in batches:
        T, ok = contents.tf.lookup("base_link", b.sensor, np.round(b.stamp_s * 1e9).astype(np.int64))
        assert ok.all()
        np.testing.assert_allclose(T, invert_transform(b.base2world[0]) @ b.sensor2world, atol=1e-12)


def test_topic_selection_and_a_forced_sensor_model(tmp_path: Path, batches: list[ReadingBatch]) -> None:
    path = write_readings_bag(tmp_path / "b", batches)
    contents = read_bag(path, topics=["/ir"])
    assert contents.range_topics == ["/ir"]
    m = VoxelMap(RES, "bayes")
    report = map_bag(contents, m)
    assert m == reference_map([batches[1]], "bayes")
    # Forced to a cone, the IR's field_of_view of 0 cannot make one: every reading is skipped, and said why.
    report = map_bag(contents, VoxelMap(RES, "bayes"), kinds={"/ir": "cone"})
    assert report.skipped == {"bad_field_of_view": len(batches[1])}
    assert report.topics[0].kind == "sonar cone (as asked)"


def test_an_absent_topic_lists_the_range_topics(tmp_path: Path, batches: list[ReadingBatch]) -> None:
    path = write_readings_bag(tmp_path / "b", batches)
    with pytest.raises(BagError, match=r"topic\(s\) /nope \(absent\) not in the bag as sensor_msgs/Range; Range topics "
                       r"present: "
                       r"/ir, /sonar"):  # fmt: skip
        read_bag(path, topics=["/nope"])


#: A Range of :func:`range_msg`: (stamp_ns, frame, radiation type, fov, min, max, range).
RangeRow = tuple[int, str, int, float, float, float, float]


def write_bag(
    path: Path,
    ranges: Sequence[RangeRow],
    tfs: Sequence[TfRow],
    static: Sequence[TfRow] = (),
    storage: Storage = "sqlite3",
) -> Path:
    """A bag of Range rows (stamp_ns, frame, rad, fov, min, max, range) on /sonar, tf rows on /tf and /tf_static."""
    with open_bag(path, storage=storage) as bw:
        if static:
            bw.write("/tf_static", "tf2_msgs/msg/TFMessage", tf_msg(bw, list(static)), T0, latched=True)
        for tf_row in tfs:
            bw.write("/tf", "tf2_msgs/msg/TFMessage", tf_msg(bw, [tf_row]), tf_row[0])
        for k, row in enumerate(ranges):  # logged in the order given, whatever the header stamps say
            bw.write("/sonar", "sensor_msgs/msg/Range", range_msg(bw, *row), T0 + 5 * 10**9 + k)
    return path


ID = (0.0, 0.0, 0.0, 1.0)
BASE_TF = [(T0, "world", "base_link", (1, 1, 0), ID), (T0 + 10**9, "world", "base_link", (2, 1, 0), ID)]
MOUNT = [(T0, "base_link", "sonar", (0.1, 0, 0.2), ID)]


def sonar_row(stamp: int, value: float = 1.0, **kw: float) -> RangeRow:
    f = {"rad": ULTRASOUND, "fov": 0.0873, "rmin": 0.0, "rmax": 5.0} | kw
    return (stamp, "sonar", int(f["rad"]), f["fov"], f["rmin"], f["rmax"], value)


def test_missing_transforms_name_the_frames_and_list_those_present(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "b", [sonar_row(T0)], BASE_TF)
    with pytest.raises(BagError, match=r"frame 'sonar' \(the sensor frame of 1 of 1 messages on /sonar, the first "
                       r"message 0\) is not in the tf tree \(frames present in /tf and /tf_static: base_link, "
                       r"world\)"):  # fmt: skip
        map_bag(read_bag(path), VoxelMap(RES))
    path = write_bag(tmp_path / "c", [sonar_row(T0)], [])
    with pytest.raises(BagError, match="no transforms on /tf or /tf_static: the sensor poses are unknown"):
        map_bag(read_bag(path), VoxelMap(RES))
    path = write_bag(tmp_path / "d", [sonar_row(T0)], BASE_TF, MOUNT)
    with pytest.raises(BagError, match=r"frame 'map' \(the fixed frame\) is not in the tf tree"):
        map_bag(read_bag(path), VoxelMap(RES), fixed_frame="map")


def test_readings_outside_the_tf_data_are_skipped_not_extrapolated(tmp_path: Path) -> None:
    rows = [sonar_row(T0 - 1), sonar_row(T0), sonar_row(T0 + 5 * 10**8), sonar_row(T0 + 10**9 + 1)]
    path = write_bag(tmp_path / "b", rows, BASE_TF, MOUNT)
    m = VoxelMap(RES)
    report = map_bag(read_bag(path), m)
    assert report.fused == 2
    assert report.skipped == {"no_transform_at_stamp": 2}


def test_readings_out_of_order_are_skipped_or_sorted(tmp_path: Path) -> None:
    t = [T0, T0 + 3 * 10**8, T0 + 2 * 10**8, T0 + 4 * 10**8]
    rows = [sonar_row(s, 1.0 + k / 10) for k, s in enumerate(t)]
    path = write_bag(tmp_path / "b", rows, BASE_TF, MOUNT)
    contents = read_bag(path)
    report = map_bag(contents, VoxelMap(RES, "dumb"))
    assert report.skipped == {"out_of_order": 1} and report.fused == 3
    sorted_map = VoxelMap(RES, "dumb")
    report = map_bag(contents, sorted_map, reorder=True)
    assert report.skipped == {} and report.fused == 4
    in_order = write_bag(tmp_path / "c", [rows[i] for i in (0, 2, 1, 3)], BASE_TF, MOUNT)
    expected = VoxelMap(RES, "dumb")
    map_bag(read_bag(in_order), expected)
    assert sorted_map == expected


def test_one_topic_of_several_sensors_is_in_order_sensor_by_sensor(tmp_path: Path) -> None:
    # A ring driver fires its sonars interleaved and publishes the cycle in the sonars' order: on the topic the
    # stamps go back (s1 at 300 ms, then s0 at 200 ms, a later reading of s0), sensor by sensor they do not; before,
    # the third message was skipped as out_of_order too. A stamp that goes back on its own frame (s1 at 350 ms
    # after 400 ms) still is.
    ms = 10**6
    mounts = [(T0, "base_link", "s0", (0.1, 0, 0.2), ID), (T0, "base_link", "s1", (0, 0.1, 0.2), ID)]
    rows = [sonar_row(T0 + 100 * ms, 1.0) for _ in range(6)]
    order = [("s0", 100), ("s1", 300), ("s0", 200), ("s1", 400), ("s0", 500), ("s1", 350)]
    rows = [(T0 + t * ms, f, *row[2:]) for (f, t), row in zip(order, rows, strict=True)]
    report = map_bag(read_bag(write_bag(tmp_path / "b", rows, BASE_TF, mounts)), VoxelMap(RES, "dumb"))
    assert report.skipped == {"out_of_order": 1} and report.fused == 5
    assert report.topics[0].first_skipped == {"out_of_order": 5}


def test_rep117_values_are_classified_and_counted(tmp_path: Path) -> None:
    values = [np.nan, np.inf, -np.inf, -1.0, 7.0, 2.0]
    rows = [sonar_row(T0 + k, v) for k, v in enumerate(values)]
    path = write_bag(tmp_path / "b", rows, BASE_TF, MOUNT)
    report = map_bag(read_bag(path), VoxelMap(RES))
    assert report.fused == 2  # +Inf (free space only) and 2.0
    assert report.topics[0].to_dict()["no_return"] == 1
    assert report.skipped == {"invalid": 1, "too_close": 1, "out_of_range": 2}


def test_bad_message_fields_are_skipped_with_their_reason(tmp_path: Path) -> None:
    rows = [
        sonar_row(T0, fov=np.nan),
        sonar_row(T0 + 1, rmax=np.inf),
        sonar_row(T0 + 2, rad=7),
        sonar_row(T0 + 3, rmin=3.0, rmax=2.0),
        sonar_row(T0 + 4, fov=3.0),
        sonar_row(T0 + 5),
        sonar_row(T0 + 6, rad=INFRARED, fov=0.0),
    ]
    path = write_bag(tmp_path / "b", rows, BASE_TF, MOUNT)
    report = map_bag(read_bag(path), VoxelMap(RES))
    assert report.fused == 2
    assert report.skipped == {"nonfinite_field": 2, "unknown_radiation_type": 1, "bad_range_limits": 1,
                              "bad_field_of_view": 1}  # fmt: skip


def test_quaternions_renormalised_within_tf2_tolerance_and_refused_beyond(tmp_path: Path) -> None:
    near = (0.0, 0.0, 0.0, math.sqrt(1.009))  # |q|^2 - 1 = 0.009 < 0.01
    far = (0.0, 0.0, 0.0, math.sqrt(1.011))
    tfs = [(T0, "world", "base_link", (1, 1, 0), near), (T0 + 10**9, "world", "base_link", (2, 1, 0), far)]
    path = write_bag(tmp_path / "b", [sonar_row(T0), sonar_row(T0 + 5 * 10**8)], tfs, MOUNT)
    report = map_bag(read_bag(path), VoxelMap(RES))
    # The far sample is refused; the one left holds only at its own stamp.
    assert report.tf_rejected == {"denormalized_quaternion": 1}
    assert report.tf_renormalized == 1
    assert report.fused == 1 and report.skipped == {"no_transform_at_stamp": 1}
    only_bad = [(T0, "world", "base_link", (1, 1, 0), far)]
    path = write_bag(tmp_path / "c", [sonar_row(T0)], only_bad, MOUNT)
    with pytest.raises(BagError, match=r"frame 'world' \(the fixed frame\) is not in the tf tree"):
        map_bag(read_bag(path), VoxelMap(RES), fixed_frame="world")


def test_nan_transforms_are_refused(tmp_path: Path) -> None:
    tfs = [*BASE_TF, (T0 + 2 * 10**9, "world", "base_link", (np.nan, 1, 0), ID)]
    path = write_bag(tmp_path / "b", [sonar_row(T0)], tfs, MOUNT)
    report = map_bag(read_bag(path), VoxelMap(RES))
    assert report.tf_rejected == {"nan": 1} and report.fused == 1


def test_an_undecodable_message_is_counted_and_the_rest_kept(tmp_path: Path) -> None:
    path = tmp_path / "b"
    with open_bag(path) as bw:
        bw.write("/tf_static", "tf2_msgs/msg/TFMessage", tf_msg(bw, [*MOUNT, BASE_TF[0]]), T0, latched=True)
        good = bw.typestore.serialize_cdr(range_msg(bw, *sonar_row(T0)), "sensor_msgs/msg/Range")
        conn = bw.connection("/sonar", "sensor_msgs/msg/Range")
        bw.writer.write(conn, T0, good)
        bw.writer.write(conn, T0 + 1, good[:15])  # cut inside the frame_id
        bw.writer.write(conn, T0 + 2, good)
    report = map_bag(read_bag(path), VoxelMap(RES), fixed_frame="world")
    assert report.skipped == {"corrupt_message": 1}
    assert report.fused == 2


@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1"])
def test_truncated_bags_raise_bag_errors(tmp_path: Path, batches: list[ReadingBatch], storage: str) -> None:
    path = write_readings_bag(bag_path(tmp_path, storage), batches, storage=storage)  # type: ignore[arg-type]
    data_file = path if storage == "ros1" else next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
    raw = data_file.read_bytes()
    data_file.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(BagError, match=r"cannot read the bag \("):
        map_bag(read_bag(path), VoxelMap(RES))


def test_corrupt_bags_raise_bag_errors(tmp_path: Path, batches: list[ReadingBatch]) -> None:
    path = write_readings_bag(tmp_path / "b", batches)
    db = next(path.glob("*.db3"))
    db.write_bytes(b"this is not a database" * 100)
    with pytest.raises(BagError, match=r"b: cannot read the bag \("):
        read_bag(path)
    path = write_readings_bag(tmp_path / "c", batches)
    (path / "metadata.yaml").unlink()
    with pytest.raises(BagError, match=r"c: cannot read the bag \("):
        read_bag(path)
    with pytest.raises(BagError, match="no such bag"):
        read_bag(tmp_path / "missing")


def test_writing_refuses_an_existing_bag_and_leaves_nothing_on_failure(
    tmp_path: Path, batches: list[ReadingBatch]
) -> None:
    path = write_readings_bag(tmp_path / "b", batches)
    with pytest.raises(ConfigError, match="exists already"):
        write_readings_bag(path, batches)
    bad = ReadingBatch("sonar", batches[0].stamp_s, batches[0].distance_m, batches[0].sensor2world,
                       batches[0].base2world, batches[0].pan_rad + 0.01, batches[0].tilt_rad)  # fmt: skip
    with pytest.raises(ArrayError, match=r"sonar reading 0: sensor2world differs from base2world x PTZ"):
        write_readings_bag(tmp_path / "c", [bad])
    with pytest.raises(ArrayError, match="disagree about the robot's pose"):
        write_readings_bag(tmp_path / "d", [batches[0], _shifted_ir(batches)])
    early = replace(batches[0], stamp_s=batches[0].stamp_s - batches[0].stamp_s[0] - 1.0)
    with pytest.raises(ArrayError, match=r"sonar stamps must be >= 0 s, got -1\.0"):
        write_readings_bag(tmp_path / "f", [early])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]
    with pytest.raises(ConfigError, match="bag storage must be sqlite3, mcap or ros1"):
        write_readings_bag(tmp_path / "e", batches, storage="zip")  # type: ignore[arg-type]


def _shifted_ir(batches: list[ReadingBatch]) -> ReadingBatch:
    """IR readings at the sonar's stamps but with the robot 1 cm further along x."""
    ir = batches[1]
    base = ir.base2world.copy()
    base[:, 0, 3] += 0.01
    poses = ir.sensor2world.copy()
    poses[:, 0, 3] += 0.01
    return ReadingBatch("ir", ir.stamp_s, ir.distance_m, poses, base, ir.pan_rad, ir.tilt_rad)


RANGE = "sensor_msgs/msg/Range"


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from(["humble", "jazzy", "ros1"]),
    st.lists(
        st.tuples(
            st.integers(0, 2**31 - 1),
            st.integers(0, 10**9 - 1),
            st.text("abcdefgh_/", max_size=9),
            st.integers(0, 255),
            *[st.floats(width=32, allow_nan=True, allow_infinity=True)] * 4,
        ),
        min_size=1,
        max_size=6,
    ),
)
def test_the_vectorised_decoder_reads_what_rosbags_reads(
    distro: str, rows: list[tuple[int, int, str, int, float, float, float, float]]
) -> None:
    storage: Storage = "ros1" if distro == "ros1" else "sqlite3"
    ts = _typestore(storage, distro if distro != "ros1" else "humble")
    types = ts.types
    raws: list[bytes | memoryview] = []
    for sec, nsec, frame, rad, *vals in rows:
        stamp = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        header = types["std_msgs/msg/Header"](**({"seq": 1} if storage == "ros1" else {}), stamp=stamp, frame_id=frame)
        kw = {"variance": 0.5} if "variance" in types[RANGE].__dataclass_fields__ else {}
        msg = types[RANGE](header=header, radiation_type=rad, field_of_view=vals[0], min_range=vals[1],
                           max_range=vals[2], range=vals[3], **kw)  # fmt: skip
        raws.append(ts.serialize_ros1(msg, RANGE) if storage == "ros1" else ts.serialize_cdr(msg, RANGE))
    ok, stamps, rads, values, frames = _decode_ranges(raws, ros1=storage == "ros1")
    assert ok.all()
    for k, (sec, nsec, frame, r, *v) in enumerate(rows):
        assert stamps[k] == sec * 10**9 + nsec and rads[k] == r and frames[k] == frame
        np.testing.assert_array_equal(values[k], np.asarray(v, dtype=np.float32).astype(np.float64))


def test_the_vectorised_decoder_refuses_short_and_big_endian_messages() -> None:
    ts = _typestore("sqlite3", "humble")
    types = ts.types
    header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="ab")
    raw = ts.serialize_cdr(types[RANGE](header=header, radiation_type=0, field_of_view=0.1, min_range=0.0,
                                        max_range=5.0, range=1.0), RANGE)  # fmt: skip
    big = bytes([0, 0]) + raw[2:]
    ok, *_ = _decode_ranges([raw, raw[:-1], raw[:14], big], ros1=False)
    assert ok.tolist() == [True, False, False, False]


name_st = st.text("abz_/", min_size=1, max_size=9)


@settings(max_examples=40, deadline=None)
@given(
    st.booleans(),
    st.lists(
        st.lists(
            st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 10**9 - 1), name_st, name_st,
                      st.lists(st.floats(allow_nan=True), min_size=7, max_size=7)),
            min_size=1, max_size=3,
        ),
        min_size=1, max_size=4,
    ),
)  # fmt: skip
def test_the_compiled_tf_decoder_reads_what_rosbags_reads(
    ros1: bool, messages: list[list[tuple[int, int, str, str, list[float]]]]
) -> None:
    from rescuemap.io.bags import _decode_tf_messages
    from rescuemap.io.bags.tf import normalize_frame

    ts = _typestore("ros1" if ros1 else "sqlite3", "humble")
    types = ts.types
    raws: list[bytes | memoryview] = []
    expected: dict[tuple[str, str, bool], list[tuple[int, list[float]]]] = {}
    for msg_rows in messages:
        out = []
        for sec, nsec, parent, child, v in msg_rows:
            stamp = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
            hdr = types["std_msgs/msg/Header"](**({"seq": 3} if ros1 else {}), stamp=stamp, frame_id=parent)
            tr = types["geometry_msgs/msg/Vector3"](x=v[0], y=v[1], z=v[2])
            rot = types["geometry_msgs/msg/Quaternion"](x=v[3], y=v[4], z=v[5], w=v[6])
            out.append(types["geometry_msgs/msg/TransformStamped"](header=hdr, child_frame_id=child,
                       transform=types["geometry_msgs/msg/Transform"](translation=tr, rotation=rot)))  # fmt: skip
            key = (normalize_frame(parent), normalize_frame(child), False)
            expected.setdefault(key, []).append((sec * 10**9 + nsec, v))
        msg = types["tf2_msgs/msg/TFMessage"](transforms=out)
        typ = "tf2_msgs/msg/TFMessage"
        raws.append(ts.serialize_ros1(msg, typ) if ros1 else ts.serialize_cdr(msg, typ))
    groups, bad = _decode_tf_messages(raws, [False] * len(raws), ["tf2_msgs/msg/TFMessage"] * len(raws),
                                      _Decoder(ts, ros1))  # fmt: skip
    assert bad == 0
    assert set(groups) == set(expected)
    for key, rows in expected.items():
        stamps, vals = groups[key]
        assert stamps.tolist() == [r[0] for r in rows]
        np.testing.assert_array_equal(vals, np.array([r[1] for r in rows]))


def test_a_damaged_tf_message_falls_back_or_is_counted() -> None:
    from rescuemap.io.bags import _decode_tf_messages

    ts = _typestore("sqlite3", "humble")
    types = ts.types
    hdr = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="a")
    tr = types["geometry_msgs/msg/Transform"](translation=types["geometry_msgs/msg/Vector3"](x=1.0, y=0.0, z=0.0),
                                              rotation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                                             w=1.0))  # fmt: skip
    msg = types["tf2_msgs/msg/TFMessage"](transforms=[types["geometry_msgs/msg/TransformStamped"](
        header=hdr, child_frame_id="b", transform=tr)])  # fmt: skip
    raw = ts.serialize_cdr(msg, "tf2_msgs/msg/TFMessage")
    groups, bad = _decode_tf_messages([raw, raw[:-8]], [True, True], ["tf2_msgs/msg/TFMessage"] * 2,
                                      _Decoder(ts, False))  # fmt: skip
    assert bad == 1
    assert groups[("a", "b", True)][0].tolist() == [10**9]


def test_a_ros1_bag_with_slashed_frame_names(tmp_path: Path) -> None:
    """ROS 1 drivers often name frames '/sonar': tf2 strips the slash, and so does map-bag."""
    rows = [(T0 + k * 10**8, "/sonar", ULTRASOUND, 0.0873, 0.0, 5.0, 1.0 + 0.1 * k) for k in range(5)]
    tfs = [(T0, "/world", "/base_link", (1, 1, 0), ID), (T0 + 10**9, "/world", "/base_link", (2, 1, 0), ID)]
    static = [(T0, "/base_link", "/sonar", (0.1, 0, 0.2), ID)]
    slashed = write_bag(tmp_path / "a.bag", rows, tfs, static, storage="ros1")
    plain_rows = [(r[0], "sonar", *r[2:]) for r in rows]
    plain_tfs = [(t[0], t[1][1:], t[2][1:], *t[3:]) for t in tfs]
    plain = write_bag(tmp_path / "b", plain_rows, plain_tfs, [(T0, "base_link", "sonar", *static[0][3:])])
    maps = []
    for path in (slashed, plain):
        m = VoxelMap(RES, "bayes")
        report = map_bag(read_bag(path), m)
        assert report.fused == 5 and report.fixed_frame == "world"
        maps.append(m)
    assert maps[0] == maps[1]


@pytest.mark.parametrize("kind", ["ros2-zstd-file", "ros2-zstd-message", "ros1-lz4", "ros1-bz2"])
def test_compressed_bags_read_the_same(tmp_path: Path, batches: list[ReadingBatch], kind: str) -> None:
    """Recorders often compress: rosbags decompresses (zstd, lz4, bz2) with what it installs itself."""
    from rosbags.rosbag1 import Reader as Reader1
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import CompressionFormat, CompressionMode
    from rosbags.rosbag2 import Reader as Reader2
    from rosbags.rosbag2 import Writer as Writer2

    ros1 = kind.startswith("ros1")
    src = write_readings_bag(bag_path(tmp_path, "ros1" if ros1 else "sqlite3", "plain"), batches,
                             storage="ros1" if ros1 else "sqlite3")  # fmt: skip
    dst = tmp_path / ("packed.bag" if ros1 else "packed")
    if ros1:
        w1 = Writer1(dst)
        w1.set_compression(Writer1.CompressionFormat.LZ4 if kind == "ros1-lz4" else Writer1.CompressionFormat.BZ2)
        with Reader1(src) as r, w1:
            conns = {c.id: w1.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
                     for c in r.connections}  # fmt: skip
            for c, t, raw in r.messages():
                w1.write(conns[c.id], t, raw)
    else:
        w2 = Writer2(dst, version=9)
        w2.set_compression(CompressionMode.FILE if kind.endswith("file") else CompressionMode.MESSAGE,
                           CompressionFormat.ZSTD)  # fmt: skip
        with Reader2(src) as r, w2:
            conns = {c.id: w2.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest)
                     for c in r.connections}  # fmt: skip
            for c, t, raw in r.messages():
                w2.write(conns[c.id], t, raw)
    maps = []
    for path in (src, dst):
        m = VoxelMap(RES, "bayes")
        map_bag(read_bag(path), m)
        maps.append(m)
    assert maps[0] == maps[1] and len(maps[0]) > 1000


def test_a_bag_that_fails_while_being_written_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="disk full"), open_bag(tmp_path / "half") as bw:  # noqa: PT012
        bw.write("/sonar", "sensor_msgs/msg/Range", range_msg(bw, *sonar_row(T0)), T0)
        raise RuntimeError("disk full")
    assert list(tmp_path.iterdir()) == []
    # Replacing an existing bag is allowed when asked, and keeps nothing of the old one.
    old = write_bag(tmp_path / "b", [sonar_row(T0)] * 3, BASE_TF, MOUNT)
    with open_bag(old, overwrite=True) as bw:
        bw.write("/sonar", "sensor_msgs/msg/Range", range_msg(bw, *sonar_row(T0)), T0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]
    assert read_bag(old).ranges["/sonar"].stamp_ns.size == 1


def test_the_recorded_tf_tree_is_the_robots(tmp_path: Path, batches: list[ReadingBatch]) -> None:
    """SPEC §1: world -> base_link -> ptz_pan -> ptz_tilt -> sonar, ir; the mounts latched on /tf_static."""
    path = write_readings_bag(tmp_path / "b", batches)
    contents = read_bag(path)
    tf = contents.tf
    assert tf.frames == ["base_link", "ir", "ptz_pan", "ptz_tilt", "sonar", "world"]
    assert tf.roots() == ["world"]
    assert [tf.root_of(f) for f in ("sonar", "ir")] == ["world", "world"]
    T, ok = tf.lookup("ptz_tilt", "sonar", [0])  # static: at any time
    assert ok.all() and T[0, :3, 3].tolist() == list(SONAR.mount_xyz_m)
    T, ok = tf.lookup("base_link", "ptz_pan", np.round(batches[0].stamp_s[:1] * 1e9).astype(np.int64))
    np.testing.assert_allclose(T[0, :3, 3], (0.30, 0.0, 0.145), atol=1e-15)  # the PTZ on the body
    assert contents.tf_messages == len(batches[0]) + 1
    meta = (path / "metadata.yaml").read_text()
    static_qos = meta[meta.index("name: /tf_static") :].split("name:")[1]
    assert "durability: transient_local" in static_qos


@pytest.mark.parametrize(
    ("bad", "reason"),
    [
        ((np.nan, 1, 0), ID),  # a NaN translation
        ((1, 1, 0), (0.0, 0.0, 0.0, 0.0)),  # a zero quaternion
        ((1, 1, 0), (0.0, 0.0, 0.0, 2.0)),  # far from unit norm
        ((1, 1, 0), (np.nan, 0.0, 0.0, 1.0)),  # a NaN quaternion
    ],
    ids=["nan_translation", "zero_quaternion", "non_unit_quaternion", "nan_quaternion"],
)
def test_a_bag_whose_robot_transforms_are_all_refused_is_an_error(
    tmp_path: Path, bad: tuple[float, float, float], reason: tuple[float, float, float, float]
) -> None:
    tfs = [(T0, "world", "base_link", bad, reason), (T0 + 10**9, "world", "base_link", bad, reason)]
    path = write_bag(tmp_path / "b", [sonar_row(T0), sonar_row(T0 + 5 * 10**8)], tfs, MOUNT)
    contents = read_bag(path)
    why = "nan 2" if np.isnan(bad).any() or np.isnan(reason).any() else "denormalized_quaternion 2"
    lost = r"every transform above 'base_link' was refused, so the readings lost their chain to the fixed frame: "
    with pytest.raises(BagError, match=rf"{lost}world -> base_link \({why}\); give --fixed-frame base_link"):
        map_bag(contents, VoxelMap(RES))
    with pytest.raises(BagError, match=rf"frame 'world' \(the fixed frame\) is not in the tf tree .*; refused: "
                       rf"world -> base_link \({why}\)"):  # fmt: skip
        map_bag(contents, VoxelMap(RES), fixed_frame="world")
    # Asked for explicitly, the robot's frame is a choice, not a fallback.
    report = map_bag(contents, VoxelMap(RES), fixed_frame="base_link")
    assert report.fused == 2 and report.tf_rejected == {why.split()[0]: 2}


def test_a_tf_topic_of_the_wrong_type_is_an_error_not_a_static_robot(tmp_path: Path) -> None:
    path = tmp_path / "b"
    with open_bag(path) as bw:
        bw.write("/tf_static", "tf2_msgs/msg/TFMessage", tf_msg(bw, [*MOUNT, BASE_TF[0]]), T0, latched=True)
        bw.write("/tf", "std_msgs/msg/String", bw.typestore.types["std_msgs/msg/String"](data="x"), T0)
        bw.write("/sonar", "sensor_msgs/msg/Range", range_msg(bw, *sonar_row(T0)), T0 + 1)
    contents = read_bag(path)
    assert contents.tf.rejected["wrong_type"] == 1
    with pytest.raises(BagError, match=r"every transform above 'world' was refused.*: /tf has type "
                       r"std_msgs/msg/String \(1 messages\)"):  # fmt: skip
        map_bag(contents, VoxelMap(RES))
    assert map_bag(contents, VoxelMap(RES), fixed_frame="world").fused == 1


def test_a_refused_self_transform_does_not_hide_the_root(tmp_path: Path) -> None:
    tfs = [*BASE_TF, (T0, "world", "world", (0, 0, 0), ID)]
    path = write_bag(tmp_path / "b", [sonar_row(T0)], tfs, MOUNT)
    report = map_bag(read_bag(path), VoxelMap(RES))
    assert report.fixed_frame == "world" and report.tf_rejected == {"self_transform": 1}
