"""The live session without the simulator: readings fused as they arrive give the batch map, the occupied set
kept from the new readings is the map's, decay pulls toward the prior and clears a box that moved."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rescuemap.analysis.projection import Grid2D, project
from rescuemap.errors import ConfigError, PoseError
from rescuemap.geometry.frames import pose_to_transform, sensor2world
from rescuemap.live.changes import OccupiedSet, beam_keys
from rescuemap.live.decay import Decay, DecayClock
from rescuemap.live.frames import Beam, FrameTree, ptz_frames
from rescuemap.live.session import LiveConfig, LiveFrame, LiveSession
from rescuemap.mapping.presets import DEFAULT_DECONVOLUTION
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap

BASE = pose_to_transform(1.0, 2.0, 0.0, yaw=0.3)


def _readings(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` stops of a sonar then an IR reading from random PTZ angles: sensor (2n,), poses (2n, 4, 4), d (2n,)."""
    rng = np.random.default_rng(seed)
    pan, tilt = rng.uniform(-1.5, 1.5, n), rng.uniform(-0.6, 0.6, n)
    poses = np.stack([sensor2world(np.repeat(BASE[None], n, 0), pan, tilt, s.mount_xyz_m) for s in (SONAR, IR)], 1)
    d = rng.uniform(0.3, 4.0, (n, 2))
    d[rng.random((n, 2)) < 0.1] = np.inf  # REP 117 no-returns carve free space only
    return np.tile([0, 1], n), poses.reshape(-1, 4, 4), d.reshape(-1)


class _Recorder:
    def __init__(self) -> None:
        self.frames: list[LiveFrame] = []
        self.grids: list[tuple[Grid2D, LiveFrame]] = []
        self.closed = False

    def publish(self, frame: LiveFrame) -> None:
        self.frames.append(frame)

    def publish_grid(self, grid: Grid2D, frame: LiveFrame) -> None:
        self.grids.append((grid, frame))

    def close(self) -> None:
        self.closed = True


class _Clock:
    """A wall clock the test moves: each reading's arrival a step later."""

    def __init__(self, step_s: float) -> None:
        self.t = 0.0
        self.step_s = step_s

    def __call__(self) -> float:
        self.t += self.step_s
        return self.t


def test_live_map_equals_the_batch_map_bit_for_bit_and_the_stream_ends_on_it() -> None:
    sensor, poses, d = _readings(150, seed=1)
    batch = VoxelMap(0.02, "logodds", model="default")
    batch.insert_mixed([SONAR, IR], sensor, poses, d)
    live = VoxelMap(0.02, "logodds", model="default")
    rec = _Recorder()
    config = LiveConfig(rate_hz=10.0, changes_every_s=0.05)
    session = LiveSession(live, (SONAR, IR), [rec], config, clock=_Clock(0.01))
    for i in range(0, d.size, 2):
        session.fuse(sensor[i : i + 2], poses[i : i + 2], d[i : i + 2], stamp_s=i * 0.1)
    session.close()
    assert live == batch
    # A stop at a time has no neighbours to deconvolve: the default preset's live map is its cone map, and
    # records no deconvolution (map-bag --no-deconvolve's map of the same readings; the module doc of live).
    assert live.deconvolve is DEFAULT_DECONVOLUTION and live.deconvolved is None
    assert "deconvolve" not in live.header()
    assert rec.closed and rec.frames[-1].final
    # 300 readings, 0.02 s of clock per stop (arrival and check): a frame of changes every 0.05 s (every third
    # stop: about 50), a snapshot of them every 0.1 s (about 30), over 3.3 s of clock.
    snapshots = [f for f in rec.frames if f.snapshot]
    assert 45 <= len(rec.frames) <= 70 and 25 <= len(snapshots) <= 40
    assert session.published == len(rec.frames) and session.snapshots == len(snapshots)
    assert [f.seq for f in rec.frames] == list(range(len(rec.frames)))
    last = rec.frames[-1]
    occupied = batch.keys[batch.probabilities() > 0.5]
    assert np.array_equal(last.occupied_keys, occupied)
    np.testing.assert_array_equal(last.occupied_xyz, batch.occupied().astype(np.float32))
    counts = [f.occupied_keys.size for f in snapshots]
    # The changes, frame by frame, add up to the final occupied set.
    mirror: set[int] = set()
    for f in rec.frames:
        mirror = (mirror | set(f.changes.added_keys.tolist())) - set(f.changes.removed_keys.tolist())
    assert mirror == set(occupied.tolist())
    # The 2D map: every 2 s of the clock (about 3.3 s of it went by) and once at the end, of the final map.
    assert len(rec.grids) == 2 and np.array_equal(rec.grids[-1][0].data, project(batch).data)
    assert counts[0] < counts[-1]
    # Every reading's latency was measured: arrival to the frame of changes that carried it (every 0.05 s, not
    # the snapshots' 0.1 s).
    assert len(session.latencies_s) == d.size
    assert 0.0 < session.latency_p95_s() <= 0.05 + 0.03


