"""A client of ``foxglove_bridge`` (the Foxglove WebSocket protocol) for a robot's Range and tf messages, with no
ROS installation: the messages arrive as CDR bytes and are decoded as a ROS 2 bag's are (:mod:`.bags.decode`).

The protocol (Foxglove WebSocket protocol v1, subprotocol ``foxglove.websocket.v1``, which ``foxglove_bridge``
speaks; the Foxglove SDK's own server offers only ``foxglove.sdk.v1``, which agrees with it on every message used
here, so both are offered and either is accepted):

* the server sends ``serverInfo`` (JSON), then ``advertise`` with its channels (``id``, ``topic``, ``encoding``,
  ``schemaName``, ``schema``, ``schemaEncoding``); later ``advertise`` / ``unadvertise`` as topics come and go;
* the client sends ``subscribe`` with ``{id, channelId}`` pairs of its choosing;
* the server sends each message as a binary frame: opcode ``0x01``, uint32 subscription id, uint64 receive
  timestamp (ns), the payload (all little-endian).

Channels used: ``sensor_msgs/msg/Range`` (all, or the topics asked) and ``tf2_msgs/msg/TFMessage`` on ``/tf``
and ``/tf_static``, whose encoding is ``cdr`` and whose schema (``ros2msg``, or ``ros2idl``) defines the type: the
message layout comes from the schema the robot sends (a Humble Range has no ``variance``, a Jazzy one has), as
rosbags rebuilds types from the definitions in a bag. Other channels are not subscribed; a channel of a wanted
topic that cannot be used (another type, encoding or schema) is listed with the reason.

Faults are data, never a traceback: a frame that cannot be used is counted by reason (:data:`MALFORMED`); a Range
payload that cannot be decoded is the mapper's ``corrupt_message``. A lost connection (refused, timed out, closed
without a closing handshake) is retried with exponential back-off up to ``retries`` times in a row; what was
received is kept, since the sink (the mapper) outlives the connections. A closing handshake from the server
ends the run.
"""

from __future__ import annotations

import asyncio
import json
import math
import struct
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol
from urllib.parse import urlparse

import numpy as np
from numpy.typing import NDArray

from rescuemap.errors import ConfigError, StreamError

from .bags.decode import RANGE_TYPE, TF_TYPES, _decode_tf_messages, _Decoder, _range_layout
from .bags.read import RangeStream, _Columns

__all__ = ["MALFORMED", "SUBPROTOCOLS", "BridgeClient", "BridgeOptions", "BridgeStats", "Sink", "parse_message_data"]

#: The subprotocols offered, in order of preference: foxglove_bridge's, then the Foxglove SDK server's.
SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
TF_TOPICS = {"/tf": False, "/tf_static": True}
#: Why a frame was not used.
MALFORMED = {
    "bad_json": "a text frame that is not a JSON object",
    "no_op": "a JSON message without a string 'op'",
    "bad_advertise": "an advertised channel without id, topic, encoding, schemaName or schema of the right types",
    "empty_binary": "a binary frame with no opcode",
    "short_message_data": "a message-data frame shorter than its 13-byte header",
    "unknown_subscription": "message data for a subscription id this client did not make",
    "unknown_opcode": "a binary frame whose opcode is not message data (1) or time (2)",
    "corrupt_tf": "a tf payload that could not be decoded",
}
_HEADER = struct.Struct("<BIQ")


def parse_message_data(frame: bytes) -> tuple[int, int, memoryview]:
    """A message-data frame (opcode 1): (subscription id, receive timestamp ns, payload).

    Raises:
        StreamError: the frame is empty, of another opcode, or shorter than its header (the reason is in the
            message: one of :data:`MALFORMED`).
    """
    if not frame:
        raise StreamError("empty_binary")
    if frame[0] != 1:
        raise StreamError("unknown_opcode")
    if len(frame) < _HEADER.size:
        raise StreamError("short_message_data")
    _, sub, stamp = _HEADER.unpack_from(frame)
    return sub, stamp, memoryview(frame)[_HEADER.size :]


