"""The sweep's report from records with chosen numbers: its sections, figures, claims worded from the numbers,
and metric names read from the records."""

from __future__ import annotations

from pathlib import Path

import pytest

from rescuemap.experiment.sweep.config import FusionSpec, parse_sweep_config
from rescuemap.experiment.sweep.records import SweepResults
from rescuemap.experiment.sweep.report import headline_metrics, write_sweep_report

from ._records import BAYES, DUMB, record

SWEEP = parse_sweep_config(
    '[sweep]\narenas = ["yellow", "red"]\npositions = ["1", "2"]\nnoise_seeds = [0]\nnoise_scales = [0.0, 1.0]\n'
    'sensors = ["sonar", "ir"]\nsensor_models = ["murphy", "bounded"]\nresolutions_m = [0.1]\n'
    '[[fusion]]\nmethod = "dumb"\n[[fusion]]\nmethod = "bayes"\n[[fusion]]\nmethod = "logodds"\n'
)
LOGODDS = FusionSpec("logodds")


def _results() -> SweepResults:
    """Dumb maps closer to the truth (F1 0.8 against 0.3), Bayes maps closer to their reference (|ΔP| 0.01
    against 0.05), the bounded model better than the book's by 0.2 of F1, noise lowering F1 by 0.1."""
    records = []
    for arena in ("yellow", "red"):
        for position in ("1", "2"):
            for scale in (0.0, 1.0):
                for sensor in ("sonar", "ir"):
                    for fusion, f1, err in ((DUMB, 0.8, 0.05), (BAYES, 0.3, 0.01), (LOGODDS, 0.4, 0.03)):
                        for model, bonus in (("murphy", 0.0), ("bounded", 0.2)):
                            records.append(
                                record(position, arena=arena, scale=scale, sensor=sensor, fusion=fusion, model=model,
                                       f1=f1 + bonus - 0.1 * scale + 0.01 * int(position), abs_error_mean=err,
                                       completeness=0.5, novel=1.0)
                            )  # fmt: skip
    return SweepResults(SWEEP, tuple(records), 61.0, 2, False)


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, str]:
    out = tmp_path_factory.mktemp("report")
    html = write_sweep_report(out, _results())
    return out, html.read_text(), (out / "sweep.md").read_text()


def test_the_metrics_are_those_of_the_records_with_a_direction() -> None:
    assert headline_metrics(_results()) == ["f1", "completeness", "abs_error_mean"]


def test_the_report_has_its_sections_and_figures(report: tuple[Path, str, str]) -> None:
    out, html, md = report
    for text in (html, md):
        for heading in ("rescuemap sweep: 96 mapping runs", "The claims, tested over the whole sweep",
                        "Metrics against the noise", "Per arena", "Paired comparisons, one factor at a time",
                        "Configuration"):  # fmt: skip
            assert heading in text, heading
    for metric in ("f1", "completeness", "abs_error_mean"):
        png = out / "figures" / f"noise_{metric}_r0.1.png"
        assert png.stat().st_size > 10_000 and f"figures/{png.name}" in html
    assert not (out / "figures" / "noise_novel_r0.1.png").exists()  # a metric without a direction: no figure
    assert "took 61 s on 2 workers" in md


def test_the_claims_are_worded_from_the_numbers(report: tuple[Path, str, str]) -> None:
    _, _, md = report
    # The thesis's statistic favours Bayes in all 4 scenes, F1 favours dumb: the claim holds by the first only.
    assert "| sonar | abs_error_mean | bayes · murphy beats dumb · murphy in 4 of 4 scenes, difference -0.040" in md
    assert "| sonar | f1 | bayes · murphy beats dumb · murphy in 0 of 4 scenes, difference -0.500" in md
    assert "the claim holds in 2 of 2 tests" in md  # claim 1: both sensors
    assert "does not hold: the other is better" in md
    assert "logodds · bounded beats logodds · murphy in 4 of 4 scenes, difference 0.200" in md


def test_per_arena_tables_and_paired_comparisons(report: tuple[Path, str, str]) -> None:
    _, _, md = report
    # yellow, sonar, dumb · murphy: F1 0.8 + 0.01 p - 0.1 x over p in {1, 2}, x in {0, 1}: 0.765, interval over
    # its 2 scenes (0.76 and 0.77).
    assert "| sonar | dumb · murphy | 2 | 0.765 [0.760, 0.770] | 0.500 [0.500, 0.500] | 0.050 [0.050, 0.050] |" in md
    assert "| sonar | sensor model | dumb · murphy beats dumb · bounded in 0 of 4 scenes" in md
    assert "| ir | fusion | dumb · murphy beats bayes · murphy in 4 of 4 scenes, difference 0.500" in md
