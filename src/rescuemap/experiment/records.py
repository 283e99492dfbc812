"""The experiment's records, from a run to the report: frozen dataclasses, written as the JSON objects of
``runs/RUN.json``, ``scans/position_N.json`` and ``results.json`` (format ``rescuemap-experiment``, version 4:
versions 1, before the honest metrics and the seeds, 2, before the metrics against each sensor's own mask, and
3, before each map was judged at its preset's threshold against masks of its own stops, are not read).

The JSON is flat, as the report's tables read it: a run's record holds its test map's figures under their own
names (``f1``), its reference map's under the same names prefixed (``reference_f1``), and the thesis's statistics
of the pair (``abs_error_mean``). The records name their keys once (:mod:`rescuemap.experiment.keyed`), so that
``Results.from_dict(results.to_dict()) == results`` and the keys are those the files have always had::

    RunRecord     name arena_seed seed position sensor method variant sensor_model ir_angular_term
                  threshold_operator threshold reference_error_model fusion
                  reference_<MapRecord keys>  <MapRecord keys>  <ThesisStats keys>  kl_to_reference
                  [abs_error_mean_by_prior: Bayes runs] [deconvolve: the deconvolved runs' settings]
    MapRecord     <TruthMetrics keys> <HeldoutRecord keys> <RangeCounts keys> [f1_curve: run files]
                  [f1_heldout_threshold: results.json] <MapCounts keys> [<ReadingsPerVoxel keys>: test maps]
                  seconds evaluation_seconds map
    ScanRecord    arena_seed position moved_by pose_error_m stops settle_simulated_s sonar_no_return
                  ir_no_return scan_seconds
    Results       format version config runs variants weighted dumb_minus_bayes summaries comparisons
                  prior_curves scans [timing]

A position named by a whole number is written as that number (``"position": 1``), as the thesis's tables do.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig, config_from_dict
from rescuemap.experiment.evaluate import (
    HeldoutRecord,
    MapCounts,
    RangeCounts,
    ReadingsPerVoxel,
    ThesisStats,
    TruthMetrics,
)
from rescuemap.experiment.keyed import Keyed, codec, key, splice
from rescuemap.mapping.deconvolve import Deconvolution
from rescuemap.mapping.fusion import Fusion, make_fusion

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "REFERENCE_ERROR_MODEL",
    "Comparison",
    "DumbMinusBayes",
    "MapRecord",
    "PriorCurve",
    "Results",
    "RunRecord",
    "ScanRecord",
    "Summary",
    "Timing",
    "WeightedStats",
]

#: The experiment's files (``manifest.json``, ``results.json``) carry this name and version.
FORMAT_NAME = "rescuemap-experiment"
FORMAT_VERSION = 4


def _position_json(name: str) -> int | str:
    """A position's name as the files hold it: a whole number as a number (only where that reads back the same)."""
    return int(name) if name.isdigit() and str(int(name)) == name else name


def _position_name(value: Any) -> str:
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise ConfigError(f"a position is a name or a number, got {value!r}")
    return str(value)


_POSITION = codec(_position_json, _position_name)


def _deconvolution(table: Any) -> Deconvolution:
    if not isinstance(table, dict):
        raise ConfigError(f"must be a table of deconvolution settings, got {table!r}")
    return Deconvolution.from_dict(table)


def _many(kind: type[Keyed]) -> dict[str, Any]:
    """Field metadata: a tuple of ``kind`` records, written as a list of objects."""

    def decode(value: Any) -> tuple[Any, ...]:
        if not isinstance(value, list):
            raise ConfigError(f"must be a list of objects, got {type(value).__name__}")
        return tuple(kind.from_dict(v) for v in value)

    return codec(lambda records: [r.to_dict() for r in records], decode)


@dataclass(frozen=True)
class MapRecord(Keyed):
    """One map of a run: its metrics against the true geometry and what its scan could see, the held-out
    beams' verdict, counts by range, its counts, how many readings its voxels rest on (test maps only), the
    seconds to build and to evaluate it, and its file (relative to the output folder; a test map of a seed
    other than 0 is not kept: ``""``).

    ``f1_curve`` (F1 at every threshold of :data:`~rescuemap.experiment.metrics.THRESHOLDS`) is in the run's own
    record; ``results.json`` holds instead ``f1_heldout_threshold``, the F1 at the threshold that was best on
    the other positions (:func:`~rescuemap.experiment.aggregate.heldout_thresholds`)."""

    truth: TruthMetrics = field(metadata=splice(TruthMetrics))
    heldout: HeldoutRecord = field(metadata=splice(HeldoutRecord))
    ranges: RangeCounts = field(metadata=splice(RangeCounts))
    f1_curve: tuple[float, ...] | None
    f1_heldout_threshold: float | None
    counts: MapCounts = field(metadata=splice(MapCounts))
    readings_per_voxel: ReadingsPerVoxel | None = field(metadata=splice(ReadingsPerVoxel))
    seconds: float
    evaluation_seconds: float
    map: str


#: How every reference map is made (disclosed in every record).
REFERENCE_ERROR_MODEL = "ideal readings of the same rays, sensor error E = 0 (dumb: the same method)"


