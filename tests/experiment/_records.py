"""Run records with chosen numbers, for the tests of the records, the tables and the report's wording."""

from __future__ import annotations

from rescuemap.experiment.evaluate import MapCounts, ReadingsPerVoxel, ThesisStats, TruthMetrics
from rescuemap.experiment.records import MapRecord, RunRecord
from rescuemap.mapping.fusion import make_fusion


def metrics(f1: float, precision: float | None = None, occupied: int = 50) -> TruthMetrics:
    return TruthMetrics(occupied, 40, f1 if precision is None else precision, f1, f1, 0.01, 0.02, 0.03, 0.04, 0.02)


def map_record(run: str, kind: str, f1: float, precision: float | None = None, counted: bool = True) -> MapRecord:
    per_voxel = ReadingsPerVoxel((5, 3, 1, 1, 0, 0, 0, 0, 0), 1.0, 1.6, 3.0, 0.5, 2.0, 2.5) if counted else None
    return MapRecord(
        metrics(f1, precision), MapCounts(361, 100, 50, 4096, 40.96), per_voxel, 0.25, 0.125, f"maps/{run}_{kind}.npz"
    )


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
) -> RunRecord:
    """A run whose test map has F1 ``f1`` and whose thesis statistics are ``err`` (mean) and ``std`` (default
    ``err``) over ``common`` voxels; its reference map has F1 0.9."""
    variant = variant or method
    name = f"p{position}_{sensor}_{variant}"
    return RunRecord(
        name=name, position=position, sensor=sensor, method=method, variant=variant,
        sensor_model="bounded" if variant.endswith("bounded") else "thesis",
        fusion=make_fusion(method),
        reference=map_record(name, "reference", 0.9, counted=False),
        noisy=map_record(name, "noisy", f1, precision),
        thesis=ThesisStats(common, err, err if std is None else std, 3, 4, (common,) + (0,) * 19),
    )  # fmt: skip
