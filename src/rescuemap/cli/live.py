"""``rescuemap live``: the simulated robot's scan, or a real robot's stream (``--connect``), fused reading by
reading, the map streamed as it grows.

The map goes to a Foxglove WebSocket server (``--foxglove PORT``, the Foxglove app's "Open connection"), an MCAP
file (``--mcap FILE``), our viewer (``--view PORT``) and/or a map file saved every ``--save-every`` seconds and
at the end (``--out``), through one :class:`~rescuemap.live.session.LiveSession` whichever the source: the
simulator's scan (the one ``record`` and the experiment run) or a robot's ``foxglove_bridge``
(:mod:`._live_connect`).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from typing import Any

from rescuemap.atomic import check_output
from rescuemap.errors import ConfigError, StreamError
from rescuemap.mapping.models import MODEL_CHOICES, choice_name
from rescuemap.mapping.presets import PRESETS

from . import _live_connect as live_connect
from ._common import CtrlC, print_json, progress, raster_args, sigint_handled, simulated_raster

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``live`` sub-command."""
    p = sub.add_parser(
        "live",
        help="watch the map grow, from the simulator or a robot's foxglove_bridge (Foxglove, MCAP, viewer, map file)",
        description="Run the simulated robot's PTZ raster from a position of an arena (--arena), or map a real "
        "robot's Range and tf messages from its foxglove_bridge (--connect), fuse the readings as they arrive, and "
        "stream what changed (every --changes-every seconds), the whole occupied set (at most --rate times a "
        "second), the frames, the robot and its beams and the 2D map to a Foxglove WebSocket server, an MCAP file "
        "and/or our viewer; the map is saved atomically every --save-every seconds and at the end. Ctrl-C stops, "
        "publishes and saves the map so far, and exits 130.",
    )
    p.add_argument("--arena", default=None, help="arena of the simulated robot (e.g. yellow); or --connect")
    p.add_argument("--arena-seed", type=int, default=0, help="seed of the arena's debris (default 0)")
    p.add_argument("--position", default="1", help="named robot position (default 1)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    raster_args(p)
    p.add_argument("--foxglove", type=int, default=None, metavar="PORT", help="serve the Foxglove WebSocket "
                   "protocol on 127.0.0.1:PORT (0: a free port, printed)")  # fmt: skip
    p.add_argument("--allow-remote", action="store_true", help="let the server listen on every interface, "
                   "not only 127.0.0.1")  # fmt: skip
    p.add_argument("--wait-viewer", type=float, default=0.0, metavar="S", help="with --foxglove: wait up to S "
                   "seconds for a viewer to subscribe before scanning (default 0)")  # fmt: skip
    p.add_argument("--mcap", default=None, metavar="FILE", help="also log every message to this MCAP file")
    p.add_argument("--view", type=int, default=None, metavar="PORT", help="serve our web viewer on "
                   "127.0.0.1:PORT (0: a free port, printed); the page redraws the map as it grows")  # fmt: skip
    p.add_argument("--out", default=None, metavar="MAP", help="map file to save (.npz), every --save-every "
                   "seconds and at the end")  # fmt: skip
    p.add_argument("--rate", type=float, default=2.0, metavar="HZ", help="most snapshots of the whole occupied "
                   "set a second (default 2)")  # fmt: skip
    p.add_argument("--changes-every", type=float, default=None, metavar="S", help="least seconds between two "
                   "messages of what changed (default 0.02, the session's CHANGES_EVERY_S; 0: after every batch "
                   "of readings)")  # fmt: skip
    p.add_argument("--save-every", type=float, default=None, metavar="S", help="with --out: save the map every "
                   "S seconds of the run too (default: at the end only)")  # fmt: skip
    p.add_argument("--decay-half-life", type=float, default=None, metavar="S", help="pull each voxel's "
                   "log-odds toward the prior with this half-life, in seconds of the robot's clock (default: "
                   "off)")  # fmt: skip
    p.add_argument("--preset", choices=tuple(PRESETS), default="default", help="map settings, as map-bag's "
                   "(default: log-odds with the default model); readings arrive one at a time, so each is fused as "
                   "its cone or line, without map-bag's deconvolution of a sonar sweep")  # fmt: skip
    p.add_argument("--method", choices=("bayes", "dumb", "logodds"), default=None, help="fusion (default: the "
                   "preset's)")  # fmt: skip
    p.add_argument("--model", choices=MODEL_CHOICES, default=None, help="inverse sensor model (default: the "
                   "preset's)")  # fmt: skip
    p.add_argument("--resolution", type=float, default=0.02, help="voxel edge in metres (default 0.02)")
    p.add_argument("--force", action="store_true", help="replace an existing --out or --mcap file")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="with --connect: stop after S "
                   "seconds (default: when the server closes, or Ctrl-C)")  # fmt: skip
    # The other source: a real robot through foxglove_bridge (its options: rescuemap.cli.live_connect).
    live_connect.add_arguments(p, common=False)
    p.set_defaults(func=run_live)


