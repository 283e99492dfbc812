"""Calibrating the learned inverse model on simulator labels: scan, label the voxels a beam touches, fit, and
calibrate the fit for fusion.

For each training scene (arena, position) the agent scans in the simulator (:func:`~.work.scan_position`); each
reading of each sensor becomes the voxels of its cone or line (:func:`~rescuemap.mapping.sensor_model.
reading_voxels`, the map's own discretisation) and each voxel a row of features
(:func:`~rescuemap.mapping.models.learned.features`) with a label from the true geometry
(:meth:`~.truth.Truth.distance_at`): **occupied** when the voxel is a true surface voxel, **free** when it lies
farther than the evaluation's tolerance from every surface, and left out in between: there a map's occupied
voxel is judged right (it is within the tolerance of a surface) but earns no completeness, so such a voxel
should pull the fit neither way. (Calling them occupied, as the first release did, put most of a cone's
Region II tail and the voxels just before every IR hit on the occupied side.)

One logistic regression per beam kind and region (:func:`~rescuemap.mapping.models.learned.fit_logistic`, the
samples as they come, not reweighted) gives ``P(occupied | one reading)``. That is not yet what a map should
add: a log-odds map sums every reading's term from a prior of 0.5, and a voxel of a wall is in a cone's band
for many readings, each of which alone rates it at ``P`` well below 0.5 (most of an arc is not the wall).
**Fusion calibration** shifts the Region I intercept of each beam kind by an offset chosen on the training
scenes' maps (log-odds fusion with its default clamps, the held-out stops left out as the experiment does):
the one with the best mean ``f1_own`` (coverage-aware F1 against the sensor's own visible-surface mask,
:func:`~.evaluate.truth_metrics`) of the maps of that kind's sensor alone (the sonar's for the cone, the IR's
for the line), **subject to** the held-out beams' ``false_free_rate`` (free meaning P <= 0.5,
:data:`~.metrics.FREE_AT_MOST`), mean over the training scenes, within :data:`MAX_FALSE_FREE_RATE`: the IR's
maps' for the line; for the cone the sonar's and the fused maps', judged with the line's offset already chosen.
Unbounded, the best F1 came at an offset whose maps called held-out hits free: a cone offset calibrated at twice the
raster's step gave a sonar false-free rate of 0.075 at the experiment's own raster, where a wall voxel that
some reading's Region II put at the lower clamp comes back too slowly under a weak Region I term. The bound is
on the mean, as the issue's target is judged: bounded scene by scene, no line offset could meet it (one training
scene's IR maps call 1.02 % of its held-out hits free at every offset from 0 to +7, a floor the Region I term
does not move; ``dumb``'s IR maps call 1.7 % free on the held-out scenes). The search tries :data:`OFFSETS`, goes
upwards while none meets the bound (a larger offset adds more per echo, and lowers the false-free rate), past
an end while the best allowed one improves, then half and a quarter step either side of the best
(:func:`search_offset`). The offsets depend on how densely the raster samples a surface: the file records the
raster's step, and ``rescuemap calibrate`` calibrates at the experiment's own by default. Region II is left as
fitted: its per-reading term (log-odds about -6) is far beyond the map's lower clamp (-2), so a cone Region II
offset of up to +3 left the sonar maps' f1_own, precision and completeness the same to four decimals at step
factor 2 (+4 cost precision, 0.42 to 0.37), and the false-free rate the same (0.0666, yellow 1) at step 1.

The held-out scenes score the per-reading fit (log-loss and the area under the ROC curve per set); the file
records both lists of scenes, and ``tools/compare_models.py`` measures the maps on the held-out scenes. The
``f1_own`` and false-free rate the offsets are chosen on are judged against the experiment's visibility masks of
the time (since visibility format 5, first echoes: :func:`~.visible.first_echoes`), which the file records
(``fit.visibility``): offsets chosen against other masks are chosen on another F1.

A calibration at the experiment's raster takes tens of CPU minutes (labelling the scenes' readings, then a map
of each training scene per sensor per offset tried); :class:`Progress` keeps what is done, so that an
interrupted run goes on where it stopped (``rescuemap calibrate --resume``).

A voxel's ``r`` is its centre's distance for a cone and its centre's projection on the axis for a line (the
kernel takes the midpoint of the ray's crossing: the two differ by less than half a voxel), clipped into the
band in Region I as the kernel does.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import rankdata

from rescuemap.agent.scan import Scan, build_map
from rescuemap.atomic import write_text_atomic
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import truth_metrics
from rescuemap.experiment.truth import Bounds, Truth
from rescuemap.experiment.visibility import VISIBILITY_FORMAT, VISIBILITY_VERSION, Visibility
from rescuemap.experiment.work import make_truth, make_visibility, map_bounds, scan_position, seeded_scan
from rescuemap.geometry.grid import centers_of
from rescuemap.mapping.fusion import LogOdds
from rescuemap.mapping.models import LEARNED_TERMS, Learned
from rescuemap.mapping.models.learned import FORMAT_VERSION, features, fit_logistic
from rescuemap.mapping.sensor_model import reading_voxels
from rescuemap.mapping.sensors import ReadingStatus, SensorSpec

__all__ = [
    "MASKS",
    "MAX_FALSE_FREE_RATE",
    "MAX_OFFSET",
    "OFFSETS",
    "PROGRESS_FORMAT",
    "PROGRESS_VERSION",
    "Progress",
    "Samples",
    "Trial",
    "calibrate",
    "choose_offset",
    "fusion_offsets",
    "progress_path",
    "run_settings",
    "scene_samples",
    "search_offset",
]

#: The four sets of a learned model, as (beam kind, region).
SETS = (("cone", 1), ("cone", 2), ("line", 1), ("line", 2))
_FIELDS = {("cone", 1): "cone_occupied", ("cone", 2): "cone_free", ("line", 1): "line_occupied",
           ("line", 2): "line_free"}  # fmt: skip


@dataclass
class Samples:
    """Feature rows (n, 5) and labels (n,) bool of each (beam kind, region)."""

    rows: dict[tuple[str, int], list[NDArray[np.float64]]]
    labels: dict[tuple[str, int], list[NDArray[np.bool_]]]

    @classmethod
    def empty(cls) -> Samples:
        return cls({s: [] for s in SETS}, {s: [] for s in SETS})

    def stacked(self, key: tuple[str, int]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        if not self.rows[key]:
            return np.empty((0, LEARNED_TERMS)), np.empty(0, bool)
        return np.concatenate(self.rows[key]), np.concatenate(self.labels[key])


#: Voxels kept per reading and region, drawn at random: a cone at 0.02 m touches tens of thousands, and a
#: scene's readings would not fit in memory otherwise.
PER_READING = 256


def _sensor_samples(
    scan: Scan, name: str, spec: SensorSpec, truth: Truth, tol_m: float, out: Samples, rng: np.random.Generator
) -> None:
    res = truth.resolution_m
    batch = scan.batch(name, ideal=False)
    cone = spec.kind == "cone"
    kind = "cone" if cone else "line"
    for T, d in zip(batch.sensor2world, batch.distance_m, strict=True):
        rv = reading_voxels(spec, T, float(d), res)
        if rv.keys.size == 0:
            continue
        seen = rv.status == ReadingStatus.VALID
        A = float(d) if seen else np.inf
        band = (float(spec.error_at(A)) + (0.5 * res if cone else 0.0)) if seen else 0.0
        v = centers_of(rv.ijk, res) - T[:3, 3]
        axis = T[:3, 0] / np.linalg.norm(T[:3, 0])
        along = v @ axis
        if cone:
            r = np.linalg.norm(v, axis=1)
            alpha = np.arccos(np.clip(along / np.maximum(r, 1e-12), -1.0, 1.0))
        else:
            r = np.where(rv.region == 1, np.clip(along, A - band, A + band), along) if seen else along
            alpha = np.zeros_like(r)
        rows = features(r, alpha, rv.region, reading=A, band=band, max_range=spec.max_range_m,
                        half_angle=spec.half_angle_rad)  # fmt: skip
        dist = truth.distance_at(rv.keys)
        label = dist <= 0.0
        known = label | (dist > tol_m)  # the voxels in between are left out (module doc)
        for reg in (1, 2):
            sel = np.flatnonzero((rv.region == reg) & known)
            if sel.size > PER_READING:
                sel = rng.choice(sel, PER_READING, replace=False)
            if sel.size:
                out.rows[kind, reg].append(rows[sel])
                out.labels[kind, reg].append(label[sel])


def scene_samples(config: ExperimentConfig, scan: Scan, truth: Truth, out: Samples, seed: int = 0) -> None:
    """Add the labelled feature rows of every reading of ``scan`` (both sensors, noisy readings; at most
    :data:`PER_READING` labelled voxels per reading and region, drawn with ``seed``) to ``out`` (labels: module
    doc)."""
    tol_m = config.evaluation.tolerance_voxels * truth.resolution_m
    rng = np.random.default_rng(seed)
    for name, spec in config.specs.items():
        _sensor_samples(scan, name, spec, truth, tol_m, out, rng)


def _scores(c: NDArray[np.float64], X: NDArray[np.float64], y: NDArray[np.bool_]) -> dict[str, float]:
    """A set's ``log_loss`` (mean, every sample alike, as fitted) and ``auc`` (the chance that an occupied sample
    is rated above a free one, ties half): a plain fit of a rare class rates every sample below 0.5, so an
    accuracy at 0.5 would say nothing."""
    if y.size == 0 or y.all() or not y.any():
        return {"samples": int(y.size), "occupied": int(y.sum())}
    z = X @ c
    p = 1.0 / (1.0 + np.exp(-np.clip(z, -20.0, 20.0)))
    loss = -float(np.mean(np.where(y, np.log(p), np.log1p(-p))))
    ranks = rankdata(z)
    pos = int(y.sum())
    auc = (float(ranks[y].sum()) - pos * (pos + 1) / 2) / (pos * (y.size - pos))
    return {"samples": int(y.size), "occupied": pos, "log_loss": round(loss, 4), "auc": round(auc, 4)}


def _fit(X: NDArray[np.float64], y: NDArray[np.bool_], key: tuple[str, int]) -> NDArray[np.float64]:
    """The logistic fit of a set, or, when its samples are all of one class (a wide cone's Region II on a coarse
    grid holds no surface voxel: nothing solid lies before a first echo), the constant rate of the rule of
    succession, ``(k + 1) / (n + 2)`` for ``k`` occupied of ``n``.

    Raises:
        ConfigError: the set has no sample at all.
    """
    if y.size == 0:
        raise ConfigError(f"no {key[0]} voxel in Region {'I' * key[1]} of any training reading: nothing to fit")
    if y.all() or not y.any():
        c = np.zeros(X.shape[1])
        c[0] = math.log((y.sum() + 1.0) / (y.size - y.sum() + 1.0))
        return c
    return fit_logistic(X, y)


#: The Region I intercept offsets fusion calibration tries first (module doc); when the best allowed one is at an
#: end, it goes on past that end a step at a time while the maps improve, or upwards until one is allowed (up to
#: :data:`MAX_OFFSET`), then tries half a step and a quarter step either side of the best.
OFFSETS = (-1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
MAX_OFFSET = 10.0
#: The held-out beams' false-free rate (free meaning P <= :data:`~.metrics.FREE_AT_MOST`), mean over the training
#: scenes, that the maps may not exceed at the chosen offsets: issue 15's target.
MAX_FALSE_FREE_RATE = 0.01
#: Which map judges each beam kind's offset: the map of the sensor of that kind alone.
_SENSOR_OF = {"cone": "sonar", "line": "ir"}
#: The maps whose false-free rate bounds each kind's offset: the cone's also bounds the fused map (whose
#: false-free voxels are mostly the sonar's), judged with the line's offset already chosen.
_BOUNDED_BY = {"cone": ("sonar", "both"), "line": ("ir",)}


@dataclass(frozen=True)
class _Scene:
    """What fusion calibration needs of a training scene: its configuration, its scan (without the held-out
    stops), what it could see, its truth and its map box."""

    config: ExperimentConfig
    scan: Scan
    vis: Visibility
    truth: Truth
    bounds: Bounds


@dataclass(frozen=True)
class Trial:
    """How the training maps did at one offset: the mean ``f1_own`` of the kind's sensor's maps over the scenes,
    and the higher of the mean ``false_free_rate`` of each map that bounds the kind (:data:`_BOUNDED_BY`; the
    fused maps are not built once the sensor's own break the bound)."""

    f1_own: float
    false_free_rate: float


def _shifted(model: Learned, kind: str, offset: float) -> Learned:
    c = getattr(model, f"{kind}_occupied")
    change: dict[str, Any] = {f"{kind}_occupied": (c[0] + offset, *c[1:])}
    return replace(model, **change)


def _judged(model: Learned, sensor: str, scenes: Sequence[_Scene]) -> tuple[float, float]:
    """The mean ``f1_own`` and the mean held-out ``false_free_rate`` of the training scenes' maps of ``sensor``."""
    f1, ffr = [], []
    for s in scenes:
        m = build_map(s.scan, sensor, ideal=False, fusion=LogOdds(), specs=dict(s.config.specs),
                      resolution_m=s.config.map.resolution_m, model=model, bounds_m=s.bounds)  # fmt: skip
        j = truth_metrics(m, s.truth, s.vis, tolerance_voxels=s.config.evaluation.tolerance_voxels, sensor=sensor)
        f1.append(j.truth.f1_own)
        ffr.append(j.heldout.false_free_rate)
    return float(np.mean(f1)), float(np.mean(ffr))


def _trial(model: Learned, kind: str, scenes: Sequence[_Scene], max_false_free_rate: float) -> Trial:
    f1, ffr = _judged(model, _SENSOR_OF[kind], scenes)
    for sensor in _BOUNDED_BY[kind][1:]:
        if ffr > max_false_free_rate:  # out of bounds already: the other maps cannot let it in
            break
        ffr = max(ffr, _judged(model, sensor, scenes)[1])
    return Trial(f1, ffr)


def choose_offset(tried: Mapping[float, Trial], max_false_free_rate: float = MAX_FALSE_FREE_RATE) -> float | None:
    """The offset of ``tried`` with the best ``f1_own`` among those whose ``false_free_rate`` is within
    ``max_false_free_rate`` (the smallest of equals), or None if none is."""
    allowed = sorted(b for b, t in tried.items() if t.false_free_rate <= max_false_free_rate)
    return max(allowed, key=lambda b: tried[b].f1_own) if allowed else None


def search_offset(
    judge: Callable[[float], Trial], max_false_free_rate: float = MAX_FALSE_FREE_RATE
) -> tuple[float, bool, dict[float, Trial]]:
    """The offset to ship for one beam kind, whether it meets the bound, and every offset tried with its trial
    (``judge(offset)``; module doc). When no offset up to :data:`MAX_OFFSET` meets the bound (a sensor whose
    maps miss held-out hits whatever a reading adds), the one with the lowest false-free rate, and False."""
    tried = {b: judge(b) for b in OFFSETS}

    def step_to(b: float) -> bool:
        """Try ``b``; whether it is new and within the search's range."""
        if b in tried or abs(b) > MAX_OFFSET:
            return False
        tried[b] = judge(b)
        return True

    best = choose_offset(tried, max_false_free_rate)
    while best is None and step_to(max(tried) + 1.0):  # a larger offset lowers the false-free rate
        best = choose_offset(tried, max_false_free_rate)
    while best is not None and best in (min(tried), max(tried)):  # the best at an end: go on past it
        if not step_to(best + (1.0 if best == max(tried) else -1.0)):
            break
        new = choose_offset(tried, max_false_free_rate)
        if new == best:
            break
        best = new
    for half in (0.5, 0.25):
        if best is not None:
            for b in (best - half, best + half):
                step_to(b)
            best = choose_offset(tried, max_false_free_rate)
    if best is None:
        return min(sorted(tried), key=lambda b: tried[b].false_free_rate), False, tried
    return best, True, tried


def fusion_offsets(
    model: Learned,
    scenes: Sequence[_Scene] | Callable[[], Sequence[_Scene]],
    *,
    max_false_free_rate: float = MAX_FALSE_FREE_RATE,
    on_trial: Callable[[str, float, Trial], None] | None = None,
    known: Mapping[str, Mapping[float, Trial]] | None = None,
) -> tuple[Learned, dict[str, Any]]:
    """``model`` with each beam kind's Region I intercept shifted by the offset whose training maps score the
    best ``f1_own`` with their mean false-free rate within ``max_false_free_rate`` (module doc), and the table
    of what was tried: per kind, the chosen ``offset``, its ``f1_own`` and ``false_free_rate``, the bound and
    whether it was met, and each ``tried`` offset's ``[offset, f1_own, false_free_rate]``. ``on_trial`` hears
    of each trial judged as it ends. ``known`` holds trials judged before (per kind, by offset: a run resumed,
    :class:`Progress`), taken as they are; ``scenes`` may be a function that gives them, called at the first
    trial not known, so that a resumed run whose trials are all known builds no map at all."""
    built: list[Sequence[_Scene]] = []

    def training() -> Sequence[_Scene]:
        if not built:
            built.append(scenes() if callable(scenes) else scenes)
        return built[0]

    table: dict[str, Any] = {}
    for kind in ("line", "cone"):  # the line first: the cone's bound judges the fused map with it
        before = (known or {}).get(kind, {})

        def judge(b: float, kind: str = kind, base: Learned = model, before: Mapping[float, Trial] = before) -> Trial:
            if b in before:
                return before[b]
            t = _trial(_shifted(base, kind, b), kind, training(), max_false_free_rate)
            if on_trial is not None:
                on_trial(kind, b, t)
            return t

        best, met, tried = search_offset(judge, max_false_free_rate)
        model = _shifted(model, kind, best)
        table[kind] = {
            "sensor": _SENSOR_OF[kind],
            "offset": best,
            "f1_own": round(tried[best].f1_own, 4),
            "false_free_rate": round(tried[best].false_free_rate, 4),
            "max_false_free_rate": max_false_free_rate,
            "bound_met": met,
            "bounded_maps": list(_BOUNDED_BY[kind]),
            "tried": [[b, round(tried[b].f1_own, 4), round(tried[b].false_free_rate, 4)] for b in sorted(tried)],
        }
    return model, table


PROGRESS_FORMAT = "rescuemap-calibrate-progress"
PROGRESS_VERSION = 1
#: What the fit table says of the masks the offsets were chosen against (:mod:`~.visibility`).
MASKS = (
    "first echoes: the true surface voxels a sensor's first echo at a mapped stop could have come from "
    "(the sonar's: the voxels its bundle's rays hit within the echo band of the bundle's nearest hit)"
)


def progress_path(out: str | Path) -> Path:
    """Where a calibration into ``out`` keeps its progress: beside it, ``OUT.progress.json``."""
    p = Path(out)
    return p.with_name(p.name + ".progress.json")


def _plain(v: Any) -> Any:
    """``v`` as JSON gives it back (tuples as lists), so that a run's settings compare equal to those read."""
    return json.loads(json.dumps(v))


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


@dataclass
class Progress:
    """What an interrupted calibration had done, kept in a small JSON file (:func:`progress_path`) rewritten
    atomically after each step, so that a run killed at any point goes on from its last step: the fit (the
    coefficients and scores of the four sets: the scenes' labelling, a third of the run, is not done again)
    and every fusion trial judged (per beam kind, offset, ``f1_own`` and ``false_free_rate`` as computed, not
    rounded). A trial costs the training scenes' maps; the search, deterministic, asks for the same offsets in
    the same order, so a resumed run chooses what an uninterrupted one would.

    ``run`` is what the result depends on (:func:`run_settings`); a file of another run is refused.
    """

    path: Path
    run: dict[str, Any]
    fitted: dict[str, Any] | None = None
    trials: dict[str, dict[float, Trial]] = field(default_factory=lambda: {"line": {}, "cone": {}})

    @classmethod
    def load(cls, path: str | Path, run: Mapping[str, Any]) -> Progress:
        """The progress in ``path``, of the run ``run``.

        Raises:
            ConfigError: naming the file: it cannot be read, is not a calibration's progress of this version,
                holds a value out of shape, or is the progress of a run with other settings (naming them).
        """
        p = Path(path)
        try:
            table = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ConfigError(f"{p}: not a calibration's progress ({type(err).__name__}: {err})") from err
        if not isinstance(table, dict) or table.get("format") != PROGRESS_FORMAT:
            raise ConfigError(f"{p}: not a calibration's progress (format is not {PROGRESS_FORMAT!r})")
        if table.get("version") != PROGRESS_VERSION:
            raise ConfigError(f"{p}: progress version {table.get('version')!r}, this release resumes version "
                              f"{PROGRESS_VERSION}: start afresh")  # fmt: skip
        mine, theirs = _plain(dict(run)), table.get("run")
        if mine != theirs:
            keys = sorted(set(mine) | set(theirs if isinstance(theirs, dict) else {}))
            differ = [k for k in keys if not isinstance(theirs, dict) or mine.get(k) != theirs.get(k)]
            raise ConfigError(f"{p}: the progress of a calibration with other settings ({', '.join(differ)} "
                              "differ): it cannot be resumed with these")  # fmt: skip
        fitted = table.get("fit")
        if fitted is not None:
            coefs = fitted.get("coefficients") if isinstance(fitted, dict) else None
            ok = isinstance(coefs, dict) and isinstance(fitted.get("scores"), dict) and all(
                isinstance(coefs.get(f), list) and len(coefs[f]) == LEARNED_TERMS and all(map(_finite, coefs[f]))
                for f in _FIELDS.values()
            )  # fmt: skip
            if not ok:
                raise ConfigError(f"{p}: its 'fit' must hold 'coefficients' ({LEARNED_TERMS} finite numbers for "
                                  f"each of {', '.join(_FIELDS.values())}) and 'scores'")  # fmt: skip
        trials: dict[str, dict[float, Trial]] = {"line": {}, "cone": {}}
        recorded = table.get("trials", {})
        for kind in trials:
            rows = recorded.get(kind, []) if isinstance(recorded, dict) else None
            if not isinstance(rows, list):
                raise ConfigError(f"{p}: trials.{kind} must be a list of [offset, f1_own, false_free_rate]")
            for row in rows:
                if not (isinstance(row, list) and len(row) == 3 and all(map(_finite, row))):
                    raise ConfigError(f"{p}: trials.{kind} holds {row!r}, not [offset, f1_own, false_free_rate]")
                trials[kind][float(row[0])] = Trial(float(row[1]), float(row[2]))
        return cls(p, dict(mine), fitted, trials)

    def save(self) -> None:
        """Write the progress, atomically (a kill leaves the previous step's file)."""
        table = {"format": PROGRESS_FORMAT, "version": PROGRESS_VERSION, "run": _plain(self.run), "fit": self.fitted,
                 "trials": {k: [[b, t.f1_own, t.false_free_rate] for b, t in v.items()]
                            for k, v in self.trials.items()}}  # fmt: skip
        write_text_atomic(self.path, json.dumps(table, indent=1) + "\n")

    def record_fit(self, coefficients: Mapping[str, Sequence[float]], scores: Mapping[str, Any]) -> None:
        self.fitted = {"coefficients": {k: list(v) for k, v in coefficients.items()}, "scores": _plain(scores)}
        self.save()

    def record_trial(self, kind: str, offset: float, trial: Trial) -> None:
        self.trials[kind][offset] = trial
        self.save()


def run_settings(
    config: ExperimentConfig,
    train: Sequence[tuple[str, str]],
    heldout: Sequence[tuple[str, str]],
    *,
    no_return_weight: float,
    max_false_free_rate: float,
) -> dict[str, Any]:
    """What a calibration's result depends on: its configuration, scenes, no-return weight and bound, and the
    versions of the labels' and masks' rules (a progress file of an older rule is not resumed)."""
    out: dict[str, Any] = _plain({
        "config": config.to_dict(), "train": list(train), "heldout": list(heldout),
        "no_return_weight": no_return_weight, "max_false_free_rate": max_false_free_rate,
        "model_format": FORMAT_VERSION, "visibility_version": VISIBILITY_VERSION, "per_reading": PER_READING,
    })  # fmt: skip
    return out


def calibrate(
    config: ExperimentConfig,
    train: Sequence[tuple[str, str]],
    heldout: Sequence[tuple[str, str]],
    *,
    no_return_weight: float = 1.0,
    max_false_free_rate: float = MAX_FALSE_FREE_RATE,
    on_scene: Callable[[str, str], None] | None = None,
    on_trial: Callable[[str, float, Trial], None] | None = None,
    progress: Progress | None = None,
) -> tuple[Learned, dict[str, Any]]:
    """Fit a learned model on the scenes ``train`` ((arena, position) pairs) of ``config``'s sensors, grid, raster
    and noise, calibrate it for fusion on the same scenes (each training map's false-free rate within
    ``max_false_free_rate``), and score the per-reading fit on ``heldout``. Returns the model and the ``fit``
    table of its file. ``on_scene`` hears of each scene scanned, ``on_trial`` of each offset tried.
    ``progress`` (of this run: :func:`run_settings`) is given what is done as it is done, and what it holds
    already is not done again (:class:`Progress`).

    Raises:
        ConfigError: no training scene, a scene shared by both lists, an unknown arena or position, or a set
            without samples.
    """
    if not train:
        raise ConfigError("calibration needs at least one training scene")
    if set(train) & set(heldout):
        raise ConfigError(f"scenes both trained on and held out: {sorted(set(train) & set(heldout))}")
    truths: dict[str, Truth] = {}
    scans: dict[tuple[str, str], Scan] = {}

    def scanned(arena: str, position: str) -> tuple[ExperimentConfig, Scan, Truth]:
        cfg = replace(config, arena=arena)
        if arena not in truths:
            truths[arena] = make_truth(cfg)
        if (arena, position) not in scans:
            scans[arena, position] = scan_position(cfg, position)
            if on_scene is not None:
                on_scene(arena, position)
        return cfg, scans[arena, position], truths[arena]

    coefs: dict[str, tuple[float, ...]] = {}
    scores: dict[str, Any] = {}
    if progress is not None and progress.fitted is not None:
        coefs = {f: tuple(v) for f, v in progress.fitted["coefficients"].items()}
        scores = progress.fitted["scores"]
    else:
        samples = {"train": Samples.empty(), "heldout": Samples.empty()}
        for part, names in (("train", train), ("heldout", heldout)):
            for arena, position in names:
                cfg, scan, truth = scanned(arena, position)
                scene_samples(cfg, scan, truth, samples[part])
                if part == "heldout":
                    del scans[arena, position]  # only the training scenes' scans are mapped
        for key in SETS:
            X, y = samples["train"].stacked(key)
            c = _fit(X, y, key)
            coefs[_FIELDS[key]] = tuple(float(v) for v in c)
            Xh, yh = samples["heldout"].stacked(key)
            scores[_FIELDS[key]] = {"train": _scores(c, X, y), "heldout": _scores(c, Xh, yh)}
        del samples
        if progress is not None:
            progress.record_fit(coefs, scores)

    def scenes() -> list[_Scene]:
        out = []
        for arena, position in train:
            cfg, scan, truth = scanned(arena, position)
            vis = make_visibility(cfg, scan, truth)
            out.append(_Scene(cfg, seeded_scan(cfg, scan, 0), vis, truth, map_bounds(cfg)))
        return out

    def heard(kind: str, b: float, t: Trial) -> None:
        if progress is not None:
            progress.record_trial(kind, b, t)
        if on_trial is not None:
            on_trial(kind, b, t)

    model, fusion = fusion_offsets(Learned(no_return_weight=no_return_weight, **coefs), scenes,
                                   max_false_free_rate=max_false_free_rate, on_trial=heard,
                                   known=None if progress is None else progress.trials)  # fmt: skip
    rounded: dict[str, Any] = {f: tuple(round(v, 6) for v in getattr(model, f)) for f in _FIELDS.values()}
    model = replace(model, **rounded)
    fit = {
        "train": [list(s) for s in train],
        "heldout": [list(s) for s in heldout],
        "labels": f"occupied: a true surface voxel; free: farther than {config.evaluation.tolerance_voxels} "
        "voxel(s) from every true surface; the voxels in between left out",
        "resolution_m": config.map.resolution_m,
        "scan_step_rad": config.scan.step_rad,
        "scores": scores,
        "fusion": fusion,
        "visibility": {"format": VISIBILITY_FORMAT, "version": VISIBILITY_VERSION, "masks": MASKS},
    }
    return model, fit
