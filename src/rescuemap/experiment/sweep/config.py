"""A sweep's configuration: the factorial's axes, a frozen dataclass validated at construction, read from TOML.

Every list of ``[sweep]`` is an axis and the sweep runs every combination of them::

    [sweep]
    arenas = ["yellow", "orange", "red"]   # the arenas (rescuemap arena --list)
    arena_seeds = [0]                      # the seeds of their loose debris
    positions = ["1", "2", "3"]            # named positions, each in every arena
    noise_seeds = [0, 1]                   # the sensors' noise draws
    noise_scales = [0.0, 1.0, 2.0]         # multiples of the error curve; 0 = the ideal readings
    noise = "uniform"                      # or "gaussian" (one value, not an axis)
    sensors = ["sonar", "ir", "both"]
    sensor_models = ["murphy", "bounded"]  # SENSOR_MODELS
    presets = ["default"]                  # (fusion, model) pairs of mapping.presets, beside the product
    resolutions_m = [0.05]

    [[fusion]]                             # one table per fusion method; a list of values is an axis too
    method = "bayes"
    prior = [0.98, 0.5]

plus ``[scan]`` (the raster, :class:`~rescuemap.agent.scan.ScanConfig`'s keys), ``[map]`` (``max_occupied``,
``margin_m``) and ``[evaluation]`` (``threshold``, ``tolerance_voxels``), as in the experiment's configuration.

The axes are data: a fusion method and its parameters are those of :mod:`rescuemap.mapping.fusion` (any
parameter its ``to_dict`` names), a sensor model is one entry of :data:`SENSOR_MODELS`, and a preset is one
of :data:`rescuemap.mapping.presets.PRESETS` (a fusion with its own model, added to the fusion x model
product: ``default`` is log-odds with the measured model, ``thesis`` Bayes with Murphy's). The noise scale
multiplies the noise the simulator draws, not the error band the sensor model assumes (a scale of 2 is a sensor
twice as noisy as the model believes); at scale 0 every noise seed reads the same, so a sweep draws it once.

Errors name the file, the line and the key (``sweep.toml:4: [sweep] noise_scales must be ...``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

from rescuemap.agent.scan import ScanConfig
from rescuemap.arenas import get_arena, list_arenas
from rescuemap.checks import check_choice, check_int, check_range
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import (
    SENSORS,
    EvaluationConfig,
    MapConfig,
    NoiseConfig,
    read_toml_text,
    toml_tables,
    toml_value,
    toml_where,
)
from rescuemap.mapping.fusion import METHODS, Fusion, make_fusion
from rescuemap.mapping.models import MODEL_CHOICES
from rescuemap.mapping.presets import PRESETS

__all__ = [
    "SENSOR_MODELS",
    "FusionSpec",
    "SweepConfig",
    "load_sweep_config",
    "parse_sweep_config",
    "sweep_from_dict",
    "sweep_toml",
]

#: The sensor models a sweep can name, each with what selects it when a map is built (the fields of the
#: experiment's :class:`~rescuemap.experiment.plan.RunKey`): every model of :mod:`rescuemap.mapping.models`
#: (``murphy``, the thesis's after Murphy §11.3; ``bounded``; ``constant``, OctoMap's; ``elfes``; ``learned``)
#: and ``default``, the model chosen by measurement; ``murphy_ir_literal`` is Murphy's with the thesis's
#: literal IR model (angular term 0). A new model of the package is an entry here by itself.
SENSOR_MODELS: dict[str, dict[str, Any]] = {
    **{name: {"model": name} for name in MODEL_CHOICES},
    "murphy_ir_literal": {"model": "murphy", "ir_literal": True},
}

_SECTIONS = ("sweep", "scan", "map", "evaluation", "fusion")


def _method_defaults(method: str) -> dict[str, Any]:
    """The parameters of fusion ``method`` with their defaults (what its ``to_dict`` names)."""
    return {k: v for k, v in make_fusion(method).to_dict().items() if k != "name"}


@dataclass(frozen=True)
class FusionSpec:
    """One fusion method with its parameters; ``params`` keeps only those that differ from the method's
    defaults, in the method's order, so that two specs of the same fusion are equal.

    Raises:
        ConfigError: the method is unknown, a parameter is not one of the method's, or a value is refused.
    """

    method: str
    params: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        check_choice("[[fusion]] method", self.method, METHODS)
        defaults = _method_defaults(self.method)
        given = dict(self.params)
        for name in given:
            if name not in defaults:
                known = ", ".join(defaults) or "none"
                raise ConfigError(f"[[fusion]] {self.method} has no parameter {name!r}; its parameters: {known}")
        try:
            make_fusion({"name": self.method, **given})
        except ConfigError as err:
            raise ConfigError(f"[[fusion]] {self.method}: {err}") from err
        kept = tuple((k, float(given[k])) for k in defaults if k in given and given[k] != defaults[k])
        object.__setattr__(self, "params", kept)

    @property
    def fusion(self) -> Fusion:
        """The fusion method itself."""
        return make_fusion({"name": self.method, **dict(self.params)})

    @property
    def label(self) -> str:
        """``bayes``, or ``bayes(prior=0.5)`` with the parameters that are not the defaults."""
        inner = ", ".join(f"{k}={v!r}" for k, v in self.params)
        return f"{self.method}({inner})" if inner else self.method

    @property
    def slug(self) -> str:
        """The label in a file name: ``bayes`` or ``bayes-prior0.5``."""
        return "-".join([self.method, *(f"{k}{v!r}" for k, v in self.params)])

    def to_dict(self) -> dict[str, float | str]:
        """The method's name and every parameter (defaults included), as a map file's header holds them."""
        return self.fusion.to_dict()


def _thesis_fusions() -> tuple[FusionSpec, ...]:
    return (FusionSpec("dumb"), FusionSpec("bayes"), FusionSpec("bayes", (("prior", 0.5),)), FusionSpec("logodds"))


def _sweep_raster() -> ScanConfig:
    """The default sweep's raster: 1.5 times coarser than the thesis's (49 x 49 stops for 73 x 73), so that the
    default sweep's 1,512 tasks take about 10 minutes on 2 cores."""
    return ScanConfig(step_rad=1.5 * ScanConfig().step_rad)


