"""``rescuemap arena``: list the arenas, or render one to a PNG (top view, perspective, or both)."""

from __future__ import annotations

import argparse
import math
import re

from rescuemap.errors import ConfigError

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``arena`` sub-command."""
    p = sub.add_parser(
        "arena",
        help="list the rescue arenas or render one to a PNG",
        description="Render an arena with the robot and its named positions, or list the arenas.",
    )
    p.add_argument("name", nargs="?", help="arena to render (see --list)")
    p.add_argument("--list", action="store_true", help="list the arenas, one line each, with their positions")
    p.add_argument("--out", help="PNG file to write (required to render)")
    p.add_argument("--seed", type=int, default=0, help="seed of the arena's debris (default 0)")
    p.add_argument("--view", choices=("top", "perspective", "both"), default="both", help="default: both")
    p.add_argument("--robot-at", default="1", help="named position the robot stands on (default 1)")
    p.add_argument("--size", default=None, help="image size WIDTHxHEIGHT (default 1200x900, 2000x800 for both)")
    p.set_defaults(func=run)


def _size(text: str | None, view: str) -> tuple[int, int]:
    if text is None:
        return (2000, 800) if view == "both" else (1200, 900)
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise ConfigError(f"--size must look like 1200x900, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _list() -> int:
    from rescuemap.arenas import describe_arena, get_arena, list_arenas

    for name in list_arenas():
        arena = get_arena(name)
        positions = " ".join(
            f"{p.name}=({p.x:.2f},{p.y:.2f},{math.degrees(p.yaw):.0f}°)" for p in arena.positions.values()
        )
        x0, y0, x1, y1 = arena.extent
        print(f"{name:7s} {x1 - x0:.1f} x {y1 - y0:.1f} m  {describe_arena(name)}")
        print(f"        positions: {positions}")
    return 0


def run(args: argparse.Namespace) -> int:
    """Entry point of ``rescuemap arena``.

    Raises:
        ConfigError: neither an arena name nor ``--list`` is given, ``--out`` is missing, or an option is
            out of range (an unknown arena, a bad ``--size``, a position the arena lacks).
    """
    if args.list:
        return _list()
    if not args.name:
        raise ConfigError("give an arena name (rescuemap arena --list shows them) or --list")
    if not args.out:
        raise ConfigError("--out FILE.png is required to render an arena")
    from rescuemap.arenas import get_arena
    from rescuemap.sim.render import render_arena, save_png

    width, height = _size(args.size, args.view)
    arena = get_arena(args.name, args.seed)
    arena.position(args.robot_at)
    image = render_arena(arena, args.view, robot_at=args.robot_at, width=width, height=height)
    out = save_png(image, args.out)
    print(f"wrote {out} ({width}x{height}, {args.view} view of the {arena.name} arena, seed {args.seed})")
    return 0
