"""The embedded proof in figures: worst-case instructions per reading, data memory, minimum clock, real parts.

The worst case of the sonar is its largest cone: a valid reading just below the max range
(A = R - 2^-16 m, so that Region I is kept and the cone reaches A + E(A) + res/2; a reading of exactly R is a
no-return, whose cone stops at R). It is run from several orientations (the count of voxels is nearly the
same; the count of columns and of tested voxels is not) and into two store states: **empty** (every voxel is
inserted, a column created for each of its columns) and **repeat** (the same reading again: every voxel is
found and updated); the largest is the worst case. The IR's worst case is its longest line, along a diagonal
of the grid. A PTZ raster stop (``both``) reads both sensors: the sum of the two. Every run stands the robot at
the origin on the floor (base_link at z = 0): the kernel's default key box holds every beam from there, at any
pan and tilt.

A robot that has mapped for a while reads into a store that holds its map. :func:`populated_worst_case` builds
one with the kernel itself: the thesis's raster (the PTZ's full range, a stop every half beam: 72 x 72 stops)
of the box room (:class:`~rescuemap.arenas.synthetic.BoxRoom`, noise seed 0), the sonar then the IR at every
stop, from the robot at :data:`POPULATED_BASE` (the benchmarks' scan), then runs the largest cone from that
sensor position in every orientation of :data:`SWEEP` into a copy of that store: the costliest is the
populated worst case.

The minimum clock of the emulated CPU is instructions x rate (one cycle per instruction, the thesis's
assumption). Real parts execute one of our memory-to-memory instructions in several of their own cycles: the
table :data:`PARTS` states cycles per instruction *class* (assumptions, to the order of magnitude), applied to
the measured mix of instructions.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from rescuemap.checks import check_choice, check_positive
from rescuemap.embedded.kernel import (
    WORDS_PER_POINT,
    DeconvolvingMapper,
    EmbeddedMapper,
    KernelConfig,
    kernel_deconvolution,
    kernel_model,
)
from rescuemap.embedded.machine import RunStats
from rescuemap.errors import ConfigError
from rescuemap.mapping.deconvolve import Deconvolution
from rescuemap.mapping.models import ModelLike, Murphy, Spread, model_from_dict

__all__ = [
    "CATEGORIES",
    "ORIENTATIONS",
    "PARTS",
    "PHASES",
    "POPULATED_BASE",
    "SWEEP",
    "Part",
    "PopulatedStore",
    "WorstCase",
    "deconvolution_worst_case",
    "finest_fitting_resolution",
    "instruction_class",
    "populated_deconvolution_worst_case",
    "populated_plane_cone_worst_case",
    "populated_store",
    "populated_worst_case",
    "worst_case",
]

#: Cost categories: the prefix of the kernel's function names -> the name in the report.
CATEGORIES = {
    "xf": "transform",
    "rd": "setup",
    "cone": "cone",
    "line": "line",
    "srch": "search",
    "upd": "update",
    "sonar": "setup",
    "ir": "setup",
    "dv": "deconvolution",
    "pc": "plane cone",
}

#: The phases of a reading (the issue's split): the kernel's functions by what they do. Every other function of
#: a sonar reading is setup (the entry point, the transform, the reading's bands); the line is one phase.
PHASES = {
    "cone_model": "P",
    "cone_region1": "P",
    "cone_region2": "P",
    "cone_region2_flat": "P",
    "upd_insert": "insert",
    "upd_column": "insert",
    "upd_last": "insert",
    "upd_put": "fusion",
    "upd_existing": "fusion",
    "upd_bayes": "fusion",
    "upd_bayes_prior": "fusion",
    # the plane cone (deconvolve.asm): its P, its carve test, its per-echo set-up; the rest of pc_ is its walk
    "pc_region1": "P",
    "pc_region2": "P",
    "pc_carve": "carve",
    "pc_carve_one": "carve",
    "dv_pcone": "deconvolution",
    "pc_plane": "deconvolution",
    "pc_cb_step": "deconvolution",
    "pc_cb_one": "deconvolution",
    "pc_echo_cone": "setup",
}


def _phase(function: str) -> str:
    if function in PHASES:
        return PHASES[function]
    prefix = function.split("_")[0]
    return {"cone": "cone enumeration", "pc": "cone enumeration", "line": "line", "srch": "search",
            "dv": "deconvolution"}.get(prefix, "setup")  # fmt: skip


#: Orientations of the worst-case runs: name -> (yaw, tilt) radians, pan 0, the robot level at the origin.
#: Negative tilt looks up; the PTZ's tilt limits are +-pi/2.
ORIENTATIONS: dict[str, tuple[float, float]] = {
    "along x": (0.0, 0.0),
    "diagonal xy": (math.pi / 4, 0.0),
    "diagonal xyz": (math.pi / 4, -0.6155),
    "tilted 45 deg": (0.0, -math.pi / 4),
    "tilted 60 deg": (0.3, -math.pi / 3),
    "near vertical": (0.3, -1.56),
    # the axis beta from the vertical: one side of the cone's surface is vertical, the hardest for the columns
    "critical": (0.0, -(math.pi / 2 - 0.04365)),
    "straight up": (0.0, -math.pi / 2),
    "straight down": (0.0, math.pi / 2),
}

#: The sweep of the populated worst case: the orientations above, and every 45 degrees of yaw at tilts from
#: -85 degrees (looking up) to 85 (looking down), 15 degrees apart. Name -> (yaw, tilt) radians, pan 0.
SWEEP: dict[str, tuple[float, float]] = ORIENTATIONS | {
    f"yaw {yaw} deg, tilt {tilt} deg": (math.radians(yaw), math.radians(tilt))
    for yaw in range(0, 360, 45)
    for tilt in (-85, -70, -55, -40, -25, -10, 0, 10, 25, 40, 55, 70, 85)
}
#: The robot of the populated store's raster: x, y (m) and yaw (rad) on the floor of the box room.
POPULATED_BASE = (0.8, 1.5, 0.0)

_CLASSES = {
    "mul": ("mul", "mulq"),
    "div": ("div", "rem", "divq"),
    "sqrt": ("sqrt", "sqrtq", "hyp"),
    "trig": ("sin", "cos", "tan", "atan", "atan2"),
}


def instruction_class(mnemonic: str) -> str:
    """``simple``, ``mul``, ``div``, ``sqrt`` or ``trig``: the classes real parts are costed by."""
    for cls, names in _CLASSES.items():
        if mnemonic in names:
            return cls
    return "simple"


@dataclass(frozen=True)
class Part:
    """A real microcontroller and the cycles it needs for one of our instructions, by class (assumptions).

    ``ram_bytes`` is the on-chip RAM of a typical part (ATmega328: 2 KB, SAMD21: 32 KB, STM32F407: 192 KB).
    ``simple`` covers moves, additions, comparisons, calls and the memory instructions: our operands live
    in memory, so each is loads, the operation and a store.
    """

    name: str
    clock_hz: float
    ram_bytes: int
    cycles: dict[str, float]
    note: str

    def cycles_for(self, by_mnemonic: dict[str, int]) -> float:
        """Cycles this part needs for a measured mix of instructions."""
        return sum(n * self.cycles[instruction_class(m)] for m, n in by_mnemonic.items())


#: The parts of the issue, with cycles per instruction class (assumptions to the order of magnitude).
PARTS: tuple[Part, ...] = (
    Part(
        "8-bit AVR (ATmega328) @ 16 MHz",
        16e6,
        2 * 1024,
        {"simple": 20.0, "mul": 120.0, "div": 600.0, "sqrt": 800.0, "trig": 1500.0},
        "32-bit words as 4 bytes from SRAM (2-cycle loads), 8x8 multiplier, software 64/32 division, "
        "square root and CORDIC",
    ),
    Part(
        "Cortex-M0 @ 48 MHz",
        48e6,
        32 * 1024,
        {"simple": 5.0, "mul": 20.0, "div": 150.0, "sqrt": 200.0, "trig": 300.0},
        "load/store around each operation, 32x32->32 multiplier (no 64-bit product), no divider",
    ),
    Part(
        "Cortex-M4 @ 168 MHz",
        168e6,
        192 * 1024,
        {"simple": 4.0, "mul": 6.0, "div": 40.0, "sqrt": 60.0, "trig": 100.0},
        "load/store around each operation, SMULL for the 64-bit product, SDIV plus a correction step for "
        "64/32 division, integer square root and CORDIC in software (no FPU use)",
    ),
)


@dataclass(frozen=True)
class WorstCase:
    """The worst-case reading of one sensor at one resolution and rate.

    Attributes:
        sensor: ``sonar``, ``ir`` or ``both`` (one PTZ raster stop: sonar then IR).
        resolution_m, rate_hz: the grid and the readings per second.
        instructions_per_reading: instructions (= cycles) of the worst case.
        by_category: those instructions by cost category (:data:`CATEGORIES`).
        by_phase: by phase (:data:`PHASES`): cone enumeration (or line), P, search, insert, fusion, setup.
        by_class: by instruction class (:func:`instruction_class`).
        points: voxels the reading stored.
        data_words: data memory in use after the reading: peripherals, variables, constants, the store's
            sentinels and ``words_per_point`` for each point (the store's unused capacity excluded).
        words_per_point: data words per store slot (key, P, next, previous): each point, and each column's
            sentinel; the column hash table (2 words an entry) counts in ``data_words`` at its allocated size.
        min_clock_hz: instructions_per_reading x rate_hz.
        case: which orientation and store state gave the worst case.
        parts: part name -> the fraction of that part's time the readings would take (<= 1 keeps up).
        bounded: whether the kernel ran the bounded form of the model (``bounded`` or ``spread``; else the
            book's).
        model: the model the kernel ran: ``murphy``, ``bounded`` or ``spread``.
        free_falloff: the spread model's ``free_falloff`` (None for the other two), written whatever its value, so
            that a record does not depend on the default of the day (``Spread()``'s changed in session 8).
        sensor_model: that model's table, every parameter (:meth:`~rescuemap.mapping.models.SensorModel.to_dict`;
            :func:`~rescuemap.mapping.models.model_from_dict` reads it back); None in a record written before
            records carried it.

    :meth:`from_dict` reads a record back. A record without ``free_falloff`` was written before session 8, when
    the kernel's spread model always had Region II's angular fall-off: it reads as ``True`` for ``spread`` (None
    for the other models).
    """

    sensor: str
    resolution_m: float
    rate_hz: float
    instructions_per_reading: int
    by_category: dict[str, int]
    by_phase: dict[str, int]
    by_class: dict[str, int]
    points: int
    data_words: int
    words_per_point: float
    min_clock_hz: float
    case: str
    parts: dict[str, float]
    bounded: bool = False
    model: str = "murphy"
    store_points: int = 0
    store_columns: int = 0
    free_falloff: bool | None = None
    sensor_model: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready record (``store_points`` and ``store_columns``: what the store held before the reading;
        0 for the empty-store worst case)."""
        return {
            "sensor": self.sensor,
            "resolution_m": self.resolution_m,
            "rate_hz": self.rate_hz,
            "instructions_per_reading": self.instructions_per_reading,
            "by_category": self.by_category,
            "by_phase": self.by_phase,
            "by_class": self.by_class,
            "points": self.points,
            "data_words": self.data_words,
            "words_per_point": self.words_per_point,
            "min_clock_hz": self.min_clock_hz,
            "case": self.case,
            "parts_load": self.parts,
            "parts_ram_fits": {p.name: self.data_words * 4 <= p.ram_bytes for p in PARTS},
            "bounded": self.bounded,
            "model": self.model,
            "free_falloff": self.free_falloff,
            "sensor_model": self.sensor_model,
            "store_points": self.store_points,
            "store_columns": self.store_columns,
        }

    @classmethod
    def from_dict(cls, record: Mapping[str, Any]) -> WorstCase:
        """The worst case of a record :meth:`to_dict` wrote (class doc: a record without ``free_falloff``).

        Raises:
            ConfigError: ``record`` is not such a table (a key missing or of another type, named), or its
                ``sensor_model`` is not a model table, or disagrees with its ``model`` or ``free_falloff``.
        """
        if not isinstance(record, Mapping):
            raise ConfigError(f"a worst-case record must be a table, got {type(record).__name__}")
        missing = [k for k in _RECORD_KEYS if k not in record]
        if missing:
            raise ConfigError(f"worst-case record lacks {', '.join(missing)}")
        model = str(record.get("model", "bounded" if record.get("bounded") else "murphy"))
        free_falloff = record.get("free_falloff", True if model == "spread" else None)
        table = record.get("sensor_model")
        if table is not None:
            chosen = model_from_dict(table)
            own = chosen.free_falloff if isinstance(chosen, Spread) else None
            if chosen.name != model or own != free_falloff:
                raise ConfigError(
                    f"worst-case record: sensor_model {table!r} is not its model {model!r} with free_falloff "
                    f"{free_falloff!r}"
                )
        try:
            return cls(
                sensor=str(record["sensor"]),
                resolution_m=float(record["resolution_m"]),
                rate_hz=float(record["rate_hz"]),
                instructions_per_reading=int(record["instructions_per_reading"]),
                by_category=dict(record["by_category"]),
                by_phase=dict(record["by_phase"]),
                by_class=dict(record["by_class"]),
                points=int(record["points"]),
                data_words=int(record["data_words"]),
                words_per_point=float(record["words_per_point"]),
                min_clock_hz=float(record["min_clock_hz"]),
                case=str(record["case"]),
                parts=dict(record["parts_load"]),
                bounded=bool(record.get("bounded", model != "murphy")),
                model=model,
                store_points=int(record.get("store_points", 0)),
                store_columns=int(record.get("store_columns", 0)),
                free_falloff=None if free_falloff is None else bool(free_falloff),
                sensor_model=None if table is None else dict(table),
            )
        except (TypeError, ValueError) as err:
            raise ConfigError(f"worst-case record: a value is of the wrong type ({err})") from err


#: The keys a record must hold (:meth:`WorstCase.to_dict`); the model's and the store's came later, and a
#: record without them reads with what the kernel ran before them.
_RECORD_KEYS = ("sensor", "resolution_m", "rate_hz", "instructions_per_reading", "by_category", "by_phase",
                "by_class", "points", "data_words", "words_per_point", "min_clock_hz", "case",
                "parts_load")  # fmt: skip


@dataclass(frozen=True)
class _Run:
    stats: RunStats
    points: int
    data_words: int
    case: str


def _tally(counts: dict[str, int], group: Callable[[str], str]) -> dict[str, int]:
    """``counts`` summed by ``group`` of each key (a function's category or phase, a mnemonic's class)."""
    out: dict[str, int] = {}
    for name, n in counts.items():
        g = group(name)
        out[g] = out.get(g, 0) + n
    return out


def _categories(stats: RunStats) -> dict[str, int]:
    return _tally(stats.exclusive, lambda fn: CATEGORIES.get(fn.split("_")[0], "other"))


def _phases(stats: RunStats) -> dict[str, int]:
    return _tally(stats.exclusive, _phase)


def _classes(stats: RunStats) -> dict[str, int]:
    return _tally(stats.by_mnemonic, instruction_class)


def _merge(a: RunStats, b: RunStats) -> RunStats:
    def add(x: dict[str, int], y: dict[str, int]) -> dict[str, int]:
        # Keys in order of first appearance (a set's order follows the hash seed: the JSON would change run to run).
        return {k: x.get(k, 0) + y.get(k, 0) for k in dict.fromkeys([*x, *y])}

    return RunStats(
        a.cycles + b.cycles,
        add(a.exclusive, b.exclusive),
        add(a.inclusive, b.inclusive),
        add(a.by_mnemonic, b.by_mnemonic),
        add(a.by_kind, b.by_kind),
        add(a.calls, b.calls),
    )


def _runs(config: KernelConfig, sensor: Literal["sonar", "ir"]) -> list[_Run]:
    """Every orientation of :data:`ORIENTATIONS`, empty store then repeat; a beam that leaves the key box is
    an error (the default box holds them all), never a skipped case."""
    program = config.program()
    spec = config.spec(sensor)
    distance = spec.max_range_m - 2.0**-16
    runs: list[_Run] = []
    for name, (yaw, tilt) in ORIENTATIONS.items():
        em = EmbeddedMapper(config, program=program)
        pose = ((0.0, 0.0, 0.0), (0.0, 0.0, yaw), 0.0, tilt)
        first = em.reading(sensor, distance, *pose)
        runs.append(_Run(first, em.size, em.words_in_use(), f"{name}, empty store"))
        again = em.reading(sensor, distance, *pose)
        runs.append(_Run(again, em.size, em.words_in_use(), f"{name}, repeat reading"))
    return runs


def worst_case(
    resolution_m: float,
    rates_hz: tuple[float, ...] = (5.0,),
    sensors: tuple[str, ...] = ("sonar", "ir", "both"),
    *,
    model: ModelLike = "murphy",
) -> list[WorstCase]:
    """Worst-case figures, one record per sensor x rate, at ``resolution_m``, measured on the machine running
    ``model`` (a name, ``default`` included, or a model :func:`~rescuemap.embedded.kernel.kernel_model` accepts).

    Raises:
        ConfigError: a rate is not a finite number > 0, a sensor is not ``sonar``, ``ir`` or ``both``,
            ``resolution_m`` is outside the kernel's range (:class:`~rescuemap.embedded.kernel.KernelConfig`),
            or the kernel does not run ``model``.
        MachineError: a worst-case beam leaves the default key box (never a skipped case) or the machine faults.
    """
    check_positive("resolution_m", resolution_m)  # before it divides; KernelConfig checks its range
    chosen = kernel_model(model)
    for r in rates_hz:
        check_positive("rate_hz", r)
    for name in sensors:
        check_choice("sensor", name, ("sonar", "ir", "both"))
    longest = 5.1 / resolution_m
    capacity = int(math.pi * (longest * 0.0437) ** 2 * longest / 3 * 1.2) + 4096
    config = KernelConfig.for_model(chosen, resolution_m=resolution_m, capacity=capacity)
    worst: dict[str, _Run] = {}
    for sensor in ("sonar", "ir"):
        if sensor in sensors or "both" in sensors:
            runs = _runs(config, sensor)
            worst[sensor] = max(runs, key=lambda r: r.stats.cycles)
    if "both" in sensors:
        s, i = worst["sonar"], worst["ir"]
        worst["both"] = _Run(
            _merge(s.stats, i.stats),
            s.points + i.points,
            # the IR's points and their columns' sentinels, at most one a point (the table is the sonar's)
            s.data_words + WORDS_PER_POINT * 2 * i.points,
            f"sonar {s.case} + ir {i.case}",
        )
    return [_record(sensor, worst[sensor], rate, config) for sensor in sensors for rate in rates_hz]


def _record(sensor: str, run: _Run, rate: float, config: KernelConfig, store: tuple[int, int] = (0, 0)) -> WorstCase:
    load = {p.name: p.cycles_for(run.stats.by_mnemonic) * rate / p.clock_hz for p in PARTS}
    return WorstCase(
        sensor=sensor,
        resolution_m=config.resolution_m,
        rate_hz=rate,
        instructions_per_reading=run.stats.cycles,
        by_category=_categories(run.stats),
        by_phase=_phases(run.stats),
        by_class=_classes(run.stats),
        points=run.points,
        data_words=run.data_words,
        words_per_point=WORDS_PER_POINT,
        min_clock_hz=float(run.stats.cycles * rate),
        case=run.case,
        parts=load,
        bounded=config.bounded,
        model=config.model.name,
        store_points=store[0],
        store_columns=store[1],
        free_falloff=config.free_falloff if config.footprint_m is not None else None,
        sensor_model=config.model.to_dict(),
    )


@dataclass(frozen=True)
class PopulatedStore:
    """The kernel's store after the thesis's raster of the box room (:func:`populated_store`).

    Attributes:
        config: the kernel's configuration (its capacity and column table sized for the map and one cone).
        mapper: the kernel with the map in its store; :meth:`snapshot` is its data memory then.
        snapshot: a copy of the machine's data memory after the raster.
        stops: raster stops read (each: sonar, then IR).
        instructions: instructions the raster took (both sensors, every stop).
        costliest_stop: the most instructions one reading of the raster took.
    """

    config: KernelConfig
    mapper: EmbeddedMapper
    snapshot: NDArray[np.int64]
    stops: int
    instructions: int
    costliest_stop: int

    def restore(self) -> None:
        """Put the store back as the raster left it."""
        np.copyto(self.mapper.machine.memory, self.snapshot)


_POPULATED: dict[KernelConfig, PopulatedStore] = {}


def _populated_config(resolution_m: float, model: Murphy | Spread) -> KernelConfig:
    from rescuemap.arenas.synthetic import BoxRoom  # the arenas load scipy: only for the populated store

    room = BoxRoom()
    sx, sy, sz = room.size_m
    voxels = sx * sy * sz / resolution_m**3
    cone = int(math.pi * (5.1 / resolution_m * 0.0437) ** 2 * 5.1 / resolution_m / 3 * 1.2) + 4096
    # the raster stores about 62 % of the room's voxels (1.12 M of 1.8 M at 0.02 m); columns: the room's floor
    # plan with a margin, and a horizontal cone's (250 x 22 at 0.02 m), the table at most half full
    columns = (sx / resolution_m + 20) * (sy / resolution_m + 20) + 8000 * (0.02 / resolution_m) ** 2
    return KernelConfig.for_model(
        model,
        resolution_m=resolution_m,
        capacity=int(0.8 * voxels) + cone,
        columns=1 << math.ceil(math.log2(2 * columns)),
    )


def populated_store(resolution_m: float, *, model: ModelLike = "murphy") -> PopulatedStore:
    """The store of a robot that has mapped its room: the thesis's raster of the box room built by the kernel
    running ``model`` (cached per resolution and model in this process; :meth:`PopulatedStore.restore` puts
    it back after a reading).

    Raises:
        ConfigError: as :func:`worst_case`.
        MachineError: the map does not fit the store sized for it, or the machine faults.
    """
    from rescuemap.arenas.synthetic import BoxRoom, raster_angles, raster_poses

    check_positive("resolution_m", resolution_m)
    config = _populated_config(resolution_m, kernel_model(model))
    cached = _POPULATED.get(config)
    if cached is not None:
        cached.restore()
        return cached
    em = EmbeddedMapper(config)
    x, y, yaw = POPULATED_BASE
    step = config.sonar.half_angle_rad
    angles = raster_angles(step, config.ptz)
    room, rng = BoxRoom(), np.random.default_rng(0)
    readings = {
        sensor: room.read(config.spec(sensor), raster_poses(config.spec(sensor), POPULATED_BASE, step, config.ptz), rng)
        for sensor in ("sonar", "ir")
    }
    total = costliest = 0
    for n, (pan, tilt) in enumerate(angles):
        for sensor in ("sonar", "ir"):
            reading = float(readings[sensor][n])
            stats = em.reading(sensor, reading, (x, y, 0.0), (0.0, 0.0, yaw), float(pan), float(tilt))
            total += stats.cycles
            costliest = max(costliest, stats.cycles)
    store = PopulatedStore(config, em, em.machine.memory.copy(), len(angles), total, costliest)
    _POPULATED[config] = store
    return store


def populated_worst_case(
    resolution_m: float = 0.02, rates_hz: tuple[float, ...] = (5.0,), *, model: ModelLike = "murphy"
) -> list[WorstCase]:
    """The sonar's worst case into a populated store, one record per rate: the largest cone (A = R - 2^-16),
    from the raster's own sensor position (pan 0), in every orientation of :data:`SWEEP`, each into the store
    of :func:`populated_store`; the costliest one.

    Raises:
        ConfigError: a rate is not a finite number > 0, or as :func:`populated_store`.
        MachineError: as :func:`populated_store`.
    """
    for r in rates_hz:
        check_positive("rate_hz", r)
    store = populated_store(resolution_m, model=model)
    em, config = store.mapper, store.config
    held = (em.size, em.columns)
    x, y, _ = POPULATED_BASE
    distance = config.sonar.max_range_m - 2.0**-16
    worst: _Run | None = None
    for name, (yaw, tilt) in SWEEP.items():
        stats = em.reading("sonar", distance, (x, y, 0.0), (0.0, 0.0, yaw), 0.0, tilt)
        if worst is None or stats.cycles > worst.stats.cycles:
            case = f"{name}, into the box room's raster map ({held[0]:,} points, {held[1]:,} columns)"
            worst = _Run(stats, em.size, em.words_in_use(), case)
        store.restore()
    assert worst is not None  # SWEEP is not empty
    return [_record("sonar", worst, rate, config, held) for rate in rates_hz]


def finest_fitting_resolution(
    budget_hz: float, rate_hz: float, candidates_m: tuple[float, ...], *, model: ModelLike = "murphy"
) -> tuple[float, WorstCase] | None:
    """The finest of ``candidates_m`` whose measured worst-case sonar reading of ``model`` fits ``budget_hz``
    at ``rate_hz``.

    Candidates are tried finest first; returns (resolution, its worst case), or None if none fits.

    Raises:
        ConfigError: ``rate_hz`` is not a finite number > 0, a candidate is outside the kernel's range, or the
            kernel does not run ``model``.
        MachineError: as for :func:`worst_case`.
    """
    for res in sorted(candidates_m):
        case = worst_case(res, (rate_hz,), ("sonar",), model=model)[0]
        if case.min_clock_hz <= budget_hz:
            return res, case
    return None


#: The deconvolution's worst case: a plane facing the centre stop's axis at this share of the max range (every
#: sub-direction of the cone within the echo band, the most rings, the longest lines short of a no-return).
DECONV_RANGE_SHARE = 0.98


def _costliest_plane(
    config: KernelConfig,
    runs: list[tuple[str, float, float, bool]],
    mapper: Callable[[], DeconvolvingMapper],
    store: str,
    *,
    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> _Run:
    """The costliest of ``runs`` (name, the robot's yaw, tilt, pitched: the robot pitched by the tilt and the PTZ
    level), tried in their order: a 5 x 5 raster of a plane facing the centre axis at :data:`DECONV_RANGE_SHARE` of
    the max range, from the robot at ``xyz_m``, pushed into the store of ``mapper()`` (called once a run) and its
    centre stop deconvolved; ``store`` ends the case's text."""
    from rescuemap.embedded.crosscheck import plane_raster

    plane_cone = config.deconvolve_form == "plane_cone"
    distance = DECONV_RANGE_SHARE * config.sonar.max_range_m
    worst: _Run | None = None
    for name, yaw, tilt, pitched in runs:
        raster = plane_raster(
            config, yaw=yaw, tilt=0.0 if pitched else tilt, pitch=tilt if pitched else 0.0, width=5,
            distance_m=distance, xyz_m=xyz_m,
        )  # fmt: skip
        em = mapper()
        centre = len(raster.stops) // 2
        stats = None
        for k, (pan, t) in enumerate(raster.stops):
            pushed = em.push(float(raster.readings_m[k]), raster.xyz_m, raster.rpy_rad, float(pan), float(t))
            if k == centre:
                stats = pushed
        assert stats is not None
        before = em.size
        run = _merge(stats, em.deconvolve(centre))
        if worst is None or run.cycles > worst.stats.cycles:
            if plane_cone:
                fused = "its plane cone" if em.plane().fitted else "no fitted plane: its cone"
                what = f"{fused}, {em.size - before:,} voxels"
            else:
                what = f"{len(em.rays()[1])} virtual rays"
            robot = ", the robot pitched, the PTZ level" if pitched else ""
            case = f"{name}{robot}, a plane facing it at {distance:g} m ({what}), {store}"
            worst = _Run(run, em.size, em.words_in_use(), case)
    assert worst is not None  # every caller's runs hold ORIENTATIONS
    return worst


def deconvolution_worst_case(
    resolution_m: float = 0.02,
    rates_hz: tuple[float, ...] = (5.0,),
    *,
    model: ModelLike = "murphy",
    settings: Deconvolution | None = None,
) -> list[WorstCase]:
    """The deconvolved sonar's worst case, one record per rate: in every orientation of :data:`ORIENTATIONS` (the
    robot level at the origin), a 5 x 5 raster of stops a half angle apart around it reads a plane facing the
    centre axis at :data:`DECONV_RANGE_SHARE` of the max range, pushed into the ring buffer; the centre stop's push
    and deconvolution (its plane, then the form's fusion into a store that holds the raster's no-return cones only:
    none here) are one reading. The costliest.

    The form is ``settings.form``: ``rays`` (sensor ``sonar deconvolved``: every virtual ray fused as a line) or
    ``plane_cone`` (sensor ``sonar plane cone``: one reading over the cone's voxels). Near the PTZ's poles (near
    vertical, critical, straight up or down) a level robot's raster has no spread of offsets to fit a plane, and the
    plane cone's echo falls back to its cone; so the plane cone's form also runs each orientation with the robot
    pitched by the tilt and the PTZ level (the same axis), where every raster fits: the costliest of both.

    ``settings``: the deconvolution's (``Deconvolution()`` if None; :func:`~rescuemap.embedded.kernel.
    kernel_deconvolution`).

    Raises:
        ConfigError: as :func:`worst_case`; ``settings`` fits an offset.
        MachineError: the machine faults.
    """
    check_positive("resolution_m", resolution_m)
    for r in rates_hz:
        check_positive("rate_hz", r)
    chosen = kernel_model(model)
    dc = kernel_deconvolution(settings)
    longest = 5.1 / resolution_m
    # every ray of the cone a line of up to 3 L voxels; the cone's own voxels bound them all (their union)
    capacity = int(math.pi * (longest * 0.0437) ** 2 * longest / 3 * 1.2) + 4096
    config = KernelConfig.for_model(chosen, resolution_m=resolution_m, capacity=capacity, deconvolve=dc)
    plane_cone = config.deconvolve_form == "plane_cone"
    program = config.program()
    runs = [(name, yaw, tilt, False) for name, (yaw, tilt) in ORIENTATIONS.items()]
    if plane_cone:
        runs += [(name, yaw, tilt, True) for name, (yaw, tilt) in ORIENTATIONS.items()]
    worst = _costliest_plane(config, runs, lambda: DeconvolvingMapper(config, program=program), "empty store")
    sensor = "sonar plane cone" if plane_cone else "sonar deconvolved"
    return [_record(sensor, worst, rate, config) for rate in rates_hz]


def populated_deconvolution_worst_case(
    resolution_m: float = 0.02,
    rates_hz: tuple[float, ...] = (5.0,),
    *,
    model: ModelLike = "murphy",
    settings: Deconvolution | None = None,
) -> list[WorstCase]:
    """The deconvolved sonar's worst case into a populated store, one record per rate, in the form of
    ``settings.form`` (sensor ``sonar deconvolved``, the virtual rays, or ``sonar plane cone``): the store of
    :func:`populated_store`'s raster (the box room mapped by the kernel, here the kernel with the deconvolution, the
    same map), then, from the raster's robot position, each run of :func:`deconvolution_worst_case` (every
    orientation of :data:`ORIENTATIONS`, the robot level, and for the plane cone pitched too, a 5 x 5 raster of a
    plane facing the centre axis at :data:`DECONV_RANGE_SHARE` of the max range) pushed and its centre stop
    deconvolved into a copy of that store; the costliest (push and deconvolution of the centre stop).

    ``settings``: the deconvolution's (``THIN_BAND``'s if None).

    Raises:
        ConfigError: as :func:`deconvolution_worst_case`.
        MachineError: as :func:`populated_store`.
    """
    from dataclasses import replace

    from rescuemap.arenas.synthetic import BoxRoom, raster_angles, raster_poses
    from rescuemap.mapping.deconvolve import THIN_BAND

    check_positive("resolution_m", resolution_m)
    for r in rates_hz:
        check_positive("rate_hz", r)
    dc = kernel_deconvolution(THIN_BAND if settings is None else settings)
    plane_cone = dc.form == "plane_cone"
    config = replace(_populated_config(resolution_m, kernel_model(model)), deconvolve=dc)
    em = DeconvolvingMapper(config)
    x, y, yaw0 = POPULATED_BASE
    step = config.sonar.half_angle_rad
    room, rng = BoxRoom(), np.random.default_rng(0)
    readings = {
        sensor: room.read(config.spec(sensor), raster_poses(config.spec(sensor), POPULATED_BASE, step, config.ptz), rng)
        for sensor in ("sonar", "ir")
    }
    for n, (pan, tilt) in enumerate(raster_angles(step, config.ptz)):
        for sensor in ("sonar", "ir"):
            em.reading(sensor, float(readings[sensor][n]), (x, y, 0.0), (0.0, 0.0, yaw0), float(pan), float(tilt))
    snapshot = em.machine.memory.copy()
    held = (em.size, em.columns)

    def restored() -> DeconvolvingMapper:
        # each run reads into the map as the raster left it, its ring buffer empty
        np.copyto(em.machine.memory, snapshot)
        em.pushed = 0
        return em

    runs = [
        (name, yaw0 + yaw, tilt, pitched)
        for name, (yaw, tilt) in ORIENTATIONS.items()
        for pitched in ((False, True) if plane_cone else (False,))
    ]
    store = f"into the box room's raster map ({held[0]:,} points, {held[1]:,} columns)"
    worst = _costliest_plane(config, runs, restored, store, xyz_m=(x, y, 0.0))
    np.copyto(em.machine.memory, snapshot)
    sensor = "sonar plane cone" if plane_cone else "sonar deconvolved"
    return [_record(sensor, worst, rate, config, held) for rate in rates_hz]


def populated_plane_cone_worst_case(
    resolution_m: float = 0.02,
    rates_hz: tuple[float, ...] = (5.0,),
    *,
    model: ModelLike = "murphy",
    settings: Deconvolution | None = None,
) -> list[WorstCase]:
    """:func:`populated_deconvolution_worst_case` with the form taken as ``plane_cone`` (``THIN_BAND``'s settings
    if None).

    Raises:
        ConfigError: as :func:`deconvolution_worst_case`.
        MachineError: as :func:`populated_store`.
    """
    from dataclasses import replace

    from rescuemap.mapping.deconvolve import THIN_BAND

    chosen = replace(THIN_BAND if settings is None else settings, form="plane_cone")
    return populated_deconvolution_worst_case(resolution_m, rates_hz, model=model, settings=chosen)
