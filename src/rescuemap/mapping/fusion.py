"""Fusion of a reading's P(occupied) into the map (thesis 3.4.2 formula 4; SPEC §4).

Three methods share one interface (:class:`Fusion`): a map stores one float32 *value* per voxel whose meaning
the method defines, and one compiled rule :func:`fuse` serves every kernel.

* :class:`Dumb` (the thesis's mean method): the value is P itself; the error is taken as zero, so a reading
  gives 1.0 in Region I and 0.0 in Region II; a seen voxel becomes the mean of its old value and the new one, a
  new voxel takes the new value. Order matters: the last reading weighs 1/2, the one before 1/4, ...
* :class:`Bayes` (formula 4): ``P = P_r P_-1 / (P_r P_-1 + (1 - P_r)(1 - P_-1))``, with ``P_-1`` = the prior for a
  voxel never seen (the thesis uses max_occupied = 0.98; Murphy uses 0.5). Formula 4 is exactly the addition of
  log-odds, ``logit(P) = logit(P_r) + logit(P_-1)``, so the value stored is the log-odds: it is order-free and
  does not round to a stuck 0 or 1 as probabilities in float32 would after a few readings. Values are held
  within +-``BAYES_LIMIT`` (P within 4e-18 of 0 or 1) only so that they stay finite.
* :class:`LogOdds` (OctoMap's way, the modern reference): the same sensor model in log-odds, prior 0.5, with the
  value clamped to [logit(0.1192), logit(0.971)] on every write so that the map can keep changing its mind.

Beside them, :class:`Count` is no fusion of evidence but a tally: its value is the number of readings that
touched the voxel, so that a map of the same readings tells how many readings each voxel of a map rests on.

:class:`Carve` (issue 15, session 9) keeps two tallies in the one value: how many readings put the voxel in their
Region I (hits) and how many in their Region II (carves: a reading whose echo came from farther away says the
voxel is empty). A hit voxel stays occupied while fewer than ``carves`` readings carve it: with ``carves`` 1 that
is the *carving* (morphological opening) of the readings, the tightest map one viewpoint's first echoes allow.
The tallies add, so the map does not depend on the order of the readings.

Model probabilities are clipped to ``[P_EPS, 1 - P_EPS]`` before ``logit`` (the model gives exactly 0 on the
beam axis at the sensor origin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap._jitcache import kernel
from rescuemap.checks import check_range
from rescuemap.errors import ConfigError

__all__ = [
    "BAYES_LIMIT",
    "CARVE_CAP",
    "METHODS",
    "P_EPS",
    "Bayes",
    "Carve",
    "Count",
    "Dumb",
    "Fusion",
    "LogOdds",
    "fuse",
    "logit",
    "make_fusion",
]

DUMB, BAYES, LOGODDS, COUNT, CARVE = 0, 1, 2, 3, 4
#: Method names, in the order of their codes.
METHODS = ("dumb", "bayes", "logodds")
#: Bound of the Bayesian log-odds value (keeps it finite; P = 1/(1 + e^40) ~ 4e-18).
BAYES_LIMIT = 40.0
#: Model probabilities are clipped to [P_EPS, 1 - P_EPS] before taking log-odds.
P_EPS = 1e-6
#: A carve map's value is ``hits * CARVE_BASE + carves``; each tally saturates at CARVE_CAP, so the value stays
#: an integer below 2**24, exact in the store's float32.
CARVE_BASE = 4096.0
CARVE_CAP = 4095.0


@kernel(inline="always")
def _logit(p: float) -> float:
    if p < P_EPS:
        p = P_EPS
    elif p > 1.0 - P_EPS:
        p = 1.0 - P_EPS
    return math.log(p / (1.0 - p))


@kernel
def fuse(method: int, prev: float, seen: bool, p: float, a: float, lo: float, hi: float) -> float:
    """New stored value of a voxel: the one compiled rule behind every method.

    ``prev`` is the stored value (ignored when ``seen`` is False), ``p`` the reading's P(occupied); ``a`` is the
    prior's log-odds, ``lo``/``hi`` the bounds of the stored value (see each class's ``params``).

    Compiled on its own, not inlined by numba: the store's kernels call it at a dozen places, and numba typed every
    method's code at each of them (a second or more of a cold compile per kernel); LLVM still inlines it at every
    call (no call to it is left in their machine code).
    """
    if method == DUMB:
        return 0.5 * (prev + p) if seen else p
    if method == COUNT:
        return prev + 1.0 if seen else 1.0
    if method == CARVE:
        v = prev if seen else 0.0
        hits = float(math.floor(v / CARVE_BASE))
        carves = v - hits * CARVE_BASE
        # The model's side of 0.5 is the region (Carve's doc); exactly 0.5 (a no-return of weight 0) tells nothing.
        if p > 0.5:
            hits = min(hits + 1.0, CARVE_CAP)
        elif p < 0.5:
            carves = min(carves + 1.0, CARVE_CAP)
        return hits * CARVE_BASE + carves
    v = (prev if seen else a) + _logit(p)
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@kernel
def _fuse_array(
    method: int,
    prev: NDArray[np.float64],
    seen: NDArray[np.bool_],
    p: NDArray[np.float64],
    a: float,
    lo: float,
    hi: float,
) -> NDArray[np.float64]:
    out = np.empty(p.size, dtype=np.float64)
    for i in range(p.size):
        out[i] = fuse(method, prev[i], seen[i], p[i], a, lo, hi)
    return out


def logit(p: ArrayLike) -> NDArray[np.float64]:
    """Log-odds ``log(p / (1 - p))`` of probabilities (any shape)."""
    q = np.asarray(p, dtype=np.float64)
    return np.log(q / (1.0 - q))


@dataclass(frozen=True)
class Fusion:
    """Base of the fusion methods: one stored value per voxel, one update rule.

    Class attributes: ``name`` (``dumb``/``bayes``/``logodds``), ``code`` (kernel code), ``binary`` (readings
    give 0/1 and the error is taken as zero), ``log_odds`` (the stored value is a log-odds).
    """

    name: ClassVar[str] = ""
    code: ClassVar[int] = -1
    binary: ClassVar[bool] = False
    log_odds: ClassVar[bool] = True

    @property
    def params(self) -> tuple[float, float, float]:
        """(prior log-odds, lower bound, upper bound) of the stored value, for :func:`fuse`."""
        raise NotImplementedError

    @property
    def cone_error_scale(self) -> float:
        """The share of a cone reading's error ``E`` that bounds its regions: 0 for a binary method (which takes
        every error as zero), else 1 (:class:`Carve` sets it)."""
        return 0.0 if self.binary else 1.0

    def to_dict(self) -> dict[str, float | str]:
        """Name and parameters, for map-file headers and reports."""
        return {"name": self.name}

    def update(self, prev: ArrayLike, seen: ArrayLike, p: ArrayLike) -> NDArray[np.float64]:
        """New stored values (n,) from previous values (n,), whether each voxel was seen (n,), and P (n,)."""
        p_arr = np.ascontiguousarray(p, dtype=np.float64).ravel()
        prev_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(prev, np.float64), p_arr.shape))
        seen_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(seen, np.bool_), p_arr.shape))
        out: NDArray[np.float64] = _fuse_array(self.code, prev_arr, seen_arr, p_arr, *self.params)
        return out

    def to_probability(self, values: ArrayLike) -> NDArray[np.float64]:
        """P(occupied) (n,) of stored values (n,)."""
        v = np.asarray(values, dtype=np.float64)
        if not self.log_odds:
            return v
        return 1.0 / (1.0 + np.exp(-v))

    def from_probability(self, p: ArrayLike) -> NDArray[np.float64]:
        """Stored values (n,) that represent P(occupied) ``p`` (n,) (clipped to this method's bounds)."""
        q = np.clip(np.asarray(p, dtype=np.float64), P_EPS, 1.0 - P_EPS)
        if not self.log_odds:
            return np.asarray(p, dtype=np.float64)
        _, lo, hi = self.params
        return np.clip(logit(q), lo, hi)


@dataclass(frozen=True)
class Dumb(Fusion):
    """The thesis's "dumb" method: 0/1 readings, the mean of old and new value."""

    name: ClassVar[str] = "dumb"
    code: ClassVar[int] = DUMB
    binary: ClassVar[bool] = True
    log_odds: ClassVar[bool] = False

    @property
    def params(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Bayes(Fusion):
    """Thesis formula 4. ``prior`` is P_-1 of a voxel never seen: 0.98 (= max_occupied, the thesis) or 0.5.

    Raises:
        ConfigError: ``prior`` is outside [1e-6, 1 - 1e-6].
    """

    prior: float = 0.98
    name: ClassVar[str] = "bayes"
    code: ClassVar[int] = BAYES

    def __post_init__(self) -> None:
        check_range("bayes.prior", self.prior, 1e-6, 1.0 - 1e-6)

    @property
    def params(self) -> tuple[float, float, float]:
        return (float(logit(self.prior)), -BAYES_LIMIT, BAYES_LIMIT)

    def to_dict(self) -> dict[str, float | str]:
        return {"name": self.name, "prior": self.prior}

    @staticmethod
    def update_probability(prev: ArrayLike, p: ArrayLike) -> NDArray[np.float64]:
        """Formula 4 written in probabilities: ``p prev / (p prev + (1 - p)(1 - prev))`` (any shape)."""
        a = np.asarray(prev, dtype=np.float64)
        b = np.asarray(p, dtype=np.float64)
        return b * a / (b * a + (1.0 - b) * (1.0 - a))


@dataclass(frozen=True)
class LogOdds(Fusion):
    """Log-odds with clamping (OctoMap's defaults: clamp 0.1192 / 0.971, prior 0.5).

    Raises:
        ConfigError: ``clamp_min`` is outside [1e-6, 0.5], ``clamp_max`` outside [0.5, 1 - 1e-6], or ``prior``
            outside the clamps.
    """

    clamp_min: float = 0.1192
    clamp_max: float = 0.971
    prior: float = 0.5
    name: ClassVar[str] = "logodds"
    code: ClassVar[int] = LOGODDS

    def __post_init__(self) -> None:
        check_range("logodds.clamp_min", self.clamp_min, 1e-6, 0.5)
        check_range("logodds.clamp_max", self.clamp_max, 0.5, 1.0 - 1e-6)
        check_range("logodds.prior", self.prior, self.clamp_min, self.clamp_max)

    @property
    def params(self) -> tuple[float, float, float]:
        return (float(logit(self.prior)), float(logit(self.clamp_min)), float(logit(self.clamp_max)))

    def to_dict(self) -> dict[str, float | str]:
        return {"name": self.name, "clamp_min": self.clamp_min, "clamp_max": self.clamp_max, "prior": self.prior}


@dataclass(frozen=True)
class Count(Fusion):
    """Not a fusion: the value is how many readings touched the voxel (exact in float32 up to 2**24).

    A map built with it from the same readings as another map holds the same voxels, each with its number of
    readings. ``errorless`` takes the error as zero, as the dumb method does, so that the voxels are the dumb
    map's. It has no probability (:meth:`to_probability` raises).
    """

    name: ClassVar[str] = "count"
    code: ClassVar[int] = COUNT
    log_odds: ClassVar[bool] = False
    errorless: bool = False

    @property
    def binary(self) -> bool:  # type: ignore[override]
        return self.errorless

    @property
    def params(self) -> tuple[float, float, float]:
        return (0.0, 0.0, float(1 << 24))

    def to_dict(self) -> dict[str, float | str]:
        return {"name": self.name, "errorless": self.errorless}

    def to_probability(self, values: ArrayLike) -> NDArray[np.float64]:
        """None: a count is no probability.

        Raises:
            ConfigError: always.
        """
        raise ConfigError("a count map holds numbers of readings, not probabilities (read its values)")

    def from_probability(self, p: ArrayLike) -> NDArray[np.float64]:
        """None: a count is no probability.

        Raises:
            ConfigError: always.
        """
        raise ConfigError("a count map holds numbers of readings, not probabilities")


@dataclass(frozen=True)
class Carve(Fusion):
    """Carving (module doc): the value tallies each voxel's hits (readings that put it in their Region I) and
    carves (readings that put it in their Region II), and a hit voxel is occupied while it has fewer than
    ``carves`` carves.

    The region is read off the model's side of 0.5 (the store passes P, not the region), so it is made with a
    model whose Region I lies above 0.5 and Region II below at every voxel: ``constant`` (OctoMap's 0.7 / 0.4)
    does; ``bounded`` and ``spread`` do except where their evidence is nil (P exactly 0.5, counted as neither).
    A no-return carves unless its weight is 0. ``cone_error_scale`` ``s`` scales the sensor's error ``E`` that
    bounds a cone's regions (Region II ends at ``A - s E`` less half a voxel, Region I is ``|r - A| <= s E`` plus
    half a voxel): 1 takes it whole, as log-odds does, 0 not at all, as the dumb method does. Below 1 a noisy
    reading's arc thickens the walls less (a wall is only as thin as the band), and carving a wall takes a reading
    whose noise put it more than ``s E`` beyond it (the README's "What one viewpoint can show"). A line keeps its
    whole error: it has no arc to thin, and its noise would carve the walls it hits.

    P(occupied) of a voxel with ``h`` hits and ``c`` carves, ``k = carves``: ``k / (k + c)`` if ``h > 0`` (1 with
    no carve, above 0.5 while ``c < k``, 0.5 at ``c = k``: no longer occupied, and called free), and 0 if ``h =
    0`` (only ever carved). So a map is judged at 0.5 and its values do not depend on ``carves``: one map serves
    every ``k`` (:meth:`counts` reads the tallies).

    Raises:
        ConfigError: ``carves`` is not a whole number in [1, 4095], or ``cone_error_scale`` not a number in [0, 1].
    """

    carves: int = 1
    cone_error_scale: float = 1.0
    name: ClassVar[str] = "carve"
    code: ClassVar[int] = CARVE
    log_odds: ClassVar[bool] = False

    def __post_init__(self) -> None:
        k = self.carves
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 1 <= k <= CARVE_CAP:
            raise ConfigError(f"carve.carves must be a whole number in [1, {int(CARVE_CAP)}], got {k!r}")
        object.__setattr__(self, "carves", int(k))
        check_range("carve.cone_error_scale", self.cone_error_scale, 0.0, 1.0)
        object.__setattr__(self, "cone_error_scale", float(self.cone_error_scale))

    @property
    def params(self) -> tuple[float, float, float]:
        return (0.0, 0.0, CARVE_BASE * CARVE_BASE)

    def to_dict(self) -> dict[str, float | str]:
        return {"name": self.name, "carves": self.carves, "cone_error_scale": self.cone_error_scale}

    @staticmethod
    def counts(values: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(hits, carves) (n,) of stored values (n,)."""
        v = np.asarray(values, dtype=np.float64)
        hits = np.floor(v / CARVE_BASE)
        return hits.astype(np.int64), (v - hits * CARVE_BASE).astype(np.int64)

    def to_probability(self, values: ArrayLike) -> NDArray[np.float64]:
        """P(occupied) (n,) of stored values (n,): the class doc's rule."""
        hits, carves = self.counts(values)
        k = float(self.carves)
        return np.where(hits > 0, k / (k + carves), 0.0)

    def from_probability(self, p: ArrayLike) -> NDArray[np.float64]:
        """None: a probability does not say how many readings hit and carved a voxel.

        Raises:
            ConfigError: always.
        """
        raise ConfigError("a carve map holds tallies of hits and carves, not probabilities")


def make_fusion(spec: str | dict[str, object] | Fusion) -> Fusion:
    """A fusion method from its name (``dumb``, ``bayes``, ``logodds``), a dict of name and parameters, or itself.

    Raises:
        ConfigError: the method is unknown, a parameter is unknown, or a parameter is out of range.
    """
    if isinstance(spec, Fusion):
        return spec
    if isinstance(spec, str):
        params: dict[str, object] = {"name": spec}
    elif isinstance(spec, dict):
        params = dict(spec)
    else:
        raise ConfigError(f"fusion must be a method name or a table, got {spec!r}")
    name = params.pop("name", None)
    classes: dict[str, type[Fusion]] = {"dumb": Dumb, "bayes": Bayes, "logodds": LogOdds, "count": Count,
                                        "carve": Carve}  # fmt: skip
    if name not in classes:
        raise ConfigError(f"fusion method must be one of {', '.join(METHODS)} (or count, carve); got {name!r}")
    try:
        return classes[str(name)](**params)
    except TypeError as err:
        raise ConfigError(f"fusion method {name!r}: {err}") from err