class _Manual:
    """A wall clock the test sets."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_changes_leave_after_every_batch_and_snapshots_at_the_rate() -> None:
    sensor, poses, d = _readings(20, seed=5)
    rec = _Recorder()
    clock = _Manual()
    session = LiveSession(VoxelMap(0.05, "logodds"), (SONAR, IR), [rec],
                          LiveConfig(rate_hz=2.0, changes_every_s=0.0), clock=clock)  # fmt: skip
    for k, i in enumerate(range(0, d.size, 2)):
        clock.t = 0.1 * (k + 1)  # a stop every 0.1 s; each leaves at once (the clock does not move meanwhile)
        session.fuse(sensor[i : i + 2], poses[i : i + 2], d[i : i + 2], stamp_s=clock.t)
    assert session.published == 20 and session.latencies_s == [0.0] * 40
    # A snapshot when 0.5 s have gone since the last: at 0.5, 1.0, 1.5 and 2.0 s.
    assert [round(f.stamp_s, 3) for f in rec.frames if f.snapshot] == [0.5, 1.0, 1.5, 2.0]
    clock.t = 2.2
    session.poll()  # nothing new since the snapshot at 2.0 s, and none due: no frame
    assert session.published == 20
    clock.t = 2.3
    _, new_poses, _ = _readings(1, seed=9)
    session.fuse([1], new_poses[1:], [2.0], stamp_s=2.3)  # an IR hit where none was: a voxel becomes occupied
    assert not rec.frames[-1].snapshot and rec.frames[-1].changes.added_keys.size > 0
    clock.t = 2.6
    session.poll()  # the robot fell quiet: the snapshot still comes, with no change of its own
    assert session.published == 22 and rec.frames[-1].snapshot and len(rec.frames[-1].changes) == 0
    # The 2D map after the snapshot at 2.0 s (2 s after the start).
    assert session.stream_summary() | {"rate_hz": None} == {
        "frames": 22, "snapshots": 5, "grids": 1, "saves": 0, "rate_hz": None, "rate_hz_asked": 2.0,
        "changes_every_s": 0.0, "latency_p95_s": 0.0,
    }  # fmt: skip


def test_batches_of_their_own_sensors_and_the_readings_skipped_by_reason() -> None:
    sensor, poses, d = _readings(30, seed=6)
    d[[3, 10]] = np.nan  # REP 117: invalid
    d[7] = -np.inf  # too close
    batch = VoxelMap(0.02, "logodds", model="default")
    batch.insert_mixed([SONAR, IR], sensor, poses, d)
    live = VoxelMap(0.02, "logodds", model="default")
    session = LiveSession(live, config=LiveConfig(changes_every_s=1e9))  # one frame at the end: every batch in it
    for i in range(d.size):  # one reading a call, each with its own sensor list
        session.fuse([0], poses[i : i + 1], d[i : i + 1], stamp_s=0.1 * i, specs=[(SONAR, IR)[int(sensor[i])]])
    session.close()
    assert live == batch
    assert np.array_equal(session.occupied.keys, batch.keys[batch.probabilities() > 0.5])
    assert session.readings_summary() == {
        "fused": 57, "no_return": int(np.count_nonzero(np.isposinf(d))), "skipped": {"invalid": 2, "too_close": 1},
        "first_skipped": {"invalid": 3, "too_close": 7},
    }  # fmt: skip


def test_nothing_is_saved_before_a_reading_is_fused(tmp_path: Path) -> None:
    out = tmp_path / "m.npz"
    session = LiveSession(VoxelMap(0.05, "logodds"), (IR,), out=out)
    session.fuse([0], np.eye(4)[None], [np.nan], stamp_s=0.0)  # invalid: the map took nothing
    session.close()
    assert session.saves == 0 and not out.exists()


class _Counting:
    def __init__(self) -> None:
        self.frames = 0

    def publish(self, frame: LiveFrame) -> None:
        self.frames += 1

    def publish_grid(self, grid: Grid2D, frame: LiveFrame) -> None:
        self.frames += 1

    def close(self) -> None:
        pass


def test_the_warm_up_touches_neither_the_map_nor_the_sinks(tmp_path: Path) -> None:
    sink = _Counting()
    m = VoxelMap(0.05, model={"sonar": "spread", "ir": "bounded"})
    session = LiveSession(m, (SONAR, IR), (sink,), LiveConfig(decay_half_life_s=5.0), out=tmp_path / "m.npz")
    session.warm_up()
    assert len(m) == 0 and session.fused == 0 and session.published == 0 and sink.frames == 0
    assert not (tmp_path / "m.npz").exists()
    # A model table of other sensors: nothing to warm, and no error.
    LiveSession(VoxelMap(0.05, model={"front": "spread"})).warm_up()
    # The session works as before.
    session.fuse([0], np.eye(4)[None], [1.0], stamp_s=1.0)
    assert session.fused == 1 and len(m) > 0


def test_the_changes_add_up_to_the_occupied_set() -> None:
    sensor, poses, d = _readings(120, seed=2)
    m = VoxelMap(0.05, "logodds", model="default")
    occ = OccupiedSet(m)
    mirror: set[int] = set()
    for i in range(0, d.size, 8):
        sl = slice(i, i + 8)
        m.insert_mixed([SONAR, IR], sensor[sl], poses[sl], d[sl])
        ch = occ.update(beam_keys(m, [SONAR, IR], sensor[sl], poses[sl], d[sl]))
        assert not mirror & set(ch.added_keys.tolist())
        assert set(ch.removed_keys.tolist()) <= mirror
        mirror = (mirror | set(ch.added_keys.tolist())) - set(ch.removed_keys.tolist())
        assert len(occ) == len(mirror)
        if i % 48 == 0:  # read now and then only: the changes held apart in between are merged when read
            assert np.array_equal(occ.keys, m.keys[m.probabilities() > 0.5])
    assert mirror == set(occ.keys.tolist())
    assert occ.xyz.dtype == np.float32 and occ.xyz.shape == (len(occ), 3)
    again = OccupiedSet(m)
    assert len(again.reset()) == 0 and np.array_equal(again.keys, occ.keys)


def test_beam_keys_are_the_voxels_the_map_writes() -> None:
    sensor, poses, d = _readings(30, seed=3)
    m = VoxelMap(0.02, "logodds", model="default")
    stats = m.insert_mixed([SONAR, IR], sensor, poses, d)
    keys = beam_keys(m, [SONAR, IR], sensor, poses, d)
    assert keys.size == stats.voxel_updates  # a voxel once per reading that touches it
    assert np.array_equal(np.unique(keys), m.keys)


def test_decay_halves_the_evidence_in_one_half_life() -> None:
    m = VoxelMap(0.05, "logodds", model="default")
    m.insert_mixed([SONAR, IR], *_readings(20, seed=4))
    before = m.values.astype(np.float64)
    clock = DecayClock(Decay(2.0), m)
    assert not clock.advance(10.0)  # the first stamp starts the clock
    assert clock.advance(12.0)
    np.testing.assert_allclose(m.values, before * 0.5, rtol=1e-6)
    assert not clock.advance(11.0)  # back in time: nothing, and the clock keeps 12
    assert clock.advance(16.0)
    np.testing.assert_allclose(m.values, before * 0.125, rtol=1e-6)
    assert Decay(3.0).factor(6.0) == 0.25 and Decay(3.0).factor(-1.0) == 1.0


def test_decay_goes_toward_a_bayes_prior_of_its_own() -> None:
    m = VoxelMap(0.05, {"name": "bayes", "prior": 0.98})
    m.insert_mixed([IR], [0], sensor2world(BASE, 0.0, 0.0, IR.mount_xyz_m)[None], [2.0])
    a = math.log(0.98 / 0.02)
    before = m.values.astype(np.float64)
    m.decay_toward_prior(0.25)
    np.testing.assert_allclose(m.values, a + (before - a) * 0.25, rtol=1e-5)


def _fan(x_m: float, n: int = 41) -> tuple[np.ndarray, np.ndarray]:
    """IR poses (n, 4, 4) from the origin of world, fanned over +-0.3 rad of yaw, and the distances (n,) to a
    wall x = ``x_m`` m (the face of a box)."""
    yaw = np.linspace(-0.3, 0.3, n)
    poses = np.stack([pose_to_transform(0.0, 0.0, 0.3, yaw=y) for y in yaw])
    return poses, x_m / np.cos(yaw)


@pytest.mark.parametrize("half_life_s", [None, 5.0])
def test_a_box_that_moves_between_two_scans_clears_with_decay_only(half_life_s: float | None) -> None:
    m = VoxelMap(0.02, "logodds", model="default")
    session = LiveSession(m, (IR,), config=LiveConfig(rate_hz=1.0, decay_half_life_s=half_life_s))
    near, d_near = _fan(2.0)
    for k in range(10):  # the box's face at x = 2 m, seen ten times
        session.fuse(np.zeros(d_near.size, np.int64), near, d_near, stamp_s=float(k))
    session.publish()
    old = set(session.occupied.keys.tolist())
    assert len(old) > 30
    # The box has gone: one minute later the same rays reach the wall behind it, through where it stood.
    _, d_far = _fan(4.0)
    session.fuse(np.zeros(d_far.size, np.int64), near, d_far, stamp_s=70.0)
    session.close()
    still = old & set(session.occupied.keys.tolist())
    far_wall = m.probability_at(np.c_[np.full(5, 4.01), np.linspace(-0.5, 0.5, 5), np.full(5, 0.31)])
    if half_life_s is None:
        assert len(still) > 0.9 * len(old)  # without decay, one pass is not enough to clear it
    else:
        assert not still  # 14 half-lives: the old evidence is gone, one pass of free space clears it
    assert np.nanmin(far_wall) > 0.5


def test_decay_refuses_a_map_without_log_odds() -> None:
    with pytest.raises(ConfigError, match="needs a log-odds map"):
        LiveSession(VoxelMap(0.05, "dumb"), (IR,), config=LiveConfig(decay_half_life_s=1.0))
    with pytest.raises(ConfigError, match="a dumb map holds none"):
        VoxelMap(0.05, "dumb").decay_toward_prior(0.5)
    with pytest.raises(ConfigError, match=r"must lie in \[0, 1\]"):
        VoxelMap(0.05, "logodds").decay_toward_prior(1.5)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rate_hz": 0.0}, "--rate must be > 0"),
        ({"rate_hz": math.nan}, "--rate"),
        ({"save_every_s": -1.0}, "--save-every must be > 0"),
        ({"decay_half_life_s": 0.0}, "half_life_s must be > 0"),
    ],
)
def test_bad_live_settings_are_named(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        LiveConfig(**kwargs)


def test_the_frame_tree_is_the_ptz_chain_and_checks_its_edges() -> None:
    tree = ptz_frames(3.0, BASE, 0.2, -0.1, {"sonar": SONAR.mount_xyz_m, "ir": IR.mount_xyz_m})
    assert tree.frames == ("world", "base_link", "ptz_pan", "ptz_tilt", "sonar", "ir")
    chain = np.eye(4)
    for _parent, _child, T in tree.edges[:4]:
        chain = chain @ T
    np.testing.assert_allclose(chain, sensor2world(BASE, 0.2, -0.1, SONAR.mount_xyz_m), atol=1e-12)
    with pytest.raises(ConfigError, match="'ir' has two parents"):
        FrameTree(0.0, (("a", "ir", np.eye(4)), ("b", "ir", np.eye(4))))
    with pytest.raises(PoseError, match="transform a -> b"):
        FrameTree(0.0, (("a", "b", np.full((4, 4), np.nan)),))
    beam = Beam("sonar", math.inf, 5.0, 0.04)
    assert beam.shown_m == 5.0 and not beam.returned
    assert Beam("ir", 2.0, 5.0, 0.0).returned
