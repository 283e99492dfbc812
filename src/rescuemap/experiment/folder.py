"""The experiment's output folder: where each of its files lives, and the JSON files of our own in it.

Layout (every file written atomically: a temporary name, then renamed)::

    manifest.json                the configuration and the plan; written first, checked on --resume
    truth_aA.npz                 arena seed A's true surface voxels on the map grid (experiment.truthfile)
    scans/aA_position_N.npz      one scan per arena seed and position (noisy and ideal readings, poses)
    scans/aA_position_N.json     the scan's record (ScanRecord)
    scans/aA_position_N_visible.npz  what the scan could see (experiment.visibility)
    maps/CELL_reference.npz      a cell's reference map (rescuemap map files), and its record
    runs/CELL_reference.json     (MapRecord), shared by the cell's seeds
    maps/RUN_noisy.npz           the test map of a run, kept for noise seed 0 only
    runs/RUN.json                the record of a finished run (RunRecord): the journal of the experiment
    results.json                 every record and the tables (Results); written last

A scan or a run is finished when its JSON record exists, so an interrupted experiment resumes from the
records. The JSON files are those of :mod:`rescuemap.experiment.records` (``manifest.json`` and
``results.json`` carry its format name and version), written with an indent of 1 and NaN where a figure is
not defined.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar

from rescuemap.atomic import write_text_atomic
from rescuemap.errors import ConfigError, MapFormatError
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.keyed import Keyed
from rescuemap.experiment.records import FORMAT_NAME, FORMAT_VERSION, MapRecord, Results, RunRecord, ScanRecord

__all__ = ["ExperimentFolder", "config_digest", "map_file", "start_manifest", "tables_digest"]

_R = TypeVar("_R", bound=Keyed)


def map_file(name: str, kind: Literal["reference", "noisy"]) -> str:
    """Where the ``kind`` map of a cell (reference) or run (noisy) ``name`` is, relative to the folder (as the
    records name it)."""
    return f"maps/{name}_{kind}.npz"


def config_digest(config: ExperimentConfig) -> str:
    """The SHA-256 of the configuration's tables: the manifest's check that a folder holds this experiment."""
    return tables_digest(config.to_dict())


def tables_digest(tables: dict[str, Any]) -> str:
    """The SHA-256 of a configuration's TOML-shaped tables (key order aside)."""
    return hashlib.sha256(json.dumps(tables, sort_keys=True).encode()).hexdigest()


def start_manifest(
    path: Path, manifest: dict[str, Any], *, resume: bool, what: str, same: dict[str, str] | None = None
) -> None:
    """Write ``manifest`` (whose ``config_sha256`` names the configuration) to ``path``, or, with ``resume``,
    check that the manifest there names the same configuration; ``what`` says what the folder holds. ``same``:
    further keys of ``manifest`` the one there must hold with the same value, each with what a manifest without
    it (written before manifests held it) may have been.

    Raises:
        ConfigError: the folder holds one (``what``) and ``resume`` is false, or its manifest is unreadable,
            of another format version, was written for another configuration, or differs in a key of ``same``
            (the message names the folder, the key and both values).
    """
    root = path.parent
    if path.exists():
        if not resume:
            raise ConfigError(f"{root} already holds {what}: pass --resume to go on with it, or another --out")
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise ConfigError(f"{path}: unreadable manifest ({err})") from err
        if isinstance(old, dict) and "version" in old and old["version"] != manifest.get("version"):
            # Its records lack keys this version writes (or hold ones it does not): they would be refused one
            # by one, hours in.
            raise ConfigError(
                f"{path}: the {what.split()[-1]} there was written in format version {old.get('version')}, this "
                f"is version {manifest.get('version')}; use another --out"
            )
        if not isinstance(old, dict) or old.get("config_sha256") != manifest["config_sha256"]:
            raise ConfigError(
                f"{path}: the {what.split()[-1]} there was run with another configuration; use another --out"
            )
        for key, before in (same or {}).items():
            if key not in old or old[key] != manifest[key]:
                was = f"{old[key]!r}" if key in old else f"not recorded ({before})"
                raise ConfigError(
                    f"{path}: the {what.split()[-1]} there has {key} {was}, this is {manifest[key]!r}: its records "
                    "would be mixed with others; use another --out"
                )
        return
    write_text_atomic(path, json.dumps(manifest, indent=1) + "\n")