class Sink(Protocol):
    """Where the decoded messages go (:class:`~rescuemap.agent.stream.StreamMapper` is one)."""

    def add_ranges(self, s: RangeStream) -> None: ...

    def add_transforms(
        self, parent: str, child: str, stamps_ns: NDArray[np.int64], values: NDArray[np.float64], *, static: bool
    ) -> int: ...

    def flush(self) -> None: ...


@dataclass(frozen=True)
class BridgeOptions:
    """How to reach the bridge and what to ask of it.

    ``url``: ``ws://HOST:PORT`` (or ``wss://``). ``range_topics``: the Range topics to subscribe (empty: every
    ``sensor_msgs/msg/Range`` channel). ``retries``: connection attempts in a row that may fail before giving up
    (0: none), waiting ``backoff_s``, then twice as long each time, at most ``backoff_max_s``.
    ``connect_timeout_s``: for the opening handshake; ``ping_timeout_s``: a connection whose pings go unanswered
    that long is lost. ``burst_s``: frames are decoded and fused in bursts of at most this long (latency against
    per-call cost). ``max_frame_bytes``: a larger frame ends the connection (protects memory).

    Raises:
        ConfigError: a URL that is not ws:// or wss:// with a host, or a number out of range.
    """

    url: str
    range_topics: tuple[str, ...] = ()
    retries: int = 5
    backoff_s: float = 0.5
    backoff_max_s: float = 8.0
    connect_timeout_s: float = 5.0
    ping_timeout_s: float = 10.0
    burst_s: float = 0.02
    max_frame_bytes: int = 16 * 1024 * 1024

    def __post_init__(self) -> None:
        u = urlparse(self.url)
        if u.scheme not in ("ws", "wss") or not u.hostname:
            raise ConfigError(f"the bridge URL must be ws://HOST:PORT or wss://HOST:PORT, got {self.url!r}")
        try:
            u.port  # noqa: B018  (parsing it is the check)
        except ValueError as err:
            raise ConfigError(f"the bridge URL {self.url!r} has a bad port: {err}") from err
        if self.retries < 0:
            raise ConfigError(f"retries must be >= 0, got {self.retries}")
        for name in ("backoff_s", "backoff_max_s", "connect_timeout_s", "ping_timeout_s", "burst_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a finite number of seconds > 0, got {v}")
        if self.max_frame_bytes < 1024:
            raise ConfigError(f"max_frame_bytes must be >= 1024, got {self.max_frame_bytes}")


@dataclass
class BridgeStats:
    """What the client saw: connections, frames, messages per topic, what it refused and why."""

    url: str
    server: str = ""
    subprotocol: str = ""
    connections: int = 0
    #: Connections lost (not closed by the server) and attempts that failed, with the last reason.
    lost: int = 0
    last_error: str = ""
    frames: int = 0
    messages: Counter[str] = field(default_factory=Counter)
    malformed: Counter[str] = field(default_factory=Counter)
    #: Channels of wanted topics that could not be used: topic -> reason.
    refused_channels: dict[str, str] = field(default_factory=dict)
    #: Server status messages by level (info, warning, error).
    status: Counter[str] = field(default_factory=Counter)
    ended: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "url": self.url,
            "server": self.server,
            "subprotocol": self.subprotocol,
            "connections": self.connections,
            "lost": self.lost,
            "last_error": self.last_error,
            "frames": self.frames,
            "messages": dict(sorted(self.messages.items())),
            "malformed": {k: v for k, v in sorted(self.malformed.items()) if v},
            "refused_channels": dict(sorted(self.refused_channels.items())),
            "status": dict(sorted(self.status.items())),
            "ended": self.ended,
        }


@dataclass(frozen=True)
class _Channel:
    """A subscribed channel: its topic, whether it carries tf (and static tf), and its decoder."""

    topic: str
    tf: bool
    static: bool
    msgtype: str
    decoder: _Decoder


