"""Inverse sensor models: what one reading says about the voxels of its cone or line, one interface for all.

A model is a small frozen dataclass of its parameters, validated at construction. The kernels do not call it:
each model has a ``code`` and a fixed-length row of parameters (:meth:`SensorModel.row`), and the kernels of
:mod:`rescuemap.mapping.sensor_model` evaluate the formula of that code per voxel, compiled, with the voxel's
distance ``r`` from the sensor (metres), its angle ``alpha`` from the beam axis (radians), the reading ``A``, the
half width of Region I (the band, ``E`` plus half a voxel for a cone), the max range ``R`` and the half angle
``beta``. Region I is the band ``|r - A| <= band``, Region II the part of the beam before it, Region III (beyond)
is not touched; that discretisation is the same for every model (see :mod:`rescuemap.mapping.sensor_model`).

The models:

* :class:`Murphy`: the thesis's (3.4.2, after Murphy, *Introduction to AI Robotics*, 11.3), unchanged:
  ``m = ((R - r)/R + (beta - alpha)/beta) / 2``; Region I ``m * max_occupied``, Region II ``1 - m``.
* :class:`Bounded`: the project's bounded form of the same evidence ``m``: Region I ``0.5 + m (max_occupied -
  0.5)``, Region II ``(1 - m) / 2``, so that a region only ever pushes towards its own side of 0.5.
* :class:`Constant`: OctoMap's sensor model (Hornung et al., *OctoMap*, Autonomous Robots 2013, 2.3; the
  defaults of ``OccupancyOcTreeBase``, ``prob_hit`` 0.7 and ``prob_miss`` 0.4): ``p_hit`` in Region I and
  ``p_miss`` in Region II, whatever the range and angle, over the same cone or line.
* :class:`Elfes`: a range profile around the reading with an angular fall-off, after Moravec & Elfes, *High
  resolution maps from wide angle sonar* (ICRA 1985) and Elfes, *Using occupancy grids for mobile robot
  perception and navigation* (IEEE Computer 22(6), 1989). Their empty and occupied profiles are
  ``E_r = 1 - (r / L)^2`` over Region II (``L = A - band``, the start of Region I, or ``R`` for a no-return),
  ``O_r = 1 - ((r - A) / band)^2`` over Region I (1 when the band is 0), and the angular fall-off
  ``A_a = 1 - (alpha / beta)^2`` (1 on a line), each floored at 0. We map them to probabilities around 0.5 as
  Elfes's later papers do: Region I ``0.5 + (p_occupied - 0.5) O_r A_a``, Region II ``0.5 - (0.5 - p_free) E_r
  A_a``. So free evidence is strongest near the sensor and on the axis, and fades to nothing just before the
  surface, where a wide beam's edge may already see it.
* :class:`Learned`: a logistic inverse model calibrated on simulator labels (:mod:`.learned`): per region and
  per beam kind (cone, line), ``P = 1 / (1 + exp(-(c0 + c1 f + c2 f^2 + c3 (alpha/beta)^2 + c4 A/R)))`` with
  ``f = (r - A)/band`` in Region I (0 when the band is 0) and ``f = r / L`` in Region II (``L`` as for Elfes);
  ``A/R`` is 1 for a no-return, ``(alpha/beta)^2`` 0 on a line. The fit and the shipped file are in
  :mod:`.learned`.
* :class:`Spread`: the bounded model with its Region I evidence spread over the arc, for the wide beams of
  sonar rings (15 to 30 degrees; issue 15). A reading says that the echo came from *somewhere* on its arc of
  radius ``A sin(beta)``, not from every voxel of it; taking the surface that echoes as a patch of radius
  ``footprint_m``, the arc holds ``n = 1 + (A sin(beta) / footprint_m)^2`` such patches, and each voxel keeps
  ``1/n`` of the bounded model's odds in favour: ``odds - 1`` becomes ``(odds - 1) / n`` (the issue's
  ``log(1 + (odds - 1)/n)`` in log-odds). An arc alone then stays below the export threshold, and only where
  readings agree (the wall) does the evidence rise above it; near readings, with small arcs, count most.
  A cone's Region II is the bounded model's without the angular fall-off (``free_falloff`` false, the default
  since session 8): its angular term is 1, as on the axis, ``(1 - ((R - r)/R + 1) / 2) / 2``, so that a first
  echo at ``A`` says the whole cone before it is empty at every angle, as the dumb method's 0 does (the sound
  came back from ``A``; nothing nearer in the cone reflected it); ``free_falloff`` true keeps the bounded
  model's ``(beta - alpha)/beta`` there (the default of session 7). A line (``beta = 0``, ``n = 1``) is the
  bounded model's, and a narrow beam close by (``n`` near 1) nearly so in Region I. The form is the project's; the idea
  that one echo's occupied evidence is shared by the arc, not given whole to each of its cells, goes back to
  Moravec and Elfes (ICRA 1985, cited above), here kept to a per-voxel formula. ``line_band_share`` ``s`` in
  [0, 1] keeps a line's Region I to ``|r - A| <= s band`` and leaves the rest of its band untouched (Region II
  still ends at ``A - band``): a line's band is its reading's error ``E``, 2-5 voxels thick at 2-5 m at 0.02 m,
  over which readings already scatter, and under log-odds every band voxel no other ray carves (behind the
  surface above all) ends occupied; ``s = 0`` keeps the end point's voxel alone, as OctoMap and the dumb method
  do. Measured (``tools/ir_precision.py``, the experiment's raster, 9 arena x position cells, 5 seeds): at 1 the
  IR maps score F1 0.960 against their own mask, at 0 0.995, ahead of the dumb method's 0.991 in every cell
  (its interval over the seeds above zero), with the same false-free rate (0.0062). At 1, the default, the
  model is the one before the parameter.

Every model has ``no_return_weight`` ``w`` in [0, 1]: how strongly a no-return reading (REP 117 ``+Inf`` or the
max range: a specular miss as much as empty space) carves free space. Its Region II value ``p`` is first capped
at 0.5 (a no-return is no evidence of anything solid) and then moved towards 0.5: ``0.5 - w (0.5 - p)``; ``w = 1``
keeps ``p`` as it is (the thesis's runs), ``w = 0`` lets no-returns change nothing.

:func:`resolve_model` turns what a user gives (a model, or a name of :data:`MODEL_CHOICES`) into a model.
``default`` names the model chosen by measurement, :data:`DEFAULT_MODEL`, ``spread``: the README's "Choosing the
default sensor model" has the tables (``tools/compare_models.py``: log-odds fusion on the yellow, orange and red
arenas, three positions, several noise seeds, where it is level with ``bounded`` in F1 with the fall-off, ahead in
``pr_auc``, and ahead by about 0.02 on the sonar and the fused maps without it; and ``tools/bag_targets.py``,
where it alone puts 95 % of a sonar ring's exported points on the walls), with a line's Region I the end point's
voxel alone (:data:`DEFAULT_LINE_BAND_SHARE`): the default preset fuses a sonar sweep as the virtual line readings
of its deconvolution (:mod:`rescuemap.mapping.presets`), and those lines, as the IR's, are sharpest so.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from typing import Any, ClassVar

from rescuemap.errors import ConfigError

__all__ = [
    "BOUNDED",
    "CONSTANT",
    "DEFAULT_LINE_BAND_SHARE",
    "DEFAULT_MODEL",
    "ELFES",
    "LEARNED",
    "LEARNED_TERMS",
    "MODEL_CHOICES",
    "MODEL_NAMES",
    "MURPHY",
    "NO_RETURN_SLOT",
    "PARAMS",
    "SPREAD",
    "Bounded",
    "Constant",
    "Elfes",
    "Learned",
    "ModelChoice",
    "ModelLike",
    "ModelSpec",
    "Murphy",
    "SensorModel",
    "Spread",
    "choice_name",
    "model_for",
    "model_from_dict",
    "models_from_json",
    "models_to_json",
    "resolve_model",
    "resolve_models",
]

#: The kernels' model codes.
MURPHY, BOUNDED, CONSTANT, ELFES, LEARNED, SPREAD = 0, 1, 2, 3, 4, 5
#: Length of every model's parameter row; the no-return weight is always in the last slot.
PARAMS = 22
#: Coefficients of a learned model per (beam kind, region): c0..c4 of the module doc.
LEARNED_TERMS = 5
NO_RETURN_SLOT = PARAMS - 1


def _probability(owner: str, field: str, value: object, lo: float, hi: float, *, open_lo: bool = False) -> float:
    v = float(value) if isinstance(value, numbers.Real) and not isinstance(value, bool) else math.nan
    ok = (lo < v <= hi) if open_lo else (lo <= v <= hi)
    if not ok:
        low = "(" if open_lo else "["
        raise ConfigError(f"sensor model {owner!r}: {field} must be within {low}{lo}, {hi}], got {value!r}")
    return v


@dataclass(frozen=True)
class SensorModel:
    """What every model has: its name, its kernel code, and the weight of a no-return reading (module doc).

    Raises:
        ConfigError: ``no_return_weight`` is not a number in [0, 1].
    """

    name: ClassVar[str] = ""
    code: ClassVar[int] = -1
    #: Parameters added after files were written, with the value the model had before: a table without one was
    #: written then, and its map was made with that value, not with today's default.
    unwritten: ClassVar[tuple[tuple[str, object], ...]] = ()
    no_return_weight: float = 1.0

    def __post_init__(self) -> None:
        w = _probability(self.name, "no_return_weight", self.no_return_weight, 0.0, 1.0)
        object.__setattr__(self, "no_return_weight", w)

    def _slots(self) -> tuple[float, ...]:
        """The model's own parameters, in the order its formula in the kernels reads them."""
        return ()

    def row(self) -> tuple[float, ...]:
        """The kernels' parameter row: :data:`PARAMS` floats, the no-return weight last."""
        own = self._slots()
        return (*own, *([0.0] * (NO_RETURN_SLOT - len(own))), self.no_return_weight)

    def to_dict(self) -> dict[str, Any]:
        """The model as a JSON table: ``name`` and its parameters (:func:`model_from_dict` reads it back)."""
        return {"name": self.name, **asdict(self)}


