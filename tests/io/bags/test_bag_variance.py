"""sensor_msgs/Range's ``variance`` (Jazzy and later): a reading's own error E = k sqrt(variance) in map_bag."""

import math
from pathlib import Path

import numpy as np
import pytest
from bag_scenes import T0_S, scan_batches, tf_msg
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.agent.replay import map_bag, recorded_spec
from rescuemap.cli import main
from rescuemap.errors import ArrayError, ConfigError
from rescuemap.io.bags import (
    RANGE_TYPE,
    ULTRASOUND,
    BagWriter,
    Storage,
    _decode_ranges,
    _typestore,
    as_recorded,
    open_bag,
    read_bag,
    write_readings_bag,
)
from rescuemap.io.bags.decode import _range_layout
from rescuemap.io.bags.read import _Columns
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import IR, SONAR, ReadingStatus, classify_readings
from rescuemap.mapping.voxelmap import VoxelMap

RES = 0.05
T0 = int(T0_S * 1e9)
SPECS = {"sonar": SONAR, "ir": IR}


@pytest.fixture(scope="module")
def batches() -> list[ReadingBatch]:
    return scan_batches(np.pi / 12)


def known_variances(batches: list[ReadingBatch]) -> dict[str, np.ndarray]:
    """Variances of 1e-4 to 4e-3 m^2 (E = 2 to 12.6 cm), every fifth one 0 (unknown); passed on as ``dict(...)``:
    write_readings_bag asks for a dict[str, ArrayLike], and a dict's value type is invariant."""
    rng = np.random.default_rng(7)
    out: dict[str, np.ndarray] = {}
    for b in batches:
        v = rng.uniform(1e-4, 4e-3, len(b))
        v[::5] = 0.0
        out[b.sensor] = v
    return out


def reference_map(batches: list[ReadingBatch], method: str, variances: dict[str, np.ndarray] | None) -> VoxelMap:
    """The readings as the bag carries them fused straight into a map (sonar, then IR), E = 2 sqrt(variance) where
    the variance (as the bag's float32) is > 0."""
    m = VoxelMap(RES, method)
    for b in sorted(batches, key=lambda b: b.sensor != "sonar"):
        r = as_recorded(b)
        err = None
        if variances is not None:
            v = variances[b.sensor].astype(np.float32).astype(np.float64)
            err = np.where(v > 0, 2 * np.sqrt(np.where(v > 0, v, 1.0)), np.nan)
        m.insert_readings(recorded_spec(SPECS[b.sensor]), r.sensor2world, r.distance_m, error_m=err)
    return m


@pytest.mark.parametrize(("storage", "method"), [("sqlite3", "bayes"), ("mcap", "logodds"), ("sqlite3", "dumb")])
def test_known_variances_give_the_map_of_their_own_errors(
    tmp_path: Path, batches: list[ReadingBatch], storage: Storage, method: str
) -> None:
    var = known_variances(batches)
    path = write_readings_bag(tmp_path / "b", batches, distro="jazzy", storage=storage, variances=var)
    contents = read_bag(path)
    np.testing.assert_array_equal(contents.ranges["/sonar"].variance, var["sonar"].astype(np.float32))
    m = VoxelMap(RES, method)
    report = map_bag(contents, m)
    assert m == reference_map(batches, method, var)
    valid = sum(
        int(np.count_nonzero((classify_readings(as_recorded(b).distance_m, recorded_spec(SPECS[b.sensor]))
                              == ReadingStatus.VALID) & (var[b.sensor] > 0)))
        for b in batches
    )  # fmt: skip
    assert report.variance_used == valid > 200
    assert report.to_dict()["variance_used"] == valid and report.to_dict()["variance_sigmas"] == 2.0
    curve = reference_map(batches, method, None)
    if method == "dumb":  # the dumb method takes the error as zero whatever it is
        assert m == curve
    else:
        assert m != curve


def test_variance_zero_or_ignored_gives_the_map_of_the_error_curve(tmp_path: Path, batches: list[ReadingBatch]) -> None:
    zero = write_readings_bag(tmp_path / "zero", batches, distro="jazzy")
    m = VoxelMap(RES, "bayes")
    assert map_bag(read_bag(zero), m).variance_used == 0
    assert m == reference_map(batches, "bayes", None)
    known = write_readings_bag(tmp_path / "known", batches, distro="jazzy", variances=dict(known_variances(batches)))
    ignored = VoxelMap(RES, "bayes")
    report = map_bag(read_bag(known), ignored, variance_sigmas=0)
    assert report.variance_used == 0 and report.to_dict()["variance_sigmas"] == 0
    assert ignored == m
    # k scales the band: k = 1 is E = sqrt(variance).
    one = VoxelMap(RES, "bayes")
    map_bag(read_bag(known), one, variance_sigmas=1.0)
    assert one != m and one != reference_map(batches, "bayes", known_variances(batches))


