"""``rescuemap live --connect ws://HOST:PORT --out MAP``: a real robot's ``sensor_msgs/Range`` and tf,
streamed by ``foxglove_bridge`` (no ROS installation here), mapped as they arrive by ``map-bag``'s rules.

:func:`add_arguments` (the bridge's options), :func:`options` (checked before anything is opened) and
:func:`stream` are the connected source of ``rescuemap live`` (:mod:`.live`), which owns the session and its sinks
(Foxglove, MCAP, our viewer, the map file) for both sources. The client is
:class:`rescuemap.io.bridge.BridgeClient`, its sink :class:`rescuemap.live.connected.RobotFeed` (the mapping of
:class:`rescuemap.agent.stream.StreamMapper`, live: arrival order, readings wait for tf, fused through the
session). The run ends when the server closes, after ``--duration``, on Ctrl-C, or when the retries run out (then
the command fails after the map so far is written).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import signal
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rescuemap.errors import BagError, ConfigError, RescuemapError
from rescuemap.mapping.models import MODEL_CHOICES
from rescuemap.mapping.presets import PRESETS

from .bags import _kinds

if TYPE_CHECKING:
    from rescuemap.agent.stream import StreamOptions
    from rescuemap.io.bridge import BridgeClient, BridgeOptions, BridgeStats
    from rescuemap.live.connected import RobotFeed
    from rescuemap.live.session import LiveSession

__all__ = ["Outcome", "add_arguments", "options", "print_bridge", "start", "stream", "summary"]

#: Wall seconds between two looks at the session while the robot is quiet (a frame or a save may be due).
_TICK_S = 0.02


def _seconds(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text}")
    return v


def add_arguments(p: argparse.ArgumentParser, *, common: bool = True) -> None:
    """The options of a live run from a bridge. With ``common=False`` only those of the bridge (``--connect``,
    the topics, the fixed frame, the variance, the retries and timeouts, ``--tf-wait``), for a command that
    defines the others itself (``out``, ``force``, ``json``, ``save_every``, ``duration``, ``resolution``,
    ``preset``, ``method`` and ``model``, in the same namespace)."""
    # Required here; a command with another source (the simulator) makes it the choice between them.
    p.add_argument("--connect", required=common, metavar="URL", help="foxglove_bridge's WebSocket, ws://HOST:PORT")
    p.add_argument("--sonar-topic", action="append", default=[], metavar="T", help="a Range topic mapped as a "
                   "sonar cone (repeatable; default: every Range topic, by its radiation_type)")  # fmt: skip
    p.add_argument("--ir-topic", action="append", default=[], metavar="T", help="a Range topic mapped as an IR "
                   "line (repeatable)")  # fmt: skip
    p.add_argument("--fixed-frame", default=None, help="frame of the map (default: the root of the first reading's "
                   "tf tree once it holds the robot's pose; name it when the tree may grow upwards)")  # fmt: skip
    p.add_argument("--variance-sigmas", type=float, default=2.0, metavar="K", help="as map-bag's (default 2)")
    p.add_argument("--retries", type=int, default=5, metavar="N", help="reconnect attempts in a row before giving "
                   "up on a lost connection (default 5; back-off 0.5 s doubling to 8 s)")  # fmt: skip
    p.add_argument("--connect-timeout", type=_seconds, default=5.0, metavar="S", help="opening handshake (5 s)")
    p.add_argument("--ping-timeout", type=_seconds, default=10.0, metavar="S", help="a connection whose pings go "
                   "unanswered this long is lost (10 s)")  # fmt: skip
    p.add_argument("--tf-wait", type=_seconds, default=2.0, metavar="S", help="how long (stamp time) a reading "
                   "may wait for tf to cover its stamp (default 2 s)")  # fmt: skip
    if not common:
        return
    p.add_argument("--out", required=True, help="map file to write (.npz), at the end and every --save-every")
    p.add_argument("--preset", choices=tuple(PRESETS), default="default", help="as map-bag's")
    p.add_argument("--method", choices=("bayes", "dumb", "logodds"), default=None, help="fusion (default: the "
                   "preset's)")  # fmt: skip
    p.add_argument("--model", choices=MODEL_CHOICES, default=None, help="inverse sensor model (default: the "
                   "preset's)")  # fmt: skip
    p.add_argument("--resolution", type=float, default=0.02, help="voxel edge in metres (default 0.02)")
    p.add_argument("--save-every", type=_seconds, default=10.0, metavar="S", help="write the map so far every S "
                   "seconds (default 10)")  # fmt: skip
    p.add_argument("--duration", type=_seconds, default=None, metavar="S", help="stop after S seconds (default: "
                   "when the server closes, or Ctrl-C)")  # fmt: skip
    p.add_argument("--force", action="store_true", help="replace an existing map file")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def options(args: argparse.Namespace) -> tuple[StreamOptions, BridgeOptions]:
    """The mapper's and the client's options from the command line, checked before anything is opened.

    Raises:
        ConfigError: an option out of range (the URL, ``--retries``, ``--variance-sigmas``, ``--tf-wait``, a topic
            for both sensors).
    """
    from rescuemap.agent.stream import StreamOptions
    from rescuemap.io.bridge import BridgeOptions

    kinds = _kinds(args)
    if args.retries < 0:
        raise ConfigError(f"--retries must be >= 0, got {args.retries}")
    mapping = StreamOptions(kinds=kinds, fixed_frame=args.fixed_frame, variance_sigmas=args.variance_sigmas,
                            tf_wait_s=args.tf_wait)  # fmt: skip
    bridge = BridgeOptions(args.connect, range_topics=tuple(kinds), retries=args.retries,
                           connect_timeout_s=args.connect_timeout, ping_timeout_s=args.ping_timeout)  # fmt: skip
    return mapping, bridge


@dataclass
class Outcome:
    """How a connected run went: the feed (its mapper's report), the client (its stats), why it ended, whether
    by Ctrl-C, and the error that ended it (the bridge lost beyond the retries, a malformed tf tree)."""

    feed: RobotFeed
    client: BridgeClient
    ended: str = ""
    interrupted: bool = False
    failure: RescuemapError | None = None

    def finish(self) -> None:
        """Resolve the readings still waiting (not after a malformed tree, which would refuse them again)."""
        if not isinstance(self.failure, BagError):
            self.feed.finish()


async def _run(outcome: Outcome, args: argparse.Namespace) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    session = outcome.feed.session

    def interrupt() -> None:
        outcome.interrupted = True
        outcome.ended = "interrupted (Ctrl-C)"
        stop.set()

    with contextlib.suppress(NotImplementedError, RuntimeError):  # no signal handlers off the main thread
        loop.add_signal_handler(signal.SIGINT, interrupt)

    async def ticker() -> None:
        while True:
            await asyncio.sleep(_TICK_S)
            session.poll()

    async def timer() -> None:
        await asyncio.sleep(args.duration)
        outcome.ended = outcome.ended or f"--duration {args.duration:g} s"
        stop.set()

    tasks = [asyncio.ensure_future(ticker())]
    if args.duration is not None:
        tasks.append(asyncio.ensure_future(timer()))
    try:
        stats = await outcome.client.run(outcome.feed, stop)
        outcome.ended = outcome.ended or stats.ended
    finally:
        for t in tasks:
            t.cancel()
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.remove_signal_handler(signal.SIGINT)


def start(session: LiveSession, mapping: StreamOptions, bridge: BridgeOptions, args: argparse.Namespace) -> Outcome:
    """The feed into ``session`` and the client, not yet connected (so that the caller holds the outcome even
    when Ctrl-C comes before the stream does)."""
    from rescuemap.io.bridge import BridgeClient
    from rescuemap.live.connected import RobotFeed

    session.map.metadata.update({"source": "live --connect", "url": args.connect})
    return Outcome(RobotFeed(session, mapping), BridgeClient(bridge))


def stream(outcome: Outcome, args: argparse.Namespace) -> None:
    """Run the client into the session until the run ends (see the module's docstring). The error that ends it
    is kept in ``outcome``, not raised: the caller closes the session (the map so far saved) first."""
    try:
        asyncio.run(_run(outcome, args))
    except RescuemapError as err:  # the bridge lost, or the robot's tf tree malformed: the map so far is kept
        outcome.failure, outcome.ended = err, str(err)


def print_bridge(stats: BridgeStats) -> None:
    """The client's summary line and what it could not use."""
    d = stats.to_dict()
    print(f"bridge {d['url']} ({d['server'] or 'no server info'}, {d['subprotocol'] or '-'}): {d['connections']} "
          f"connection(s), {d['lost']} lost or failed, {d['frames']} frames; ended: {d['ended']}")  # fmt: skip
    malformed = {k: v for k, v in d["malformed"].items() if v}
    if malformed:
        print("  malformed frames: " + ", ".join(f"{k} {v}" for k, v in malformed.items()))
    for topic, reason in d["refused_channels"].items():
        print(f"  channel {topic} not used: {reason}")


def summary(outcome: Outcome) -> dict[str, Any]:
    """map-bag's summary of what was fused and skipped (the mapper's report), with the client's and the end."""
    report = outcome.feed.mapper.report(outcome.client.options.url, "foxglove.websocket")
    return report.to_dict() | {"bridge": outcome.client.stats.to_dict(), "ended": outcome.ended}
