"""Run records with chosen numbers, for the tests of the records, the tables and the report's wording."""

from __future__ import annotations

from rescuemap.experiment.evaluate import (
    HeldoutRecord,
    MapCounts,
    RangeCounts,
    ReadingsPerVoxel,
    ThesisStats,
    TruthMetrics,
)
from rescuemap.experiment.folder import map_file
from rescuemap.experiment.metrics import THRESHOLDS
from rescuemap.experiment.plan import RunKey
from rescuemap.experiment.records import REFERENCE_ERROR_MODEL, MapRecord, RunRecord
from rescuemap.mapping.fusion import make_fusion

#: Ten range bins of 0.5 m (to 5 m), counts that add up to the map's.
RANGES = RangeCounts((0, 10, 20, 20, 0, 0, 0, 0, 0, 0), (0, 9, 15, 16, 0, 0, 0, 0, 0, 0),
                     (0, 8, 16, 16, 0, 0, 0, 0, 0, 0), (0, 6, 12, 12, 0, 0, 0, 0, 0, 0))  # fmt: skip


def metrics(
    f1: float, precision: float | None = None, occupied: int = 50, completeness: float | None = None
) -> TruthMetrics:
    """Metrics with F1 ``f1``; precision and completeness ``f1`` unless given (then F1 is still ``f1``: the
    tables read the figures as they are, they do not recompute them)."""
    p = f1 if precision is None else precision
    c = f1 if completeness is None else completeness
    return TruthMetrics(occupied, 40, 38, p, c, 0.999, f1, f1 * 0.9, min(1.0, f1 + 0.05), 0.4, 0.01, 0.02, 0.03,
                        0.04, 0.02, 30, min(1.0, c + 0.1), p, min(1.0, f1 + 0.01), f1 * 0.95)  # fmt: skip


def heldout(false_free_rate: float = 0.125) -> HeldoutRecord:
    return HeldoutRecord(0.75, 0.125, 0.125, false_free_rate, 800, 64)


def map_record(
    rel: str,
    f1: float,
    precision: float | None = None,
    counted: bool = True,
    *,
    completeness: float | None = None,
    false_free_rate: float = 0.125,
    curve: bool = False,
) -> MapRecord:
    """A map's record; ``curve`` gives it an F1 curve (a run's own file) whose best is ``f1`` at 0.5 and that
    falls off by 0.001 per step of the grid on either side."""
    per_voxel = ReadingsPerVoxel((5, 3, 1, 1, 0, 0, 0, 0, 0), 1.0, 1.6, 3.0, 0.5, 2.0, 2.5) if counted else None
    f1_curve = tuple(round(f1 - 0.4 * abs(t - 0.5), 6) for t in THRESHOLDS) if curve else None
    return MapRecord(
        metrics(f1, precision, completeness=completeness), heldout(false_free_rate), RANGES, f1_curve, None,
        MapCounts(361, 100, 50, 4096, 40.96), per_voxel, 0.25, 0.125, rel,
    )  # fmt: skip


def run_record(
    position: str,
    sensor: str,
    method: str,
    err: float,
    f1: float,
    variant: str | None = None,
    *,
    common: int = 100,
    std: float | None = None,
    precision: float | None = None,
    completeness: float | None = None,
    false_free_rate: float = 0.125,
    seed: int = 0,
    arena_seed: int = 0,
    kl: float = 0.5,
    by_prior: tuple[float, ...] | None = None,
    curve: bool = False,
) -> RunRecord:
    """A run whose test map has F1 ``f1`` and whose thesis statistics are ``err`` (mean) and ``std`` (default
    ``err``) over ``common`` voxels; its reference map has F1 0.9. Named and filed as the experiment names and
    files a run of that position, sensor, variant and seeds (a test map is kept for noise seed 0 only)."""
    variant = variant or method
    key = RunKey(position, sensor, method, variant, arena_seed=arena_seed, seed=seed)
    return RunRecord(
        name=key.name, arena_seed=arena_seed, seed=seed, position=position, sensor=sensor, method=method,
        variant=variant, sensor_model="bounded" if variant.endswith("bounded") else "murphy",
        ir_angular_term=0 if variant.endswith("ir_literal") else 1, threshold_operator="P > 0.5", threshold=0.5,
        reference_error_model=REFERENCE_ERROR_MODEL, fusion=make_fusion(method),
        reference=map_record(map_file(key.cell, "reference"), 0.9, counted=False, curve=curve),
        noisy=map_record(map_file(key.name, "noisy") if seed == 0 else "", f1, precision, completeness=completeness,
                         false_free_rate=false_free_rate, curve=curve),
        thesis=ThesisStats(common, err, err if std is None else std, 3, 4, (common,) + (0,) * 19),
        kl_to_reference=kl, abs_error_mean_by_prior=by_prior,
    )  # fmt: skip
