"""The orange arena: harder terrain on 8.4 m x 6.0 m: a random step field, crossing ramps (pitch and roll),
a low overhang, pipes, dense debris and two victims. The seed draws the step heights and the debris.

Layout (x east, y north, metres)::

      y=6 +-----------+-----------+-----------+
          | step      |  crossing D  victim_1 |
          | field     |  ramps    |  overhang |
      y=3 |           D           +---[win]---+
          |  1 ->     |           |     3     |
          |  victim_0 |    2 ^    D   pipes   |
      y=0 +-----------+-----------+-----------+
         x=0         2.8         5.6         8.4
"""

from __future__ import annotations

import math

import numpy as np

from ._builder import WALL_HEIGHT_M, ArenaBuilder
from .arena import Arena

__all__ = ["DESCRIPTION", "build"]

DESCRIPTION = "harder terrain: random step field, crossing ramps, overhang, pipes, dense debris, 2 victims"


def build(seed: int = 0) -> Arena:
    """The orange arena with step heights and debris drawn from ``seed``."""
    b = ArenaBuilder("orange", seed, extent=(0.0, 0.0, 8.4, 6.0))
    b.floor()
    b.wall((0.0, 0.0), (8.4, 0.0))
    b.wall((8.4, 0.0), (8.4, 6.0))
    b.wall((8.4, 6.0), (0.0, 6.0))
    b.wall((0.0, 6.0), (0.0, 0.0))
    b.wall((2.8, 0.0), (2.8, 6.0), openings=[(2.4, 3.3, 0.0, 0.95)])
    b.wall((5.6, 0.0), (5.6, 6.0), openings=[(0.6, 1.5, 0.0, 0.95), (4.4, 5.3, 0.0, WALL_HEIGHT_M)])
    b.wall((5.6, 3.0), (8.4, 3.0), openings=[(1.0, 1.8, 0.35, 0.8)])

    # West room: a 8 x 12 random step field of 0.15 m posts, heights 0.05-0.30 m in 5 cm steps.
    heights = 0.05 * b.rng.integers(1, 7, size=(8, 12))
    b.step_field((0.4, 3.6), (8, 12), 0.15, heights.astype(np.float64))
    b.victim((1.3, 0.9), yaw=0.3)
    # Middle: crossing ramps, 0.9 m squares pitched and rolled by 15 degrees in turn.
    rise = 0.9 * math.tan(math.radians(15.0))
    for i in range(2):
        for j in range(3):
            cx, cy = 3.3 + 0.9 * i, 2.0 + 0.9 * j
            yaw = [0.0, math.pi / 2, math.pi, -math.pi / 2][(i + 2 * j) % 4]
            foot = (cx - 0.45 * math.cos(yaw), cy - 0.45 * math.sin(yaw))
            b.wedge(foot, 0.9, 0.9, rise, yaw=yaw, prefix="crossramp")
    # East, south room: a pipe rack and a tangle of pipes on the floor.
    for z in (0.25, 0.55):
        b.pipe((6.0, 0.15, z), (8.2, 0.15, z), 0.05)
    b.pipe((7.6, 0.9, 0.05), (8.2, 2.4, 0.05), 0.05)
    b.pipe((7.3, 2.5, 0.05), (8.2, 1.6, 0.16), 0.05)
    # East, north room: a low overhang (a shelf on blocks) with a victim lying under it.
    b.box("overhang", (7.4, 5.2, 0.55), (1.6, 1.0, 0.04), material="wood", kind="furniture")
    for x in (6.7, 8.1):
        b.box("support", (x, 5.2, 0.27), (0.15, 0.9, 0.56), material="concrete", kind="furniture")
    b.victim((7.6, 5.15), yaw=math.pi)

    b.position("1", 2.15, 2.3, 2.35, "west room, looking north-west at the step field")
    b.position("2", 4.2, 0.75, math.pi / 2, "middle, looking north over the crossing ramps")
    b.position("3", 6.4, 2.25, -0.45, "east room, looking south-east at the pipe rack")
    b.position("4", 6.25, 3.75, 0.6, "east room, looking north-east under the overhang at the victim")

    b.scatter_debris((0.1, 0.1, 2.7, 3.4), 7)
    b.scatter_debris((2.9, 0.1, 5.5, 5.9), 6)
    b.scatter_debris((5.7, 0.1, 8.3, 2.9), 7)
    b.scatter_debris((5.7, 3.1, 8.3, 5.9), 6)
    return b.build(DESCRIPTION)
