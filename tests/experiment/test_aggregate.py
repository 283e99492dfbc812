"""The thesis's tables from run records: one weighted mean, dumb minus Bayesian, the results' split."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from rescuemap.experiment.aggregate import dumb_minus_bayes, results, weighted
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.records import DumbMinusBayes, ScanRecord, WeightedStats

from ._records import run_record


def test_weighted_pools_every_position_of_a_sensor_and_variant() -> None:
    records = [
        run_record("1", "sonar", "dumb", 0.1, 0.5, common=1, std=0.0),
        run_record("1", "ir", "dumb", 0.5, 0.5, common=0, std=math.nan),  # no common voxel: left out
        run_record("2", "sonar", "dumb", 0.3, 0.5, common=3, std=0.0),
        run_record("1", "sonar", "bayes", 0.2, 0.5, common=2, std=0.1),
    ]
    got = weighted(records)
    assert [(w.sensor, w.variant) for w in got] == [("sonar", "dumb"), ("sonar", "bayes")]  # first seen first
    w = got[0]
    assert w.mean == pytest.approx(0.25) and w.common_voxels == 4  # (1 * 0.1 + 3 * 0.3) / 4
    assert w.std == pytest.approx(math.sqrt((0.15**2 + 3 * 0.05**2) / 4))
    assert got[1] == WeightedStats("sonar", "bayes", 0.2, pytest.approx(0.1), 2)


def test_dumb_minus_bayes_pairs_the_two_methods_of_a_position_and_sensor() -> None:
    main = [
        run_record("1", "ir", "dumb", 0.05, 0.9, std=0.25),
        run_record("1", "ir", "bayes", 0.01, 0.2, std=0.125),
        run_record("1", "ir", "logodds", 0.5, 0.5),
        run_record("2", "ir", "dumb", 0.05, 0.9),  # no Bayesian run here: no row
    ]
    (row,) = dumb_minus_bayes(main)
    assert row == DumbMinusBayes("1", "ir", pytest.approx(0.04), 0.125, pytest.approx(0.7))


def test_results_split_the_thesis_runs_from_the_variants() -> None:
    config = replace(ExperimentConfig(), positions=("1",), sensors=("ir",))
    main = [run_record("1", "ir", m, 0.01, 0.5) for m in ("dumb", "bayes")]
    extra = run_record("1", "ir", "bayes", 0.02, 0.6, "bayes_prior0.5")
    scan = ScanRecord("1", "place", 0.0, 361, 30.0, 1, 2, 1.0)
    r = results(config, [main[0], extra, main[1]], [scan])
    assert r.runs == tuple(main) and r.variants == (extra,) and r.scans == (scan,) and r.config == config
    assert [w.variant for w in r.weighted] == ["dumb", "bayes_prior0.5", "bayes"]
    assert len(r.dumb_minus_bayes) == 1 and r.timing is None
