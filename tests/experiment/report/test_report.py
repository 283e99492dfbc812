"""The report: its projection, the sensor model's numbers it quotes, its wording of claims over draws, and the
whole report written from chosen results (figures, summary, provenance, conclusions that quote intervals and
never blame the prior)."""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rescuemap.errors import ArrayError, ConfigError, MapFormatError
from rescuemap.experiment.records import Comparison, PriorCurve, Results, Summary
from rescuemap.experiment.report import conclusions, write_report
from rescuemap.experiment.report.conclusions import claim, interval, prior_sentence, thresholds_text, unknown_text
from rescuemap.experiment.report.figures import iso_projection
from rescuemap.experiment.report.inversion import (
    bins_below,
    cone_shares,
    line_values,
    mean_crossing_m,
    near_far_precision,
    pool_ranges,
    prior_shift,
)
from rescuemap.experiment.stats import mean_ci
from rescuemap.mapping.sensors import IR, SONAR

from . import _results


def test_iso_projection_seen_from_the_east_at_the_horizon() -> None:
    # Azimuth 0, elevation 0: the eye looks west along -x; right is +y, up is +z, and depth grows westward.
    q = iso_projection(np.array([[1.0, 2.0, 3.0], [-1.0, 0.0, 0.0]]), azim_rad=0.0, elev_rad=0.0)
    np.testing.assert_allclose(q, [[2.0, 3.0, -1.0], [0.0, 0.0, 1.0]], atol=1e-15)
    with pytest.raises(ArrayError, match=r"points must have shape \(n, 3\), got \(2,\)"):
        iso_projection(np.array([1.0, 2.0]))


# --- the sensor model's numbers, from the mapping core's own formula -------------------------------------


def test_region_two_marks_the_outer_ring_of_the_cone_occupied() -> None:
    # Region II > 0.5 where alpha > beta (1 - r/R): a share 1 - (1 - r/R)^2 of the cross-section (R = 5 m).
    r = np.array([0.5, 1.0, 2.0, 3.0, 4.0])
    shares = cone_shares(SONAR, r, max_occupied=0.98)
    np.testing.assert_allclose(shares.free_marked_occupied, 1 - (1 - r / 5.0) ** 2, atol=1e-3)
    np.testing.assert_allclose(shares.free_marked_occupied[1:4], [0.36, 0.64, 0.84], atol=1e-3)
    # The hit shell: m * 0.98 <= 0.5 where alpha/beta >= 1 - r/R - (1/0.98 - 1), a share 1 - (that)^2.
    np.testing.assert_allclose(shares.hit_left_free, 1 - (1 - r / 5.0 - (1 / 0.98 - 1)) ** 2, atol=1e-3)


def test_the_mean_of_region_two_passes_one_half_at_a_third_of_the_range() -> None:
    assert mean_crossing_m(SONAR, max_occupied=0.98) == pytest.approx(5.0 / 3.0, abs=2e-3)
    assert mean_crossing_m(replace(SONAR, max_range_m=3.0), max_occupied=0.98) == pytest.approx(1.0, abs=2e-3)
    assert mean_crossing_m(SONAR, max_occupied=0.98, threshold=0.99) is None


def test_the_literal_ir_model_inverts_and_ours_does_not() -> None:
    ours = line_values(IR, [1.0, 3.0], max_occupied=0.98, angular_term=True)
    lit = line_values(IR, [1.0, 3.0], max_occupied=0.98, angular_term=False)
    np.testing.assert_allclose(ours.free, [0.1, 0.3])  # r / 2R
    np.testing.assert_allclose(ours.hit, [0.882, 0.686])  # (1 - r/R + 1) / 2 * 0.98
    np.testing.assert_allclose(lit.free, [0.6, 0.8])  # 0.5 + r / 2R
    np.testing.assert_allclose(lit.hit, [0.392, 0.196])  # (1 - r/R) / 2 * 0.98
    with pytest.raises(ConfigError, match=r"need a line sensor, got sonar \(cone\)"):
        line_values(SONAR, [1.0], max_occupied=0.98, angular_term=True)
    with pytest.raises(ConfigError, match=r"need a cone sensor, got ir \(line\)"):
        cone_shares(IR, [1.0], max_occupied=0.98)


def test_the_prior_is_a_shift_of_the_log_odds() -> None:
    assert prior_shift(0.98) == pytest.approx(math.log(49.0))
    assert round(prior_shift(0.98), 3) == 3.892
    assert prior_shift(0.5) == 0.0


def test_counts_by_range_pool_over_runs() -> None:
    res = _results.results()
    p = pool_ranges(res.records, "sonar", "dumb")
    assert p is not None and p.runs == len(_results.POSITIONS) * _results.SEEDS == 6
    np.testing.assert_array_equal(p.occupied, [600] * 10)
    np.testing.assert_allclose(p.precision[:3], [0.95, 0.90, 0.85])
    np.testing.assert_allclose(p.completeness, [0.5] * 10)
    assert pool_ranges(res.records, "sonar", "bayes_ir_literal") is None
    # Below 1.5 m (the bin edge at or below R/3): (95 + 90 + 85) / 300; from it on: the other seven bins.
    edge, near, far = near_far_precision(p, 5.0 / 3.0)
    assert edge == 1.5 and near == pytest.approx(0.9) and far == pytest.approx(455 / 700)
    murphy = pool_ranges(res.records, "sonar", "logodds")
    assert murphy is not None
    assert bins_below([murphy], [p]) == (10, 10)
    assert bins_below([p], [murphy]) == (0, 10)


