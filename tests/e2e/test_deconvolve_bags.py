"""Issue 15's bag targets with ``rescuemap map-bag BAG --deconvolve --out m.npz`` and ``rescuemap export m.npz
--format ply --out m.ply``: >= 95 % of the exported points within 0.10 m of a true surface and >= 90 % of the
true hits within 0.10 m of an exported point.

Kind A (a PTZ raster, ideal readings): a room session 10's default (``--preset spread``, cones) misses (the
oblique ceiling's sonar arcs) meets both targets once the sonar's echoes are fused as their virtual rays, as the
default preset now fuses them without being asked. Kind B (a ring on a moving base, noise and
misses): few echoes have a local plane (a sonar's neighbours are its own earlier readings, from elsewhere), so the
bag is mapped as without the option, and still meets both.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from audit_bags import build, map_and_score

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("deconvolve_bags")


def _counts(summary: str) -> tuple[int, int, int, int]:
    """map-bag's line of the deconvolution: (deconvolved, echoes, rays, cones)."""
    m = re.search(r"deconvolved (\d+) of (\d+) sonar echoes into (\d+) virtual rays; stayed cones: (\d+) echoes",
                  summary)  # fmt: skip
    assert m, summary
    a, b, c, d = (int(g) for g in m.groups())
    return a, b, c, d


def test_a_room_the_default_misses_meets_both_targets_deconvolved(folder: Path) -> None:
    bag = build("A", "5 x 4 m, two boxes, step 2, MCAP", folder)
    s0, _, _, _ = map_and_score(bag, folder, "--preset", "spread")
    assert s0 < 0.95  # session 10's default's miss (README's audit table: 0.949)
    s, c, _, summary = map_and_score(bag, folder, "--deconvolve")
    assert s >= 0.95 and c >= 0.90
    assert (s, c) == pytest.approx((0.992, 1.000), abs=0.002)  # measured: audit_bags.py A --deconvolve
    deconvolved, echoes, rays, cones = _counts(summary)
    assert echoes == bag.readings // 2 and deconvolved + cones == echoes and deconvolved >= 0.9 * echoes
    assert rays > 10 * deconvolved


def test_a_ring_bag_still_meets_both_targets_deconvolved(folder: Path) -> None:
    bag = build("B", "wide L 2.5 m, 12 x 10 deg, 0.5 %, 2 %, 50 Hz, misses +inf", folder)
    s, c, _, summary = map_and_score(bag, folder, "--deconvolve")
    assert s >= 0.95 and c >= 0.90
    # No echo had a plane, so the map is the default's: its shares as test_audit_bags measures them.
    deconvolved, echoes, rays, cones = _counts(summary)
    assert deconvolved == rays == 0 and cones == echoes > 0
    assert (s, c) == pytest.approx((0.977, 0.999), abs=0.002)