#: Options that only the simulated robot has, refused beside --connect.
_SIMULATOR_ONLY = ("arena", "step_deg")


def _check_args(args: argparse.Namespace) -> None:
    if args.connect is not None:
        given = [f"--{name.replace('_', '-')}" for name in _SIMULATOR_ONLY if getattr(args, name) is not None]
        if given:
            raise ConfigError(f"--connect maps a real robot's stream; {', '.join(given)} belong to the simulated "
                              "scan")  # fmt: skip
        if args.out is None:
            raise ConfigError("rescuemap live --connect needs --out MAP: the map file to write")
        if args.save_every is None:
            args.save_every = 10.0
        if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
            raise ConfigError(f"--duration must be a finite number of seconds > 0, got {args.duration}")
    else:
        if args.duration is not None:
            raise ConfigError("--duration is about --connect; the simulated scan ends when its raster does")
        if args.arena is None:
            raise ConfigError("rescuemap live needs --arena NAME: the arena of the simulated robot")
    if args.foxglove is None and args.mcap is None and args.out is None and args.view is None:
        raise ConfigError(
            "rescuemap live has nowhere to send the map: give --foxglove PORT, --mcap FILE, --view PORT or --out MAP"
        )
    for flag, port in (("--foxglove", args.foxglove), ("--view", args.view)):
        if port is not None and not 0 <= port <= 65535:
            raise ConfigError(f"{flag} must be a port in [0, 65535], got {port}")
    if args.save_every is not None and args.out is None:
        raise ConfigError("--save-every needs --out MAP: the file to save")
    if args.allow_remote and args.foxglove is None and args.view is None:
        raise ConfigError("--allow-remote is about the --foxglove and --view servers; no server was asked for")
    if not (math.isfinite(args.wait_viewer) and args.wait_viewer >= 0):
        raise ConfigError(f"--wait-viewer must be a number of seconds >= 0, got {args.wait_viewer}")
    if args.wait_viewer and args.foxglove is None:
        raise ConfigError("--wait-viewer needs --foxglove PORT: there is no server to wait on")
    if args.mcap is not None and args.out is not None and args.mcap == args.out:
        raise ConfigError(f"--mcap and --out name the same file {args.out}")


def _open_sinks(args: argparse.Namespace, vmap: Any) -> tuple[list[Any], Any]:
    """The sinks asked for (printing where the servers listen); returns them and the Foxglove sink (or None).

    Raises:
        ConfigError: a server cannot listen on its port.
    """
    from rescuemap.live.foxglove_sink import FoxgloveSink

    host = "0.0.0.0" if args.allow_remote else "127.0.0.1"  # every interface: only with --allow-remote
    sinks: list[Any] = []
    fox = None
    try:
        if args.foxglove is not None or args.mcap is not None:
            fox = FoxgloveSink(port=args.foxglove, mcap=args.mcap, host=host)
            sinks.append(fox)
            if fox.port is not None:
                print(f"foxglove: ws://{host}:{fox.port} (Foxglove app: Open connection)", flush=True)
        if args.view is not None:
            from rescuemap.live.viewer_sink import ViewerSink

            viewer = ViewerSink(vmap, port=args.view, host=host, allow_remote=args.allow_remote)
            sinks.append(viewer)
            print(f"viewer: {viewer.url}", flush=True)
    except BaseException:  # the ones opened are closed (an MCAP begun is removed with its server stopped)
        for sink in sinks:
            sink.close()
        raise
    return sinks, fox


def _print_stream(session: Any, args: argparse.Namespace) -> None:
    st = session.stream_summary()
    print(f"published {st['frames']} frames of changes, {st['snapshots']} of them snapshots at "
          f"{session.rate_hz:.2f} Hz (asked {args.rate:g}); latency p95 {session.latency_p95_s():.3f} s; "
          f"{len(session.occupied)} occupied voxels")  # fmt: skip
    if args.mcap:
        print(f"wrote {args.mcap}")