@dataclass(frozen=True)
class RunRecord(Keyed):
    """A finished run: which one (:class:`~rescuemap.experiment.plan.RunKey`'s fields, the sensor model, the IR's
    angular term, the threshold operator and the threshold its maps were judged at (``threshold``: its
    preset's, :meth:`~rescuemap.experiment.config.EvaluationConfig.threshold_for`, unless the configuration sets
    one), the reference maps' error model and the fusion with its parameters,
    prior included), its reference map, its test map, the thesis's statistics of the two (and, for Bayes, the
    statistic at every prior of :data:`~rescuemap.experiment.evaluate.PRIORS`), the KL divergence of the test
    map from its reference, and the settings its sonar sweeps were deconvolved with (``deconvolve``, the default
    preset's runs; absent from every other record, which stays what it was)."""

    name: str
    arena_seed: int
    seed: int
    position: str = field(metadata=_POSITION)
    sensor: str
    method: str
    variant: str
    sensor_model: Literal["murphy", "bounded", "constant", "elfes", "learned", "spread"]
    ir_angular_term: int
    threshold_operator: str
    threshold: float
    reference_error_model: str
    fusion: Fusion = field(metadata=codec(lambda f: f.to_dict(), make_fusion))
    reference: MapRecord = field(metadata=splice(MapRecord, "reference_"))
    noisy: MapRecord = field(metadata=splice(MapRecord))
    thesis: ThesisStats = field(metadata=splice(ThesisStats))
    kl_to_reference: float
    abs_error_mean_by_prior: tuple[float, ...] | None
    deconvolve: Deconvolution | None = field(default=None, metadata=codec(lambda d: d.to_dict(), _deconvolution))

    @property
    def main(self) -> bool:
        """Whether this is one of the thesis's runs (``runs`` of results.json) rather than an extra variant."""
        return self.variant == self.method


@dataclass(frozen=True)
class ScanRecord(Keyed):
    """A position's scan: how the robot got there and how far from the position it scanned (metres), PTZ
    stops, simulated settling time, readings with no return, and the seconds it took."""

    arena_seed: int
    position: str = field(metadata=_POSITION)
    moved_by: Literal["place", "drive"]
    pose_error_m: float
    stops: int
    settle_simulated_s: float
    sonar_no_return: int
    ir_no_return: int
    scan_seconds: float


@dataclass(frozen=True)
class WeightedStats(Keyed):
    """The thesis's statistics of one sensor and variant over every position, weighted by common voxels
    (:func:`~rescuemap.experiment.evaluate.weighted_mean`)."""

    sensor: str
    variant: str
    mean: float = field(metadata=key("abs_error_mean_w"))
    std: float = field(metadata=key("abs_error_std_w"))
    common_voxels: int


@dataclass(frozen=True)
class DumbMinusBayes(Keyed):
    """The thesis's table at one position and sensor: the dumb run's mean and std of the absolute error, and its
    F1, minus the Bayesian run's (> 0 in the error: the Bayesian map is closer to its reference)."""

    position: str = field(metadata=_POSITION)
    sensor: str
    abs_error_mean: float
    abs_error_std: float
    f1: float


@dataclass(frozen=True)
class Summary(Keyed):
    """One metric of one sensor and variant over every run (positions, arena seeds, noise seeds): its mean and
    95 % bootstrap interval (:func:`~rescuemap.experiment.stats.mean_ci`) over the seeds' values, each seed's
    value the mean over the positions."""

    sensor: str
    variant: str
    metric: str
    mean: float
    lo: float
    hi: float
    n: int


@dataclass(frozen=True)
class Comparison(Keyed):
    """A paired comparison of variants ``a`` and ``b`` of one sensor on one metric, pair by pair over the
    (arena seed, noise seed) draws, each draw's value the mean over the positions
    (:func:`~rescuemap.experiment.stats.paired`): ``a`` was ahead in ``wins`` of ``n``; the difference
    (a − b, or b − a for an error) and its interval; ``holds`` when the interval lies above zero."""

    sensor: str
    metric: str
    a: str
    b: str
    wins: int
    n: int
    difference: float
    lo: float
    hi: float
    holds: bool


@dataclass(frozen=True)
class PriorCurve(Keyed):
    """The thesis's statistic (weighted mean |ΔP|) of the Bayesian runs of one sensor as a function of the
    prior, beside the dumb runs' (a constant), and the lowest prior from which Bayes is below dumb (None if at
    no prior)."""

    sensor: str
    priors: tuple[float, ...]
    bayes: tuple[float, ...]
    dumb: float
    crossover: float | None


@dataclass(frozen=True)
class Timing(Keyed):
    """The experiment's wall time in this process, and whether it finished an interrupted one."""

    experiment_seconds: float
    resumed: bool


@dataclass(frozen=True, kw_only=True)
class Results(Keyed):
    """``results.json``: the configuration, every run record (the thesis's runs, then the extra variants), the
    tables computed from them, the scans, and the timing of the process that finished it."""

    format: str = FORMAT_NAME
    version: int = FORMAT_VERSION
    config: ExperimentConfig = field(metadata=codec(lambda c: c.to_dict(), config_from_dict))
    runs: tuple[RunRecord, ...] = field(metadata=_many(RunRecord))
    variants: tuple[RunRecord, ...] = field(metadata=_many(RunRecord))
    weighted: tuple[WeightedStats, ...] = field(metadata=_many(WeightedStats))
    dumb_minus_bayes: tuple[DumbMinusBayes, ...] = field(metadata=_many(DumbMinusBayes))
    summaries: tuple[Summary, ...] = field(metadata=_many(Summary))
    comparisons: tuple[Comparison, ...] = field(metadata=_many(Comparison))
    prior_curves: tuple[PriorCurve, ...] = field(metadata=_many(PriorCurve))
    scans: tuple[ScanRecord, ...] = field(metadata=_many(ScanRecord))
    timing: Timing | None = field(default=None, metadata=codec(lambda t: t.to_dict(), Timing.from_dict))

    @property
    def records(self) -> tuple[RunRecord, ...]:
        """Every run record, the thesis's runs first."""
        return self.runs + self.variants