@dataclass(frozen=True)
class SweepConfig:
    """The factorial (see the module docstring); the defaults are the sweep ``rescuemap sweep --default-config``
    prints, sized for about 10 minutes on a 2-core laptop.

    Raises:
        ConfigError: an axis is empty, lists a value twice or holds a value out of range; an arena is unknown or
            lacks a position; a sensor or sensor model is unknown.
    """

    arenas: tuple[str, ...] = ("yellow", "orange", "red")
    arena_seeds: tuple[int, ...] = (0,)
    positions: tuple[str, ...] = ("1", "2", "3")
    noise_seeds: tuple[int, ...] = (0, 1)
    noise_scales: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0)
    noise: Literal["uniform", "gaussian"] = "uniform"
    sensors: tuple[str, ...] = SENSORS
    sensor_models: tuple[str, ...] = ("murphy", "bounded")
    presets: tuple[str, ...] = ()
    resolutions_m: tuple[float, ...] = (0.05,)
    fusions: tuple[FusionSpec, ...] = field(default_factory=_thesis_fusions)
    scan: ScanConfig = field(default_factory=_sweep_raster)
    max_occupied: float = 0.98
    margin_m: float = 0.1
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)

    def __post_init__(self) -> None:
        _axis("arenas", self.arenas, lambda v: check_choice("[sweep] arenas", v, list_arenas()))
        _axis("arena_seeds", self.arena_seeds, lambda v: check_int("[sweep] arena_seeds", v, 0, 2**32 - 1))
        _axis("positions", self.positions, lambda v: _name("[sweep] positions", v))
        _axis("noise_seeds", self.noise_seeds, lambda v: check_int("[sweep] noise_seeds", v, 0, 2**31 - 1))
        _axis("noise_scales", self.noise_scales, _scale)
        check_choice("[sweep] noise", self.noise, ("uniform", "gaussian"))
        _axis("sensors", self.sensors, lambda v: check_choice("[sweep] sensors", v, SENSORS))
        _axis(
            "sensor_models",
            self.sensor_models,
            lambda v: check_choice("[sweep] sensor_models", v, tuple(SENSOR_MODELS)),
        )
        if self.presets != ():
            _axis("presets", self.presets, lambda v: check_choice("[sweep] presets", v, tuple(PRESETS)))
        _axis("resolutions_m", self.resolutions_m, lambda v: check_range("[sweep] resolutions_m", v, 0.005, 0.5))
        _axis("fusion", self.fusions, lambda v: v if isinstance(v, FusionSpec) else _not_spec(v))
        for r in self.resolutions_m:
            MapConfig(resolution_m=r, max_occupied=self.max_occupied, margin_m=self.margin_m)
        if not isinstance(self.scan, ScanConfig) or not isinstance(self.evaluation, EvaluationConfig):
            raise ConfigError("[scan] and [evaluation] must be a ScanConfig and an EvaluationConfig")
        for a in self.arenas:
            for s in self.arena_seeds:
                arena = get_arena(a, s)
                missing = [p for p in self.positions if p not in arena.positions]
                if missing:
                    known = ", ".join(arena.positions)
                    raise ConfigError(f"[sweep] positions: arena {a!r} has no position {missing[0]!r}; it has {known}")

    def map_config(self, resolution_m: float) -> MapConfig:
        """The maps of the variants at ``resolution_m``."""
        return MapConfig(resolution_m=resolution_m, max_occupied=self.max_occupied, margin_m=self.margin_m)

    def to_dict(self) -> dict[str, Any]:
        """The configuration as TOML-shaped tables (for the manifest and ``sweep.json``)."""
        axes: dict[str, Any] = {k: list(getattr(self, k)) for k in _AXES}
        axes["noise"] = self.noise
        return {
            "sweep": axes,
            "scan": {f.name: getattr(self.scan, f.name) for f in fields(self.scan)},
            "map": {"max_occupied": self.max_occupied, "margin_m": self.margin_m},
            "evaluation": {f.name: getattr(self.evaluation, f.name) for f in fields(self.evaluation)},
            "fusion": [{"method": f.method, **dict(f.params)} for f in self.fusions],
        }


