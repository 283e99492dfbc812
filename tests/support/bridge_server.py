"""Loopback servers that speak the bridge protocol, for the live client's tests (all bind 127.0.0.1 only).

* :class:`BagBridge` -- the Foxglove SDK's own server (``foxglove.start_server``) replaying a recorded ROS 2 bag
  at its stamps (sped up), each topic a channel of encoding ``cdr`` and schema encoding ``ros2msg`` whose schema
  is the definition stored in the bag, as ``foxglove_bridge`` advertises a robot's topics. The SDK offers only
  the subprotocol ``foxglove.sdk.v1`` (``foxglove_bridge`` speaks ``foxglove.websocket.v1``; the two agree on
  serverInfo, advertise, subscribe and message data). Unlike a robot, the replay waits while no client is
  subscribed (a paused ``ros2 bag play``), so that a test can drop the connection mid-stream and still expect
  every message; it sends the latched ``/tf_static`` again to each new subscriber, as the bridge does for a
  transient-local topic. With ``drop_after=k`` the connection is cut after the k-th message through a
  :class:`DroppingProxy` (closed without a closing handshake: a network that failed, not a server that left).
* :class:`ScriptedBridge` -- a ``websockets`` server speaking ``foxglove.websocket.v1`` that sends what a test
  scripts, malformed frames included.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import socket
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import foxglove
from foxglove import Channel, Context, Schema
from foxglove.websocket import ServerListener


class DroppingProxy:
    """A TCP forwarder on 127.0.0.1 to ``upstream_port``; :meth:`drop` resets every connection through it."""

    def __init__(self, upstream_port: int) -> None:
        self.upstream = upstream_port
        self._listen = socket.create_server(("127.0.0.1", 0))
        self.port = self._listen.getsockname()[1]
        self._socks: list[socket.socket] = []
        self._lock = threading.Lock()
        self.accepted = 0
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._listen.accept()
            except OSError:
                return
            try:
                up = socket.create_connection(("127.0.0.1", self.upstream))
            except OSError:  # the server has gone (the replay ended): this client gets a reset, the proxy goes on
                client.close()
                continue
            with self._lock:
                self._socks += [client, up]
                self.accepted += 1
            for a, b in ((client, up), (up, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(a: socket.socket, b: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := a.recv(65536):
                b.sendall(data)
        for s in (a, b):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def drop(self) -> None:
        """Reset every connection (RST, no closing handshake)."""
        with self._lock:
            socks, self._socks = self._socks, []
        for s in socks:
            # shutdown first: a close alone leaves the socket alive under the pump thread blocked in recv.
            with contextlib.suppress(OSError):
                s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def close(self) -> None:
        """Accept no more; the connections through it end as their server ends them (a reset here could
        overtake the closing handshake still on its way)."""
        self._listen.close()


class _Listener(ServerListener):
    """Records each (client id, topic) subscribed (the SDK's ServerListener; its other callbacks do nothing)."""

    def __init__(self, subscriptions: set[tuple[int, str]]) -> None:
        self.subscriptions = subscriptions

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.subscriptions.add((client.id, channel.topic))


class BagBridge:
    """The SDK's server replaying ``bag`` (a ROS 2 bag folder) ``speed`` times faster than its stamps.

    Start with :meth:`start`; :attr:`url` is where a client connects (through the proxy when ``drop_after`` is
    set). The server stops (a clean close) once every message is sent, or after ``timeout_s``. ``backlog``: the
    messages the SDK queues per client before it drops the oldest (its default 1024; a benchmark sending as fast
    as it can raises it). ``rejoin_timeout_s``: how long to wait for the client to come back after the cut
    (default ``timeout_s``).
    """

    def __init__(self, bag: Path, *, speed: float = 50.0, drop_after: int | None = None, timeout_s: float = 60.0,
                 wait_topics: Callable[[str], bool] | None = None, backlog: int | None = None,
                 rejoin_timeout_s: float | None = None) -> None:  # fmt: skip
        from rosbags.highlevel import AnyReader

        self.ctx = Context()
        self.channels: dict[str, Channel] = {}
        self.messages: list[tuple[str, int, bytes]] = []
        self._types: dict[str, tuple[str, str]] = {}
        with AnyReader([bag]) as reader:
            for c in reader.connections:
                schema = Schema(name=c.msgtype, encoding="ros2msg", data=c.msgdef.data.encode())
                self.channels[c.topic] = Channel(c.topic, schema=schema, message_encoding="cdr", context=self.ctx)
                self._types[c.topic] = (c.msgtype, c.msgdef.data)
            self.messages = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
        self.speed = speed
        self.drop_after = drop_after
        self.timeout_s = timeout_s
        self.rejoin_timeout_s = timeout_s if rejoin_timeout_s is None else rejoin_timeout_s
        #: Set by a test that can tell: True once the client has received everything (the server then stops).
        self.until: Callable[[], bool] | None = None
        self.wait_topics = wait_topics or (lambda topic: True)
        #: (client id, topic) of every subscription the server has had.
        self.subscriptions: set[tuple[int, str]] = set()
        self.server = foxglove.start_server(name="rescuemap test bridge", host="127.0.0.1", port=0, context=self.ctx,
                                            server_listener=_Listener(self.subscriptions),
                                            message_backlog_size=backlog)  # fmt: skip
        self.proxy = DroppingProxy(self.server.port) if drop_after is not None else None
        self.sent = 0
        self.dropped = False
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._replay, daemon=True)

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.proxy.port if self.proxy else self.server.port}"

    def start(self) -> BagBridge:
        self._thread.start()
        return self

    def join(self) -> None:
        self._thread.join(self.timeout_s + 5)
        if self.error is not None:
            raise self.error

    def prefix_bag(self, n: int, path: Path) -> Path:
        """The first ``n`` messages of the replay, in the order it sends them, as a ROS 2 bag at ``path``: what a
        client that received ``n`` of them (on one connection) was given."""
        from rosbags.rosbag2 import Writer
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.EMPTY)
        for msgtype, msgdef in self._types.values():
            store.register(get_types_from_msg(msgdef, msgtype))
        with Writer(path, version=8) as w:
            conns = {t: w.add_connection(t, msgtype, typestore=store) for t, (msgtype, _) in self._types.items()}
            for topic, t, raw in self.messages[:n]:
                w.write(conns[topic], t, raw)
        return path

    def _subscribed(self, clients_before: set[int] | None = None) -> bool:
        """Whether one client (a new one, when ``clients_before`` is given) has subscribed to every topic."""
        old = clients_before or set()
        wanted = {t for t in self.channels if self.wait_topics(t)}
        by_client: dict[int, set[str]] = {}
        for cid, topic in list(self.subscriptions):
            if cid not in old:
                by_client.setdefault(cid, set()).add(topic)
        return any(wanted <= topics for topics in by_client.values())

    def _wait(self, cond: Callable[[], bool], deadline: float) -> None:
        while not cond():
            if time.monotonic() > deadline:
                raise TimeoutError("the client did not subscribe in time")
            time.sleep(0.01)

    def _resend_static(self) -> None:
        for topic, t, raw in self.messages:
            if topic == "/tf_static":
                self.channels[topic].log(raw, log_time=t)

    def _replay(self) -> None:
        deadline = time.monotonic() + self.timeout_s
        try:
            self._wait(self._subscribed, deadline)
            t0 = self.messages[0][1] if self.messages else 0
            w0 = time.monotonic()
            for k, (topic, t, raw) in enumerate(self.messages):
                delay = w0 + (t - t0) / 1e9 / self.speed - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                self.channels[topic].log(raw, log_time=t)
                self.sent += 1
                if self.proxy is not None and k + 1 == self.drop_after:
                    time.sleep(0.5)  # what was sent reaches the client before the line is cut
                    before = {cid for cid, _ in self.subscriptions}  # before the cut: a quick return is new
                    self.proxy.drop()
                    self.dropped = True
                    deadline = time.monotonic() + self.rejoin_timeout_s
                    self._wait(functools.partial(self._subscribed, before), deadline)
                    self._resend_static()
                    w0 = time.monotonic() - (t - t0) / 1e9 / self.speed
            # The SDK drops a client's queued frames when it stops: wait until the client has them (when the test
            # can tell), or a while.
            end = time.monotonic() + (self.timeout_s if self.until is not None else 1.0)
            while time.monotonic() < end and not (self.until is not None and self.until()):
                time.sleep(0.01)
        except BaseException as err:  # reported to the test by join()
            self.error = err
        finally:
            self.server.stop()
            if self.proxy is not None:
                self.proxy.close()