# --- claims over draws, in words --------------------------------------------------------------------------


def _comparison(d: float, lo: float, hi: float, wins: int, n: int = 5, metric: str = "f1") -> Comparison:
    return Comparison("sonar", metric, "logodds_bounded", "dumb", wins, n, d, lo, hi, lo > 0 and n > 0)


def test_a_claim_is_paired_over_draws_and_only_made_when_its_interval_is_clear_of_zero() -> None:
    assert claim(_comparison(0.02, 0.017, 0.023, 5)) == (
        "logodds_bounded beats dumb on F1 in 5 of 5 draws, difference 0.020 [0.017, 0.023]"
    )
    assert claim(_comparison(-0.375, -0.378, -0.373, 0)) == (
        "dumb beats logodds_bounded on F1, difference 0.375 [0.373, 0.378] (logodds_bounded ahead in 0 of 5 draws)"
    )
    assert claim(_comparison(0.001, -0.004, 0.006, 3)) == (
        "neither logodds_bounded nor dumb beats the other on F1: logodds_bounded ahead in 3 of 5 draws, "
        "difference 0.001 [-0.004, 0.006]"
    )
    one = claim(_comparison(0.2, 0.2, 0.2, 1, n=1, metric="abs_error_mean"))  # a small error: four digits
    assert one == "logodds_bounded against dumb on mean |ΔP|: one draw only, difference 0.2000, no claim"
    assert interval(Summary("sonar", "dumb", "f1", 0.4683, 0.4654, 0.4712, 2)) == "0.468 [0.465, 0.471]"
    assert interval(None) == "n/a"


def test_the_statistic_against_the_prior_is_worded_from_its_crossover() -> None:
    curve = PriorCurve("sonar", (0.5, 0.8, 0.98), (0.0145, 0.0112, 0.0050), 0.0119, 0.8)
    assert prior_sentence(curve) == (
        "sonar: Bayes beats dumb when the prior is >= 0.8 (Bayes 0.0145 at 0.5 and 0.0050 at 0.98, dumb 0.0119)"
    )
    assert "at no prior from 0.5 to 0.98" in prior_sentence(replace(curve, crossover=None))
    assert "when the prior is >= 0.5, that is at every prior tried up to 0.98" in prior_sentence(
        replace(curve, crossover=0.5)
    )


# --- the whole report --------------------------------------------------------------------------------------

_CAUSAL = re.compile(r"\b(reason|because|due to|follows? from|caused? by|explains?|blame)\b", re.IGNORECASE)


def _sentences(text: str) -> list[str]:
    return [s for s in re.split(r"(?<=[.;])\s+", text) if s]


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Results]:
    out = tmp_path_factory.mktemp("report")
    res = _results.results()
    write_report(out, res, res.config, cpu=False, hero=False)
    return out, res