#: The keys of ``[sweep]`` that are lists, in the order they are written.
_AXES = (
    "arenas",
    "arena_seeds",
    "positions",
    "noise_seeds",
    "noise_scales",
    "sensors",
    "sensor_models",
    "presets",
    "resolutions_m",
)
_COMMENTS = {
    "arenas": "the arenas (rescuemap arena --list)",
    "arena_seeds": "seeds of their loose debris",
    "positions": "named positions, each in every arena",
    "noise_seeds": "the sensors' noise draws",
    "noise_scales": "multiples of the error curve; 0 = ideal readings (drawn once)",
    "noise": "uniform within the error curve, or gaussian (E/3, clipped)",
    "sensors": "each sensor alone, and both fused into one map",
    "sensor_models": f"sensor models: {', '.join(SENSOR_MODELS)}",
    "presets": "methods beside fusion x sensor model: default (log-odds, the measured model), thesis",
    "resolutions_m": "voxel edges",
}


def _name(where: str, value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{where} must be names, got {value!r}")
    return value


def _not_spec(value: Any) -> FusionSpec:
    raise ConfigError(f"[[fusion]] must be fusion tables, got {value!r}")


def _scale(value: Any) -> float:
    try:
        return NoiseConfig(error_scale=value).error_scale  # the range the experiment's noise takes
    except ConfigError as err:
        raise ConfigError(f"[sweep] noise_scales: {err}") from err


def _axis(name: str, values: Any, check: Callable[[Any], Any]) -> None:
    """Check every value of an axis, and that it has one at least and none twice."""
    where = "[[fusion]]" if name == "fusion" else f"[sweep] {name}"
    if not isinstance(values, tuple) or not values:
        raise ConfigError(f"{where} must list at least one value, got {values!r}")
    seen: set[Any] = set()
    for v in values:
        check(v)
        if v in seen:
            shown = v.label if isinstance(v, FusionSpec) else v
            raise ConfigError(f"{where} lists {shown!r} twice")
        seen.add(v)


# ------------------------------------------------------------------------------------------------ TOML
def sweep_toml(config: SweepConfig | None = None, title: str | None = None) -> str:
    """The configuration as a TOML file that :func:`parse_sweep_config` reads back (the defaults when
    ``config`` is None), each axis with a comment."""
    c = config if config is not None else SweepConfig()
    tables = c.to_dict()
    lines = [
        f"# {title or 'rescuemap sweep: every combination of the lists below'}",
        "# rescuemap sweep --config THIS.toml --out DIR [--dry-run]. Angles in radians, lengths in metres.",
        "",
        "[sweep]",
    ]
    rows = [(f"{k} = {toml_value(v)}", _COMMENTS[k]) for k, v in tables["sweep"].items()]
    width = max(len(r) for r, _ in rows)
    lines += [f"{r:<{width}}  # {why}" for r, why in rows]
    for section in ("scan", "map", "evaluation"):
        # TOML has no null: an unset value (the evaluation's threshold: each map at its preset's) is commented out.
        unset = "  (unset: each map at its preset's export threshold)"
        lines += ["", f"[{section}]"]
        lines += [f"# {k} = 0.5{unset}" if v is None else f"{k} = {toml_value(v)}" for k, v in tables[section].items()]
    lines += ["", "# One table per fusion method; a list of values for a parameter is an axis too."]
    for f in tables["fusion"]:
        lines += ["", "[[fusion]]", *(f"{k} = {toml_value(v)}" for k, v in f.items())]
    return "\n".join(lines) + "\n"


def parse_sweep_config(text: str, source: str = "<sweep>") -> SweepConfig:
    """The sweep in TOML ``text``; keys not given take the defaults. ``source`` names the file.

    Raises:
        ConfigError: the text is not TOML, names an unknown section or key, or a value is wrong; the message
            starts with ``source`` and the line of the key.
    """
    return _from_tables(toml_tables(text, source), source, text)


def sweep_from_dict(tables: Mapping[str, Any], source: str = "<sweep>") -> SweepConfig:
    """The sweep in TOML-shaped ``tables`` (what :meth:`SweepConfig.to_dict` gives, as ``sweep.json`` holds it).

    Raises:
        ConfigError: a table or key is unknown or a value is wrong; the message starts with ``source``.
    """
    return _from_tables(tables, source, "")


def load_sweep_config(path: str | Path) -> SweepConfig:
    """The sweep in the TOML file ``path``.

    Raises:
        ConfigError: the file cannot be read, or :func:`parse_sweep_config` refuses its text.
    """
    p = Path(path)
    return parse_sweep_config(read_toml_text(p, "the sweep's configuration"), str(p))


def _list(key: str, value: Any, kind: type[Any]) -> tuple[Any, ...]:
    """A TOML list of ``kind`` as a tuple (an int is a float where floats are wanted)."""
    if not isinstance(value, list):
        raise ConfigError(f"[sweep] {key} must be a list, got {value!r}")
    out = []
    for v in value:
        ok = isinstance(v, kind) and not isinstance(v, bool)
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            v, ok = float(v), True
        if not ok or (kind is float and not math.isfinite(v)):
            raise ConfigError(f"[sweep] {key} must be a list of {kind.__name__}s, got {value!r}")
        out.append(v)
    return tuple(out)


_KINDS: dict[str, type[Any]] = {
    "arenas": str,
    "arena_seeds": int,
    "positions": str,
    "noise_seeds": int,
    "noise_scales": float,
    "sensors": str,
    "sensor_models": str,
    "presets": str,
    "resolutions_m": float,
}


def _fusions(tables: Any, source: str, text: str) -> tuple[FusionSpec, ...]:
    """Every fusion of the ``[[fusion]]`` tables, a list of values expanded into one fusion each."""
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise ConfigError(f"{source}: fusion must be [[fusion]] tables, got {tables!r}")
    out: list[FusionSpec] = []
    for n, table in enumerate(tables):
        method = table.get("method")
        if not isinstance(method, str):
            raise ConfigError(f'{toml_where(source, text, "fusion", None, n)}: [[fusion]] needs method = "NAME"')
        names, values = [], []
        for k, v in table.items():
            if k == "method":
                continue
            options = v if isinstance(v, list) else [v]
            if not options or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in options):
                where = toml_where(source, text, "fusion", k, n)
                raise ConfigError(f"{where}: [[fusion]] {k} must be a number or a list of numbers, got {v!r}")
            names.append(k)
            values.append(options)
        for combo in itertools.product(*values):
            try:
                out.append(FusionSpec(method, tuple(zip(names, combo, strict=True))))
            except ConfigError as err:
                key = next((k for k in names if k in str(err)), None)
                raise ConfigError(f"{toml_where(source, text, 'fusion', key, n)}: {err}") from err
    return tuple(out)