def _typestore(schema: str, schema_encoding: str, msgtype: str) -> Any:
    """The message types an advertised schema defines (as rosbags rebuilds them from a bag's definitions)."""
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    if schema_encoding == "ros2msg":
        types = get_types_from_msg(schema, msgtype)
    else:
        sep = "=" * 80 + "\n"
        types = {}
        parts = schema.split(sep)[1:] if schema.startswith(f"{sep}IDL: ") else [schema]
        for part in parts:
            types.update(get_types_from_idl(part.split("\n", 1)[1] if part.startswith("IDL: ") else part))
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    return store


def _channel(ch: dict[str, Any], wanted: Callable[[str, str], bool]) -> _Channel | str | None:
    """A channel to subscribe, the reason a wanted one cannot be used, or None for a channel not wanted."""
    topic, name = ch["topic"], ch["schemaName"]
    is_tf = topic in TF_TOPICS
    if not (wanted(topic, name) or is_tf):
        return None
    if is_tf and name not in TF_TYPES[:1]:
        return f"type {name} (tf needs {TF_TYPES[0]})"
    if not is_tf and name != RANGE_TYPE:
        return f"type {name}, not {RANGE_TYPE}"
    if ch["encoding"] != "cdr":
        return f"encoding {ch['encoding']} (only cdr, ROS 2's, is read)"
    enc = ch.get("schemaEncoding") or "ros2msg"
    if enc not in ("ros2msg", "ros2idl"):
        return f"schema encoding {enc} (ros2msg or ros2idl needed)"
    if not ch["schema"]:
        return "no schema: the message layout is unknown"
    try:
        store = _typestore(ch["schema"], enc, name)
        if name == RANGE_TYPE and _range_layout(store, ros1=False) is None and RANGE_TYPE not in store.fielddefs:
            return "the schema does not define sensor_msgs/msg/Range"
    except Exception as err:  # rosbags' parsers raise several types for a bad definition: one reason here
        return f"its schema cannot be parsed ({type(err).__name__}: {err})"
    return _Channel(topic, is_tf, TF_TOPICS.get(topic, False), name, _Decoder(store, ros1=False))


def _valid_channel(ch: Any) -> bool:
    if not isinstance(ch, dict):
        return False
    kinds = {"id": int, "topic": str, "encoding": str, "schemaName": str, "schema": str}
    return all(isinstance(ch.get(k), t) and not isinstance(ch.get(k), bool) for k, t in kinds.items())


