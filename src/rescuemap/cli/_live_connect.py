"""``rescuemap live --connect ws://HOST:PORT --out MAP``: a real robot's ``sensor_msgs/Range`` and tf,
streamed by ``foxglove_bridge`` (no ROS installation here), mapped as they arrive by ``map-bag``'s rules.

:func:`add_arguments` (the bridge's options) and :func:`run` are the connected half of ``rescuemap live``
(:mod:`.live`). The client is
:class:`rescuemap.io.bridge.BridgeClient`, the mapping :class:`rescuemap.agent.stream.StreamMapper` (live: arrival
order, readings wait for tf). The map is written atomically at the end (the server closing, ``--duration``, or
Ctrl-C) and every ``--save-every`` seconds, always to ``--out``; when the retries run out, the map so far is
written and the command fails.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from rescuemap.atomic import check_output
from rescuemap.errors import BagError, ConfigError, RescuemapError, StreamError
from rescuemap.mapping.models import MODEL_CHOICES
from rescuemap.mapping.presets import PRESETS

from ._common import print_json
from .bags import _kinds, _new_map, _print_summary

if TYPE_CHECKING:
    from rescuemap.agent.stream import StreamMapper
    from rescuemap.io.bridge import BridgeClient, BridgeStats
    from rescuemap.mapping.voxelmap import VoxelMap

__all__ = ["add_arguments", "run"]


def _seconds(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text}")
    return v


def add_arguments(p: argparse.ArgumentParser, *, common: bool = True) -> None:
    """The options of a live run from a bridge. With ``common=False`` only those of the bridge (``--connect``,
    the topics, the fixed frame, the variance, the retries and timeouts, ``--tf-wait``), for a command that
    defines the others itself: :func:`run` reads ``out``, ``force``, ``json``, ``save_every``, ``duration``,
    ``resolution``, ``preset``, ``method`` and ``model`` from the same namespace."""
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


def _save(vmap: VoxelMap, mapper: StreamMapper, args: argparse.Namespace) -> Path | None:
    """Write the map when it holds a fused reading (an empty map is not a map of the run)."""
    report = mapper.report(args.connect, "foxglove.websocket")
    if report.fused == 0:
        return None
    vmap.metadata.update({"source": "live --connect", "url": args.connect, "fixed_frame": report.fixed_frame,
                          "topics": [t.topic for t in report.topics]})  # fmt: skip
    return vmap.save(args.out)


async def _stream(client: BridgeClient, mapper: StreamMapper, vmap: VoxelMap, args: argparse.Namespace) -> str:
    """Run the client until it ends; save every ``--save-every`` s. Returns how the run ended."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    why = ""

    def interrupt() -> None:
        nonlocal why
        why = "interrupted (Ctrl-C)"
        stop.set()

    with contextlib.suppress(NotImplementedError, RuntimeError):  # no signal handlers off the main thread
        loop.add_signal_handler(signal.SIGINT, interrupt)

    async def saver() -> None:
        while True:
            await asyncio.sleep(args.save_every)
            _save(vmap, mapper, args)

    async def timer() -> None:
        nonlocal why
        await asyncio.sleep(args.duration)
        why = why or f"--duration {args.duration:g} s"
        stop.set()

    tasks = [asyncio.ensure_future(saver())]
    if args.duration is not None:
        tasks.append(asyncio.ensure_future(timer()))
    try:
        stats = await client.run(mapper, stop)
    finally:
        for t in tasks:
            t.cancel()
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.remove_signal_handler(signal.SIGINT)
    return why or stats.ended


def _print_bridge(stats: BridgeStats) -> None:
    d = stats.to_dict()
    print(f"bridge {d['url']} ({d['server'] or 'no server info'}, {d['subprotocol'] or '-'}): {d['connections']} "
          f"connection(s), {d['lost']} lost or failed, {d['frames']} frames; ended: {d['ended']}")  # fmt: skip
    malformed = {k: v for k, v in d["malformed"].items() if v}
    if malformed:
        print("  malformed frames: " + ", ".join(f"{k} {v}" for k, v in malformed.items()))
    for topic, reason in d["refused_channels"].items():
        print(f"  channel {topic} not used: {reason}")


def run(args: argparse.Namespace) -> int:
    """Entry point of a live run from a bridge.

    Raises:
        ConfigError: an option out of range (the URL, ``--retries``, ``--variance-sigmas``, a topic for both
            sensors), or an existing ``--out`` without ``--force``.
        StreamError: the bridge could not be reached or was lost beyond ``--retries`` (the map so far is
            written first), or no reading could be fused.
        BagError: the robot's tf tree is malformed (two parents, a loop, static and dynamic at once).
    """
    from rescuemap.agent.stream import StreamMapper, StreamOptions
    from rescuemap.io.bridge import BridgeClient, BridgeOptions

    kinds = _kinds(args)
    if args.retries < 0:
        raise ConfigError(f"--retries must be >= 0, got {args.retries}")
    options = StreamOptions(kinds=kinds, fixed_frame=args.fixed_frame, variance_sigmas=args.variance_sigmas,
                            tf_wait_s=args.tf_wait)  # fmt: skip
    client = BridgeClient(BridgeOptions(args.connect, range_topics=tuple(kinds), retries=args.retries,
                                        connect_timeout_s=args.connect_timeout,
                                        ping_timeout_s=args.ping_timeout))  # fmt: skip
    vmap = _new_map(args)
    check_output(args.out, force=args.force)
    mapper = StreamMapper(vmap, options, live=True)
    failure: RescuemapError | None = None
    try:
        ended = asyncio.run(_stream(client, mapper, vmap, args))
    except RescuemapError as err:  # the bridge lost, or the robot's tf tree malformed: the map so far is kept
        failure, ended = err, str(err)
    if not isinstance(failure, BagError):  # a malformed tree would refuse the waiting readings' lookups again
        mapper.finish()
    out = _save(vmap, mapper, args)
    report = mapper.report(args.connect, "foxglove.websocket")
    if failure is not None:
        kept = f"; the map so far is in {out}" if out else "; no reading was fused, no map written"
        raise type(failure)(f"{failure}{kept}") from failure
    if out is None:
        raise StreamError(f"{args.connect}: no reading could be fused (ended: {ended}; skipped: "
                          f"{report.skipped or 'none'}; bridge: {client.stats.to_dict()}); no map written")  # fmt: skip
    if args.json:
        print_json(report.to_dict() | {"bridge": client.stats.to_dict(), "ended": ended, "out": str(out),
                                       "voxels": len(vmap)})  # fmt: skip
    else:
        _print_bridge(client.stats)
        _print_summary(report, vmap, out)
    sys.stdout.flush()
    return 0
