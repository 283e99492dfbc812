"""Calibrating the learned inverse model on simulator labels: scan, label every voxel a beam touches, fit.

For each training scene (arena, position) the agent scans in the simulator (:func:`~.work.scan_position`); each
reading of each sensor becomes the voxels of its cone or line (:func:`~rescuemap.mapping.sensor_model.
reading_voxels`, the map's own discretisation) and each voxel a row of features
(:func:`~rescuemap.mapping.models.learned.features`) with a label: whether a true surface lies within the
evaluation's tolerance of it (:meth:`~.truth.Truth.distance_at`). One logistic regression per beam kind and
region (:func:`~rescuemap.mapping.models.learned.fit_logistic`) gives the model; the held-out scenes score it
(balanced accuracy and balanced log-loss per set), and the file records both lists of scenes.

A voxel's ``r`` is its centre's distance for a cone and its centre's projection on the axis for a line (the
kernel takes the midpoint of the ray's crossing: the two differ by less than half a voxel), clipped into the
band in Region I as the kernel does.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rescuemap.agent.scan import Scan
from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.work import make_truth, scan_position
from rescuemap.geometry.grid import centers_of
from rescuemap.mapping.models import LEARNED_TERMS, Learned
from rescuemap.mapping.models.learned import features, fit_logistic
from rescuemap.mapping.sensor_model import reading_voxels
from rescuemap.mapping.sensors import ReadingStatus, SensorSpec

__all__ = ["Samples", "calibrate", "scene_samples"]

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
        label = truth.distance_at(rv.keys) <= tol_m
        for reg in (1, 2):
            sel = np.flatnonzero(rv.region == reg)
            if sel.size > PER_READING:
                sel = rng.choice(sel, PER_READING, replace=False)
            if sel.size:
                out.rows[kind, reg].append(rows[sel])
                out.labels[kind, reg].append(label[sel])


def scene_samples(config: ExperimentConfig, scan: Scan, truth: Truth, out: Samples, seed: int = 0) -> None:
    """Add the labelled feature rows of every reading of ``scan`` (both sensors, noisy readings; at most
    :data:`PER_READING` voxels per reading and region, drawn with ``seed``) to ``out``."""
    tol_m = config.evaluation.tolerance_voxels * truth.resolution_m
    rng = np.random.default_rng(seed)
    for name, spec in config.specs.items():
        _sensor_samples(scan, name, spec, truth, tol_m, out, rng)


def _scores(c: NDArray[np.float64], X: NDArray[np.float64], y: NDArray[np.bool_]) -> dict[str, float]:
    if y.size == 0 or y.all() or not y.any():
        return {"samples": int(y.size), "occupied": int(y.sum())}
    p = 1.0 / (1.0 + np.exp(-np.clip(X @ c, -20.0, 20.0)))
    w = np.where(y, 0.5 / y.sum(), 0.5 / (~y).sum())
    loss = -float(np.sum(w * np.where(y, np.log(p), np.log1p(-p))))
    acc = float(np.sum(w * ((p > 0.5) == y)))
    return {"samples": int(y.size), "occupied": int(y.sum()), "balanced_log_loss": round(loss, 4),
            "balanced_accuracy": round(acc, 4)}  # fmt: skip


def calibrate(
    config: ExperimentConfig,
    train: Sequence[tuple[str, str]],
    heldout: Sequence[tuple[str, str]],
    *,
    no_return_weight: float = 1.0,
    on_scene: Callable[[str, str], None] | None = None,
) -> tuple[Learned, dict[str, Any]]:
    """Fit a learned model on the scenes ``train`` ((arena, position) pairs) of ``config``'s sensors, grid and
    noise, and score it on ``heldout``. Returns the model and the ``fit`` table of its file.

    Raises:
        ConfigError: no training scene, a scene shared by both lists, an unknown arena or position, or a set
            without samples of both classes.
    """
    if not train:
        raise ConfigError("calibration needs at least one training scene")
    if set(train) & set(heldout):
        raise ConfigError(f"scenes both trained on and held out: {sorted(set(train) & set(heldout))}")
    samples = {"train": Samples.empty(), "heldout": Samples.empty()}
    truths: dict[str, Truth] = {}
    for part, scenes in (("train", train), ("heldout", heldout)):
        for arena, position in scenes:
            cfg = replace(config, arena=arena)
            if arena not in truths:
                truths[arena] = make_truth(cfg)
            scan = scan_position(cfg, position)
            scene_samples(cfg, scan, truths[arena], samples[part])
            if on_scene is not None:
                on_scene(arena, position)
    coefs: dict[str, tuple[float, ...]] = {}
    scores: dict[str, Any] = {}
    for key in SETS:
        X, y = samples["train"].stacked(key)
        c = fit_logistic(X, y)
        coefs[_FIELDS[key]] = tuple(round(float(v), 6) for v in c)
        Xh, yh = samples["heldout"].stacked(key)
        scores[_FIELDS[key]] = {"train": _scores(c, X, y), "heldout": _scores(c, Xh, yh)}
    model = Learned(no_return_weight=no_return_weight, **coefs)
    fit = {
        "train": [list(s) for s in train],
        "heldout": [list(s) for s in heldout],
        "labels": f"a true surface within {config.evaluation.tolerance_voxels} voxel(s) of the voxel's centre",
        "resolution_m": config.map.resolution_m,
        "scores": scores,
    }
    return model, fit
