"""What a position's scan could see (:class:`Visibility`), and its file (format ``rescuemap-visibility``).

:mod:`.visible` casts the rays that build it; :mod:`.metrics` judges maps with it. The file is an ``.npz``
written atomically, holding the format name and version, the grid, the held-out rule, the keys as sorted
differences (the mask of both sensors and each sensor's own) and each sensor's frame at every stop; a corrupt or
foreign file raises :class:`~rescuemap.errors.MapFormatError` naming it. Older versions are refused, naming
what they lack: version 1 kept one mean origin instead of the stops' frames (its maps' ranges would be measured
from the wrong place), version 2 only the mask of both sensors (a map of one sensor could not be judged against
what that sensor could see), version 3 masks from every stop, held-out ones included (a voxel only a held-out
stop saw, which no map could hold, counted as missed), version 4 a sonar mask of every voxel a ray of the bundle
hit, beyond the reading's first echo too (a surface the reading says nothing of counted as missed).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap.atomic import atomic_path
from rescuemap.checks import check_array, check_choice, check_int, check_range, read_npz
from rescuemap.errors import ArrayError, ConfigError, MapFormatError
from rescuemap.geometry.grid import union_keys

__all__ = [
    "STOP_SENSORS",
    "VISIBILITY_FORMAT",
    "VISIBILITY_VERSION",
    "Visibility",
    "check_visibility",
    "load_visibility",
    "save_visibility",
]

VISIBILITY_FORMAT = "rescuemap-visibility"
VISIBILITY_VERSION = 5
#: What each older version lacks, for the error that refuses it.
_OLD_VERSIONS = {
    1: "the stops' frames (it kept one mean origin)",
    2: "each sensor's own mask (it kept only the mask of both sensors)",
    3: "masks of the mapped stops alone (its masks held what only the held-out stops saw)",
    4: "first-echo masks (its sonar mask held every voxel a ray of the bundle hit, beyond the reading's echo too)",
}
#: The sensors whose frames at each stop a visibility keeps, in the order of its ``stop_*`` arrays' first axis.
STOP_SENSORS = ("sonar", "ir")
_I64 = NDArray[np.int64]
_F64 = NDArray[np.float64]
_KEYS = ("mask", "free", "occupied", "mask_sonar", "mask_ir")


@dataclass(frozen=True, eq=False)
class Visibility:
    """A position's visible-surface masks and held-out beams on a grid of ``resolution_m``.

    Attributes:
        mask: (m,) sorted keys of the true surface voxels the ideal readings' first echoes at the mapped stops
            (every stop but the held-out ones: what the maps are built from) could have come from, both sensors'
            (the union of the two below).
        mask_sonar: sorted keys of those of the sonar: the voxels the rays of its bundle hit within the echo band
            of the bundle's nearest hit (:func:`.visible.first_echoes`): the sonar's own mask.
        mask_ir: sorted keys of those the IR's rays hit (one ray a stop: its hit is its first echo): the IR's own
            mask.
        free: (f,) sorted keys the held-out stops' rays cross before their hits (truly free; a seeded sample of
            at most ``max_free`` of them, see :func:`.visible.visibility`).
        occupied: (o,) sorted keys the held-out stops' rays hit (truly occupied).
        stop_origins_m: (2, n, 3) each sensor's origin at each of the sweep's n stops (the PTZ chain's
            ``sensor2world`` translation), sonar first (:data:`STOP_SENSORS`), metres, world.
        stop_axes: (2, n, 3) each sensor's unit beam axis (its frame's +x) at each stop, world.
        heldout_every: every this-many-th PTZ stop was held out of the maps.

    Raises:
        ArrayError: keys that are not 1-D sorted unique int64, a ``mask`` that is not the union of the sensors'
            masks, stop frames of another shape or not finite, or axes that are not unit vectors.
        ConfigError: a resolution or held-out rule out of range.
    """

    resolution_m: float
    mask: _I64
    free: _I64
    occupied: _I64
    stop_origins_m: _F64
    stop_axes: _F64
    heldout_every: int
    mask_sonar: _I64
    mask_ir: _I64

    def __post_init__(self) -> None:
        check_range("resolution_m", self.resolution_m, 1e-3, 1.0)
        check_int("heldout_every", self.heldout_every, 2, 10_000)
        for name in _KEYS:
            keys = check_array(name, getattr(self, name), (None,), dtype=np.int64)
            if keys.size > 1 and not np.all(keys[1:] > keys[:-1]):
                raise ArrayError(f"visibility {name} keys must be sorted and unique")
            object.__setattr__(self, name, keys)
        if not np.array_equal(self.mask, union_keys(self.mask_sonar, self.mask_ir)):
            raise ArrayError("the visibility mask must be the union of mask_sonar and mask_ir")
        origins = check_array("stop_origins_m", self.stop_origins_m, (len(STOP_SENSORS), None, 3))
        axes = check_array("stop_axes", self.stop_axes, origins.shape)
        if origins.shape[1] == 0:
            raise ArrayError("a visibility needs the sensors' frames of at least one stop")
        if not np.allclose(np.linalg.norm(axes, axis=2), 1.0, atol=1e-6):
            raise ArrayError("stop_axes must be unit vectors")
        object.__setattr__(self, "stop_origins_m", origins)
        object.__setattr__(self, "stop_axes", axes)

    def stops_of(self, sensor: str) -> tuple[_F64, _F64]:
        """(origins (n, 3), axes (n, 3)) of ``sensor`` (one of :data:`STOP_SENSORS`) at every stop.

        Raises:
            ConfigError: ``sensor`` is not one of them.
        """
        check_choice("sensor", sensor, STOP_SENSORS)
        i = STOP_SENSORS.index(sensor)
        return self.stop_origins_m[i], self.stop_axes[i]

    def mask_of(self, sensor: str) -> _I64:
        """The own mask of ``sensor`` (``sonar``, ``ir``), or of both sensors (``both``: :attr:`mask`).

        Raises:
            ConfigError: ``sensor`` is none of these.
        """
        check_choice("sensor", sensor, (*STOP_SENSORS, "both"))
        own: _I64 = self.mask if sensor == "both" else getattr(self, f"mask_{sensor}")
        return own


def save_visibility(vis: Visibility, path: str | Path) -> Path:
    """Write ``vis`` to ``path`` (``.npz``) atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:  # a file object: the temporary stays unnamed
        np.savez_compressed(
            f, format=np.array(VISIBILITY_FORMAT), version=np.array(VISIBILITY_VERSION),
            resolution_m=np.array(vis.resolution_m), heldout_every=np.array(vis.heldout_every),
            stop_origins_m=vis.stop_origins_m, stop_axes=vis.stop_axes,
            **{f"{n}_delta": np.diff(getattr(vis, n), prepend=np.int64(0)) for n in _KEYS},
        )  # fmt: skip
    return Path(path)