class _Session:
    """One connection: its channels and subscriptions, and the frames of the current burst."""

    def __init__(self, client: BridgeClient, ws: Any) -> None:
        self.client = client
        self.ws = ws
        self.subs: dict[int, _Channel] = {}
        self.by_channel: dict[int, int] = {}
        self.next_sub = 0
        self.burst: list[tuple[_Channel, memoryview]] = []

    async def text(self, frame: str) -> None:
        stats = self.client.stats
        try:
            msg = json.loads(frame)
        except ValueError:
            stats.malformed["bad_json"] += 1
            return
        if not isinstance(msg, dict):
            stats.malformed["bad_json"] += 1
            return
        op = msg.get("op")
        if not isinstance(op, str):
            stats.malformed["no_op"] += 1
        elif op == "serverInfo":
            stats.server = str(msg.get("name", ""))
        elif op == "advertise":
            await self.advertise(msg.get("channels"))
        elif op == "unadvertise":
            ids = msg.get("channelIds")
            for cid in ids if isinstance(ids, list) else []:
                sub = self.by_channel.pop(cid, None) if isinstance(cid, int) else None
                if sub is not None:
                    self.subs.pop(sub, None)  # the server dropped the channel: its subscription with it
        elif op == "status":
            level = msg.get("level")
            stats.status[{0: "info", 1: "warning", 2: "error"}.get(level, "other") if isinstance(level, int)
                         else "other"] += 1  # fmt: skip

    async def advertise(self, channels: Any) -> None:
        stats = self.client.stats
        if not isinstance(channels, list):
            stats.malformed["bad_advertise"] += 1
            return
        subscribe = []
        for ch in channels:
            if not _valid_channel(ch):
                stats.malformed["bad_advertise"] += 1
                continue
            if ch["id"] in self.by_channel:
                continue  # advertised again: already subscribed
            got = _channel(ch, self.client.wanted)
            if isinstance(got, str):
                stats.refused_channels[ch["topic"]] = got
            elif got is not None:
                sid = self.next_sub
                self.next_sub += 1
                self.subs[sid] = got
                self.by_channel[ch["id"]] = sid
                subscribe.append({"id": sid, "channelId": ch["id"]})
                stats.refused_channels.pop(ch["topic"], None)
        if subscribe:
            await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscribe}))

    def binary(self, frame: bytes) -> None:
        stats = self.client.stats
        if frame[:1] == b"\x02":  # the server's time: not needed, the messages carry their stamps
            return
        try:
            sub, _, payload = parse_message_data(frame)
        except StreamError as err:
            stats.malformed[str(err)] += 1
            return
        ch = self.subs.get(sub)
        if ch is None:
            stats.malformed["unknown_subscription"] += 1
            return
        stats.messages[ch.topic] += 1
        self.burst.append((ch, payload))

    def deliver(self, sink: Sink) -> None:
        """Decode the burst and hand it to ``sink`` in arrival order (Range runs of one topic as one chunk;
        transforms first, which only lets more readings through), then let it fuse what it can."""
        burst, self.burst = self.burst, []
        tf = [(ch, p) for ch, p in burst if ch.tf]
        for decoder in {id(ch.decoder): ch.decoder for ch, _ in tf}.values():
            mine = [(ch, p) for ch, p in tf if ch.decoder is decoder]
            rows, bad = _decode_tf_messages([p for _, p in mine], [ch.static for ch, _ in mine],
                                            [ch.msgtype for ch, _ in mine], decoder)  # fmt: skip
            self.client.stats.malformed["corrupt_tf"] += bad
            for (parent, child, static), (stamps, values) in rows.items():
                sink.add_transforms(parent, child, stamps, values, static=static)
        ranges = [(ch, p) for ch, p in burst if not ch.tf]
        decoded = {id(d): _ranges(d, [p for ch, p in ranges if ch.decoder is d])
                   for d in {id(ch.decoder): ch.decoder for ch, _ in ranges}.values()}  # fmt: skip
        # Arrival order: runs of one topic, each cut from its decoder's columns (one vectorised decode a burst).
        seen: dict[int, int] = {}
        start = 0
        for k, (ch, _) in enumerate(ranges):
            nxt = ranges[k + 1][0] if k + 1 < len(ranges) else None
            if nxt is None or nxt.topic != ch.topic or nxt.decoder is not ch.decoder:
                a = seen.get(id(ch.decoder), 0)
                seen[id(ch.decoder)] = a + k + 1 - start
                sink.add_ranges(_cut(decoded[id(ch.decoder)], ch.topic, a, a + k + 1 - start))
                start = k + 1
        sink.flush()


def _ranges(decoder: _Decoder, payloads: list[memoryview]) -> RangeStream:
    """Range payloads decoded in one pass (as a bag's topic is, :mod:`.bags.read`); corrupt ones dropped."""
    cols = _Columns()
    cols.raws.extend(payloads)
    layout = _range_layout(decoder.typestore, ros1=False)
    return cols.freeze("", layout, lambda raw: decoder(raw, RANGE_TYPE))


def _cut(s: RangeStream, topic: str, a: int, b: int) -> RangeStream:
    """Messages ``a`` to ``b`` (positions among the decoded payloads, corrupt ones included) of ``s``, as a
    topic's chunk: positions from 0, the corrupt ones counted, only the frames they name."""
    sel = (s.index >= a) & (s.index < b)
    used, fidx = np.unique(s.frame_index[sel], return_inverse=True)
    cols = ("stamp_ns", "radiation_type", "field_of_view", "min_range", "max_range", "range", "variance")
    return RangeStream(topic, frame_index=fidx.reshape(-1).astype(np.int64), frame_ids=[s.frame_ids[i] for i in used],
                       index=s.index[sel] - a, corrupt=int(b - a - np.count_nonzero(sel)),
                       **{c: getattr(s, c)[sel] for c in cols})  # fmt: skip