def _from_tables(data: Mapping[str, Any], source: str, text: str) -> SweepConfig:
    base = SweepConfig()
    values: dict[Any, Any] = {}
    for section, table in data.items():
        if not isinstance(table, dict | list):
            raise ConfigError(f"{source}: {section} = {table!r} is outside a section; put it under [sweep] or another")
        if section not in _SECTIONS:
            known = ", ".join(f"[{s}]" for s in _SECTIONS)
            where = toml_where(source, text, section, None, top="sweep")
            raise ConfigError(f"{where}: unknown section [{section}]; known: {known}")
        if section == "fusion":
            values["fusions"] = _fusions(table, source, text)
            continue
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: [{section}] must be a table, got {table!r}")
        known_keys = {
            "sweep": (*_AXES, "noise"),
            "scan": tuple(f.name for f in fields(ScanConfig)),
            "map": ("max_occupied", "margin_m"),
            "evaluation": tuple(f.name for f in fields(EvaluationConfig)),
        }[section]
        for key, value in table.items():
            where = toml_where(source, text, section, key, top="sweep")
            if key not in known_keys:
                raise ConfigError(f"{where}: unknown key {key!r} in [{section}]; known: {', '.join(known_keys)}")
            try:
                values[(section, key)] = (
                    _list(key, value, _KINDS[key]) if section == "sweep" and key in _KINDS else value
                )
            except ConfigError as err:
                raise ConfigError(f"{where}: {err}") from err
    return _build(base, values, source, text)


def _build(base: SweepConfig, values: dict[Any, Any], source: str, text: str) -> SweepConfig:
    """``base`` with the ``values`` read; an error points at the key it names."""

    def section(name: str) -> dict[str, Any]:
        return {k: v for (s, k), v in _items(values) if s == name}

    try:
        scan = replace(base.scan, **section("scan"))
        evaluation = replace(base.evaluation, **section("evaluation"))
        top = section("sweep") | section("map") | ({"fusions": values["fusions"]} if "fusions" in values else {})
        return replace(base, scan=scan, evaluation=evaluation, **top)
    except ConfigError as err:
        hit = next(((s, k) for (s, k), _ in _items(values) if k in str(err)), None)
        where = toml_where(source, text, hit[0], hit[1], top="sweep") if hit else source
        raise ConfigError(f"{where}: {err}") from err


def _items(values: dict[Any, Any]) -> list[tuple[tuple[str, str], Any]]:
    """The ``((section, key), value)`` pairs read (the fusions are apart: they carry their own lines)."""
    return [(k, v) for k, v in values.items() if isinstance(k, tuple)]
