"""Results with chosen numbers for the report's tests: runs of two positions, three noise seeds, the sonar and
the IR, every variant, whose metrics, counts by range and statistic against the prior are set here, and the
tables computed from them by the experiment's own aggregation."""

from __future__ import annotations

from dataclasses import replace

from rescuemap.experiment.aggregate import results as aggregate
from rescuemap.experiment.config import ExperimentConfig, NoiseConfig
from rescuemap.experiment.evaluate import (
    PRIORS,
    HeldoutRecord,
    MapCounts,
    RangeCounts,
    ReadingsPerVoxel,
    ThesisStats,
    TruthMetrics,
)
from rescuemap.experiment.records import REFERENCE_ERROR_MODEL, MapRecord, Results, RunRecord
from rescuemap.mapping.fusion import Bayes, Dumb, Fusion, LogOdds

POSITIONS = ("1", "2")
SEEDS = 3
#: Test-map F1 of each variant at noise seed 0; seed s adds 0.01 * s.
F1 = {"dumb": 0.80, "bayes": 0.20, "logodds": 0.25, "bayes_prior0.5": 0.25, "logodds_bounded": 0.85,
      "bayes_ir_literal": 0.15}  # fmt: skip
#: The thesis's statistic of each variant (Bayes closer to its reference than dumb).
ERR = {"dumb": 0.02, "bayes": 0.01, "logodds": 0.03, "bayes_prior0.5": 0.025, "logodds_bounded": 0.03,
       "bayes_ir_literal": 0.005}  # fmt: skip
#: Bayes's statistic at every prior of PRIORS: below dumb's 0.02 from 0.8 on.
BY_PRIOR = (0.03, 0.029, 0.028, 0.027, 0.026, 0.025, 0.019, 0.017, 0.015, 0.013, 0.01)
#: Counts by range (10 bins of 0.5 m): occupied and correct of an inverting (Murphy) map and of the others.
INVERTED = ((100,) * 10, (40, 20, 10, 5, 5, 5, 5, 5, 5, 5))
UPRIGHT = ((100,) * 10, (95, 90, 85, 80, 75, 70, 65, 60, 55, 50))
MASK = ((200,) * 10, (100,) * 10)


def _fusion(variant: str) -> Fusion:
    if variant == "dumb":
        return Dumb()
    if variant.startswith("logodds"):
        return LogOdds()
    return Bayes(prior=0.5 if variant == "bayes_prior0.5" else 0.98)


def map_record(name: str, f1: float, inverted: bool, *, kept: bool = True) -> MapRecord:
    truth = TruthMetrics(
        occupied=500, mask=400, seen_surface=300, precision=f1, completeness=f1, recall_seen=0.99, f1=f1,
        pr_auc=f1 - 0.05, f1_best=f1 + 0.02, threshold_best=0.5, map_to_truth_mean_m=0.02,
        map_to_truth_p95_m=0.05, truth_to_map_mean_m=0.03, truth_to_map_p95_m=0.08, chamfer_mean_m=0.025,
        mask_own=300, completeness_own=f1, precision_own=f1, f1_own=f1, pr_auc_own=f1 - 0.05,
    )  # fmt: skip
    occupied, correct = INVERTED if inverted else UPRIGHT
    return MapRecord(
        truth=truth,
        heldout=HeldoutRecord(0.6, 0.1, 0.3, 0.01 if inverted else 0.05, 1000, 100),
        ranges=RangeCounts(occupied, correct, *MASK),
        f1_curve=None,
        f1_heldout_threshold=f1 - 0.01,
        counts=MapCounts(361, 1000, 500, 4096, 4.096),
        readings_per_voxel=ReadingsPerVoxel((5, 3, 1, 1, 0, 0, 0, 0, 0), 1.0, 1.6, 3.0, 0.5, 2.0, 2.5),
        seconds=0.25,
        evaluation_seconds=0.125,
        map=f"maps/{name}.npz" if kept else "",
    )


def run(position: str, sensor: str, variant: str, seed: int) -> RunRecord:
    method = "dumb" if variant == "dumb" else ("logodds" if variant.startswith("logodds") else "bayes")
    name = f"a0_p{position}_{sensor}_{variant}_s{seed}"
    inverted = variant in ("bayes", "logodds", "bayes_prior0.5", "bayes_ir_literal")
    return RunRecord(
        name=name, arena_seed=0, seed=seed, position=position, sensor=sensor, method=method, variant=variant,
        sensor_model="bounded" if variant == "logodds_bounded" else "murphy",
        ir_angular_term=0 if variant == "bayes_ir_literal" else 1, threshold_operator="P > 0.5", threshold=0.5,
        reference_error_model=REFERENCE_ERROR_MODEL, fusion=_fusion(variant),
        reference=map_record(f"a0_p{position}_{sensor}_{variant}_reference", 0.9, inverted),
        noisy=map_record(f"{name}_noisy", F1[variant] + 0.01 * seed, inverted, kept=seed == 0),
        thesis=ThesisStats(1000, ERR[variant], ERR[variant], 3, 4, (1000,) + (0,) * 19),
        kl_to_reference=0.1, abs_error_mean_by_prior=BY_PRIOR if variant == "bayes" else None,
    )  # fmt: skip


def config() -> ExperimentConfig:
    return replace(ExperimentConfig(), positions=POSITIONS, sensors=("sonar", "ir"), noise=NoiseConfig(seeds=SEEDS))


def results() -> Results:
    """Every run of :func:`config` and the tables computed from them."""
    cfg = config()
    records = [
        run(p, s, v, seed)
        for s in cfg.sensors
        for v in F1
        if not (s == "sonar" and v == "bayes_ir_literal")
        for p in POSITIONS
        for seed in range(SEEDS)
    ]
    assert len(PRIORS) == len(BY_PRIOR)
    return aggregate(cfg, records, ())