class BridgeClient:
    """Connects to a bridge, subscribes to the Range and tf channels and feeds what arrives to a :class:`Sink`,
    across reconnections, until the server closes, ``stop`` is set, or the retries run out (:meth:`run`)."""

    def __init__(self, options: BridgeOptions) -> None:
        self.options = options
        self.stats = BridgeStats(options.url)

    def wanted(self, topic: str, schema_name: str) -> bool:
        """Whether a channel is one to subscribe: a Range topic asked for (or any Range topic when none was)."""
        if self.options.range_topics:
            return topic in self.options.range_topics
        return schema_name == RANGE_TYPE

    async def run(self, sink: Sink, stop: asyncio.Event | None = None) -> BridgeStats:
        """Stream into ``sink`` until the server closes the connection or ``stop`` is set; returns the stats.

        Raises:
            StreamError: the server could not be reached, or was lost, ``retries`` + 1 times in a row (the map so
                far is the sink's: it is kept); or it accepted none of the subprotocols offered.
        """
        import websockets

        stop = stop or asyncio.Event()
        failures = 0
        o = self.options
        while not stop.is_set():
            try:
                ws = await websockets.connect(
                    o.url, subprotocols=[websockets.Subprotocol(p) for p in SUBPROTOCOLS],
                    open_timeout=o.connect_timeout_s, ping_interval=o.ping_timeout_s / 2,
                    ping_timeout=o.ping_timeout_s, max_size=o.max_frame_bytes, compression=None,
                )  # fmt: skip
            except (OSError, TimeoutError, websockets.InvalidHandshake) as err:
                failures += 1
                self.stats.lost += 1
                self.stats.last_error = f"cannot connect ({type(err).__name__}: {err})"
            else:
                failures = 0
                self.stats.connections += 1
                ended = await self._session(ws, sink, stop)
                if ended:
                    self.stats.ended = ended
                    return self.stats
                failures = 1  # lost: the first retry comes after the first back-off
                self.stats.lost += 1
            if failures > o.retries:
                self.stats.ended = f"gave up after {failures} failed attempts: {self.stats.last_error}"
                raise StreamError(f"{o.url}: {self.stats.ended}")
            wait = min(o.backoff_max_s, o.backoff_s * 2 ** (failures - 1))
            try:
                await asyncio.wait_for(stop.wait(), wait)
            except TimeoutError:
                continue
        self.stats.ended = "stopped"
        return self.stats

    async def _session(self, ws: Any, sink: Sink, stop: asyncio.Event) -> str:
        """Stream one connection; returns why the run ends ('' when the connection was lost: retry)."""
        import websockets

        async with ws:
            if ws.subprotocol not in SUBPROTOCOLS:
                raise StreamError(f"{self.options.url}: the server accepted none of {', '.join(SUBPROTOCOLS)} "
                                  f"(it chose {ws.subprotocol!r})")  # fmt: skip
            self.stats.subprotocol = str(ws.subprotocol)
            session = _Session(self, ws)
            stopping = asyncio.ensure_future(stop.wait())
            deadline = 0.0
            try:
                while True:
                    timeout = max(0.0, deadline - time.monotonic()) if session.burst else None
                    recv = asyncio.ensure_future(ws.recv())
                    done, _ = await asyncio.wait({recv, stopping}, timeout=timeout,
                                                 return_when=asyncio.FIRST_COMPLETED)  # fmt: skip
                    if recv not in done:
                        recv.cancel()
                        session.deliver(sink)
                        if stopping in done:
                            return "stopped"
                        continue
                    frame = recv.result()
                    self.stats.frames += 1
                    if isinstance(frame, str):
                        await session.text(frame)
                    else:
                        if not session.burst:
                            deadline = time.monotonic() + self.options.burst_s
                        session.binary(frame)
                    if len(session.burst) >= 4096:
                        session.deliver(sink)
            except websockets.ConnectionClosedOK:
                session.deliver(sink)
                return "the server closed the connection"
            except websockets.ConnectionClosed as err:
                session.deliver(sink)
                self.stats.last_error = f"connection lost ({err})"
                return ""
            finally:
                stopping.cancel()