def run_live(args: argparse.Namespace) -> int:
    """Entry point of ``rescuemap live`` (both sources).

    Raises:
        ConfigError: a flag is out of range or contradicts another, an output exists without ``--force``, an
            unknown arena or position, or a server cannot listen on its port.
        StreamError: (``--connect``) the bridge could not be reached or was lost beyond ``--retries`` (the map
            so far is written first), or no reading could be fused.
        BagError: (``--connect``) the robot's tf tree is malformed.
    """
    from rescuemap.live.session import CHANGES_EVERY_S, LiveConfig, LiveSession

    from .bags import _new_map

    _check_args(args)
    changes = CHANGES_EVERY_S if args.changes_every is None else args.changes_every
    config = LiveConfig(rate_hz=args.rate, changes_every_s=changes, save_every_s=args.save_every,
                        decay_half_life_s=args.decay_half_life)  # fmt: skip
    vmap = _new_map(args)
    if args.out is not None:
        check_output(args.out, force=args.force)
    if args.mcap is not None:
        check_output(args.mcap, force=args.force, option="--mcap")
    if args.connect is not None:
        source: Any = live_connect.options(args)  # checked before a server is opened
        specs: tuple[Any, ...] = ()
    else:
        source = simulated_raster(args)
        specs = (source[0].sonar, source[0].ir)
        vmap.metadata.update({"source": "live", "arena": args.arena, "position": args.position})
    sinks, fox = _open_sinks(args, vmap)
    session = LiveSession(vmap, specs, sinks, config, out=args.out)
    session.warm_up()  # the JIT before the robot's first reading, not during its first seconds
    outcome = None if args.connect is None else live_connect.start(session, source[0], source[1], args)
    stops = 0
    interrupted = False
    try:
        if fox is not None and args.wait_viewer > 0 and not fox.wait_for_subscriber(args.wait_viewer):
            print(f"no viewer subscribed within {args.wait_viewer:g} s; streaming anyway", file=sys.stderr)
        if outcome is not None:
            live_connect.stream(outcome, args)
        else:
            stops = _scan(args, session, source)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        with sigint_handled(signal.SIG_IGN):  # a second Ctrl-C must not break the last save
            try:
                if outcome is not None:
                    outcome.finish()
            finally:
                session.close()
    if outcome is not None:
        return _connected_end(outcome, session, args, interrupted)
    n = source[1].size
    summary = {
        "arena": args.arena, "position": args.position, "stops": stops, "of_stops": n,
        "interrupted": interrupted, **session.readings_summary(), "limits": _limits(),
        "voxels": len(vmap), "occupied": len(session.occupied), "out": args.out, "mcap": args.mcap,
        "decay_half_life_s": args.decay_half_life, "stream": session.stream_summary(),
    }  # fmt: skip
    if args.json:
        print_json(summary)
    else:
        state = "interrupted after" if interrupted else "scanned"
        print(f"{state} {stops} of {n} stops ({session.stats.readings} readings, {session.fused} fused), arena "
              f"{args.arena} position {args.position}")  # fmt: skip
        _print_stream(session, args)
        if args.out and session.saves:
            print(f"wrote {args.out} ({len(vmap)} voxels, {vmap.resolution_m} m, {vmap.method}, model "
                  f"{choice_name(vmap.model)}; saved {session.saves} times)")  # fmt: skip
    return 130 if interrupted else 0


def _limits() -> dict[str, int]:
    from rescuemap.mapping.beams import MAX_READING_VOXELS

    return {"max_reading_voxels": MAX_READING_VOXELS}


def _scan(args: argparse.Namespace, session: Any, source: tuple[Any, Any, Any, Any]) -> int:
    from rescuemap.live.simulated import stream_scan

    backend, pans, tilts, settle = source
    done = 0
    ctrl_c = CtrlC()

    def step(k: int) -> None:
        nonlocal done
        done = k
        bar.update(1)
        ctrl_c.check()  # a Ctrl-C whose KeyboardInterrupt a finalizer swallowed stops the scan here

    with (
        ctrl_c.watch(),
        progress(pans.size, "scanning", "stop", disable=args.no_progress or not sys.stderr.isatty()) as bar,
    ):
        stream_scan(backend, pans, tilts, session, settle_timeout_s=settle, on_stop=step)
    return done


def _connected_end(outcome: live_connect.Outcome, session: Any, args: argparse.Namespace, interrupted: bool) -> int:
    """The connected run's summary, or its error (after the map so far was saved)."""
    from .bags import _print_summary

    interrupted = interrupted or outcome.interrupted
    vmap = session.map
    report = outcome.feed.mapper.report(args.connect, "foxglove.websocket")
    out = session.out if session.saves else None
    if outcome.failure is not None:
        kept = f"; the map so far is in {out}" if out else "; no reading was fused, no map written"
        raise type(outcome.failure)(f"{outcome.failure}{kept}") from outcome.failure
    if out is None:
        raise StreamError(f"{args.connect}: no reading could be fused (ended: {outcome.ended}; skipped: "
                          f"{report.skipped or 'none'}; bridge: {outcome.client.stats.to_dict()}); "
                          "no map written")  # fmt: skip
    if args.json:
        print_json(live_connect.summary(outcome) | {
            "interrupted": interrupted, "voxels": len(vmap), "occupied": len(session.occupied), "out": str(out),
            "mcap": args.mcap, "decay_half_life_s": args.decay_half_life, "stream": session.stream_summary(),
        })  # fmt: skip
    else:
        live_connect.print_bridge(outcome.client.stats)
        _print_summary(report, vmap, out)
        _print_stream(session, args)
    sys.stdout.flush()
    return 130 if interrupted else 0
