"""The experiment's plan and the report's conclusion, worded from the numbers it is given."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rescuemap.arenas import get_arena
from rescuemap.experiment.config import ExperimentConfig, FusionConfig, MapConfig
from rescuemap.experiment.plan import plan
from rescuemap.experiment.records import DumbMinusBayes, Results, WeightedStats
from rescuemap.experiment.report import conclusions
from rescuemap.experiment.work import map_bounds
from rescuemap.mapping.fusion import Bayes

from ._records import run_record


def test_plan_has_the_thesis_runs_then_the_variants() -> None:
    config = ExperimentConfig()
    keys = plan(config)
    main = [k for k in keys if k.main]
    assert len(main) == 27 and keys[:27] == main
    assert len(keys) == 27 + 3 * 3 * 2
    assert len({k.name for k in keys}) == len(keys)
    prior = next(k for k in keys if k.variant == "bayes_prior0.5")
    assert prior.fusion(config) == Bayes(prior=0.5) and not prior.bounded
    assert next(k for k in keys if k.variant == "logodds_bounded").bounded
    assert next(k for k in keys if k.name == "p2_both_bayes").fusion(config) == Bayes(prior=0.98)
    assert len(plan(replace(config, fusion=FusionConfig(extra_variants=False)))) == 27


def test_maps_cover_the_arena_and_the_margin() -> None:
    config = replace(ExperimentConfig(), map=MapConfig(margin_m=0.25))
    lo, hi = get_arena("yellow", 0).bounds()
    (x0, y0, z0), (x1, y1, z1) = map_bounds(config)
    assert np.allclose([x0, y0, z0], lo - 0.25) and np.allclose([x1, y1, z1], hi + 0.25)


def test_conclusion_names_the_winners_from_the_numbers() -> None:
    config = replace(ExperimentConfig(), positions=("1",), sensors=("ir",))
    runs = (
        run_record("1", "ir", "dumb", 0.02, 0.9),
        run_record("1", "ir", "bayes", 0.01, 0.2),
        run_record("1", "ir", "logodds", 0.03, 0.95),
    )
    results = Results(
        config=config,
        runs=runs,
        variants=(run_record("1", "ir", "logodds", 0.04, 0.97, "logodds_bounded"),),
        weighted=tuple(WeightedStats("ir", r.variant, r.thesis.mean, 0.0, 100) for r in runs),
        dumb_minus_bayes=(DumbMinusBayes("1", "ir", 0.01, 0.0, 0.7),),
        scans=(),
    )
    text = conclusions(results, config)
    assert text[0].startswith(
        "ir: closest to its own reference (thesis statistic, weighted mean |ΔP|) is bayes (0.0100"
    )
    assert "among the thesis's runs is logodds (mean F1 0.950" in text[0]
    assert "over every variant, logodds_bounded (F1 0.970)" in text[0]
    assert "closer to its reference in 1 of 1" in text[1] and "we agree with its conclusion" in text[1]
    assert "the dumb map has the higher F1 in 1 of 1" in text[1]
    # The other way round, the text says so.
    results = replace(results, dumb_minus_bayes=(DumbMinusBayes("1", "ir", -0.01, 0.0, 0.7),))
    assert "we do not reproduce its conclusion" in conclusions(results, config)[1]


@pytest.mark.parametrize("missing", ["bayes_prior0.5", "logodds_bounded"])
def test_conclusion_skips_what_was_not_run(missing: str) -> None:
    config = replace(ExperimentConfig(), positions=("1",), sensors=("sonar",))
    runs = tuple(run_record("1", "sonar", m, 0.01, 0.5) for m in ("dumb", "bayes", "logodds"))
    variants = tuple(
        run_record("1", "sonar", "bayes", 0.01, 0.5, v) for v in ("bayes_prior0.5", "logodds_bounded") if v != missing
    )
    results = Results(
        config=config,
        runs=runs,
        variants=variants,
        weighted=tuple(WeightedStats("sonar", m, 0.01, 0.0, 100) for m in ("dumb", "bayes", "logodds")),
        dumb_minus_bayes=(),
        scans=(),
    )
    text = " ".join(conclusions(results, config))
    assert ("The prior" in text) == (missing != "bayes_prior0.5")
    assert ("Sensor model" in text) == (missing != "logodds_bounded")
