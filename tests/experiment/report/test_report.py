"""The report's projection and its refusal of a corrupt map."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rescuemap.errors import ArrayError, MapFormatError
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.records import Results
from rescuemap.experiment.report import write_report
from rescuemap.experiment.report.figures import iso_projection

from .._records import run_record


def test_iso_projection_seen_from_the_east_at_the_horizon() -> None:
    # Azimuth 0, elevation 0: the eye looks west along -x; right is +y, up is +z, and depth grows westward.
    q = iso_projection(np.array([[1.0, 2.0, 3.0], [-1.0, 0.0, 0.0]]), azim_rad=0.0, elev_rad=0.0)
    np.testing.assert_allclose(q, [[2.0, 3.0, -1.0], [0.0, 0.0, 1.0]], atol=1e-15)
    with pytest.raises(ArrayError, match=r"points must have shape \(n, 3\), got \(2,\)"):
        iso_projection(np.array([1.0, 2.0]))


def test_a_corrupt_map_stops_the_report_with_its_name(tmp_path: Path) -> None:
    config = replace(ExperimentConfig(), positions=("1",), sensors=("ir",))
    record = run_record("1", "ir", "dumb", 0.01, 0.5)
    results = Results(config=config, runs=(record,), variants=(), weighted=(), dumb_minus_bayes=(), scans=())
    (tmp_path / "maps").mkdir()
    (tmp_path / record.noisy.map).write_bytes(b"not a map")
    with pytest.raises(MapFormatError, match=r"p1_ir_dumb_noisy\.npz: "):
        write_report(tmp_path, results, config, cpu=False, hero=False)
