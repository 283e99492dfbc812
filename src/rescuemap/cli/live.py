"""``rescuemap live``: the simulated robot's scan, fused reading by reading, the map streamed as it grows.

The map goes to a Foxglove WebSocket server (``--foxglove PORT``, the Foxglove app's "Open connection"), an MCAP
file (``--mcap FILE``) and/or a map file saved every ``--save-every`` seconds and at the end (``--out``). The
streams are :mod:`rescuemap.live`'s; the scan is the one ``record`` and the experiment run.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from typing import Any

from rescuemap.atomic import check_output
from rescuemap.errors import ConfigError
from rescuemap.mapping.models import MODEL_CHOICES, choice_name
from rescuemap.mapping.presets import PRESETS

from . import _live_connect as live_connect
from ._common import print_json, progress, raster_args, scan_config

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``live`` sub-command."""
    p = sub.add_parser(
        "live",
        help="scan in the simulator and watch the map grow (Foxglove server, MCAP, map file)",
        description="Run the simulated robot's PTZ raster from a position of an arena, fuse each stop's sonar and "
        "IR readings as they arrive, and stream the occupied voxels, the frames, the robot and its beams and the "
        "2D map, at most --rate times a second, to a Foxglove WebSocket server and/or an MCAP file; the map is "
        "saved atomically every --save-every seconds and at the end. Ctrl-C stops the scan and saves the map.",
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
    p.add_argument("--rate", type=float, default=2.0, metavar="HZ", help="most messages a second (default 2)")
    p.add_argument("--save-every", type=float, default=None, metavar="S", help="with --out: save the map every "
                   "S seconds of the run too (default: at the end only)")  # fmt: skip
    p.add_argument("--decay-half-life", type=float, default=None, metavar="S", help="pull each voxel's "
                   "log-odds toward the prior with this half-life, in seconds of the robot's clock (default: "
                   "off)")  # fmt: skip
    p.add_argument("--preset", choices=tuple(PRESETS), default="default", help="map settings, as map-bag's "
                   "(default: log-odds with the default model)")  # fmt: skip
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
_SIMULATOR_ONLY = ("arena", "foxglove", "mcap", "view", "decay_half_life", "step_deg")


def _run_connected(args: argparse.Namespace) -> int:
    """``live --connect``: the robot's own readings from foxglove_bridge, mapped as map-bag maps a bag."""
    given = [f"--{name.replace('_', '-')}" for name in _SIMULATOR_ONLY if getattr(args, name) is not None]
    if given:
        raise ConfigError(f"--connect maps a real robot's stream; {', '.join(given)} belong to the simulated scan")
    if args.out is None:
        raise ConfigError("rescuemap live --connect needs --out MAP: the map file to write")
    if args.save_every is None:
        args.save_every = 10.0
    for name in ("save_every", "duration"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ConfigError(f"--{name.replace('_', '-')} must be a finite number of seconds > 0, got {value}")
    return live_connect.run(args)


def _check_args(args: argparse.Namespace) -> None:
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


def run_live(args: argparse.Namespace) -> int:
    """Entry point of ``rescuemap live``.

    Raises:
        ConfigError: a flag is out of range or contradicts another, an output exists without ``--force``, an
            unknown arena or position, or the server cannot listen on the port.
    """
    from rescuemap.agent.scan import raster
    from rescuemap.live.foxglove_sink import FoxgloveSink
    from rescuemap.live.session import LiveConfig, LiveSession
    from rescuemap.live.simulated import stream_scan
    from rescuemap.sim import MujocoBackend, SimConfig

    from .bags import _new_map

    if args.connect is not None:
        return _run_connected(args)
    if args.duration is not None:
        raise ConfigError("--duration is about --connect; the simulated scan ends when its raster does")
    _check_args(args)
    config = LiveConfig(rate_hz=args.rate, save_every_s=args.save_every, decay_half_life_s=args.decay_half_life)
    vmap = _new_map(args)
    if args.out is not None:
        check_output(args.out, force=args.force)
    if args.mcap is not None:
        check_output(args.mcap, force=args.force, option="--mcap")
    scan_cfg = scan_config(args)
    pans, tilts = raster(scan_cfg)
    backend = MujocoBackend(args.arena, arena_seed=args.arena_seed, config=SimConfig(noise_seed=args.seed),
                            start=args.position)  # fmt: skip
    vmap.metadata.update({"source": "live", "arena": args.arena, "position": args.position})
    sinks: list[Any] = []
    fox = None
    if args.foxglove is not None or args.mcap is not None:
        host = "0.0.0.0" if args.allow_remote else "127.0.0.1"  # every interface: only with --allow-remote
        fox = FoxgloveSink(port=args.foxglove, mcap=args.mcap, host=host)
        sinks.append(fox)
        if fox.port is not None:
            print(f"foxglove: ws://{host}:{fox.port} (Foxglove app: Open connection)", flush=True)
    if args.view is not None:
        from rescuemap.live.viewer_sink import ViewerSink

        host = "0.0.0.0" if args.allow_remote else "127.0.0.1"
        viewer = ViewerSink(vmap, port=args.view, host=host, allow_remote=args.allow_remote)
        sinks.append(viewer)
        print(f"viewer: {viewer.url}", flush=True)
    session = LiveSession(vmap, (backend.sonar, backend.ir), sinks, config, out=args.out)
    n = pans.size
    interrupted = False
    quiet = args.no_progress or not sys.stderr.isatty()
    try:
        if fox is not None and args.wait_viewer > 0 and not fox.wait_for_subscriber(args.wait_viewer):
            print(f"no viewer subscribed within {args.wait_viewer:g} s; scanning anyway", file=sys.stderr)
        with progress(n, "scanning", "stop", disable=quiet) as bar:
            stream_scan(backend, pans, tilts, session, settle_timeout_s=scan_cfg.settle_timeout_s,
                               on_stop=lambda _: bar.update(1))  # fmt: skip
    except KeyboardInterrupt:
        interrupted = True
    finally:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not break the last save
        try:
            session.close()
        finally:
            signal.signal(signal.SIGINT, previous)
    summary = {
        "arena": args.arena, "position": args.position, "stops": int(session.stats.readings // 2), "of_stops": n,
        "interrupted": interrupted, "readings": session.stats.readings, "voxels": len(vmap),
        "occupied": len(session.occupied), "messages": session.published, "rate_hz": round(session.rate_hz, 3),
        "latency_p95_s": round(session.latency_p95_s(), 4), "saves": session.saves, "out": args.out,
        "mcap": args.mcap, "decay_half_life_s": args.decay_half_life,
    }  # fmt: skip
    if args.json:
        print_json(summary)
    else:
        state = "interrupted after" if interrupted else "scanned"
        print(f"{state} {summary['stops']} of {n} stops ({session.stats.readings} readings), arena {args.arena} "
              f"position {args.position}")  # fmt: skip
        print(f"published {session.published} messages at {session.rate_hz:.2f} Hz (asked {args.rate:g}); latency "
              f"p95 {session.latency_p95_s():.3f} s; {len(session.occupied)} occupied voxels")  # fmt: skip
        if args.mcap:
            print(f"wrote {args.mcap}")
        if args.out:
            print(f"wrote {args.out} ({len(vmap)} voxels, {vmap.resolution_m} m, {vmap.method}, model "
                  f"{choice_name(vmap.model)}; saved {session.saves} times)")  # fmt: skip
    return 130 if interrupted else 0