#: The members of a visibility file, with their dtype and number of dimensions (:func:`~rescuemap.checks.read_npz`):
#: a member of another type is refused, not cast (an int8 delta would wrap the keys, a float one round them).
_MEMBERS: dict[str, tuple[str | None, int | None]] = {
    "format": ("U", 0),
    "version": ("i8", 0),
    "resolution_m": ("f8", 0),
    "heldout_every": ("i8", 0),
    "stop_origins_m": ("f8", 3),
    "stop_axes": ("f8", 3),
    **{f"{n}_delta": ("i8", 1) for n in _KEYS},
}


def _read(path: str | Path, names: tuple[str, ...]) -> dict[str, NDArray[Any]]:
    """The members ``names`` of the visibility file ``path``, its format and version checked first."""
    if not Path(path).exists():
        raise MapFormatError(f"{path}: not a readable visibility file (no such file)")
    z, _ = read_npz(path, "visibility file", {n: _MEMBERS[n] for n in ("format", "version", *names)})
    if "format" not in z or "version" not in z:
        raise MapFormatError(f"{path}: not a readable visibility file (it has no format or version)")
    fmt, version = str(z["format"]), int(z["version"])
    if fmt == VISIBILITY_FORMAT and version in _OLD_VERSIONS:
        raise MapFormatError(
            f"{path}: visibility version {version} lacks {_OLD_VERSIONS[version]}; this is version "
            f"{VISIBILITY_VERSION}: run the experiment again in a new folder"
        )
    if fmt != VISIBILITY_FORMAT or version != VISIBILITY_VERSION:
        raise MapFormatError(f"{path}: format {fmt!r} version {version} is not a visibility file")
    missing = [n for n in names if n not in z]
    if missing:
        raise MapFormatError(f"{path}: not a readable visibility file (it lacks {', '.join(missing)})")
    return z


def check_visibility(path: str | Path) -> None:
    """Check that ``path`` is a visibility file of this version, reading its header alone (a resumed experiment
    checks every finished scene's before it starts, not when a run first needs one).

    Raises:
        MapFormatError: the file is missing, unreadable, of another format, or of an older version (naming what
            it lacks).
    """
    _read(path, ())


def load_visibility(path: str | Path) -> Visibility:
    """Read what :func:`save_visibility` wrote.

    Raises:
        MapFormatError: the file is missing, unreadable, truncated, of another format or version, corrupt, or a
            member has another type or number of dimensions than the format's.
    """
    names = tuple(n for n in _MEMBERS if n not in ("format", "version"))
    z = _read(path, names)
    try:
        keys = {n: np.cumsum(z[f"{n}_delta"]) for n in _KEYS}
        return Visibility(
            float(z["resolution_m"]), keys["mask"], keys["free"], keys["occupied"],
            z["stop_origins_m"], z["stop_axes"], int(z["heldout_every"]),
            keys["mask_sonar"], keys["mask_ir"],
        )  # fmt: skip
    except (ArrayError, ConfigError) as err:
        raise MapFormatError(f"{path}: a corrupt visibility file ({err})") from err
