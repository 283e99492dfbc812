"""A sweep's records and folder: lossless JSON (NaN as null), strict reading, published once, sweep.json."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from rescuemap.errors import ConfigError, MapFormatError
from rescuemap.experiment.sweep.config import SweepConfig, parse_sweep_config
from rescuemap.experiment.sweep.plan import plan
from rescuemap.experiment.sweep.records import SweepFolder, SweepRecord, SweepResults
from rescuemap.experiment.visibility import VISIBILITY_VERSION

from ._records import BAYES, record

SWEEP = parse_sweep_config('[sweep]\narenas = ["yellow"]\npositions = ["1"]\nsensors = ["ir"]\n')


def test_a_record_reads_back_and_writes_nan_as_null() -> None:
    r = record("2", fusion=BAYES, f1=0.5, voxels=1234, chamfer_mean_m=math.nan)
    data = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert data["metrics"] == {"f1": 0.5, "voxels": 1234, "chamfer_mean_m": None}
    assert data["task"] == r.name == "yellow-0-p2-n0-x1.0-sonar-bayes-murphy-r0.1"
    assert data["fusion"] == {"name": "bayes", "prior": 0.98} and data["method"] == "bayes · murphy"
    back = SweepRecord.from_dict(data)
    assert back.same_result(r) and back.task == r.task and isinstance(back.metrics["voxels"], int)
    assert not back.same_result(record("2", fusion=BAYES, f1=0.6, voxels=1234, chamfer_mean_m=math.nan))


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda d: d.pop("seconds"), "missing key 'seconds'"),
        (lambda d: d.update(task="other"), "named 'other' but its factors are those of 'yellow-0-p1"),
        (lambda d: d.update(metrics={"f1": "high"}), "metrics must be an object of numbers"),
        (lambda d: d.update(sensor="radar"), "sensor must be one of sonar, ir, both"),
        (lambda d: d.update(extra=1), "not those of a task"),
    ],
)
def test_a_bad_record_is_refused(change: object, match: str) -> None:
    data = record(f1=0.5).to_dict()
    change(data)  # type: ignore[operator]
    with pytest.raises(MapFormatError, match=match):
        SweepRecord.from_dict(data)


def test_the_folder_publishes_once_and_names_what_it_cannot_read(tmp_path: Path) -> None:
    folder = SweepFolder(tmp_path / "s")
    folder.start(SWEEP, 3, resume=False)
    with pytest.raises(ConfigError, match="already holds a sweep: pass --resume"):
        folder.start(SWEEP, 3, resume=False)
    folder.start(SWEEP, 3, resume=True)
    with pytest.raises(ConfigError, match="run with another configuration"):
        folder.start(SweepConfig(), 3, resume=True)
    tasks = plan(SWEEP)
    first = record(f1=0.5)
    assert folder.write_record(first) and not folder.write_record(record(f1=0.9))  # the first one stays
    assert folder.read_record(first.name).metrics == {"f1": 0.5}
    assert folder.finished(tasks) == set()
    folder.record(tasks[0].name).write_text("{")
    assert folder.finished(tasks) == {tasks[0].name}
    with pytest.raises(MapFormatError, match=rf"{tasks[0].name}\.json: not readable JSON"):
        folder.read_record(tasks[0].name)
    with pytest.raises(MapFormatError, match=rf"{tasks[1].name}\.json: no such record"):
        folder.read_record(tasks[1].name)


def test_sweep_json_holds_every_record_and_the_metrics_directions(tmp_path: Path) -> None:
    folder = SweepFolder(tmp_path)
    records = (record(f1=0.5, voxels=10), record("2", f1=math.nan, voxels=12, novel=3.0))
    results = SweepResults(SWEEP, records, 12.5, 2, False)
    folder.write_results(results)
    data = json.loads(folder.results.read_text())
    assert data["tasks"] == 2 and data["timing"] == {"seconds": 12.5, "workers": 2, "resumed": False}
    assert data["metrics"] == [
        {"name": "f1", "better": "higher"}, {"name": "voxels", "better": None}, {"name": "novel", "better": None},
    ]  # fmt: skip
    back = folder.read_results()
    assert back.config == SWEEP and all(a.same_result(b) for a, b in zip(back.records, records, strict=True))
    folder.results.write_text(json.dumps({**data, "version": 9}))
    with pytest.raises(MapFormatError, match=r"sweep\.json: not a rescuemap-sweep file of version 1"):
        folder.read_results()


@pytest.mark.parametrize(
    ("old", "was"),
    [
        (4, "visibility_version 4"),
        (None, "visibility_version not recorded (a sweep of before manifests named it: version 4 or older possible)"),
    ],
)
def test_a_resume_over_records_judged_against_other_masks_is_refused(tmp_path: Path, old: int | None, was: str) -> None:
    """A task's masks are made in memory: a sweep begun by a version of the masks before first-echo masks (4), or
    by one whose manifest did not say (before it recorded the version), would mix records judged against the
    old masks with new ones. Its manifest is fabricated as such a version wrote it."""
    folder = SweepFolder(tmp_path / "s")
    folder.start(SWEEP, 3, resume=False)
    manifest = json.loads(folder.manifest.read_text())
    assert manifest["visibility_version"] == VISIBILITY_VERSION == 5
    if old is None:
        del manifest["visibility_version"]
    else:
        manifest["visibility_version"] = old
    folder.manifest.write_text(json.dumps(manifest))
    folder.write_record(record(f1=0.5))
    message = f"{folder.manifest}: the sweep there has {was}, this is 5: its records would be mixed with others"
    with pytest.raises(ConfigError, match=re.escape(message)):
        folder.start(SWEEP, 3, resume=True)
