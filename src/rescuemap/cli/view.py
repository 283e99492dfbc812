"""``rescuemap view`` (serve maps to a browser) and ``rescuemap snapshot`` (render them to a PNG headless)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from rescuemap.viewer import DEFAULT_POINT_BUDGET, ViewerServer, ViewState, load_layer, snapshot
from rescuemap.viewer.colours import SCHEMES
from rescuemap.viewer.overlays import AnalysisOverlay, load_overlay
from rescuemap.viewer.view_state import LAYOUTS, VIEWS

__all__ = ["register"]


def _add_state_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheme", choices=SCHEMES, default="four", help="colour scheme (default: four colours)")
    p.add_argument("--accessible", action="store_true", help="colour-blind-safe colours and larger points")
    p.add_argument("--p-min", type=float, default=0.0, help="probability filter: lowest P shown (default 0)")
    p.add_argument("--p-max", type=float, default=1.0, help="probability filter: highest P shown (default 1)")
    p.add_argument(
        "--box",
        type=float,
        nargs=6,
        metavar=("XMIN", "XMAX", "YMIN", "YMAX", "ZMIN", "ZMAX"),
        help="window function: a box in world metres",
    )
    p.add_argument("--hide-inside", action="store_true", help="hide the box (default: show only it)")
    p.add_argument("--view", choices=VIEWS, default="iso", help="camera view (default iso)")
    p.add_argument("--layout", choices=LAYOUTS, default="overlay", help="two maps over each other or beside")
    p.add_argument(
        "--analysis",
        metavar="DIR",
        default=None,
        help="a folder of rescuemap analyze: its 2D map, traversability and voids as layers (keys m, t, v)",
    )
    p.add_argument(
        "--budget",
        type=int,
        default=DEFAULT_POINT_BUDGET,
        help=f"points per map sent to the page; more are decimated (default {DEFAULT_POINT_BUDGET:,})",
    )


def _state(args: argparse.Namespace, *, panels: bool) -> ViewState:
    return ViewState(
        scheme=args.scheme,
        accessible=args.accessible,
        p_min=args.p_min,
        p_max=args.p_max,
        box=tuple(args.box) if args.box else None,
        box_mode="outside" if args.hide_inside else "inside",
        view=args.view,
        layout=args.layout,
        panels=panels,
    )


def _analysis(args: argparse.Namespace) -> AnalysisOverlay | None:
    return None if args.analysis is None else load_overlay(args.analysis)


def _view(args: argparse.Namespace) -> int:
    state = _state(args, panels=True)
    layers = [load_layer(p) for p in args.maps]
    analysis = _analysis(args)
    server = ViewerServer(
        layers,
        host=args.host,
        port=args.port,
        allow_remote=args.allow_remote,
        budget=args.budget,
        defaults=state,
        analysis=analysis,
    )
    if server.remote:
        print(
            f"rescuemap: warning: serving on {args.host}, reachable from other machines; the maps are "
            "readable by anyone who can connect (prefer 127.0.0.1 and an SSH tunnel)",
            file=sys.stderr,
        )
    names = ", ".join(layer.name for layer in layers)
    print(f"serving {names} at {server.url}  (Ctrl-C to stop)", flush=True)
    if analysis is not None:
        print(f"with the analysis {analysis.name}: keys m (2D map), t (traversability), v (voids)", flush=True)
    if not server.remote:
        print(
            f"from another machine: ssh -L {server.port}:127.0.0.1:{server.port} THIS_HOST, then open {server.url}",
            flush=True,
        )
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
    return 0


def _snapshot(args: argparse.Namespace) -> int:
    state = _state(args, panels=args.panels)
    out = snapshot(
        list(args.maps),
        args.out,
        view=args.view,
        width=args.width,
        height=args.height,
        state=state,
        panels=args.panels,
        budget=args.budget,
        analysis=_analysis(args),
    )
    print(f"wrote {out}")
    return 0


def register(sub: Any) -> None:
    """Add the ``view`` and ``snapshot`` sub-commands."""
    v = sub.add_parser(
        "view",
        help="serve one or two maps to a web browser",
        description="Serve maps on a local web page: colour schemes, filters, window cut, picking, help (h).",
    )
    v.add_argument("maps", nargs="+", metavar="MAP", help="map file(s) (.npz); a second is shown over/beside")
    v.add_argument("--port", type=int, default=8765, help="TCP port (default 8765; 0 picks a free one)")
    v.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine)")
    v.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow a non-loopback --host (the maps become readable from the network)",
    )
    _add_state_options(v)
    v.set_defaults(func=_view)

    s = sub.add_parser(
        "snapshot",
        help="render maps as the viewer shows them to a PNG (headless Chromium)",
        description="Render the viewer's page headless and save the picture; no person or display needed.",
    )
    s.add_argument("maps", nargs="+", metavar="MAP", help="map file(s) (.npz)")
    s.add_argument("--out", required=True, help="PNG file to write")
    s.add_argument("--width", type=int, default=1280, help="image width in pixels (default 1280)")
    s.add_argument("--height", type=int, default=800, help="image height in pixels (default 800)")
    s.add_argument("--panels", action="store_true", help="also draw the control and state panels")
    _add_state_options(s)
    s.set_defaults(func=_snapshot)