@dataclass(frozen=True)
class Murphy(SensorModel):
    """The thesis's three-region model (module doc); ``max_occupied`` caps Region I (Murphy's 0.98).

    Raises:
        ConfigError: a parameter is out of range (``max_occupied`` in (0, 1]).
    """

    name: ClassVar[str] = "murphy"
    code: ClassVar[int] = MURPHY
    max_occupied: float = 0.98

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(
            self, "max_occupied", _probability(self.name, "max_occupied", self.max_occupied, 0.0, 1.0, open_lo=True)
        )

    def _slots(self) -> tuple[float, ...]:
        return (self.max_occupied,)


@dataclass(frozen=True)
class Bounded(Murphy):
    """The bounded form of Murphy's model (module doc): each region pushes only towards its own side of 0.5."""

    name: ClassVar[str] = "bounded"
    code: ClassVar[int] = BOUNDED


@dataclass(frozen=True)
class Constant(SensorModel):
    """OctoMap's model (module doc): ``p_hit`` in Region I, ``p_miss`` in Region II.

    Raises:
        ConfigError: ``p_hit`` is not in [0.5, 1] or ``p_miss`` not in [0, 0.5].
    """

    name: ClassVar[str] = "constant"
    code: ClassVar[int] = CONSTANT
    p_hit: float = 0.7
    p_miss: float = 0.4

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "p_hit", _probability(self.name, "p_hit", self.p_hit, 0.5, 1.0))
        object.__setattr__(self, "p_miss", _probability(self.name, "p_miss", self.p_miss, 0.0, 0.5))

    def _slots(self) -> tuple[float, ...]:
        return (self.p_hit, self.p_miss)


