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
**Fusion calibration** shifts the Region I intercept of each beam kind by the offset that gives the best mean
``f1_own`` (coverage-aware F1 against the sensor's own visible-surface mask, :func:`~.evaluate.truth_metrics`)
of the training scenes' maps of that sensor alone (the sonar's for the cone, the IR's for the line; log-odds
fusion with its default clamps, the held-out stops left out as the experiment does), searched on
:data:`OFFSETS`, past its ends while the maps improve, and then half a step either side of the best. The
offsets depend on how densely the raster samples a surface: the file records the raster's step. Region II is
left as fitted: its per-reading term (log-odds about -6) is far beyond the map's lower clamp (-2), so on the
default training scenes a cone Region II offset of up to +3 left the sonar maps' f1_own, precision and
completeness the same to four decimals, and +4 cost precision (0.42 to 0.37).

The held-out scenes score the per-reading fit (log-loss and the area under the ROC curve per set); the file
records both lists of scenes, and ``tools/compare_models.py`` measures the maps on the held-out scenes.

A voxel's ``r`` is its centre's distance for a cone and its centre's projection on the axis for a line (the
kernel takes the midpoint of the ray's crossing: the two differ by less than half a voxel), clipped into the
band in Region I as the kernel does.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import rankdata

from rescuemap.agent.scan import Scan, build_map
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.evaluate import truth_metrics
from rescuemap.experiment.truth import Bounds, Truth
from rescuemap.experiment.visibility import Visibility
from rescuemap.experiment.work import make_truth, make_visibility, map_bounds, scan_position, seeded_scan
from rescuemap.geometry.grid import centers_of
from rescuemap.mapping.fusion import LogOdds
from rescuemap.mapping.models import LEARNED_TERMS, Learned
from rescuemap.mapping.models.learned import features, fit_logistic
from rescuemap.mapping.sensor_model import reading_voxels
from rescuemap.mapping.sensors import ReadingStatus, SensorSpec

__all__ = ["MAX_OFFSET", "OFFSETS", "Samples", "calibrate", "fusion_offsets", "scene_samples"]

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


#: The Region I intercept offsets fusion calibration tries first (module doc); when the best is at an end, it
#: goes on past that end a step at a time while the maps improve (up to :data:`MAX_OFFSET`), then tries half a
#: step either side of the best.
OFFSETS = (-1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
MAX_OFFSET = 10.0
#: Which map judges each beam kind's offset: the map of the sensor of that kind alone.
_SENSOR_OF = {"cone": "sonar", "line": "ir"}


@dataclass(frozen=True)
class _Scene:
    """What fusion calibration needs of a training scene: its configuration, its scan (without the held-out
    stops), what it could see, its truth and its map box."""

    config: ExperimentConfig
    scan: Scan
    vis: Visibility
    truth: Truth
    bounds: Bounds


def _shifted(model: Learned, kind: str, offset: float) -> Learned:
    c = getattr(model, f"{kind}_occupied")
    change: dict[str, Any] = {f"{kind}_occupied": (c[0] + offset, *c[1:])}
    return replace(model, **change)


def _f1_own(model: Learned, kind: str, scenes: Sequence[_Scene]) -> float:
    sensor = _SENSOR_OF[kind]
    out = []
    for s in scenes:
        m = build_map(s.scan, sensor, ideal=False, fusion=LogOdds(), specs=dict(s.config.specs),
                      resolution_m=s.config.map.resolution_m, model=model, bounds_m=s.bounds)  # fmt: skip
        t = truth_metrics(m, s.truth, s.vis, tolerance_voxels=s.config.evaluation.tolerance_voxels, sensor=sensor)
        out.append(t.truth.f1_own)
    return float(np.mean(out))


def fusion_offsets(model: Learned, scenes: Sequence[_Scene]) -> tuple[Learned, dict[str, Any]]:
    """``model`` with each beam kind's Region I intercept shifted by the offset whose training maps score best
    (module doc), and the table of what was tried: per kind, the chosen ``offset`` and each ``tried`` offset's
    mean ``f1_own``."""
    table: dict[str, Any] = {}
    for kind in ("cone", "line"):
        tried = {b: _f1_own(_shifted(model, kind, b), kind, scenes) for b in OFFSETS}
        best = max(tried, key=lambda b: tried[b])  # the first of equals: the smallest offset
        while best in (min(tried), max(tried)) and abs(best) < MAX_OFFSET:  # the best at an end: go on past it
            b = best + (1.0 if best == max(tried) else -1.0)
            tried[b] = _f1_own(_shifted(model, kind, b), kind, scenes)
            if tried[b] <= tried[best]:
                break
            best = b
        for b in (best - 0.5, best + 0.5):
            tried[b] = _f1_own(_shifted(model, kind, b), kind, scenes)
        best = max(sorted(tried), key=lambda b: tried[b])
        model = _shifted(model, kind, best)
        table[kind] = {"sensor": _SENSOR_OF[kind], "offset": best, "f1_own": round(tried[best], 4),
                       "tried": [[b, round(tried[b], 4)] for b in sorted(tried)]}  # fmt: skip
    return model, table


def calibrate(
    config: ExperimentConfig,
    train: Sequence[tuple[str, str]],
    heldout: Sequence[tuple[str, str]],
    *,
    no_return_weight: float = 1.0,
    on_scene: Callable[[str, str], None] | None = None,
) -> tuple[Learned, dict[str, Any]]:
    """Fit a learned model on the scenes ``train`` ((arena, position) pairs) of ``config``'s sensors, grid, raster
    and noise, calibrate it for fusion on the same scenes, and score the per-reading fit on ``heldout``. Returns
    the model and the ``fit`` table of its file.

    Raises:
        ConfigError: no training scene, a scene shared by both lists, an unknown arena or position, or a set
            without samples.
    """
    if not train:
        raise ConfigError("calibration needs at least one training scene")
    if set(train) & set(heldout):
        raise ConfigError(f"scenes both trained on and held out: {sorted(set(train) & set(heldout))}")
    samples = {"train": Samples.empty(), "heldout": Samples.empty()}
    truths: dict[str, Truth] = {}
    scenes: list[_Scene] = []
    for part, names in (("train", train), ("heldout", heldout)):
        for arena, position in names:
            cfg = replace(config, arena=arena)
            if arena not in truths:
                truths[arena] = make_truth(cfg)
            scan = scan_position(cfg, position)
            scene_samples(cfg, scan, truths[arena], samples[part])
            if part == "train":
                vis = make_visibility(cfg, scan, truths[arena])
                scenes.append(_Scene(cfg, seeded_scan(cfg, scan, 0), vis, truths[arena], map_bounds(cfg)))
            if on_scene is not None:
                on_scene(arena, position)
    coefs: dict[str, tuple[float, ...]] = {}
    scores: dict[str, Any] = {}
    for key in SETS:
        X, y = samples["train"].stacked(key)
        c = _fit(X, y, key)
        coefs[_FIELDS[key]] = tuple(float(v) for v in c)
        Xh, yh = samples["heldout"].stacked(key)
        scores[_FIELDS[key]] = {"train": _scores(c, X, y), "heldout": _scores(c, Xh, yh)}
    model, fusion = fusion_offsets(Learned(no_return_weight=no_return_weight, **coefs), scenes)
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
    }
    return model, fit
