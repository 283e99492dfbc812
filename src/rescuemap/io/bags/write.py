"""Writing ROS bags with no ROS installation: :func:`open_bag` (any messages, atomically) and
:func:`write_readings_bag` (what the robot saw, as the messages a real robot would log).

:func:`write_readings_bag` writes ``sensor_msgs/Range`` on one topic per sensor, the base pose and the PTZ joints
on ``/tf`` at each reading's stamp, the sensor mounts on ``/tf_static``. Bags are written into a temporary name
beside the target and renamed when complete, so a failed write leaves nothing behind. Range values are float32
in ROS: a bag holds the readings rounded to float32 (:func:`as_recorded` gives the same rounding for
comparisons).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.errors import ArrayError, ConfigError
from rescuemap.geometry.frames import PtzGeometry, sensor2world
from rescuemap.geometry.quaternions import matrix_to_quaternion
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec

from .decode import INFRARED, RANGE_TYPE, ULTRASOUND

__all__ = ["BagWriter", "Storage", "as_recorded", "open_bag", "write_readings_bag"]

Storage = Literal["sqlite3", "mcap", "ros1"]
_F64 = NDArray[np.float64]


def _typestore(storage: Storage, distro: str) -> Any:
    from rosbags.typesys import Stores, get_typestore

    if storage == "ros1":
        from rosbags.typesys import get_types_from_msg

        store = get_typestore(Stores.ROS1_NOETIC)
        # The noetic store of rosbags lacks tf2_msgs; its one message is a list of TransformStamped.
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
        return store
    stores = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY}
    if distro not in stores:
        raise ConfigError(f"ROS 2 distribution must be one of {', '.join(stores)}, got {distro!r}")
    return get_typestore(stores[distro])


class BagWriter:
    """A bag being written to a temporary name; :meth:`commit` renames it into place (see :func:`open_bag`)."""

    def __init__(self, writer: Any, typestore: Any, storage: Storage) -> None:
        self.writer = writer
        self.typestore = typestore
        self.storage = storage
        self._conns: dict[str, Any] = {}

    def connection(self, topic: str, msgtype: str, *, latched: bool = False) -> Any:
        if topic not in self._conns:
            if self.storage == "ros1":
                self._conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                                latching=1 if latched else None)  # fmt: skip
            else:
                qos = [_latched_qos()] if latched else []
                self._conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                                offered_qos_profiles=qos)  # fmt: skip
        return self._conns[topic]

    def header(self, stamp_ns: int, frame_id: str) -> Any:
        types = self.typestore.types
        stamp = types["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 1_000_000_000),
                                                     nanosec=int(stamp_ns % 1_000_000_000))  # fmt: skip
        if self.storage == "ros1":
            return types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame_id)
        return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def write(self, topic: str, msgtype: str, msg: Any, log_ns: int, *, latched: bool = False) -> None:
        conn = self.connection(topic, msgtype, latched=latched)
        if self.storage == "ros1":
            data = self.typestore.serialize_ros1(msg, msgtype)
        else:
            data = self.typestore.serialize_cdr(msg, msgtype)
        self.writer.write(conn, int(log_ns), data)


def _latched_qos() -> Any:
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, zero, zero,
               QosLiveliness.AUTOMATIC, zero, False)  # fmt: skip


@contextlib.contextmanager
def open_bag(
    path: str | os.PathLike[str], *, storage: Storage = "sqlite3", distro: str = "humble", overwrite: bool = False
) -> Iterator[BagWriter]:
    """Write a bag at ``path`` atomically: into a temporary folder beside it, renamed when the block succeeds.

    ROS 2 bags are folders (``storage`` sqlite3 or mcap), ROS 1 bags files (``ros1``). An existing ``path`` is
    refused unless ``overwrite``.

    Raises:
        ConfigError: an unknown ``storage`` or ROS 2 ``distro``, or ``path`` exists and ``overwrite`` is false.
    """
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer

    target = Path(path)
    if storage not in ("sqlite3", "mcap", "ros1"):
        raise ConfigError(f"bag storage must be sqlite3, mcap or ros1, got {storage!r}")
    if target.exists() and not overwrite:
        raise ConfigError(f"{target} exists already (give --force to replace it)")
    typestore = _typestore(storage, distro)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"))
    inner = tmpdir / target.name
    try:
        if storage == "ros1":
            writer: Any = Writer1(inner)
        else:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            writer = Writer(inner, version=9, storage_plugin=plugin)
        writer.open()
        try:
            yield BagWriter(writer, typestore, storage)
        finally:
            writer.close()
        # Private, as the atomic files are (0600 whatever the umask; the folder is mkdtemp's 0700).
        for f in [inner, *inner.rglob("*")] if inner.is_dir() else [inner]:
            os.chmod(f, 0o700 if f.is_dir() else 0o600)
        if target.exists():
            old = tmpdir / ".old"
            os.replace(target, old)
        os.replace(inner, target)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def _tf_msg(bw: BagWriter, stamp_ns: int, frames: list[tuple[str, str]], T: _F64) -> Any:
    """A TFMessage of transforms ``T`` (k, 4, 4) for (parent, child) pairs, all at ``stamp_ns``."""
    types = bw.typestore.types
    q = matrix_to_quaternion(T[:, :3, :3], check=False)  # the chain's own joints and poses, checked before
    out = []
    for (parent, child), Tk, qk in zip(frames, T, q, strict=True):
        tr = types["geometry_msgs/msg/Vector3"](x=float(Tk[0, 3]), y=float(Tk[1, 3]), z=float(Tk[2, 3]))
        rot = types["geometry_msgs/msg/Quaternion"](x=float(qk[0]), y=float(qk[1]), z=float(qk[2]), w=float(qk[3]))
        out.append(types["geometry_msgs/msg/TransformStamped"](
            header=bw.header(stamp_ns, parent), child_frame_id=child,
            transform=types["geometry_msgs/msg/Transform"](translation=tr, rotation=rot)))  # fmt: skip
    return types["tf2_msgs/msg/TFMessage"](transforms=out)


def _range_msg(bw: BagWriter, stamp_ns: int, spec: SensorSpec, distance: float, variance: float = 0.0) -> Any:
    types = bw.typestore.types
    kw: dict[str, Any] = {
        "header": bw.header(stamp_ns, spec.name),
        "radiation_type": ULTRASOUND if spec.kind == "cone" else INFRARED,
        "field_of_view": 2 * spec.half_angle_rad,
        "min_range": spec.min_range_m,
        "max_range": spec.max_range_m,
        "range": float(distance),
    }
    if "variance" in types[RANGE_TYPE].__dataclass_fields__:
        kw["variance"] = float(variance)  # Jazzy and later: 0 means "unknown"
    return types[RANGE_TYPE](**kw)


def _check_chain(batch: ReadingBatch, spec: SensorSpec, ptz: PtzGeometry, tol_m: float = 1e-6) -> None:
    """Raise unless each reading's sensor2world is base2world @ PTZ(pan, tilt) @ mount (what the bag will say)."""
    if len(batch) == 0:
        return
    chain = sensor2world(batch.base2world, batch.pan_rad, batch.tilt_rad, spec.mount_xyz_m, ptz)
    err = np.max(np.abs(chain - batch.sensor2world), axis=(1, 2))
    if not np.all(err <= tol_m):
        i = int(np.argmax(~(err <= tol_m)))
        raise ArrayError(
            f"{batch.sensor} reading {i}: sensor2world differs from base2world x PTZ(pan, tilt) x mount by "
            f"{err[i]:.3g} (> {tol_m}); the bag's tf would not reproduce the readings' poses"
        )