@dataclass(frozen=True)
class Elfes(SensorModel):
    """Moravec and Elfes's range profile with an angular fall-off (module doc).

    ``p_occupied`` is the value at the reading on the axis, ``p_free`` at the sensor on the axis.

    Raises:
        ConfigError: ``p_occupied`` is not in [0.5, 1] or ``p_free`` not in [0, 0.5].
    """

    name: ClassVar[str] = "elfes"
    code: ClassVar[int] = ELFES
    p_occupied: float = 0.9
    p_free: float = 0.3

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "p_occupied", _probability(self.name, "p_occupied", self.p_occupied, 0.5, 1.0))
        object.__setattr__(self, "p_free", _probability(self.name, "p_free", self.p_free, 0.0, 0.5))

    def _slots(self) -> tuple[float, ...]:
        return (self.p_occupied, self.p_free)


def _coefficients(field: str, value: object) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError) as err:
        raise ConfigError(f"sensor model 'learned': {field} must be {LEARNED_TERMS} numbers, got {value!r}") from err
    if len(out) != LEARNED_TERMS or not all(math.isfinite(v) for v in out):
        raise ConfigError(f"sensor model 'learned': {field} must be {LEARNED_TERMS} finite numbers, got {value!r}")
    return out


@dataclass(frozen=True)
class Learned(SensorModel):
    """A logistic inverse model fitted on simulator labels (module doc; :mod:`.learned` fits, writes and loads it).

    ``cone_occupied``, ``cone_free``, ``line_occupied``, ``line_free``: the coefficients c0..c4 of Region I and
    Region II of a cone and of a line.

    Raises:
        ConfigError: a set of coefficients is not :data:`LEARNED_TERMS` finite numbers.
    """

    name: ClassVar[str] = "learned"
    code: ClassVar[int] = LEARNED
    cone_occupied: tuple[float, ...] = (0.0,) * LEARNED_TERMS
    cone_free: tuple[float, ...] = (0.0,) * LEARNED_TERMS
    line_occupied: tuple[float, ...] = (0.0,) * LEARNED_TERMS
    line_free: tuple[float, ...] = (0.0,) * LEARNED_TERMS

    def __post_init__(self) -> None:
        super().__post_init__()
        for f in ("cone_occupied", "cone_free", "line_occupied", "line_free"):
            object.__setattr__(self, f, _coefficients(f, getattr(self, f)))

    def _slots(self) -> tuple[float, ...]:
        return (*self.cone_occupied, *self.cone_free, *self.line_occupied, *self.line_free)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **{k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}}