def jazzy_range(bw: BagWriter, stamp_ns: int, value: float, variance: float) -> object:
    """A Jazzy sensor_msgs/Range of a sonar in frame ``sonar``, with ``variance`` (m^2) written as given."""
    return bw.typestore.types[RANGE_TYPE](header=bw.header(stamp_ns, "sonar"), radiation_type=ULTRASOUND,
                                          field_of_view=0.0873, min_range=0.0, max_range=5.0, range=value,
                                          variance=variance)  # fmt: skip


def bad_variance_bag(path: Path) -> Path:
    ident = (0.0, 0.0, 0.0, 1.0)
    with open_bag(path, distro="jazzy") as bw:
        bw.write("/tf_static", "tf2_msgs/msg/TFMessage", tf_msg(bw, [(T0, "base_link", "sonar", (0.1, 0, 0.2), ident)]),
                 T0, latched=True)  # fmt: skip
        for k in range(2):
            t = T0 + k * 10**9
            bw.write("/tf", "tf2_msgs/msg/TFMessage", tf_msg(bw, [(t, "world", "base_link", (1 + k, 1, 0), ident)]), t)
        for k, var in enumerate([0.01, -0.01, math.nan, math.inf, 0.0, -1.0]):
            bw.write("/sonar", RANGE_TYPE, jazzy_range(bw, T0 + k * 10**8, 1.0 + 0.1 * k, var), T0 + k)
    return path


def test_a_bad_variance_is_skipped_with_its_reason_and_first_message(tmp_path: Path) -> None:
    contents = read_bag(bad_variance_bag(tmp_path / "b"))
    m = VoxelMap(RES)
    report = map_bag(contents, m)
    assert report.skipped == {"bad_variance": 4}
    assert report.fused == 2 and report.variance_used == 1
    (topic,) = report.topics
    assert topic.topic == "/sonar" and topic.to_dict()["first_skipped"] == {"bad_variance": 1}
    # Ignoring the field, every reading is fused with the error curve.
    report = map_bag(contents, VoxelMap(RES), variance_sigmas=0)
    assert report.skipped == {} and report.fused == 6 and report.variance_used == 0


@pytest.mark.parametrize("k", [-1.0, math.nan, math.inf])
def test_variance_sigmas_must_be_finite_and_not_negative(tmp_path: Path, k: float) -> None:
    contents = read_bag(bad_variance_bag(tmp_path / "b"))
    m = VoxelMap(RES)
    with pytest.raises(ConfigError, match=r"variance_sigmas must be a finite number >= 0 \(0 ignores the variance\)"):
        map_bag(contents, m, variance_sigmas=k)
    assert len(m) == 0