def test_the_report_draws_the_range_and_prior_figures(written: tuple[Path, Results]) -> None:
    out, _ = written
    html, md = (out / "report.html").read_text(), (out / "report.md").read_text()
    for name in ("by_range.png", "prior_curve.png", "error_histograms.png", "maps_position_1.png"):
        data = (out / "figures" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
        assert f"figures/{name}" in html and f"figures/{name}" in md
    assert "r = R/3 = 1.67 m" in md


def test_the_summary_gives_every_metric_as_an_interval_over_the_draws(written: tuple[Path, Results]) -> None:
    out, res = written
    md = (out / "report.md").read_text()
    header = ("| sensor | variant | F1 | precision | completeness | recall seen | PR AUC | best F1 | best threshold "
              "| held-out F1 |")  # fmt: skip
    assert header in md
    assert "| sensor | variant | false-free rate | held-out correct | mean \\|ΔP\\| (thesis) | KL to reference |" in md
    # The sonar's dumb maps: F1 0.80, 0.81, 0.82 over the three draws (each the mean of two positions).
    f1 = mean_ci([0.80, 0.81, 0.82])
    assert f1.mean == pytest.approx(0.81)
    assert f"| sonar | dumb | {f1.text()} |" in md
    assert "Occupied means P > 0.5" in md and "threshold operator 'P > 0.5'" in md
    assert "3 draws (1 arena seed × 3 noise seeds)" in md
    assert len(res.summaries) > 0


def test_the_provenance_table_discloses_what_departs_from_the_thesis(written: tuple[Path, Results]) -> None:
    md = (written[0] / "report.md").read_text()
    assert "| IR angular term (β − α)/β of a line | 1 (bayes_ir_literal: 0) | 0 (3.4.2, literally) |" in md
    assert "| reference maps | ideal readings of the same rays, sensor error E = 0" in md
    assert "| threshold operator | P > 0.5; free P <= threshold" in md
    assert "| Bayes prior P₋₁ | 0.98 (bayes_prior0.5: 0.5) |" in md
    assert "| sensor model | murphy (logodds_bounded: bounded) |" in md


def test_the_conclusions_quote_paired_comparisons_and_the_sensor_model(written: tuple[Path, Results]) -> None:
    _, res = written
    text = conclusions(res, res.config)
    joined = " ".join(text)
    assert "cells) of one arena share its walls and debris and are not independent" in joined
    # Every difference is constant over the draws here, so each interval is the point itself.
    assert "sonar: bayes beats dumb on mean |ΔP| in 3 of 3 draws, difference 0.0100 [0.0100, 0.0100]" in joined
    assert "sonar: dumb beats bayes on F1, difference 0.600 [0.600, 0.600] (bayes ahead in 0 of 3 draws)" in joined
    assert "logodds_bounded beats logodds on F1 in 3 of 3 draws, difference 0.600 [0.600, 0.600]" in joined
    assert "sonar: Bayes beats dumb when the prior is >= 0.8" in joined
    assert "36 % at 1 m, 64 % at 2 m, 84 % at 3 m" in joined
    assert "R/3 = 1.67 m" in joined and "logit(0.98) = 3.892" in joined
    assert "below both dumb and the bounded model in 10 of the 10 range bins" in joined
    assert "bayes_ir_literal: ir: bayes beats bayes_ir_literal on F1 in 3 of 3 draws" in joined
    # The two priors' best F1: 0.23 + 0.01 s against 0.28 + 0.01 s; the false-free rate, lowest first.
    assert "at each map's best threshold the two differ by at most 0.050 in F1" in joined
    assert "lowest first: sonar: bayes 0.0100 [0.0100, 0.0100], logodds 0.0100" in joined
    # Every value in the conclusion is a mean with its interval, none a bare one-seed figure.
    f1_lists = [p for p in text if "F1 at P > 0.5 (best first)" in p]
    assert f1_lists and all(re.search(r"dumb \d\.\d{3} \[\d\.\d{3}, \d\.\d{3}\]", p) for p in f1_lists)


def test_no_sentence_blames_the_prior(written: tuple[Path, Results]) -> None:
    out, res = written
    md = (out / "report.md").read_text()
    for old in ("The reason is the thesis's prior", "follow from the thesis's prior", "the statistic rewards maps"):
        assert old not in md
    for sentence in _sentences(" ".join(conclusions(res, res.config))):
        if "prior" in sentence and _CAUSAL.search(sentence):
            assert "cannot explain" in sentence, sentence


def test_a_single_draw_makes_no_claim(tmp_path: Path) -> None:
    res = _results.results()
    one = tuple(r for r in res.records if r.seed == 0)
    from rescuemap.experiment.aggregate import results as aggregate

    single = aggregate(replace(res.config, noise=replace(res.config.noise, seeds=1)), one, ())
    joined = " ".join(conclusions(single, single.config))
    assert " beats dumb on F1 in" not in joined and "one draw only" in joined
    assert "With 1 draw an interval spans little more than the draws seen" in joined


def test_a_corrupt_map_stops_the_report_with_its_name(tmp_path: Path) -> None:
    res = _results.results()
    (tmp_path / "maps").mkdir()
    kept = next(r for r in res.records if r.seed == 0 and r.noisy.map)
    (tmp_path / kept.noisy.map).write_bytes(b"not a map")
    with pytest.raises(MapFormatError, match=re.escape(Path(kept.noisy.map).name) + ": "):
        write_report(tmp_path, res, res.config, cpu=False, hero=False)


def test_the_report_states_how_much_of_the_heldout_beams_the_maps_do_not_know() -> None:
    res, cfg = _results.results(), _results.config()
    # Every test map of the chosen results does not know 30 % of its held-out voxels.
    text = unknown_text(res, cfg)
    assert text is not None and "on average sonar 30%, ir 30%" in text
    # The full raster's step is half the sonar's beam: its cones cover the held-out stops' rays.
    assert "the raster's step, 2.5°, is within the sonar's beam, 5.0°" in text
    # The --quick raster's is twice the beam: the share is the raster's.
    quick = unknown_text(res, cfg.quick())
    assert quick is not None and "the raster's step, 10.0°, is wider than the sonar's beam, 5.0°" in quick
    assert text in " ".join(conclusions(res, cfg))


def test_the_report_names_each_variants_threshold() -> None:
    runs = [_results.run("1", "ir", v, 0) for v in ("dumb", "bayes", "logodds_bounded")]
    assert thresholds_text(runs) == "0.5" and thresholds_text([]) == "0.5"
    # The default's maps judged at its preset's 0.7: named beside the threshold most variants were judged at.
    default = [
        replace(_results.run("1", s, "logodds_bounded", 0), variant="default", threshold=0.7) for s in ("ir", "both")
    ]
    assert thresholds_text(runs + default) == "0.5 (0.7 for default: their preset's export threshold)"
