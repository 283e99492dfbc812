"""The yellow arena: the thesis's arena (NIST's easiest), a plywood building of four rooms on 7.2 m x 6.0 m.

Walls 1.2 m high; doorways (one with a header), a window and a crawl hole; a table with a victim lying under
it, a ramp up to a platform, a panel leaning on a wall, pipes along a wall, crates, a victim sitting against a
wall. The seed moves the loose debris only; the named positions stay clear of everything for every seed, and the
routes from position 1 to 2 and from 2 to 3 lead through doorways.

Layout (x east, y north, metres)::

      y=6 +-----------------+--------------------+
          |  B   victim_1   |  D      pipes      |
          |  (sitting)      D            hole    |
          |                 |    3 ->   +--------+ y=3.6
      y=3 +----D----[win]---+      gap           |
          |  A              D   C    2           |
          |  [table]   1 <- |        ramp/platform|
      y=0 +-----------------+--------------------+
         x=0               3.6                 7.2
"""

from __future__ import annotations

import math

from ._builder import WALL_HEIGHT_M, ArenaBuilder
from .arena import Arena

__all__ = ["DESCRIPTION", "build"]

DESCRIPTION = "thesis arena: 4 plywood rooms, doorways, window, ramp and platform, table, pipes, 2 victims"


def build(seed: int = 0) -> Arena:
    """The yellow arena with debris drawn from ``seed``."""
    b = ArenaBuilder("yellow", seed, extent=(0.0, 0.0, 7.2, 6.0))
    b.floor()
    # Outer walls.
    b.wall((0.0, 0.0), (7.2, 0.0))
    b.wall((7.2, 0.0), (7.2, 6.0))
    b.wall((7.2, 6.0), (0.0, 6.0))
    b.wall((0.0, 6.0), (0.0, 0.0))
    # W1 (x = 3.6): a doorway with a header into room A, an open doorway into room B.
    b.wall((3.6, 0.0), (3.6, 6.0), openings=[(1.0, 1.9, 0.0, 0.95), (4.3, 5.2, 0.0, WALL_HEIGHT_M)])
    # W2 (y = 3.0) between A and B: a doorway with a header and a window.
    b.wall((0.0, 3.0), (3.6, 3.0), openings=[(1.3, 2.2, 0.0, 0.95), (2.6, 3.3, 0.45, 0.85)])
    # W3 (y = 3.6) between C and D, from x = 4.8 (a gap to the corridor) with a crawl hole.
    b.wall((4.8, 3.6), (7.2, 3.6), openings=[(1.2, 1.7, 0.0, 0.4)])

    # Room A: a table with a victim lying under it; crates in the corner.
    b.table((1.1, 0.95), (1.2, 0.7), 0.72)
    b.victim((1.0, 0.95), yaw=math.pi)
    b.box("crate", (0.35, 2.6, 0.2), (0.5, 0.5, 0.42), yaw=0.1)
    b.box("crate", (0.35, 2.6, 0.6), (0.4, 0.4, 0.4), yaw=-0.3)
    # Room B: a plywood panel leaning on the west wall (a void behind it), shelving, a sitting victim.
    b.tilted_panel((0.27, 4.2, 0.55), (0.02, 1.2, 1.15), yaw=0.0, pitch=-math.radians(25.0))
    b.box("shelf", (2.9, 5.75, 0.6), (1.0, 0.4, 1.2), material="wood", kind="furniture")
    b.victim((1.2, 5.82), yaw=-math.pi / 2, pose="sitting")
    # Room C: a 14 degree ramp up to a 0.3 m platform, and a loose pipe on the floor.
    b.wedge((4.6, 0.9), 1.2, 1.2, 0.3, yaw=0.0)
    b.box("platform", (6.35, 0.9, 0.145), (1.1, 1.2, 0.31), material="plywood", kind="ramp")
    b.pipe((5.2, 2.0, 0.06), (6.6, 2.9, 0.06), 0.06)
    # Room D: three pipes along the north wall, a riser in the corner.
    for z in (0.3, 0.6, 0.9):
        b.pipe((4.4, 5.9, z), (6.9, 5.9, z), 0.05)
    b.pipe((6.95, 3.9, -0.01), (6.95, 3.9, 1.2), 0.07)
    b.pipe((4.4, 5.9, 0.9), (4.4, 5.9, -0.01), 0.05)

    b.position("1", 2.9, 1.25, math.pi - 0.15, "room A, looking west at the table and the victim under it")
    b.position("2", 4.35, 2.7, -0.55, "room C, looking south-east at the ramp and the platform")
    b.position("3", 4.55, 4.35, 0.55, "room D, looking north-east at the pipes along the wall")
    b.position("4", 2.55, 4.1, 2.5, "room B, looking north-west at the sitting victim and the leaning panel")
    b.position("5", 4.2, 3.3, math.pi / 2, "the corridor between rooms C and D, looking north")
    # The experiment's moves (``move = "drive"``): from 1 through W1's doorway with the header into room C, and
    # from 2 through the gap at the west end of W3 into room D.
    b.route("1", "2", [(3.25, 1.45), (3.95, 1.45)])
    b.route("2", "3", [(4.3, 3.6)])

    # Seeded debris in each room (never within the positions' discs).
    b.scatter_debris((0.1, 0.1, 3.5, 2.9), 5)
    b.scatter_debris((0.1, 3.1, 3.5, 5.9), 5)
    b.scatter_debris((3.7, 0.1, 7.1, 3.5), 4)
    b.scatter_debris((3.7, 3.7, 7.1, 5.9), 4)
    return b.build(DESCRIPTION)
