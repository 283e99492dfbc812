"""Sweep records with chosen numbers, for the tests of the statistics, the records and the report."""

from __future__ import annotations

from rescuemap.experiment.sweep.config import FusionSpec
from rescuemap.experiment.sweep.plan import Draw, Scene, SweepTask, Variant
from rescuemap.experiment.sweep.records import SweepRecord

DUMB, BAYES = FusionSpec("dumb"), FusionSpec("bayes")


def record(
    position: str = "1",
    *,
    arena: str = "yellow",
    seed: int = 0,
    scale: float = 1.0,
    sensor: str = "sonar",
    fusion: FusionSpec = DUMB,
    model: str = "murphy",
    resolution_m: float = 0.1,
    seconds: float = 0.5,
    **metrics: float,
) -> SweepRecord:
    task = SweepTask(Scene(arena, 0, position), Draw(seed, scale), Variant(sensor, fusion, model, resolution_m))
    return SweepRecord(task, dict(metrics), seconds)
