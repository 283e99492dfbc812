"""Where the robot can drive: from the terrain and the robot's limits, each column's obstacles, a nav2 costmap
and the mask of places its centre can be (:class:`Traversability`, :func:`traversability`).

A column is an **obstacle** for one or more reasons (bit flags of ``obstacle``): a step to a neighbour higher
than ``max_step_m`` (:data:`STEP`), a slope steeper than ``max_slope_rad`` (:data:`SLOPE`), or less overhead
clearance than ``min_clearance_m`` (:data:`CLEARANCE`). A column whose ground is unknown is neither obstacle nor
free: it is unknown (cost -1, as nav2's ``NO_INFORMATION``).

**Cost** (``nav_msgs/OccupancyGrid`` values, written as a nav2 costmap in ``scale`` mode), in the manner of
nav2's inflation layer: 100 on an obstacle; 99 within the robot's inscribed radius of one (its centre there
collides whatever its heading); beyond, ``98 exp(-k (d - r_inscribed))`` with ``k`` = :data:`COST_SCALING_PER_M`
out to the inflation radius (the circumscribed radius plus :data:`INFLATION_MARGIN_M`), then 0. On a slope the
cost is at least ``SLOPE_COST * slope / max_slope`` (steeper ground is harder going). All of these are project
defaults. **Traversable**: known ground and a cost below 99 (the robot's centre can be there, for some heading,
as far as the map knows).

The file ``terrain.npz`` (:meth:`Traversability.save`, :meth:`Traversability.load`) holds the terrain, the
obstacles, cost and mask with a JSON header (format, version, the robot, the parameters), deflated.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from rescuemap.atomic import write_atomic
from rescuemap.checks import check_positive, read_npz
from rescuemap.errors import ConfigError, MapFormatError

from .projection import Grid2D
from .robot import RobotSpec
from .terrain import Terrain

__all__ = [
    "CLEARANCE",
    "COST_SCALING_PER_M",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "INFLATION_MARGIN_M",
    "INSCRIBED",
    "LETHAL",
    "SLOPE",
    "SLOPE_COST",
    "STEP",
    "Traversability",
    "traversability",
]

#: Reasons a column is an obstacle (bit flags).
STEP, SLOPE, CLEARANCE = 1, 2, 4
#: Costs: an obstacle, and within the inscribed radius of one.
LETHAL, INSCRIBED = 100, 99
#: Project defaults of the cost (module docstring).
COST_SCALING_PER_M = 3.0
INFLATION_MARGIN_M = 0.2
SLOPE_COST = 50
FORMAT_NAME = "rescuemap-terrain"
FORMAT_VERSION = 1

_ARRAYS = ("ground_m", "measured", "step_m", "slope_rad", "clearance_m", "obstacle", "cost", "traversable")
#: Each member's dtype and number of dimensions, as :meth:`Traversability.save` writes them: another is refused,
#: not cast (:func:`~rescuemap.checks.read_npz`).
_MEMBERS: dict[str, tuple[str | None, int | None]] = {
    "header": ("u1", 1),
    "ground_m": ("f8", 2),
    "measured": ("b1", 2),
    "step_m": ("f4", 3),
    "slope_rad": ("f8", 2),
    "clearance_m": ("f8", 2),
    "obstacle": ("u1", 2),
    "cost": ("i1", 2),
    "traversable": ("b1", 2),
}


@dataclass(frozen=True, eq=False)
class Traversability:
    """The terrain judged for one robot (module docstring); arrays are (rows, cols) like the terrain's.

    Attributes:
        terrain: the 2.5D layer it was computed from.
        robot: the robot.
        obstacle: uint8 bit flags :data:`STEP`, :data:`SLOPE`, :data:`CLEARANCE`; 0 where none holds.
        cost: int8 nav2 cost: -1 unknown, 0 to 100.
        traversable: where the robot's centre can be.
    """

    terrain: Terrain
    robot: RobotSpec
    obstacle: NDArray[np.uint8]
    cost: NDArray[np.int8]
    traversable: NDArray[np.bool_]

    def costmap(self) -> Grid2D:
        """The cost as a grid (for :mod:`rescuemap.io.nav2`, ``scale`` mode)."""
        return Grid2D(self.cost, self.terrain.resolution_m, self.terrain.origin_xy_m)

    def counts(self) -> dict[str, int]:
        """How many columns are traversable, obstacles (and for which reason), and unknown."""
        known = self.terrain.known
        return {
            "columns": int(known.size),
            "known": int(known.sum()),
            "unknown": int((~known).sum()),
            "traversable": int(self.traversable.sum()),
            "obstacle": int((self.obstacle != 0).sum()),
            "obstacle_step": int((self.obstacle & STEP != 0).sum()),
            "obstacle_slope": int((self.obstacle & SLOPE != 0).sum()),
            "obstacle_clearance": int((self.obstacle & CLEARANCE != 0).sum()),
        }

    # -- file ---------------------------------------------------------------------------------------------

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write ``terrain.npz`` (module docstring) to ``path`` atomically; returns the path."""
        t = self.terrain
        header = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "resolution_m": t.resolution_m,
            "origin_xy_m": list(t.origin_xy_m),
            "floor_m": t.floor_m,
            "fill_radius_m": t.fill_radius_m,
            "support_radius_m": t.support_radius_m,
            "slope_radius_m": t.slope_radius_m,
            "overhead_radius_m": t.overhead_radius_m,
            "shape": list(t.shape),
            "robot": self.robot.to_dict(),
        }
        arrays = {
            "header": np.frombuffer(json.dumps(header, sort_keys=True).encode("utf-8"), dtype=np.uint8),
            "ground_m": t.ground_m,
            "measured": t.measured,
            "step_m": t.step_m.astype(np.float32),
            "slope_rad": t.slope_rad,
            "clearance_m": t.clearance_m,
            "obstacle": self.obstacle,
            "cost": self.cost,
            "traversable": self.traversable,
        }
        write_atomic(path, lambda f: np.savez_compressed(f, **arrays))  # type: ignore[arg-type]
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Traversability:
        """Read a ``terrain.npz`` written by :meth:`save`.

        Raises:
            MapFormatError: the file is missing, unreadable, truncated or corrupt, of another format or version,
                or an array has another dtype or shape than the format's, or values out of its range (a cost not
                -1 to 100, an unknown obstacle flag, an infinite height, step or slope, a negative clearance);
                the message names the file.
        """
        p = Path(path)
        # The header first: a file of another format is named as such, not by the first member it types otherwise.
        z, names = read_npz(p, "terrain file", {"header": _MEMBERS["header"]})
        missing = [k for k in _MEMBERS if k not in names]
        if missing:
            raise MapFormatError(f"{p}: not a terrain file (missing {', '.join(missing)})")
        try:
            header = json.loads(bytes(z["header"]).decode("utf-8"))
        except (ValueError, UnicodeDecodeError) as err:
            raise MapFormatError(f"{p}: truncated or corrupt terrain file ({type(err).__name__}: {err})") from err
        if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
            raise MapFormatError(f"{p}: not a rescuemap terrain file")
        if header.get("version") != FORMAT_VERSION:
            raise MapFormatError(f"{p}: terrain format version {header.get('version')!r} is not {FORMAT_VERSION}")
        z, _ = read_npz(p, "terrain file", {k: _MEMBERS[k] for k in _ARRAYS})
        arrays = {k: z[k] for k in _ARRAYS}
        try:
            shape = tuple(int(v) for v in header["shape"])
            robot = RobotSpec.from_dict(header["robot"])
            terrain = Terrain(
                ground_m=arrays["ground_m"].astype(np.float64),
                measured=arrays["measured"].astype(bool),
                step_m=arrays["step_m"].astype(np.float64),
                slope_rad=arrays["slope_rad"].astype(np.float64),
                clearance_m=arrays["clearance_m"].astype(np.float64),
                resolution_m=float(header["resolution_m"]),
                origin_xy_m=(float(header["origin_xy_m"][0]), float(header["origin_xy_m"][1])),
                floor_m=float(header["floor_m"]),
                fill_radius_m=float(header["fill_radius_m"]),
                support_radius_m=float(header["support_radius_m"]),
                slope_radius_m=float(header["slope_radius_m"]),
                # A file written before the overhead was filled from a neighbour's: its clearances filled none.
                overhead_radius_m=float(header.get("overhead_radius_m", 0.0)),
            )
        except (KeyError, TypeError, ValueError, IndexError, ConfigError) as err:
            raise MapFormatError(f"{p}: bad terrain header ({type(err).__name__}: {err})") from err
        for name, arr in arrays.items():
            want = (8, *shape) if name == "step_m" else shape
            if arr.shape != want:
                raise MapFormatError(f"{p}: array {name} has shape {arr.shape}, the header says {want}")
        cost, obstacle = arrays["cost"], arrays["obstacle"]
        bad = {
            "cost": ~((cost == -1) | ((cost >= 0) & (cost <= LETHAL))),
            "obstacle": (obstacle & ~np.uint8(STEP | SLOPE | CLEARANCE)) != 0,
            **{k: np.isinf(arrays[k]) for k in ("ground_m", "step_m", "slope_rad")},
            "clearance_m": (arrays["clearance_m"] < 0) | np.isneginf(arrays["clearance_m"]),
        }
        for name, wrong in bad.items():
            if wrong.any():
                at = int(np.argmax(wrong.reshape(-1)))
                raise MapFormatError(f"{p}: array {name} holds {arrays[name].reshape(-1)[at]} at flat index {at}, "
                                     "out of its range (the file is corrupt)")  # fmt: skip
        return cls(
            terrain,
            robot,
            arrays["obstacle"].astype(np.uint8),
            arrays["cost"].astype(np.int8),
            arrays["traversable"].astype(bool),
        )