def test_map_bag_cli_names_bad_variances_and_takes_k(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag, out = bad_variance_bag(tmp_path / "b"), tmp_path / "m.npz"
    assert main(["map-bag", str(bag), "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "/sonar: sonar cone (ULTRASOUND), frame sonar: 6 messages, 2 fused (0 no return), skipped: bad_variance 4 " \
           "(first: message 1)" in text  # fmt: skip
    assert "bad_variance: 4  (variance is negative, NaN or infinite" in text
    assert "1 with their own error from the message's variance (E = 2 sqrt(variance))" in text
    assert main(["map-bag", str(bag), "--out", str(out), "--variance-sigmas", "0", "--no-progress", "--force"]) == 0
    assert "readings fused 6, skipped 0" in capsys.readouterr().out
    assert main(["map-bag", str(bag), "--out", str(out), "--variance-sigmas", "-2"]) == 1
    err = capsys.readouterr().err
    assert "--variance-sigmas must be a finite number >= 0 (0 ignores the variance), got -2.0" in err


def test_a_corrupt_message_is_named_by_its_position(tmp_path: Path) -> None:
    path = tmp_path / "b"
    with open_bag(path, distro="jazzy") as bw:
        bw.write("/tf_static", "tf2_msgs/msg/TFMessage",
                 tf_msg(bw, [(T0, "world", "sonar", (0.0, 0, 0), (0.0, 0.0, 0.0, 1.0))]), T0, latched=True)  # fmt: skip
        conn = bw.connection("/sonar", RANGE_TYPE)
        good = bw.typestore.serialize_cdr(jazzy_range(bw, T0, 1.0, 0.0), RANGE_TYPE)
        for k, raw in enumerate([good, good, good[:-2], good[:15], good]):
            bw.writer.write(conn, T0 + k, raw)
    contents = read_bag(path)
    assert contents.ranges["/sonar"].index.tolist() == [0, 1, 4]
    report = map_bag(contents, VoxelMap(RES))
    assert report.skipped == {"corrupt_message": 2} and report.topics[0].first_skipped == {"corrupt_message": 2}


def test_writing_variances_is_checked(tmp_path: Path, batches: list[ReadingBatch]) -> None:
    var = known_variances(batches)
    with pytest.raises(ConfigError, match="humble sensor_msgs/Range has no variance field; write variances with "
                       "distro='jazzy'"):  # fmt: skip
        write_readings_bag(tmp_path / "a", batches, variances=var)
    with pytest.raises(ConfigError, match="ROS 1 sensor_msgs/Range has no variance field"):
        write_readings_bag(tmp_path / "a.bag", batches, storage="ros1", variances=var)
    bad = dict(var, ir=np.where(np.arange(len(batches[1])) == 3, -1e-3, var["ir"]))
    with pytest.raises(ArrayError, match=r"ir reading 3: variance -0.001 m\^2 is not a finite float32 >= 0"):
        write_readings_bag(tmp_path / "a", batches, distro="jazzy", variances=dict(bad))
    with pytest.raises(ArrayError, match=r"sonar variances must have shape \(169,\), got \(3,\)"):
        write_readings_bag(tmp_path / "a", batches, distro="jazzy", variances={"sonar": [0.0, 0.0, 0.0]})
    with pytest.raises(ConfigError, match="variances given for lidar, which have no readings here"):
        write_readings_bag(tmp_path / "a", batches, distro="jazzy", variances={"lidar": [0.0]})
    assert list(tmp_path.iterdir()) == []


f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.text("abc_/", max_size=7), st.integers(0, 255), f32, f32), min_size=1, max_size=6))
def test_the_fast_and_the_generic_decoders_read_the_same_variance(rows: list[tuple[str, int, float, float]]) -> None:
    ts = _typestore("sqlite3", "jazzy")
    types = ts.types
    raws = []
    for k, (frame, rad, value, var) in enumerate(rows):
        header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=k, nanosec=7),
                                              frame_id=frame)  # fmt: skip
        msg = types[RANGE_TYPE](header=header, radiation_type=rad, field_of_view=0.1, min_range=0.0, max_range=5.0,
                                range=value, variance=var)  # fmt: skip
        raws.append(ts.serialize_cdr(msg, RANGE_TYPE))
    layout = _range_layout(ts, ros1=False)
    assert layout is not None and layout.variance and layout.floats == 5
    ok, *_, vals, _frames = _decode_ranges(raws, ros1=False, floats=5)
    assert ok.all()
    np.testing.assert_array_equal(vals[:, 4], np.asarray([r[3] for r in rows], np.float32).astype(np.float64))
    cols = _Columns()
    cols.raws = list(raws)
    fast = cols.freeze("/t", layout, lambda raw: ts.deserialize_cdr(bytes(raw), RANGE_TYPE))
    generic = cols.freeze("/t", None, lambda raw: ts.deserialize_cdr(bytes(raw), RANGE_TYPE))
    for name in ("stamp_ns", "frame_index", "radiation_type", "range", "variance", "index"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(generic, name))
    assert fast.frame_ids == generic.frame_ids and fast.corrupt == generic.corrupt == 0


def test_humble_and_ros1_streams_have_zero_variance(tmp_path: Path, batches: list[ReadingBatch]) -> None:
    for storage, name in (("sqlite3", "h"), ("ros1", "r.bag")):
        contents = read_bag(write_readings_bag(tmp_path / name, batches, storage=storage))  # type: ignore[arg-type]
        for s in contents.ranges.values():
            assert s.variance.shape == (len(s),) and not s.variance.any()
            assert s.index.tolist() == list(range(len(s)))
    assert _range_layout(_typestore("sqlite3", "humble"), ros1=False).variance is False  # type: ignore[union-attr]


def test_map_bag_cli_takes_the_error_fraction_of_readings_without_a_variance(
    tmp_path: Path, batches: list[ReadingBatch], capsys: pytest.CaptureFixture[str]
) -> None:
    bag = write_readings_bag(tmp_path / "b", batches)  # Humble: no variance, every reading on the error curve
    wide, curve = VoxelMap(RES, "bayes", model="murphy"), VoxelMap(RES, "bayes", model="murphy")  # the thesis's
    map_bag(read_bag(bag), wide, error_fraction=0.04)
    map_bag(read_bag(bag), curve)
    out = tmp_path / "m.npz"
    argv = ["map-bag", str(bag), "--out", str(out), "--preset", "thesis", "--resolution", str(RES), "--no-progress"]
    assert main([*argv, "--error-fraction", "0.04"]) == 0
    assert VoxelMap.load(out) == wide
    assert main([*argv, "--force"]) == 0  # the default is the sensors' own curve, 1 % of the distance
    assert VoxelMap.load(out) == curve != wide
    capsys.readouterr()
    for bad in ("1", "-0.01", "nan"):
        assert main([*argv, "--force", "--error-fraction", bad]) == 1
        assert f"--error-fraction must be a finite number in [0, 1) (the error as a share of the distance), got " \
               f"{float(bad)}" in capsys.readouterr().err  # fmt: skip