@dataclass(frozen=True)
class Spread(SensorModel):
    """The bounded model with its Region I evidence spread over the arc (module doc); ``footprint_m`` is the
    radius of the patch of surface one echo stands for (0.2 m measured on the bags of issue 15: the README's
    "Choosing the default sensor model"). Its no-return weight is 1/4 unless given: on the same bags it keeps
    0.98-1.00 of the true hits covered against 0.92-0.96 at weight 1 (a specular miss no longer erases the wall
    the arcs agreed on), with the same share of points on a surface. ``free_falloff``: a cone's Region II keeps
    the bounded model's angular fall-off (true) or takes the axis's angular term 1 at every angle (false, the
    default: at the experiment's raster its sonar and fused F1 are 0.02 higher, the IR the same, and it meets
    both bag targets on the same bags; the README's "Region II without the angular fall-off (session 8)").
    ``line_band_share``: the share of a line's band that is Region I, the rest of the band untouched (module doc;
    1, the whole band, unless given).

    Raises:
        ConfigError: a parameter is out of range (``max_occupied`` in (0, 1], ``footprint_m`` a finite number > 0,
            ``free_falloff`` a bool, ``line_band_share`` in [0, 1]).
    """

    name: ClassVar[str] = "spread"
    code: ClassVar[int] = SPREAD
    unwritten: ClassVar[tuple[tuple[str, object], ...]] = (("free_falloff", True),)
    no_return_weight: float = 0.25
    max_occupied: float = 0.98
    footprint_m: float = 0.2
    free_falloff: bool = False
    line_band_share: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(
            self, "max_occupied", _probability(self.name, "max_occupied", self.max_occupied, 0.0, 1.0, open_lo=True)
        )
        v = self.footprint_m
        f = float(v) if isinstance(v, numbers.Real) and not isinstance(v, bool) else math.nan
        if not (math.isfinite(f) and f > 0.0):
            raise ConfigError(f"sensor model {self.name!r}: footprint_m must be a finite number > 0 metres, got {v!r}")
        object.__setattr__(self, "footprint_m", f)
        # Only a truth value: a number or a string here ("false" is truthy) is a slip, not a choice.
        if not isinstance(self.free_falloff, bool):
            raise ConfigError(
                f"sensor model {self.name!r}: free_falloff must be true or false, got {self.free_falloff!r}"
            )
        object.__setattr__(
            self, "line_band_share", _probability(self.name, "line_band_share", self.line_band_share, 0.0, 1.0)
        )

    def _slots(self) -> tuple[float, ...]:
        return (self.max_occupied, self.footprint_m, 1.0 if self.free_falloff else 0.0, self.line_band_share)

    def to_dict(self) -> dict[str, Any]:
        table = super().to_dict()
        # At 1 (the whole band) the model is the one written before the parameter existed: its tables, and the
        # map files and records that carry them, stay byte for byte what they were.
        if table["line_band_share"] == 1.0:
            del table["line_band_share"]
        return table


