"""The learned inverse model: its features, its fit (logistic regression, numpy only) and its parameter file.

A :class:`~rescuemap.mapping.models.Learned` model gives P(occupied) of a voxel of a beam as a logistic function
of a few features, per beam kind (cone, line) and region (I: the band around the reading, II: before it):

* Region I: ``f = (r - A) / band`` (0 when the band is 0), where the reading lies in the band;
* Region II: ``f = r / L``, ``L = A - band`` (``R`` for a no-return), how far towards the reading;
* both: ``(alpha / beta)^2`` (0 on a line), how far off the axis; ``A / R`` (1 for a no-return), how far the
  reading reached.

The row of features is ``(1, f, f^2, (alpha/beta)^2, A/R)`` and ``P = 1 / (1 + exp(-row . c))``; the kernels
evaluate the same formula (:mod:`rescuemap.mapping.sensor_model`), this module's :func:`features` is its numpy
twin for fitting and checking.

:func:`fit_logistic` fits ``c`` by Newton's method (iteratively reweighted least squares), every sample
weighted alike, so that ``P`` estimates P(occupied | one reading's features). The first release weighted the two
classes equally instead, taking ``logit P`` for the log-likelihood ratio a log-odds map adds: but that puts
``P > 0.5`` wherever occupied voxels are denser than their share of the set (0.2 % in a cone's Region II), and
its maps marked 16 % of Region II voxels occupied. What a map adds per reading is calibrated for fusion
afterwards, by an offset of the Region I intercept (:mod:`rescuemap.experiment.calibrate`).

The fitted model ships as a small JSON file, ``learned_default.json`` beside this module, format
:data:`FORMAT_NAME` version :data:`FORMAT_VERSION`: ``format``, ``version``, ``model`` (the four coefficient
sets and ``no_return_weight``, as :meth:`Learned.to_dict`), ``sensor`` (what it was fitted for) and ``fit``
(where: training and held-out scenes, samples, held-out scores, and ``fusion``: the offsets fusion calibration
chose, per beam kind, with the training maps' worst ``false_free_rate`` there and the bound it was chosen
under, ``max_false_free_rate``), and ``visibility``: the masks the offsets' F1 and false-free rate were judged
against (the experiment's visibility ``format``, ``version`` and what its ``masks`` are). :func:`read_learned`
checks every field it uses; :func:`write_learned` writes atomically. ``rescuemap calibrate`` refits it for
another sensor. Versions 2 (offsets chosen on F1 alone, no false-free bound) and 3 (no record of the masks:
they were visibility version 4's, every voxel a ray of the sonar's bundle hit) are read as they are: their
model is of the same form. Version 1 files (fitted with balanced classes, no fusion calibration) are refused:
refit them.
"""

from __future__ import annotations

import functools
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.atomic import write_text_atomic
from rescuemap.errors import ConfigError, MapFormatError
from rescuemap.mapping.models import LEARNED_TERMS, Learned, model_from_dict

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "READABLE_VERSIONS",
    "SHIPPED",
    "features",
    "fit_logistic",
    "read_learned",
    "shipped_model",
    "write_learned",
]

FORMAT_NAME = "rescuemap-learned-model"
FORMAT_VERSION = 4
#: Version 2 lacks the fusion calibration's false-free figures, version 3 the masks it was judged against
#: (module doc).
READABLE_VERSIONS = (2, 3, 4)
#: The file shipped in the package.
SHIPPED = Path(__file__).with_name("learned_default.json")


def features(
    r: ArrayLike,
    alpha: ArrayLike,
    region: ArrayLike,
    *,
    reading: ArrayLike,
    band: ArrayLike,
    max_range: float,
    half_angle: float,
) -> NDArray[np.float64]:
    """The rows ``(1, f, f^2, (alpha/beta)^2, A/R)`` (n, 5) of beam elements (module doc).

    Args:
        r: (n,) distances from the sensor, metres.
        alpha: (n,) angles from the axis, radians (ignored on a line, ``half_angle = 0``).
        region: (n,) 1 or 2.
        reading: (n,) or scalar, the reading A, metres (``inf`` for a no-return).
        band: (n,) or scalar, the half width of Region I, metres.
        max_range: R, metres.
        half_angle: beta, radians; 0 for a line.
    """
    r_, a_, reg = (np.asarray(v, np.float64).ravel() for v in (r, alpha, region))
    A = np.broadcast_to(np.asarray(reading, np.float64), r_.shape)
    tol = np.broadcast_to(np.asarray(band, np.float64), r_.shape)
    seen = np.isfinite(A)
    with np.errstate(divide="ignore", invalid="ignore"):
        f1 = np.where(tol > 0.0, (r_ - A) / tol, 0.0)
        extent = np.where(seen, A - tol, max_range)
        f2 = np.where(extent > 0.0, np.minimum(r_ / extent, 1.0), 1.0)
    f = np.where(reg == 1, f1, f2)
    a2 = (np.abs(a_) / half_angle) ** 2 if half_angle > 0.0 else np.zeros_like(r_)
    q = np.where(seen, A / max_range, 1.0)
    return np.stack([np.ones_like(r_), f, f * f, a2, q], axis=1)


def _sigmoid(x: NDArray[np.float64]) -> NDArray[np.float64]:
    out: NDArray[np.float64] = 1.0 / (1.0 + np.exp(-np.clip(x, -20.0, 20.0)))
    return out