def as_recorded(batch: ReadingBatch) -> ReadingBatch:
    """The batch as a bag carries it: distances rounded to float32 (sensor_msgs/Range's type)."""
    return replace(batch, distance_m=batch.distance_m.astype(np.float32).astype(np.float64))


def _variances(
    batches: Sequence[ReadingBatch], variances: Mapping[str, ArrayLike], storage: Storage, distro: str
) -> list[_F64]:
    """Each batch's variances (n,) m^2 for :func:`write_readings_bag`, 0 where not given; checked."""
    if variances and "variance" not in _typestore(storage, distro).types[RANGE_TYPE].__dataclass_fields__:
        raise ConfigError(f"{'ROS 1' if storage == 'ros1' else distro} sensor_msgs/Range has no variance field; "
                          "write variances with distro='jazzy'")  # fmt: skip
    unknown = sorted(set(variances) - {b.sensor for b in batches})
    if unknown:
        raise ConfigError(f"variances given for {', '.join(unknown)}, which have no readings here")
    out = []
    for b in batches:
        v = np.asarray(variances.get(b.sensor, np.zeros(len(b))), dtype=np.float64)
        if v.shape != (len(b),):
            raise ArrayError(f"{b.sensor} variances must have shape ({len(b)},), got {v.shape}")
        bad = ~((v >= 0) & (v <= np.finfo(np.float32).max))  # the field is a float32
        if bad.any():
            i = int(np.argmax(bad))
            raise ArrayError(f"{b.sensor} reading {i}: variance {v[i]} m^2 is not a finite float32 >= 0")
        out.append(v)
    return out