_CLASSES: dict[str, type[SensorModel]] = {c.name: c for c in (Murphy, Bounded, Constant, Elfes, Learned, Spread)}
#: The models' own names.
MODEL_NAMES: tuple[str, ...] = tuple(_CLASSES)
#: The model ``default`` names, chosen by measurement (module doc).
DEFAULT_MODEL = "spread"
#: The share of a line's band that is Region I in the model ``default`` names (:class:`Spread`'s
#: ``line_band_share``): 0, the end point's voxel alone, measured with the sonar's deconvolution (whose virtual
#: rays are lines) in the README's "Beyond the ceiling: deconvolving the beam (session 10)": sonar F1 0.912 and
#: fused 0.919 against 0.609 and 0.650 with the whole band and cones.
DEFAULT_LINE_BAND_SHARE = 0.0
#: The names :func:`resolve_model` accepts: the models' and ``default``.
MODEL_CHOICES: tuple[str, ...] = (*MODEL_NAMES, "default")

ModelLike = str | SensorModel


def resolve_model(model: ModelLike, *, max_occupied: float = 0.98) -> SensorModel:
    """The model ``model`` names (or ``model`` itself); ``max_occupied`` is given to a named Murphy, bounded or
    spread model. ``default`` is :data:`DEFAULT_MODEL` (read at each call), a spread model with
    :data:`DEFAULT_LINE_BAND_SHARE`.

    Raises:
        ConfigError: ``model`` is neither a :class:`SensorModel` nor one of :data:`MODEL_CHOICES`.
    """
    if isinstance(model, SensorModel):
        return model
    if model == "default":
        chosen = resolve_model(DEFAULT_MODEL, max_occupied=max_occupied)
        return replace(chosen, line_band_share=DEFAULT_LINE_BAND_SHARE) if isinstance(chosen, Spread) else chosen
    cls = _CLASSES.get(model) if isinstance(model, str) else None
    if cls is None:
        raise ConfigError(f"unknown sensor model {model!r} (known: {', '.join(MODEL_CHOICES)})")
    if issubclass(cls, Murphy | Spread):  # the models with a Region I cap
        return cls(max_occupied=max_occupied)
    if cls is Learned:
        from rescuemap.mapping.models.learned import shipped_model  # the file is read at first use

        return shipped_model()
    return cls()