def traversability(
    terrain: Terrain,
    robot: RobotSpec,
    *,
    cost_scaling_per_m: float = COST_SCALING_PER_M,
    inflation_margin_m: float = INFLATION_MARGIN_M,
) -> Traversability:
    """Obstacles, cost and the traversable mask of ``terrain`` for ``robot`` (module docstring).

    Raises:
        ConfigError: ``cost_scaling_per_m`` is not > 0 or ``inflation_margin_m`` not >= 0.
    """
    k = check_positive("cost_scaling_per_m", cost_scaling_per_m)
    margin = check_positive("inflation_margin_m", inflation_margin_m, allow_zero=True)
    known = terrain.known
    with np.errstate(invalid="ignore"):
        step = np.nan_to_num(terrain.max_step_m(), nan=0.0) > robot.max_step_m
        slope = np.nan_to_num(terrain.slope_rad, nan=0.0) > robot.max_slope_rad
        low = np.nan_to_num(terrain.clearance_m, nan=np.inf) < robot.min_clearance_m
    obstacle = (np.where(step, STEP, 0) | np.where(slope, SLOPE, 0) | np.where(low, CLEARANCE, 0)).astype(np.uint8)
    obstacle[~known] = 0
    blocked = obstacle != 0
    r = terrain.resolution_m
    if blocked.any():
        dist = np.asarray(ndimage.distance_transform_edt(~blocked)) * r
    else:
        dist = np.full(terrain.shape, np.inf)
    r_in = robot.inscribed_radius_m
    r_out = robot.circumscribed_radius_m + margin
    decay = np.where(dist <= r_out, (INSCRIBED - 1) * np.exp(-k * np.maximum(dist - r_in, 0.0)), 0.0)
    cost = np.rint(decay)
    cost[dist <= r_in + 1e-9] = INSCRIBED
    cost[blocked] = LETHAL
    with np.errstate(invalid="ignore"):
        hill = np.rint(SLOPE_COST * np.nan_to_num(terrain.slope_rad, nan=0.0) / robot.max_slope_rad)
    cost = np.where(blocked, cost, np.maximum(cost, np.minimum(hill, SLOPE_COST)))
    cost[~known] = -1
    cost_i8 = cost.astype(np.int8)
    traversable = known & (cost_i8 >= 0) & (cost_i8 < INSCRIBED)
    return Traversability(terrain, robot, obstacle, cost_i8, traversable)
