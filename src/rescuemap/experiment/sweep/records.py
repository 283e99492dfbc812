"""A sweep's records and its output folder (format ``rescuemap-sweep``, version 1).

Layout::

    manifest.json          the sweep's configuration and the visibility version that judges its records;
                           written first, checked on --resume
    records/TASK.json      one record per task (SweepRecord), written once: the journal of the sweep
    sweep.json             every record with its factors, the metrics' directions, the timing; written last
    sweep.md sweep.html    the report, with figures/*.png

A record is a flat JSON object: the task's name, its factors (:meth:`SweepTask.params`), its metrics (an
object, NaN written as null so that any JSON reader takes the file) and the seconds it took. A record is
published once (:func:`rescuemap.atomic.write_text_once`): a task run again because its worker died finds its
record there and leaves it, so each task has exactly one record whatever happened to the workers.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rescuemap.atomic import write_text_atomic, write_text_once
from rescuemap.errors import ConfigError, MapFormatError
from rescuemap.experiment.folder import start_manifest, tables_digest
from rescuemap.experiment.sweep.config import SweepConfig, sweep_from_dict
from rescuemap.experiment.sweep.evaluation import BETTER, Metrics
from rescuemap.experiment.sweep.plan import SweepTask
from rescuemap.experiment.visibility import VISIBILITY_VERSION

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "SweepFolder", "SweepRecord", "SweepResults"]

FORMAT_NAME = "rescuemap-sweep"
FORMAT_VERSION = 1
#: What a resume checks in the manifest beside the configuration, with what a manifest without the key was.
_SAME = {"visibility_version": "a sweep of before manifests named it: version 4 or older possible"}


def _json_number(v: float) -> float | None:
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class SweepRecord:
    """A finished task: which one, its metrics and the seconds it took on its worker."""

    task: SweepTask
    metrics: Metrics
    seconds: float

    @property
    def name(self) -> str:
        return self.task.name

    def to_dict(self) -> dict[str, Any]:
        return {
            "task": self.task.name,
            **self.task.params(),
            "metrics": {k: _json_number(v) for k, v in self.metrics.items()},
            "seconds": self.seconds,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SweepRecord:
        """The record that :meth:`to_dict` wrote as ``data``.

        Raises:
            MapFormatError: a key is missing or left over, a factor is refused, a metric is not a number, or
                the name is not the task's.
        """
        data = dict(data)
        try:
            name, metrics, seconds = data.pop("task"), data.pop("metrics"), data.pop("seconds")
        except KeyError as err:
            raise MapFormatError(f"missing key {err.args[0]!r}") from err
        try:
            task = SweepTask.from_params(data)
        except ConfigError as err:
            raise MapFormatError(str(err)) from err
        if name != task.name:
            raise MapFormatError(f"the record is named {name!r} but its factors are those of {task.name!r}")
        if not isinstance(metrics, dict) or not all(
            v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in metrics.values()
        ):
            raise MapFormatError(f"metrics must be an object of numbers (or null), got {metrics!r}")
        if isinstance(seconds, bool) or not isinstance(seconds, int | float):
            raise MapFormatError(f"seconds must be a number, got {seconds!r}")
        values = {str(k): math.nan if v is None else v for k, v in metrics.items()}
        return cls(task, values, float(seconds))

    def same_result(self, other: SweepRecord) -> bool:
        """Whether the two records hold the same task and the same metrics (NaN equal to NaN), timing aside."""
        a, b = self.metrics, other.metrics
        same = a.keys() == b.keys() and all(a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])) for k in a)
        return self.task == other.task and same


@dataclass(frozen=True)
class SweepResults:
    """``sweep.json``: the configuration, every record in the plan's order, and the timing of the process that
    finished the sweep (its wall time, the workers it ran on, whether it resumed an interrupted one)."""

    config: SweepConfig
    records: tuple[SweepRecord, ...]
    seconds: float
    workers: int
    resumed: bool
    format: str = field(default=FORMAT_NAME)
    version: int = field(default=FORMAT_VERSION)

    @property
    def metrics(self) -> list[str]:
        """The metrics the records hold, in the order of their first record."""
        seen: dict[str, None] = {}
        for r in self.records:
            seen.update(dict.fromkeys(r.metrics))
        return list(seen)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": self.format,
            "version": self.version,
            "config": self.config.to_dict(),
            "tasks": len(self.records),
            "metrics": [{"name": m, "better": BETTER.get(m)} for m in self.metrics],
            "timing": {"seconds": self.seconds, "workers": self.workers, "resumed": self.resumed},
            "records": [r.to_dict() for r in self.records],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SweepResults:
        """What :meth:`to_dict` wrote.

        Raises:
            MapFormatError: another format or version, a key missing, or a record refused.
        """
        if not isinstance(data, Mapping) or (data.get("format"), data.get("version")) != (FORMAT_NAME, FORMAT_VERSION):
            raise MapFormatError(f"not a {FORMAT_NAME} file of version {FORMAT_VERSION}")
        try:
            timing = data["timing"]
            config = sweep_from_dict(data["config"])
            records = tuple(SweepRecord.from_dict(r) for r in data["records"])
            return cls(config, records, float(timing["seconds"]), int(timing["workers"]), bool(timing["resumed"]))
        except (KeyError, TypeError, ConfigError) as err:
            raise MapFormatError(f"not a sweep's results ({err!r})") from err


@dataclass(frozen=True)
class SweepFolder:
    """The output folder of a sweep at ``root`` (see the module docstring)."""

    root: Path

    @property
    def manifest(self) -> Path:
        return self.root / "manifest.json"

    @property
    def records(self) -> Path:
        return self.root / "records"

    @property
    def results(self) -> Path:
        return self.root / "sweep.json"

    def record(self, name: str) -> Path:
        """The record file of task ``name``."""
        return self.records / f"{name}.json"

    def start(self, config: SweepConfig, tasks: int, *, resume: bool) -> None:
        """Make the folder and write its manifest, or, with ``resume``, check the one there.

        Raises:
            ConfigError: the folder holds a sweep and ``resume`` is false, or its manifest is unreadable, was
                written for another configuration, or names another visibility version than
                :data:`~rescuemap.experiment.visibility.VISIBILITY_VERSION` (or none: a sweep of before
                manifests named it, whose records may have been judged against version 4's masks).
        """
        self.records.mkdir(parents=True, exist_ok=True)
        tables = config.to_dict()
        manifest = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "config": tables,
            "config_sha256": tables_digest(tables),
            "tasks": tasks,
            "visibility_version": VISIBILITY_VERSION,
        }
        # A task's masks are made in memory, not read from the folder: the manifest says which version judged its
        # records, so that a resume by another version does not add records judged against other masks.
        start_manifest(self.manifest, manifest, resume=resume, what="a sweep", same=_SAME)

    def finished(self, tasks: Iterable[SweepTask]) -> set[str]:
        """The names of ``tasks`` whose record exists (one listing of the folder, not one look-up a task)."""
        there = {p.stem for p in self.records.glob("*.json")} if self.records.is_dir() else set()
        return {t.name for t in tasks if t.name in there}

    def write_record(self, record: SweepRecord) -> bool:
        """Publish ``record`` unless its task has one already; returns whether this call wrote it."""
        text = json.dumps(record.to_dict(), indent=1, allow_nan=False) + "\n"
        return write_text_once(self.record(record.name), text)

    def read_record(self, name: str) -> SweepRecord:
        """The record of task ``name``.

        Raises:
            MapFormatError: the file is missing, not JSON, or not a sweep's record; the message names it.
        """
        path = self.record(name)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError as err:
            raise MapFormatError(f"{path}: no such record (the task did not finish)") from err
        except (OSError, ValueError) as err:
            raise MapFormatError(f"{path}: not readable JSON ({err})") from err
        if not isinstance(data, dict):
            raise MapFormatError(f"{path}: not a sweep's record (a JSON {type(data).__name__})")
        try:
            return SweepRecord.from_dict(data)
        except MapFormatError as err:
            raise MapFormatError(f"{path}: not a sweep's record: {err}") from err

    def write_results(self, results: SweepResults) -> None:
        """Write ``sweep.json``."""
        write_text_atomic(self.results, json.dumps(results.to_dict(), indent=1, allow_nan=False) + "\n")

    def read_results(self) -> SweepResults:
        """What ``sweep.json`` holds.

        Raises:
            MapFormatError: the file is missing, not JSON, or not a sweep's results; the message names it.
        """
        try:
            data = json.loads(self.results.read_text(encoding="utf-8"))
            return SweepResults.from_dict(data)
        except (OSError, ValueError) as err:
            raise MapFormatError(f"{self.results}: not readable ({err})") from err
        except MapFormatError as err:
            raise MapFormatError(f"{self.results}: {err}") from err