def write_readings_bag(
    path: str | os.PathLike[str],
    batches: Sequence[ReadingBatch],
    *,
    specs: dict[str, SensorSpec] | None = None,
    ptz: PtzGeometry | None = None,
    fixed_frame: str = "world",
    topics: dict[str, str] | None = None,
    storage: Storage = "sqlite3",
    distro: str = "humble",
    overwrite: bool = False,
    variances: Mapping[str, ArrayLike] | None = None,
) -> Path:
    """Write ``batches`` (one per sensor) as a bag of Range + tf; returns the path.

    The tf tree is ``fixed_frame -> base_link -> ptz_pan -> ptz_tilt -> <sensor>`` (SPEC §1): the base pose, the
    pan and the tilt joints on ``/tf`` at every reading's stamp, the sensor mounts on ``/tf_static``. ``specs``
    maps a batch's sensor name to its spec (default: the thesis's ``sonar`` and ``ir``), ``topics`` to its topic
    (default ``/<sensor>``). Stamps must be >= 0 s.

    ``variances`` maps a sensor name to its readings' variances (n,) m^2, written in the Range messages'
    ``variance`` field (only Jazzy's messages have one: ``distro="jazzy"``); a sensor not in it gets 0, which
    ROS defines as "unknown". Write a variance only where it is known: :func:`map_bag` turns it into the
    reading's own error.

    Raises:
        ArrayError: a batch's sensor poses do not follow from its base poses and PTZ angles (the bag could not
            reproduce them), two batches disagree about the pose at a shared stamp, a stamp is below 0 s, or a
            sensor's variances are not (n,) finite float32 values >= 0.
        PoseError: a batch's base poses are not rigid transforms.
        ConfigError: a batch of a sensor without a spec, variances for a sensor without readings or for a
            distro whose Range has no variance field, or a bad ``storage``, ``distro`` or existing ``path``
            (:func:`open_bag`).
    """
    specs = specs or {SONAR.name: SONAR, IR.name: IR}
    topics = topics or {}
    geometry = ptz or PtzGeometry()
    for b in batches:
        if b.sensor not in specs:
            raise ConfigError(f"no sensor spec for readings of {b.sensor!r} (known: {', '.join(specs)})")
        _check_chain(b, specs[b.sensor], geometry)
        if len(b) and not (np.min(b.stamp_s) >= 0):
            raise ArrayError(f"{b.sensor} stamps must be >= 0 s, got {float(np.min(b.stamp_s))}")
    var = _variances(batches, variances or {}, storage, distro)
    stamp_ns = [np.round(b.stamp_s * 1e9).astype(np.int64) for b in batches]
    all_ns = np.concatenate(stamp_ns) if batches else np.zeros(0, np.int64)
    uniq, first = np.unique(all_ns, return_index=True)
    base = np.concatenate([b.base2world for b in batches]) if batches else np.zeros((0, 4, 4))
    pan = np.concatenate([b.pan_rad for b in batches]) if batches else np.zeros(0)
    tilt = np.concatenate([b.tilt_rad for b in batches]) if batches else np.zeros(0)
    where = np.searchsorted(uniq, all_ns)
    dev = np.max(np.abs(base - base[first][where]), axis=(1, 2), initial=0.0) if base.size else np.zeros(0)
    dev = np.maximum(dev, np.abs(pan - pan[first][where]))
    dev = np.maximum(dev, np.abs(tilt - tilt[first][where]))
    if dev.size and not np.all(dev <= 1e-9):
        raise ArrayError(f"readings at stamp {int(all_ns[int(np.argmax(dev))])} ns disagree about the robot's pose")
    pan2base = geometry.pan2base(pan[first])
    tilt2pan = geometry.tilt2pan(tilt[first])
    # Messages in time order: the tf of a stamp, then the readings taken at it.
    events: list[tuple[int, int, int]] = [(int(t), -1, k) for k, t in enumerate(uniq)]
    for bi, ns in enumerate(stamp_ns):
        events.extend((int(t), bi, i) for i, t in enumerate(ns))
    events.sort()
    chain = [(fixed_frame, "base_link"), ("base_link", "ptz_pan"), ("ptz_pan", "ptz_tilt")]
    with open_bag(path, storage=storage, distro=distro, overwrite=overwrite) as bw:
        t0 = int(uniq[0]) if uniq.size else 0
        mounts = [b.sensor for b in batches]
        T_static = np.stack([np.eye(4) for _ in mounts]) if mounts else np.zeros((0, 4, 4))
        for k, name in enumerate(mounts):
            T_static[k, :3, 3] = specs[name].mount_xyz_m
        if mounts:
            bw.write("/tf_static", "tf2_msgs/msg/TFMessage",
                     _tf_msg(bw, t0, [("ptz_tilt", m) for m in mounts], T_static), t0, latched=True)  # fmt: skip
        for t, bi, i in events:
            if bi < 0:
                T = np.stack([base[first[i]], pan2base[i], tilt2pan[i]])
                bw.write("/tf", "tf2_msgs/msg/TFMessage", _tf_msg(bw, t, chain, T), t)
            else:
                b = batches[bi]
                msg = _range_msg(bw, t, specs[b.sensor], b.distance_m[i], var[bi][i])
                bw.write(topics.get(b.sensor, f"/{b.sensor}"), RANGE_TYPE, msg, t)
    return Path(path)