def message_data(sub: int, payload: bytes, stamp_ns: int = 0) -> bytes:
    """A binary message-data frame: opcode 1, subscription id, receive time, payload."""
    return struct.pack("<BIQ", 1, sub, stamp_ns) + payload


class ScriptedBridge:
    """A ``foxglove.websocket.v1`` server on 127.0.0.1 that, to each client, sends ``serverInfo`` and
    ``advertise(channels)``, waits for its ``subscribe``, then sends what ``script(subscriptions)`` returns
    (text or binary frames; ``subscriptions`` maps channel id to subscription id) and closes cleanly."""

    def __init__(self, channels: list[dict[str, Any]], script: Callable[[dict[int, int]], list[str | bytes]]) -> None:
        self.channels = channels
        self.script = script
        self.subscribed: list[dict[str, Any]] = []
        self.subprotocols: list[str | None] = []
        self.port = 0
        self._server: Any = None

    async def _handler(self, ws: Any) -> None:
        self.subprotocols.append(ws.subprotocol)
        await ws.send(json.dumps({"op": "serverInfo", "name": "scripted", "capabilities": []}))
        await ws.send(json.dumps({"op": "advertise", "channels": self.channels}))
        msg = json.loads(await ws.recv())
        self.subscribed.append(msg)
        subs = {s["channelId"]: s["id"] for s in msg["subscriptions"]}
        for frame in self.script(subs):
            await ws.send(frame)
        await ws.close()

    async def __aenter__(self) -> ScriptedBridge:
        import websockets
        from websockets.typing import Subprotocol

        self._server = await websockets.serve(
            self._handler, "127.0.0.1", 0, subprotocols=[Subprotocol("foxglove.websocket.v1")]
        )
        self.port = self._server.sockets[0].getsockname()[1]
        return self

    async def __aexit__(self, *exc: object) -> None:
        self._server.close()
        await self._server.wait_closed()

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"


def run(coro: Any) -> Any:
    """Run a coroutine to its end (the tests have no asyncio plugin)."""
    return asyncio.run(coro)
