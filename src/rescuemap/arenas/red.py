"""The red arena: a collapsed structure on 8.0 m x 6.0 m: rubble piles of irregular convex chunks, a slab
fallen onto a broken wall (a void beneath it with a victim), a pit in the floor, a toppled wall panel and
broken wall stubs. The seed draws the rubble and the debris.

Layout (x east, y north, metres)::

      y=6 +---------------------------------+
          |  rubble pile       pit          |
          |          2 <-          3 ->     |
          |  ======slab=====|stub           |
          |  (void, victim_0)       victim_1|
          |        1 ^          rubble      |
      y=0 +---------------------------------+
         x=0                               8.0
"""

from __future__ import annotations

import math

from ._builder import ArenaBuilder
from .arena import Arena
from .shapes import Box

__all__ = ["DESCRIPTION", "build"]

DESCRIPTION = "collapse: rubble piles of irregular meshes, a fallen slab over a void, a pit, broken walls, 2 victims"

_PIT = (5.0, 4.2, 6.2, 5.2)  # x0, y0, x1, y1 of the hole in the floor
_PIT_DEPTH = 0.45


def _floor_with_pit(b: ArenaBuilder) -> None:
    x0, y0, x1, y1 = b.extent
    px0, py0, px1, py1 = _PIT
    m, t = 0.3, 0.1
    parts = [  # (x0, y0, x1, y1) floor tiles around the pit
        (x0 - m, y0 - m, x1 + m, py0),
        (x0 - m, py1, x1 + m, y1 + m),
        (x0 - m, py0, px0, py1),
        (px1, py0, x1 + m, py1),
    ]
    for i, (a0, b0, a1, b1) in enumerate(parts):
        name = "floor" if i == 0 else f"floor_{i}"
        b.add(
            Box(
                name,
                center=((a0 + a1) / 2, (b0 + b1) / 2, -t / 2),
                half_size=(
                    (a1 - a0) / 2 + (0.001 if i >= 2 else 0.0),
                    (b1 - b0) / 2 + (0.001 if i < 2 else 0.0),
                    t / 2,
                ),
                material="floor",
                kind="floor",
            )
        )
    # The pit: a concrete box below the floor, open at the top (its walls are the floor tiles' sides).
    b.add(
        Box(
            "pit_bottom",
            center=((px0 + px1) / 2, (py0 + py1) / 2, -_PIT_DEPTH - 0.05),
            half_size=((px1 - px0) / 2 + 0.2, (py1 - py0) / 2 + 0.2, 0.05),
            material="concrete",
            kind="floor",
        )
    )
    for i, (cx, cy, hx, hy) in enumerate(
        [
            ((px0 + px1) / 2, py0 - 0.1, (px1 - px0) / 2 + 0.2, 0.1),
            ((px0 + px1) / 2, py1 + 0.1, (px1 - px0) / 2 + 0.2, 0.1),
            (px0 - 0.1, (py0 + py1) / 2, 0.1, (py1 - py0) / 2),
            (px1 + 0.1, (py0 + py1) / 2, 0.1, (py1 - py0) / 2),
        ]
    ):
        b.add(
            Box(
                f"pit_wall_{i}",
                center=(cx, cy, -(_PIT_DEPTH + 0.0) / 2 - 0.05),
                half_size=(hx, hy, _PIT_DEPTH / 2 + 0.001),
                material="concrete",
                kind="floor",
            )
        )


def build(seed: int = 0) -> Arena:
    """The red arena with rubble and debris drawn from ``seed``."""
    b = ArenaBuilder("red", seed, extent=(0.0, 0.0, 8.0, 6.0))
    _floor_with_pit(b)
    b.wall((0.0, 0.0), (8.0, 0.0), material="concrete")
    b.wall((8.0, 0.0), (8.0, 6.0), material="concrete")
    b.wall((8.0, 6.0), (0.0, 6.0), material="concrete")
    b.wall((0.0, 6.0), (0.0, 0.0), material="concrete")
    # A broken interior wall: a stub 0.7 m high that holds up the fallen slab, and a taller piece.
    b.box("stub", (3.9, 2.7, 0.345), (0.2, 1.8, 0.71), material="concrete", kind="wall")
    b.box("stub", (3.9, 4.6, 0.55), (0.2, 1.0, 1.12), material="concrete", kind="wall")
    # The slab: 2.6 m x 1.8 m x 0.12 m, one edge on the floor at x = 1.3, the other on the stub.
    run, rise = 3.8 - 1.35, 0.69
    pitch = -math.atan2(rise, run)
    length = math.hypot(run, rise) + 0.25
    cx = (1.35 + 3.8) / 2 + 0.1
    b.tilted_panel(
        (cx, 2.7, rise / 2 + 0.02),
        (length, 1.8, 0.12),
        yaw=0.0,
        pitch=pitch,
        kind="slab",
        material="concrete",
    )
    b.victim((2.75, 2.55), yaw=0.1)  # in the void under the slab
    # A toppled wall panel leaning on rubble, and rubble piles.
    b.rubble_pile((1.5, 5.1), 0.8, 0.7, 55)
    b.tilted_panel((2.6, 5.2, 0.45), (1.4, 0.1, 0.9), yaw=0.3, pitch=0.0, kind="panel", material="concrete")
    b.rubble_pile((6.9, 1.3), 0.9, 0.55, 50)
    b.victim((6.5, 2.6), yaw=-2.6)  # beside the second pile, its legs among the chunks
    b.rubble_chunk((6.9, 2.2, 0.12), 0.35)

    b.position("1", 2.6, 0.65, math.pi / 2, "looking north into the void under the fallen slab")
    b.position("2", 2.9, 4.2, 2.3, "north of the slab, looking north-west at the rubble pile")
    b.position("3", 4.75, 3.35, 0.75, "beside the broken wall, looking north-east at the pit")
    b.position("4", 5.3, 1.45, -0.1, "looking east at the second rubble pile and the victim beside it")

    b.scatter_debris((0.1, 0.1, 7.9, 5.9), 18)
    return b.build(DESCRIPTION)