def model_from_dict(table: object) -> SensorModel:
    """The model of a JSON table written by :meth:`SensorModel.to_dict`; a parameter the table lacks is the
    value the model had when such tables were written (:attr:`SensorModel.unwritten`), else its default.

    Raises:
        ConfigError: ``table`` is not a table with a known ``name``, or its parameters are unknown or out of range.
    """
    if not isinstance(table, dict) or not isinstance(table.get("name"), str):
        raise ConfigError(f"a sensor model must be a table with a name, got {table!r}")
    params = {k: v for k, v in table.items() if k != "name"}
    cls = _CLASSES.get(table["name"])
    if cls is None:
        raise ConfigError(f"unknown sensor model {table['name']!r} (known: {', '.join(MODEL_NAMES)})")
    try:
        return cls(**{**dict(cls.unwritten), **params})
    except TypeError as err:
        raise ConfigError(f"sensor model {table['name']!r}: unknown parameter in {sorted(params)}") from err


#: One model for every sensor, or one per sensor: keyed by the sensor's name or, as a fallback, its kind
#: (``cone`` or ``line``).
ModelSpec = ModelLike | Mapping[str, ModelLike]
ModelChoice = SensorModel | dict[str, SensorModel]


def resolve_models(models: ModelSpec, *, max_occupied: float = 0.98) -> ModelChoice:
    """One model (:func:`resolve_model`), or a dict of them keyed by sensor name or kind.

    Raises:
        ConfigError: a model is unknown, or a key is not a non-empty string.
    """
    if isinstance(models, Mapping):
        out: dict[str, SensorModel] = {}
        for key, value in models.items():
            if not (isinstance(key, str) and key):
                raise ConfigError(f"sensor models are keyed by sensor name or kind, got key {key!r}")
            out[key] = resolve_model(value, max_occupied=max_occupied)
        if not out:
            raise ConfigError("an empty table of sensor models: give one model or one per sensor")
        return out
    return resolve_model(models, max_occupied=max_occupied)


def model_for(choice: ModelChoice, name: str, kind: str) -> SensorModel:
    """The model of the sensor called ``name`` of kind ``kind`` (``cone`` or ``line``) in ``choice``.

    Raises:
        ConfigError: ``choice`` is per sensor and has neither the name nor the kind.
    """
    if isinstance(choice, SensorModel):
        return choice
    found = choice.get(name, choice.get(kind))
    if found is None:
        raise ConfigError(f"no sensor model for sensor {name!r} ({kind}); models are given for {sorted(choice)}")
    return found


def models_to_json(choice: ModelChoice) -> dict[str, Any]:
    """``choice`` as a JSON table (:func:`models_from_json` reads it back)."""
    if isinstance(choice, SensorModel):
        return choice.to_dict()
    return {"per_sensor": {k: m.to_dict() for k, m in sorted(choice.items())}}


def models_from_json(table: object) -> ModelChoice:
    """The models of a table written by :func:`models_to_json`.

    Raises:
        ConfigError: the table is malformed or a model in it is unknown or out of range.
    """
    if isinstance(table, dict) and "per_sensor" in table:
        per = table["per_sensor"]
        if not isinstance(per, dict) or not per:
            raise ConfigError(f"per_sensor must be a non-empty table of models, got {per!r}")
        return {str(k): model_from_dict(v) for k, v in per.items()}
    return model_from_dict(table)


def choice_name(choice: ModelChoice) -> str:
    """A short name of ``choice``: the model's, or ``name:model`` pairs joined by commas."""
    if isinstance(choice, SensorModel):
        return choice.name
    return ",".join(f"{k}:{m.name}" for k, m in sorted(choice.items()))