@dataclass(frozen=True)
class ExperimentFolder:
    """The output folder at ``root`` (see the module docstring)."""

    root: Path

    @property
    def manifest(self) -> Path:
        return self.root / "manifest.json"

    def truth(self, arena_seed: int) -> Path:
        """The truth file of arena seed ``arena_seed``."""
        return self.root / f"truth_a{arena_seed}.npz"

    @property
    def results(self) -> Path:
        return self.root / "results.json"

    def scan(self, arena_seed: int, position: str) -> Path:
        """The scan file of ``position`` in the arena of ``arena_seed``."""
        return self.root / "scans" / f"a{arena_seed}_position_{position}.npz"

    def scan_record(self, arena_seed: int, position: str) -> Path:
        return self.root / "scans" / f"a{arena_seed}_position_{position}.json"

    def visibility(self, arena_seed: int, position: str) -> Path:
        """What the scan of ``position`` in the arena of ``arena_seed`` could see."""
        return self.root / "scans" / f"a{arena_seed}_position_{position}_visible.npz"

    def reference_record(self, cell: str) -> Path:
        return self.root / "runs" / f"{cell}_reference.json"

    def run_record(self, run: str) -> Path:
        return self.root / "runs" / f"{run}.json"

    def create(self) -> None:
        """Make the folder and its sub-folders (those that exist are kept)."""
        for sub in ("scans", "maps", "runs"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)

    def start(self, config: ExperimentConfig, runs: list[str], *, resume: bool) -> None:
        """Write the manifest of ``config`` and its ``runs``, or, with ``resume``, check the one there.

        Raises:
            ConfigError: the folder holds an experiment and ``resume`` is false, or its manifest is unreadable
                or was written for another configuration.
        """
        manifest = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "config": config.to_dict(),
            "config_sha256": config_digest(config),
            "runs": runs,
        }
        start_manifest(self.manifest, manifest, resume=resume, what="an experiment")

    def write_scan(self, record: ScanRecord) -> None:
        """Write a scan's record (which marks the scan finished)."""
        path = self.scan_record(record.arena_seed, record.position)
        write_text_atomic(path, json.dumps(record.to_dict(), indent=1) + "\n")

    def read_scan(self, arena_seed: int, position: str) -> ScanRecord:
        """The record of ``position``'s scan in the arena of ``arena_seed``.

        Raises:
            MapFormatError: the file is missing, not JSON, or not a scan record; the message names it.
        """
        return _read(self.scan_record(arena_seed, position), ScanRecord)

    def write_reference(self, cell: str, record: MapRecord) -> None:
        """Write the record of a cell's reference map (shared by its seeds' runs)."""
        write_text_atomic(self.reference_record(cell), json.dumps(record.to_dict(), indent=1, allow_nan=True) + "\n")

    def read_reference(self, cell: str) -> MapRecord:
        """The record of a cell's reference map.

        Raises:
            MapFormatError: the file is missing, not JSON, or not a map record; the message names it.
        """
        return _read(self.reference_record(cell), MapRecord)

    def write_run(self, record: RunRecord) -> None:
        """Write a run's record (which marks the run finished)."""
        write_text_atomic(self.run_record(record.name), json.dumps(record.to_dict(), indent=1, allow_nan=True) + "\n")

    def read_run(self, run: str) -> RunRecord:
        """The record of the run ``run``.

        Raises:
            MapFormatError: the file is missing, not JSON, or not a run record; the message names it.
        """
        return _read(self.run_record(run), RunRecord)

    def write_results(self, results: Results) -> None:
        """Write ``results.json``."""
        write_text_atomic(self.results, json.dumps(results.to_dict(), indent=1, allow_nan=True) + "\n")

    def read_results(self) -> Results:
        """What ``results.json`` holds.

        Raises:
            MapFormatError: the file is missing, not JSON, of another format or version, or does not hold what
                :class:`~rescuemap.experiment.records.Results` does; the message names it.
        """
        results = _read(self.results, Results)
        if (results.format, results.version) != (FORMAT_NAME, FORMAT_VERSION):
            raise MapFormatError(
                f"{self.results}: format {results.format!r} version {results.version} is not "
                f"{FORMAT_NAME!r} version {FORMAT_VERSION}"
            )
        return results


def _read(path: Path, kind: type[_R]) -> _R:
    try:
        data: Any = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise MapFormatError(f"{path}: no such file") from err
    except (OSError, ValueError) as err:
        raise MapFormatError(f"{path}: not readable JSON ({err})") from err
    if not isinstance(data, dict):
        raise MapFormatError(f"{path}: not a {kind.__name__} (a JSON {type(data).__name__}, not an object)")
    try:
        return kind.from_dict(data)
    except MapFormatError as err:
        raise MapFormatError(f"{path}: not a {kind.__name__}: {err}") from err
