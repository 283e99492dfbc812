"""The incremental mapper: the live path (readings waiting for tf, arrival order, bounded waits) and its equality
with map-bag, message by message; and the tf buffer's live side (latest common time, forgetting)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from bag_scenes import T0_S, scan_batches

from rescuemap.agent.replay import map_bag
from rescuemap.agent.stream import StreamMapper, StreamOptions
from rescuemap.errors import ConfigError
from rescuemap.io.bags import RangeStream, TfBuffer, read_bag, write_readings_bag
from rescuemap.mapping.voxelmap import VoxelMap

RES = 0.05
T0 = int(T0_S * 1e9)
S = 1_000_000_000
_COLS = ("stamp_ns", "frame_index", "radiation_type", "field_of_view", "min_range", "max_range", "range", "variance")


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_readings_bag(tmp_path_factory.mktemp("stream") / "scan", scan_batches(np.pi / 12))


def one(s: RangeStream, i: int) -> RangeStream:
    """Message ``i`` of a topic, alone, as a live client hands it over."""
    cols = {c: getattr(s, c)[i : i + 1] for c in _COLS}
    return replace(s, **cols, index=np.zeros(1, np.int64), corrupt=0)


def ranges(frame: str, stamps_s: list[float], value: float = 1.0, rad: int = 1) -> RangeStream:
    n = len(stamps_s)
    f = np.ones(n)
    return RangeStream("/ir", T0 + np.round(np.asarray(stamps_s) * S).astype(np.int64), np.zeros(n, np.int64),
                       [frame], np.full(n, rad), 0.0 * f, 0.1 * f, 5.0 * f, value * f, 0.0 * f,
                       np.arange(n))  # fmt: skip


def robot_tf(tf: TfBuffer | StreamMapper, stamps_s: list[float], *, mount_too: bool = True) -> None:
    """world -> base_link moving along x at 1 m/s, and (``mount_too``) the static mount base_link -> ir."""
    st = T0 + np.round(np.asarray(stamps_s) * S).astype(np.int64)
    moving = np.zeros((st.size, 7))
    moving[:, 0] = stamps_s
    moving[:, 6] = 1.0
    mount = np.array([[0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0]])
    if isinstance(tf, StreamMapper):
        if mount_too:
            tf.add_transforms("base_link", "ir", np.array([T0]), mount, static=True)
        tf.add_transforms("world", "base_link", st, moving, static=False)
    else:
        if mount_too:
            tf.add("base_link", "ir", [T0], mount[:, :3], mount[:, 3:], static=True)
        tf.add("world", "base_link", st, moving[:, :3], moving[:, 3:], static=False)


def test_a_live_stream_message_by_message_gives_map_bags_map_in_stamp_order(bag: Path) -> None:
    contents = read_bag(bag)
    batch = VoxelMap(RES, "logodds", model="murphy")
    want = map_bag(contents, batch, order="stamp")
    live = VoxelMap(RES, "logodds", model="murphy")
    mapper = StreamMapper(live, StreamOptions(), tf=contents.tf, live=True)
    # The bag's order: at each stamp the sonar reading, then the IR one (as write_readings_bag writes them).
    events = sorted((int(s.stamp_ns[i]), topic != "/sonar", topic, i) for topic, s in contents.ranges.items()
                    for i in range(len(s)))  # fmt: skip
    for _, _, topic, i in events:
        mapper.add_ranges(one(contents.ranges[topic], i))
        mapper.flush()
    got = mapper.finish()
    assert live == batch and len(live) > 1000
    assert got.fused == want.fused == 338 and got.skipped == want.skipped == {}
    # The default order (sonar topics, then IR) is another map: why a live stream is compared in stamp order
    # (Murphy's model, whose cones reach the clamps, where the order of log-odds updates shows).
    topics_first = VoxelMap(RES, "logodds", model="murphy")
    map_bag(contents, topics_first)
    assert topics_first != live


def test_readings_wait_until_tf_covers_their_stamp() -> None:
    m = VoxelMap(RES, "logodds")
    mapper = StreamMapper(m, StreamOptions(), live=True)
    mapper.add_ranges(ranges("ir", [0.5, 1.5]))
    mapper.flush()
    assert mapper.pending == 2 and len(m) == 0  # no tf yet
    robot_tf(mapper, [0.0, 1.0])
    mapper.flush()
    # 0.5 s lies between two samples; 1.5 s beyond the last: it waits (tf2 would extrapolate).
    assert mapper.pending == 1 and mapper.fixed_frame == "world"
    fused_at_0_5 = len(m)
    assert fused_at_0_5 > 0
    robot_tf(mapper, [2.0], mount_too=False)
    mapper.flush()
    assert mapper.pending == 0
    rep = mapper.finish()
    assert rep.fused == 2 and rep.skipped == {}
    # The pose was interpolated: the first IR line starts at x = 0.5 m (the robot halfway between 0 and 1 m).
    ref = VoxelMap(RES, "logodds")
    tf = TfBuffer()
    robot_tf(tf, [0.0, 1.0, 2.0])
    assert map_bag_like(ref, tf) == m


def map_bag_like(ref: VoxelMap, tf: TfBuffer) -> VoxelMap:
    """The two readings of the test above mapped as a batch with the whole tf known."""
    mapper = StreamMapper(ref, StreamOptions(fixed_frame="world"), tf=tf, live=False)
    mapper.add_ranges(ranges("ir", [0.5, 1.5]))
    mapper.finish()
    return ref


def test_a_reading_that_waits_holds_back_those_behind_it() -> None:
    mapper = StreamMapper(VoxelMap(RES, "logodds"), StreamOptions(), live=True)
    robot_tf(mapper, [0.0, 1.0])
    mapper.add_ranges(replace(ranges("ir", [0.5]), topic="/a"))
    mapper.add_ranges(replace(ranges("lost", [0.6]), topic="/b"))  # a frame not in the tree (yet)
    mapper.add_ranges(replace(ranges("ir", [0.7]), topic="/a"))
    mapper.flush()
    # /a's first reading goes; /b's waits for its frame, and /a's second waits behind it (arrival order).
    assert mapper.pending == 2
    rep = mapper.finish()  # the frame never joined the tree: tf_timeout, then the rest is fused
    by_topic = {t.topic: t.to_dict() for t in rep.topics}
    assert by_topic["/a"]["fused"] == 2 and by_topic["/b"]["skipped"] == {"tf_timeout": 1}
    assert by_topic["/b"]["first_skipped"] == {"tf_timeout": 0}


def test_the_wait_for_tf_is_bounded_in_stamp_time_and_in_readings() -> None:
    mapper = StreamMapper(VoxelMap(RES, "logodds"), StreamOptions(tf_wait_s=1.0, max_pending=3), live=True)
    robot_tf(mapper, [0.0, 1.0])
    mapper.add_ranges(ranges("ir", [2.0, 2.5]))  # beyond the tf: they wait
    mapper.flush()
    assert mapper.pending == 2
    mapper.add_ranges(ranges("ir", [3.1]))  # 2.0 is now more than 1 s older than the newest reading
    mapper.flush()
    assert mapper.pending == 2
    mapper.add_ranges(ranges("ir", [3.2, 3.3]))  # four waiting: the oldest beyond max_pending goes
    mapper.flush()
    assert mapper.pending == 3
    rep = mapper.finish()  # the rest joined the tree but lie after its last sample: as map-bag skips them
    assert rep.skipped == {"no_transform_at_stamp": 3, "tf_timeout": 2}
    assert rep.topics[0].first_skipped == {"tf_timeout": 0, "no_transform_at_stamp": 2}
    assert rep.topics[0].messages == 5


def test_the_fixed_frame_is_chosen_once_the_chain_holds_the_robots_pose() -> None:
    mapper = StreamMapper(VoxelMap(RES, "logodds"), StreamOptions(), live=True)
    mapper.add_transforms("base_link", "ir", np.array([T0]), np.array([[0, 0, 0.2, 0, 0, 0, 1.0]]), static=True)
    mapper.add_ranges(ranges("ir", [0.5]))
    mapper.flush()
    assert mapper.fixed_frame is None and mapper.pending == 1  # the mount alone: base_link is no fixed frame
    robot_tf(mapper, [0.0, 1.0], mount_too=False)
    mapper.flush()
    assert mapper.fixed_frame == "world" and mapper.pending == 0


def test_out_of_order_and_bad_fields_are_skipped_on_arrival_across_chunks() -> None:
    mapper = StreamMapper(VoxelMap(RES, "logodds"), StreamOptions(), live=True)
    robot_tf(mapper, [0.0, 1.0, 2.0])
    mapper.add_ranges(ranges("ir", [0.5, 0.9]))
    mapper.add_ranges(ranges("ir", [0.7]))  # earlier than 0.9, offered before it: out of order
    mapper.add_ranges(ranges("ir", [1.2], rad=7))
    rep = mapper.finish()
    assert rep.skipped == {"out_of_order": 1, "unknown_radiation_type": 1}
    # Positions count every message of the topic, across the chunks.
    assert rep.topics[0].first_skipped == {"out_of_order": 2, "unknown_radiation_type": 3}


def test_options_and_orders_are_checked() -> None:
    with pytest.raises(ConfigError, match="tf_wait_s must be a finite number of seconds > 0, got 0"):
        StreamOptions(tf_wait_s=0)
    with pytest.raises(ConfigError, match="max_pending must be >= 1 reading, got 0"):
        StreamOptions(max_pending=0)
    with pytest.raises(ConfigError, match="a topic's kind must be cone, line or None"):
        StreamOptions(kinds={"/a": "ray"})
    with pytest.raises(ConfigError, match="error_fraction must lie in"):
        StreamOptions(error_fraction=1.5)
    with pytest.raises(ConfigError, match="arrival order: order='stamp' is for a whole bag"):
        StreamMapper(VoxelMap(RES), live=True, order="stamp")
    with pytest.raises(ConfigError, match="order must be 'topics' or 'stamp'"):
        StreamMapper(VoxelMap(RES), live=False, order="name")  # type: ignore[arg-type]
    mapper = StreamMapper(VoxelMap(RES), live=True)
    mapper.finish()
    with pytest.raises(ConfigError, match="the stream has finished"):
        mapper.add_ranges(ranges("ir", [0.5]))


def test_latest_common_time_is_the_oldest_newest_sample_of_the_dynamic_links() -> None:
    tf = TfBuffer()
    robot_tf(tf, [0.0, 1.0])
    tf.add("base_link", "pan", T0 + np.array([0, S // 2]), np.zeros((2, 3)), [[0, 0, 0, 1.0]] * 2, static=False)
    assert tf.latest_common_time("world", "pan") == T0 + S // 2
    assert tf.latest_common_time("world", "ir") == T0 + S
    assert tf.latest_common_time("base_link", "ir") == np.iinfo(np.int64).max  # static only
    assert tf.latest_common_time("ir", "pan") == T0 + S // 2  # the links above the common ancestor don't count
    assert tf.latest_common_time("world", "nowhere") is None


def test_forgetting_keeps_what_lookups_at_or_after_the_cut_need() -> None:
    tf = TfBuffer()
    robot_tf(tf, [0.0, 1.0, 2.0, 3.0])
    before, ok = tf.lookup("world", "ir", [T0 + S + S // 2, T0 + 3 * S])
    assert tf.samples == 5
    tf.forget_before(T0 + S + S // 2)
    assert tf.samples == 4  # 0 s is gone, 1 s (before the cut) is kept for interpolation
    after, ok2 = tf.lookup("world", "ir", [T0 + S + S // 2, T0 + 3 * S])
    assert ok.all() and ok2.all() and np.array_equal(before, after)
    assert not tf.lookup("world", "ir", [T0 + S // 2])[1][0]


def test_a_growing_buffer_counts_a_repeated_stamp_once() -> None:
    tf = TfBuffer()
    robot_tf(tf, [0.0, 1.0])
    robot_tf(tf, [1.0], mount_too=False)  # repeated
    assert tf.frames and tf.repeated == 1
    robot_tf(tf, [2.0], mount_too=False)
    assert tf.frames and tf.repeated == 1  # built again: the repeat is not counted twice


def test_a_tree_that_becomes_malformed_live_is_an_error_naming_the_frame() -> None:
    from rescuemap.errors import BagError

    mapper = StreamMapper(VoxelMap(RES, "logodds"), StreamOptions(), live=True)
    robot_tf(mapper, [0.0, 1.0])
    mapper.add_ranges(ranges("ir", [0.5]))
    mapper.flush()
    mapper.add_transforms("odom", "base_link", np.array([T0]), np.array([[0, 0, 0, 0, 0, 0, 1.0]]), static=False)
    mapper.add_ranges(ranges("ir", [0.6]))
    with pytest.raises(BagError, match="frame 'base_link' has more than one parent in the tf tree: odom, world"):
        mapper.flush()
    assert mapper.report().fused == 1  # what was fused before stays in the map