def fit_logistic(
    rows: ArrayLike, labels: ArrayLike, *, ridge: float = 1e-3, iterations: int = 50
) -> NDArray[np.float64]:
    """Coefficients (k,) of a logistic regression of ``labels`` (n,) bool on ``rows`` (n, k), every sample weighted
    alike (module doc), with an L2 penalty ``ridge`` (on the mean loss) that keeps it finite when the classes
    separate.

    Raises:
        ConfigError: fewer than one sample of each class, or rows that are not (n, k) finite numbers.
    """
    X = np.asarray(rows, np.float64)
    y = np.asarray(labels, bool).ravel()
    if X.ndim != 2 or X.shape[0] != y.size or not np.all(np.isfinite(X)):
        raise ConfigError(f"need (n, k) finite feature rows and n labels, got {X.shape} and {y.size}")
    pos = int(y.sum())
    if pos == 0 or pos == y.size:
        raise ConfigError(f"need samples of both classes to fit, got {pos} occupied of {y.size}")
    weight = np.full(y.size, 1.0 / y.size)
    c = np.zeros(X.shape[1])
    eye = ridge * np.eye(X.shape[1])
    for _ in range(iterations):
        p = _sigmoid(X @ c)
        grad = X.T @ (weight * (p - y)) + ridge * c
        hess = (X * (weight * p * (1.0 - p))[:, None]).T @ X + eye
        step = np.linalg.solve(hess, grad)
        c -= step
        if float(np.max(np.abs(step))) < 1e-10:
            break
    return c


def _bad(path: Path, why: str) -> MapFormatError:
    return MapFormatError(f"{path}: not a valid learned sensor model ({why})")


def read_learned(path: str | os.PathLike[str]) -> tuple[Learned, dict[str, Any]]:
    """The model of a learned-model file and the file's whole table.

    Raises:
        MapFormatError: naming the file: it cannot be read, is not JSON, is of another format or version, its
            coefficients are not four sets of :data:`~rescuemap.mapping.models.LEARNED_TERMS` finite numbers, or
            it does not record its fusion calibration (``fit.fusion``: per beam kind a finite ``offset``, and
            from version 3 its ``false_free_rate`` and ``max_false_free_rate``) or, from version 4, the masks
            it was judged against (``fit.visibility``).
    """
    p = Path(path)
    try:
        table = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise _bad(p, f"{type(err).__name__}: {err}") from err
    if not isinstance(table, dict) or table.get("format") != FORMAT_NAME:
        raise _bad(p, f"format is not {FORMAT_NAME!r}")
    version = table.get("version")
    if version not in READABLE_VERSIONS or isinstance(version, bool):
        known = ", ".join(map(str, READABLE_VERSIONS[:-1])) + f" and {READABLE_VERSIONS[-1]}"
        raise _bad(p, f"version {version!r}, this release reads {known}; refit it with rescuemap calibrate")
    model = table.get("model")
    if not isinstance(model, dict) or model.get("name") != "learned":
        raise _bad(p, "its 'model' is not a learned model's table")
    for key in ("cone_occupied", "cone_free", "line_occupied", "line_free"):
        v = model.get(key)
        if not (isinstance(v, list) and len(v) == LEARNED_TERMS):
            raise _bad(p, f"{key} must hold {LEARNED_TERMS} numbers, got {v!r}")
        if not all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v):
            raise _bad(p, f"{key} holds a value that is not a finite number: {v!r}")
    fusion = table.get("fit", {}).get("fusion") if isinstance(table.get("fit"), dict) else None
    fields = ("offset",) if version == 2 else ("offset", "false_free_rate", "max_false_free_rate")
    for kind in ("cone", "line"):
        entry = fusion.get(kind) if isinstance(fusion, dict) else None
        for field in fields:
            v = entry.get(field) if isinstance(entry, dict) else None
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)):
                raise _bad(p, f"fit.fusion.{kind}.{field} must be a finite number (the fusion calibration), got {v!r}")
    if version >= 4:
        vis = table["fit"].get("visibility")
        ok = isinstance(vis, dict) and isinstance(vis.get("format"), str) and isinstance(vis.get("masks"), str)
        v = vis.get("version") if isinstance(vis, dict) else None
        if not (ok and isinstance(v, int) and not isinstance(v, bool) and v >= 1):
            raise _bad(p, f"fit.visibility must name the masks it was calibrated against (a 'format', a 'version' "
                       f">= 1 and its 'masks'), got {vis!r}")  # fmt: skip
    try:
        learned = model_from_dict(model)
    except ConfigError as err:
        raise _bad(p, str(err)) from err
    assert isinstance(learned, Learned)
    return learned, table


def write_learned(path: str | os.PathLike[str], model: Learned, *, sensor: dict[str, Any], fit: dict[str, Any]) -> Path:
    """Write ``model`` with what it was fitted for (``sensor``) and how (``fit``) to ``path``, atomically.

    Returns the path.
    """
    table = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "model": model.to_dict(), "sensor": sensor,
             "fit": fit}  # fmt: skip
    p = Path(path)
    write_text_atomic(p, json.dumps(table, indent=1, sort_keys=True) + "\n")
    return p


@functools.cache
def shipped_model() -> Learned:
    """The learned model shipped in the package (read at first use, then kept).

    Raises:
        MapFormatError: the shipped file is damaged.
    """
    return read_learned(SHIPPED)[0]
