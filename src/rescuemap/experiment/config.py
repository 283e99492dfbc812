"""The experiment's configuration: frozen dataclasses validated at construction, loaded from one TOML file.

Every value has a provenance, ``thesis`` (a value the thesis gives: thesis Table 10, 3.3.1, 3.4.2) or ``ours``
(a project default where the thesis is silent or its value is lost); :func:`default_toml` prints the defaults
with that mark beside each key, and :data:`PROVENANCE` holds it for the report.

Loading (:func:`load_config`) refuses unknown sections and keys and wrong types with a :class:`ConfigError`
that names the file, the line and the key (``config.toml:12: [scan] step_rad must be > 0, got -1.0``).
Angles are radians, lengths metres, times seconds.

The sensors are the mapping core's :class:`~rescuemap.mapping.sensors.SensorSpec` (the thesis's sonar and IR
with the values of their sections); a section names the three values a user sets, the full beam angle among
them (``beam_angle_rad``, twice the spec's half angle). The routes of ``move = "drive"`` are the arena's
(:meth:`~rescuemap.arenas.Arena.route`) unless the configuration gives its own.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from itertools import pairwise
from pathlib import Path
from typing import Any, Literal

from rescuemap.agent.scan import ScanConfig
from rescuemap.arenas import Waypoints, get_arena, list_arenas
from rescuemap.checks import check_choice, check_int, check_range
from rescuemap.errors import ConfigError
from rescuemap.mapping.fusion import METHODS, Bayes, Fusion, LogOdds, make_fusion
from rescuemap.mapping.models import MODEL_CHOICES
from rescuemap.mapping.presets import occupied_threshold
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec

__all__ = [
    "PROVENANCE",
    "SENSORS",
    "EvaluationConfig",
    "ExperimentConfig",
    "FusionConfig",
    "MapConfig",
    "NoiseConfig",
    "Routes",
    "ScanConfig",
    "config_from_dict",
    "default_toml",
    "load_config",
    "parse_config",
    "read_toml_text",
    "toml_tables",
    "toml_value",
    "toml_where",
]

#: The maps of one position: each sensor alone, and both fused into one map.
SENSORS = ("sonar", "ir", "both")
#: One route per move: the waypoints from each position to the next.
Routes = tuple[Waypoints, ...]


@dataclass(frozen=True)
class NoiseConfig:
    """Noise of the test maps' sensors (SPEC §2): reading = true + U(-E, E) (or clipped Gaussian), seeded.

    Raises:
        ConfigError: the kind is unknown or a value out of range.
    """

    kind: Literal["uniform", "gaussian"] = "uniform"
    seed: int = 0
    error_scale: float = 1.0
    seeds: int = 5

    def __post_init__(self) -> None:
        check_choice("[noise] kind", self.kind, ("uniform", "gaussian"))
        check_int("[noise] seed", self.seed, 0, 2**31 - 1)
        check_range("[noise] error_scale", self.error_scale, 0.0, 10.0)
        check_int("[noise] seeds", self.seeds, 1, 1000)


@dataclass(frozen=True)
class MapConfig:
    """The voxel maps: edge length, Region I cap, and the box they cover (the arena's bounds + ``margin_m``).

    Raises:
        ConfigError: a value is out of range.
    """

    resolution_m: float = 0.02
    max_occupied: float = 0.98
    margin_m: float = 0.1

    def __post_init__(self) -> None:
        check_range("[map] resolution_m", self.resolution_m, 0.005, 0.5)
        check_range("[map] max_occupied", self.max_occupied, 0.5, 1.0)
        check_range("[map] margin_m", self.margin_m, 0.0, 5.0)


@dataclass(frozen=True)
class FusionConfig:
    """The fusion methods to run and their parameters (SPEC §4), and the inverse sensor model of the main runs
    (``sensor_model``, one of :data:`~rescuemap.mapping.models.MODEL_CHOICES`; the thesis's is ``murphy``).

    Raises:
        ConfigError: a method is unknown or listed twice, none is listed, a parameter is out of range, or the
            sensor model is unknown.
    """

    methods: tuple[str, ...] = METHODS
    bayes_prior: float = 0.98
    logodds_clamp_min: float = 0.1192
    logodds_clamp_max: float = 0.971
    logodds_prior: float = 0.5
    extra_variants: bool = True
    extra_seeds: int = 2
    sensor_model: str = "murphy"

    def __post_init__(self) -> None:
        if not self.methods:
            raise ConfigError("[fusion] methods must name at least one method")
        for m in self.methods:
            check_choice("[fusion] methods", m, METHODS)
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"[fusion] methods lists a method twice: {list(self.methods)}")
        self.fusion("bayes")
        self.fusion("logodds")
        if not isinstance(self.extra_variants, bool):
            raise ConfigError(f"[fusion] extra_variants must be true or false, got {self.extra_variants!r}")
        check_int("[fusion] extra_seeds", self.extra_seeds, 1, 1000)
        check_choice("[fusion] sensor_model", self.sensor_model, MODEL_CHOICES)

    def fusion(self, method: str) -> Fusion:
        """The :class:`~rescuemap.mapping.fusion.Fusion` of ``method`` with these parameters.

        Raises:
            ConfigError: ``method`` is unknown or a parameter is out of range.
        """
        try:
            if method == "bayes":
                return Bayes(prior=self.bayes_prior)
            if method == "logodds":
                return LogOdds(self.logodds_clamp_min, self.logodds_clamp_max, self.logodds_prior)
            return make_fusion(method)
        except ConfigError as err:
            raise ConfigError(f"[fusion] {err}") from err


@dataclass(frozen=True)
class EvaluationConfig:
    """Ground-truth metrics: P above the threshold is occupied; a voxel is right within ``tolerance_voxels``.

    ``threshold`` None (the default, no key in the file) judges each map at the occupied threshold its preset
    exports (:meth:`threshold_for`): a map is judged as its user sees it. A number judges every map at it.

    Raises:
        ConfigError: a value is out of range.
    """

    threshold: float | None = None
    tolerance_voxels: int = 1
    heldout_every: int = 5

    def __post_init__(self) -> None:
        if self.threshold is not None:
            check_range("[evaluation] threshold", self.threshold, 0.01, 0.99)
            if abs(self.threshold * 400 - round(self.threshold * 400)) > 1e-9:
                raise ConfigError(
                    f"[evaluation] threshold must be a multiple of 0.0025 (the curves' grid), got {self.threshold}"
                )
        check_int("[evaluation] tolerance_voxels", self.tolerance_voxels, 0, 5)
        check_int("[evaluation] heldout_every", self.heldout_every, 2, 1000)

    def threshold_for(self, method: str, model_name: str) -> float:
        """The threshold a map of fusion ``method`` and sensor model ``model_name`` (resolved, not ``default``)
        is judged at: the configured one, else its preset's occupied threshold
        (:func:`~rescuemap.mapping.presets.occupied_threshold`: 0.7 for the default's and ``spread``'s maps,
        0.5 for the thesis's methods and every map of no preset)."""
        return occupied_threshold(method, model_name) if self.threshold is None else self.threshold


@dataclass(frozen=True)
class ExperimentConfig:
    """The whole experiment: arena, positions, how the robot gets there, sensors, maps, methods, seeds.

    ``routes`` None (the default) takes the arena's routes between consecutive positions, looked up at
    construction (so :func:`dataclasses.replace` keeps them: pass ``routes=None`` with another arena);
    after construction it always holds one route per move, or none if the arena lacks one and the robot is
    placed. ``sonar`` and ``ir`` are the noisy sensors (their ``.ideal()`` are the reference maps').

    Raises:
        ConfigError: a value is out of range or of the wrong type, the arena or a sensor is unknown (the
            sonar must be the thesis's cone, the IR its line), or driving needs a route that is missing.
    """

    arena: str = "yellow"
    arena_seed: int = 0
    arena_seeds: int = 1
    positions: tuple[str, ...] = ("1", "2", "3")
    sensors: tuple[str, ...] = SENSORS
    workers: int = 2
    move: Literal["place", "drive"] = "place"
    routes: Routes | None = None
    scan: ScanConfig = field(default_factory=ScanConfig)
    sonar: SensorSpec = SONAR
    ir: SensorSpec = IR
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    map: MapConfig = field(default_factory=MapConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.arena, str) or not self.arena:
            raise ConfigError(f"[experiment] arena must be an arena name, got {self.arena!r}")
        check_choice("[experiment] arena", self.arena, list_arenas())
        check_int("[experiment] arena_seed", self.arena_seed, 0, 2**32 - 1)
        check_int("[experiment] arena_seeds", self.arena_seeds, 1, 1000)
        if not self.positions or not all(isinstance(p, str) and p for p in self.positions):
            raise ConfigError(f"[experiment] positions must be a list of position names, got {self.positions!r}")
        if len(set(self.positions)) != len(self.positions):
            raise ConfigError(f"[experiment] positions lists a position twice: {list(self.positions)}")
        if not self.sensors:
            raise ConfigError("[experiment] sensors must name at least one of sonar, ir, both")
        for s in self.sensors:
            check_choice("[experiment] sensors", s, SENSORS)
        check_int("[experiment] workers", self.workers, 1, 64)
        check_choice("[experiment] move", self.move, ("place", "drive"))
        routes = self._arena_routes() if self.routes is None else _check_routes(self.routes)
        object.__setattr__(self, "routes", routes)
        if self.move == "drive" and len(routes) < len(self.positions) - 1:
            raise ConfigError(
                f"[experiment] routes must give one route (a list of [x, y] waypoints, maybe empty) from each "
                f"position to the next: {len(self.positions) - 1} for {len(self.positions)} positions, "
                f"got {len(routes)}"
            )
        for section, base in (("sonar", SONAR), ("ir", IR)):
            spec = getattr(self, section)
            if not isinstance(spec, SensorSpec) or (spec.name, spec.kind) != (base.name, base.kind):
                raise ConfigError(f"[{section}] must be the {base.name} ({base.kind}) sensor, got {spec!r}")
            _sensor_from_table(section, spec, _sensor_table(spec))  # the ranges a section accepts

    def _arena_routes(self) -> Routes:
        arena = get_arena(self.arena, self.arena_seed)
        routes = [arena.route(a, b) for a, b in pairwise(self.positions)]
        for (a, b), route in zip(pairwise(self.positions), routes, strict=True):
            if route is None:
                if self.move == "drive":
                    raise ConfigError(
                        f"[experiment] routes: arena {self.arena!r} gives no route from position {a!r} to {b!r}; "
                        "give the routes (one list of [x, y] waypoints per move)"
                    )
                return ()
        return tuple(r for r in routes if r is not None)

    def route_to(self, index: int) -> Waypoints:
        """The waypoints of the move to ``positions[index]`` from the position before it (``index >= 1``)."""
        return (self.routes or ())[index - 1]

    @property
    def specs(self) -> dict[str, SensorSpec]:
        """The noisy sensors by name (``sonar``, ``ir``), as the agent's map building takes them."""
        return {"sonar": self.sonar, "ir": self.ir}

    @property
    def arena_seed_list(self) -> tuple[int, ...]:
        """The arena seeds of the experiment: ``arena_seed``, ``arena_seed + 1``, ... (``arena_seeds`` of them)."""
        return tuple(self.arena_seed + i for i in range(self.arena_seeds))

    def quick(self) -> ExperimentConfig:
        """The ``--quick`` run: the same experiment with a raster 4 times coarser, 0.04 m voxels and at most
        two noise seeds."""
        return replace(
            self,
            scan=replace(self.scan, step_rad=self.scan.step_rad * 4),
            map=replace(self.map, resolution_m=max(self.map.resolution_m, 0.04)),
            noise=replace(self.noise, seeds=min(self.noise.seeds, 2)),
        )

    def to_dict(self) -> dict[str, Any]:
        """The configuration as TOML-shaped tables (for the manifest, ``results.json`` and the report)."""
        out: dict[str, Any] = {"experiment": {}}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in _SECTIONS:
                out[f.name] = {k: _plain(x) for k, x in _SECTIONS[f.name].keys(v).items()}
            else:
                out["experiment"][f.name] = _plain(v)
        return out


def _check_routes(routes: Any) -> Routes:
    """``routes`` as nested tuples of finite floats, or a :class:`ConfigError` naming the bad entry."""
    if not isinstance(routes, list | tuple):
        raise ConfigError(f"[experiment] routes must be a list of routes, got {routes!r}")
    out = []
    for i, route in enumerate(routes):
        if not isinstance(route, list | tuple):
            raise ConfigError(f"[experiment] routes[{i}] must be a list of [x, y] waypoints, got {route!r}")
        points = []
        for j, wp in enumerate(route):
            ok = isinstance(wp, list | tuple) and len(wp) == 2
            ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in wp)
            if not ok:
                raise ConfigError(f"[experiment] routes[{i}][{j}] must be [x, y] in metres, got {wp!r}")
            points.append((float(wp[0]), float(wp[1])))
        out.append(tuple(points))
    return tuple(out)


def _plain(v: Any) -> Any:
    return [_plain(x) for x in v] if isinstance(v, tuple) else v


def _sensor_table(spec: SensorSpec) -> dict[str, Any]:
    """The values of a sensor's section: the full beam angle, not the spec's half angle."""
    return {"max_range_m": spec.max_range_m, "max_error_m": spec.max_error_m, "beam_angle_rad": 2 * spec.half_angle_rad}


def _sensor_from_table(section: str, base: SensorSpec, values: Mapping[str, Any]) -> SensorSpec:
    """``base`` with the values of its section (thesis Table 10: max range, error at max range, full beam angle),
    within the ranges the experiment accepts."""
    table = {**_sensor_table(base), **values}
    max_range = check_range(f"[{section}] max_range_m", table["max_range_m"], 0.1, 100.0)
    max_error = check_range(f"[{section}] max_error_m", table["max_error_m"], 0.0, max_range / 2)
    beam = check_range(f"[{section}] beam_angle_rad", table["beam_angle_rad"], 0.0, 2.0)
    if base.kind == "cone" and beam <= 0.0:
        raise ConfigError(f"[{section}] beam_angle_rad must be > 0 for a cone, got {beam}")
    if base.kind == "line" and beam != 0.0:
        raise ConfigError(f"[{section}] beam_angle_rad must be 0 for a line sensor, got {beam}")
    return replace(base, max_range_m=max_range, max_error_m=max_error, half_angle_rad=beam / 2)


@dataclass(frozen=True)
class _Section:
    """How one TOML table maps to a field of :class:`ExperimentConfig`: its keys and values, and the field's
    value from its default and the keys a file gives."""

    keys: Callable[[Any], dict[str, Any]]
    build: Callable[[str, Any, dict[str, Any]], Any]


def _dataclass_keys(value: Any) -> dict[str, Any]:
    return {f.name: getattr(value, f.name) for f in fields(value)}


_TABLE = _Section(_dataclass_keys, lambda section, default, values: replace(default, **values))
_SENSOR = _Section(_sensor_table, _sensor_from_table)
_SECTIONS: dict[str, _Section] = {
    "scan": _TABLE,
    "sonar": _SENSOR,
    "ir": _SENSOR,
    "noise": _TABLE,
    "map": _TABLE,
    "fusion": _TABLE,
    "evaluation": _TABLE,
}

#: (section, key) -> (``thesis`` | ``ours``, why).
PROVENANCE: dict[tuple[str, str], tuple[str, str]] = {
    ("experiment", "arena"): ("thesis", "USARSim's yellow arena (ours is a NIST-style rebuild)"),
    ("experiment", "arena_seed"): ("ours", "seed of the arena's loose debris (the first, with arena_seeds > 1)"),
    ("experiment", "arena_seeds"): ("ours", "arenas of seeds arena_seed, arena_seed + 1, ...: each its own scans"),
    ("experiment", "positions"): ("thesis", "three positions (where they stand is ours)"),
    ("experiment", "sensors"): ("thesis", "sonar, IR, and both fused into one map"),
    ("experiment", "workers"): ("ours", "processes that run positions in parallel"),
    ("experiment", "move"): ("ours", "place the robot at each position, or drive it there by wheel commands"),
    ("experiment", "routes"): ("ours", "waypoints [x, y] from each position to the next (for move = drive)"),
    ("scan", "pan_min_rad"): ("thesis", "-90 degrees (3.3.1)"),
    ("scan", "pan_max_rad"): ("thesis", "+90 degrees (3.3.1)"),
    ("scan", "tilt_min_rad"): ("thesis", "-90 degrees (3.3.1)"),
    ("scan", "tilt_max_rad"): ("thesis", "+90 degrees (3.3.1)"),
    ("scan", "step_rad"): ("ours", "half the sonar beam (SPEC 6)"),
    ("scan", "settle_timeout_s"): ("ours", "longest wait for the PTZ at a stop"),
    ("sonar", "max_range_m"): ("thesis", "Table 10"),
    ("sonar", "max_error_m"): ("thesis", "Table 10, error at max range"),
    ("sonar", "beam_angle_rad"): ("thesis", "Table 10, full cone angle"),
    ("ir", "max_range_m"): ("thesis", "Table 10"),
    ("ir", "max_error_m"): ("thesis", "Table 10, error at max range"),
    ("ir", "beam_angle_rad"): ("thesis", "a single ray"),
    ("noise", "kind"): ("ours", "uniform within the error curve (SPEC 2)"),
    ("noise", "seed"): ("ours", "seed of the sensors' noise"),
    ("noise", "error_scale"): ("ours", "multiplies the error curve"),
    ("noise", "seeds"): ("ours", "noise draws per cell (position, sensor, method): the intervals are over them"),
    ("map", "resolution_m"): ("ours", "voxel edge (SPEC 4)"),
    ("map", "max_occupied"): ("ours", "Murphy's value; the thesis's is lost"),
    ("map", "margin_m"): ("ours", "maps cover the arena's bounds plus this"),
    ("fusion", "methods"): ("thesis", "dumb and Bayesian (log-odds is ours, after OctoMap)"),
    ("fusion", "bayes_prior"): ("thesis", "max_occupied as P of a point never seen"),
    ("fusion", "logodds_clamp_min"): ("ours", "OctoMap's default"),
    ("fusion", "logodds_clamp_max"): ("ours", "OctoMap's default"),
    ("fusion", "logodds_prior"): ("ours", "OctoMap's default"),
    ("fusion", "extra_variants"): ("ours", "also run Bayes with prior 0.5 and log-odds with the bounded model"),
    ("fusion", "extra_seeds"): ("ours", "noise seeds of the extra variants: the first of [noise] seeds (time budget)"),
    ("fusion", "sensor_model"): ("thesis", "the inverse sensor model of the thesis's runs: Murphy's (3.4.2)"),
    ("evaluation", "threshold"): (
        "ours",
        "occupied means P > threshold, free P <= threshold; unset: each map at "
        "its preset's export threshold (0.7 default and spread, else 0.5)",
    ),
    ("evaluation", "tolerance_voxels"): ("ours", "a voxel this close to a true surface is right"),
    ("evaluation", "heldout_every"): ("ours", "every k-th PTZ stop is left out of the maps and judges them"),
}


def toml_value(v: Any) -> str:
    """``v`` (a bool, string, number, or a list or tuple of them) as a TOML value (the experiment's and the
    sweep's configurations written out)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def default_toml(config: ExperimentConfig | None = None) -> str:
    """The configuration as a TOML file, every key marked ``# thesis`` or ``# ours`` with its reason."""
    c = config if config is not None else ExperimentConfig()
    lines = [
        "# rescuemap experiment configuration. Angles in radians, lengths in metres, times in seconds.",
        "# Each value is marked: 'thesis' (the thesis gives it) or 'ours' (a project default).",
    ]
    for section, table in c.to_dict().items():
        lines += ["", f"[{section}]"]
        # TOML has no null: an unset value is shown commented out, with the value most maps take.
        keys = {k: f"# {k} = 0.5" if v is None else f"{k} = {toml_value(v)}" for k, v in table.items()}
        width = max(len(line) for line in keys.values())
        for k, line in keys.items():
            src, why = PROVENANCE[(section, k)]
            lines.append(f"{line:<{width}}  # {src}: {why}")
    return "\n".join(lines) + "\n"


def _key_line(text: str, section: str, key: str | None, nth: int = 0, top: str = "experiment") -> int | None:
    """1-based line of ``key`` in ``[section]`` (or of the section header when ``key`` is None); ``nth`` picks
    one table of an array of tables (``[[section]]``); keys before the first header are in ``top``."""
    current, seen = top, -1
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if line.startswith("[") and line.endswith("]"):
            current = line.strip("[] ")
            seen += current == section
            if key is None and current == section and seen == nth:
                return n
        elif key is not None and current == section and max(seen, 0) == nth and line.split("=", 1)[0].strip() == key:
            return n
    return None


def toml_where(source: str, text: str, section: str, key: str | None, nth: int = 0, top: str = "experiment") -> str:
    """``source:line`` of ``key`` in ``[section]`` of the TOML ``text`` (:func:`_key_line`), or ``source`` alone
    when it is not found: where an error message points."""
    line = _key_line(text, section, key, nth, top)
    return f"{source}:{line}" if line else source


_where = toml_where


def toml_tables(text: str, source: str) -> dict[str, Any]:
    """The tables of the TOML ``text`` (the experiment's and the sweep's configurations).

    Raises:
        ConfigError: the text is not TOML; the message starts with ``source``.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML: {err}") from err


def read_toml_text(path: Path, what: str) -> str:
    """The text of the TOML file ``path``; ``what`` names what it holds in the message of an unreadable file
    (``the configuration``).

    Raises:
        ConfigError: the file cannot be read, or is not UTF-8 text (TOML is UTF-8); the message starts with
            ``path``.
    """
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not UTF-8 text (byte {err.start}: {err.reason}); TOML is UTF-8") from err
    except OSError as err:
        raise ConfigError(f"{path}: cannot read {what} ({err.strerror})") from err


def _coerce(section: str, key: str, value: Any, default: Any) -> Any:
    """``value`` in the type of ``default`` (ints are accepted for floats, lists become tuples; a default of
    None, an unset optional number, takes a number, or None from a results file's tables)."""
    if default is None:
        if value is None:
            return None
        default = 0.0
    if isinstance(default, (bool, str)):
        if type(value) is not type(default):
            raise ConfigError(f"[{section}] {key} must be a {type(default).__name__}, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"[{section}] {key} must be a number, got {value!r}")
        return float(value)
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"[{section}] {key} must be an integer, got {value!r}")
        return value
    if key == "routes":
        return _check_routes(value)
    if isinstance(default, tuple):
        if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
            raise ConfigError(f"[{section}] {key} must be a list of strings, got {value!r}")
        return tuple(value)
    return value  # pragma: no cover - every field has one of the types above


def parse_config(text: str, source: str = "<config>") -> ExperimentConfig:
    """The configuration in TOML ``text``; missing keys take their defaults. ``source`` names the file.

    Raises:
        ConfigError: the text is not TOML, or names an unknown section or key, or a value is wrong; the
            message starts with ``source`` and the line of the key.
    """
    return _from_tables(toml_tables(text, source), source, text)


def config_from_dict(tables: Mapping[str, Any], source: str = "<config>") -> ExperimentConfig:
    """The configuration in TOML-shaped ``tables`` (what :meth:`ExperimentConfig.to_dict` gives, as in
    ``results.json``); missing keys take their defaults.

    Raises:
        ConfigError: a table or a key is unknown or a value is wrong; the message starts with ``source``.
    """
    return _from_tables(tables, source, "")


def _from_tables(data: Mapping[str, Any], source: str, text: str) -> ExperimentConfig:
    base = ExperimentConfig()
    top: dict[str, Any] = {}
    for section, table in data.items():
        if section not in ("experiment", *_SECTIONS):
            known = ", ".join(f"[{s}]" for s in ("experiment", *_SECTIONS))
            raise ConfigError(f"{_where(source, text, section, None)}: unknown section [{section}]; known: {known}")
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: [{section}] must be a table, got {table!r}")
        if section == "experiment":
            defaults = {f.name: getattr(base, f.name) for f in fields(base) if f.name not in _SECTIONS}
        else:
            defaults = _SECTIONS[section].keys(getattr(base, section))
        values: dict[str, Any] = {}
        for key, value in table.items():
            where = _where(source, text, section, key)
            if key not in defaults:
                known = ", ".join(sorted(defaults))
                raise ConfigError(f"{where}: unknown key {key!r} in [{section}]; known: {known}")
            try:
                values[key] = _coerce(section, key, value, defaults[key])
            except ConfigError as err:
                raise ConfigError(f"{where}: {err}") from err
        if section == "experiment":
            top.update(values)
            continue
        try:
            top[section] = _SECTIONS[section].build(section, getattr(base, section), values)
        except ConfigError as err:
            key = next((k for k in values if k in str(err) or k.replace("_", ".", 1) in str(err)), None)
            msg = str(err) if str(err).startswith("[") else f"[{section}] {err}"
            raise ConfigError(f"{_where(source, text, section, key)}: {msg}") from err
    top.setdefault("routes", None)  # not given: the arena's (the defaults' are the default arena's)
    try:
        return replace(base, **top)
    except ConfigError as err:
        key = next((k for k in top if k in str(err)), None)
        section = "experiment" if key is None or key not in _SECTIONS else key
        raise ConfigError(f"{_where(source, text, section, key)}: {err}") from err


def load_config(path: str | Path) -> ExperimentConfig:
    """The configuration in the TOML file ``path``.

    Raises:
        ConfigError: the file cannot be read, or :func:`parse_config` refuses its text.
    """
    p = Path(path)
    return parse_config(read_toml_text(p, "the configuration"), str(p))
