"""The report's pictures, drawn headless with matplotlib (Agg) and, for the arena, MuJoCo's offscreen renderer.

Map views are oblique orthographic projections (:func:`iso_projection`) of the occupied voxels
(P(occupied) > threshold, 0.5 by default), drawn far to near, coloured by probability (viridis from the threshold
to 1) and decimated to a point budget with a seeded generator so that a figure is the same every time.

Two figures carry the conclusion's causes: precision and completeness by range (:func:`range_figure`, the
sensor model's inversion beyond r = R/3) and the thesis's statistic against the prior (:func:`prior_figure`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from itertools import pairwise
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import Normalize
from numpy.typing import NDArray

from rescuemap.atomic import write_atomic
from rescuemap.checks import check_array
from rescuemap.errors import RescuemapError
from rescuemap.experiment.evaluate import HIST_BINS, READINGS_BINS
from rescuemap.experiment.records import PriorCurve, RunRecord
from rescuemap.experiment.report.inversion import MIN_BIN_VOXELS, PooledRanges
from rescuemap.mapping.voxelmap import VoxelMap

__all__ = [
    "arena_pictures",
    "error_histograms",
    "iso_projection",
    "map_grid",
    "prior_figure",
    "range_figure",
    "readings_histograms",
]

#: Most points drawn in one map view.
POINT_BUDGET = 6000


def _save(fig: Any, path: Path) -> Path:
    # Through a file object: the temporary then needs no extension and has no name until it is renamed.
    write_atomic(path, lambda f: fig.savefig(f, format="png", dpi=90, bbox_inches="tight"))
    plt.close(fig)
    return path


def _points(m: VoxelMap, budget: int, seed: int, threshold: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    p = m.probabilities()
    occ = np.flatnonzero(p > threshold)
    if occ.size > budget:
        occ = np.sort(np.random.default_rng(seed).choice(occ, budget, replace=False))
    return m.centers()[occ] if occ.size else np.empty((0, 3)), p[occ]


def iso_projection(points: NDArray[np.float64], azim_rad: float = -1.05, elev_rad: float = 0.6) -> NDArray[np.float64]:
    """Screen coordinates (n, 2) and depth (n,) as columns (n, 3) of ``points`` (n, 3) metres in ``world``,
    seen from azimuth ``azim_rad`` and elevation ``elev_rad`` (orthographic; larger depth is farther).

    Raises:
        ArrayError: ``points`` is not (n, 3) or not finite.
    """
    points = check_array("points", points, (None, 3))
    ca, sa, ce, se = np.cos(azim_rad), np.sin(azim_rad), np.cos(elev_rad), np.sin(elev_rad)
    right = np.array([-sa, ca, 0.0])
    toward = np.array([ca * ce, sa * ce, se])  # from the scene towards the eye
    up = np.cross(toward, right)
    return np.column_stack((points @ right, points @ up, -(points @ toward)))


def map_grid(
    maps: Sequence[Sequence[VoxelMap | None]],
    row_labels: Sequence[str],
    col_labels: Sequence[str],
    path: Path,
    *,
    title: str,
    robot_xy: tuple[float, float] | None = None,
    budget: int = POINT_BUDGET,
    threshold: float | Sequence[float] = 0.5,
) -> Path:
    """One PNG: a grid of oblique 3D views of the maps ``maps[row][col]`` (None leaves a cell empty), their
    occupied voxels (P > ``threshold``, or P > ``threshold[col]``: each column's own).

    Each view is an orthographic projection from the south-south-east, above, drawn far to near so that
    near voxels cover far ones; the robot is a red triangle.
    """
    rows, cols = len(maps), max(len(r) for r in maps)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    ts = [float(threshold)] * cols if isinstance(threshold, int | float) else [float(t) for t in threshold]
    norm = Normalize(min(ts), 1.0)
    for i, row in enumerate(maps):
        for j in range(cols):
            ax = axes[i][j]
            ax.set_xticks([])
            ax.set_yticks([])
            m = row[j] if j < len(row) else None
            if m is None:
                ax.set_axis_off()
                continue
            pts, p = _points(m, budget, seed=i * cols + j, threshold=ts[j])
            occupied = int(np.count_nonzero(m.probabilities() > ts[j]))
            if pts.size:
                q = iso_projection(pts)
                order = np.argsort(-q[:, 2], kind="stable")
                ax.scatter(q[order, 0], q[order, 1], c=p[order], cmap="viridis", norm=norm, s=2.0, linewidths=0)
            if robot_xy is not None:
                r = iso_projection(np.array([[robot_xy[0], robot_xy[1], 0.2]]))
                ax.scatter(r[:, 0], r[:, 1], c="red", s=40, marker="^")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"{row_labels[i]} / {col_labels[j]}: {occupied:,} occupied of {len(m):,}", fontsize=8)
    fig.suptitle(title, fontsize=11)
    mappable = plt.cm.ScalarMappable(norm=norm, cmap="viridis")
    fig.colorbar(mappable, ax=axes.ravel().tolist(), shrink=0.5, label="P(occupied)")
    return _save(fig, path)


def error_histograms(records: Sequence[RunRecord], sensors: Sequence[str], path: Path) -> Path:
    """Histograms of |P_noisy - P_reference| per sensor, one line per variant, pooled over positions."""
    fig, axes = plt.subplots(1, len(sensors), figsize=(5 * len(sensors), 3.6), squeeze=False)
    centres = (HIST_BINS[:-1] + HIST_BINS[1:]) / 2
    for ax, sensor in zip(axes[0], sensors, strict=True):
        variants: dict[str, NDArray[np.float64]] = {}
        for r in records:
            if r.sensor == sensor:
                h = np.asarray(r.thesis.histogram, dtype=np.float64)
                variants[r.variant] = variants.get(r.variant, np.zeros_like(h)) + h
        for name, h in variants.items():
            frac = h / max(h.sum(), 1.0)
            ax.plot(centres, np.where(frac > 0, frac, np.nan), marker="o", ms=3, label=name)  # gaps where empty
        ax.set_yscale("log")
        ax.set_xlabel("|P_noisy - P_reference|")
        ax.set_ylabel("fraction of common voxels")
        ax.set_title(sensor)
        ax.legend(fontsize=7)
    return _save(fig, path)


def readings_histograms(records: Sequence[RunRecord], sensors: Sequence[str], path: Path) -> Path:
    """How many readings the test maps' voxels rest on: per sensor, the share of voxels in each bin of
    :data:`~rescuemap.experiment.evaluate.READINGS_BINS`, one bar group per variant, pooled over the positions."""
    edges = READINGS_BINS
    labels = [str(a) if b == a + 1 else (f">{a - 1}" if b == edges[-1] else f"{a}-{b - 1}") for a, b in pairwise(edges)]
    fig, axes = plt.subplots(1, len(sensors), figsize=(5 * len(sensors), 3.6), squeeze=False)
    x = np.arange(len(labels))
    for ax, sensor in zip(axes[0], sensors, strict=True):
        variants: dict[str, NDArray[np.float64]] = {}
        for r in records:
            counted = r.noisy.readings_per_voxel
            if r.sensor == sensor and counted is not None:
                h = np.asarray(counted.histogram, dtype=np.float64)
                variants[r.variant] = variants.get(r.variant, np.zeros_like(h)) + h
        width = 0.8 / max(len(variants), 1)
        for k, (name, h) in enumerate(variants.items()):
            ax.bar(x + (k - (len(variants) - 1) / 2) * width, h / max(h.sum(), 1.0), width, label=name)
        ax.set_yscale("log")  # the tail of voxels that many readings touched is a small fraction
        ax.set_xticks(x, labels, fontsize=7)
        ax.set_xlabel("readings that touched the voxel")
        ax.set_ylabel("fraction of the map's voxels")
        ax.set_title(sensor)
        ax.legend(fontsize=7)
    return _save(fig, path)


def _styles(variants: Sequence[str]) -> dict[str, dict[str, Any]]:
    """One colour and marker per variant, the same in every panel (lines that coincide stay told apart)."""
    cmap = plt.get_cmap("tab10")
    markers = "osD^vP*X"
    return {
        v: {"color": cmap(i % 10), "marker": markers[i % len(markers)], "ms": 4, "lw": 1.4, "mfc": "none",
            "ls": "--" if v.endswith("bounded") else "-"}
        for i, v in enumerate(variants)
    }  # fmt: skip


def range_figure(
    pooled: Mapping[tuple[str, str], PooledRanges],
    sensors: Sequence[str],
    variants: Sequence[str],
    path: Path,
    *,
    marks: Mapping[str, float],
    threshold: float | str = 0.5,
) -> Path:
    """One PNG: precision, completeness and falsely occupied voxels per map against the range (metres, from the
    position's sensor origin), one column per sensor and one line per variant of ``pooled[(sensor, variant)]``;
    a vertical line at ``marks[sensor]`` (r = R/3, where Murphy's Region II passes 0.5 on average). Bins with
    fewer than :data:`MIN_BIN_VOXELS` pooled voxels are left out of the shares."""
    styles = _styles(variants)
    fig, axes = plt.subplots(3, len(sensors), figsize=(4.8 * len(sensors), 9.0), squeeze=False, sharex=True)
    handles: dict[str, Any] = {}
    for j, sensor in enumerate(sensors):
        axes[0][j].set_title(sensor)
        for v in variants:
            p = pooled.get((sensor, v))
            if p is None:
                continue
            x = p.starts_m + p.bin_m / 2
            prec = np.where(p.occupied >= MIN_BIN_VOXELS, p.precision, np.nan)
            comp = np.where(p.mask >= MIN_BIN_VOXELS, p.completeness, np.nan)
            wrong = (p.occupied - p.correct) / max(p.runs, 1)
            (handles[v],) = axes[0][j].plot(x, prec, label=v, **styles[v])
            axes[1][j].plot(x, comp, **styles[v])
            axes[2][j].plot(x, np.where(wrong > 0, wrong, np.nan), **styles[v])  # log axis: gaps where none
        mark = marks.get(sensor)
        for ax in axes[:, j]:
            if mark is not None:
                handles.setdefault("mark", ax.axvline(mark, color="0.3", ls=":", lw=1.2))
            ax.grid(alpha=0.3)
        axes[0][j].set_ylim(-0.02, 1.02)
        axes[1][j].set_ylim(-0.02, 1.02)
        axes[2][j].set_yscale("log")
        axes[2][j].set_xlabel("range from the sensor (m); the last bin holds all beyond")
    first = next(iter(pooled.values()), None)
    if first is not None:
        axes[2][0].set_xticks(np.append(first.starts_m, first.starts_m[-1] + first.bin_m))
    t = f"{threshold:g}" if isinstance(threshold, float | int) else threshold
    axes[0][0].set_ylabel(f"precision (occupied: P > {t})")
    axes[1][0].set_ylabel("completeness")
    axes[2][0].set_ylabel("falsely occupied voxels per map")
    labels = [v for v in variants if v in handles]
    lines = [handles[v] for v in labels]
    if "mark" in handles:
        lines.append(handles["mark"])
        labels.append(f"r = R/3 = {next(iter(marks.values())):.2f} m (the sonar's R)")
    fig.legend(lines, labels, loc="lower center", ncol=min(len(labels), 4), fontsize=8, frameon=False)
    fig.suptitle("By range: the test maps, counts pooled over every position and draw", fontsize=11)
    fig.tight_layout(rect=(0, 0.06, 1, 0.97))
    return _save(fig, path)


def prior_figure(curves: Sequence[PriorCurve], path: Path, *, prior: float) -> Path:
    """One PNG: the thesis's statistic (weighted mean |ΔP|) of the Bayesian maps against the prior, one panel per
    sensor of ``curves``, dumb's as a horizontal line, the crossover (the lowest prior from which Bayes stays
    below dumb) as a vertical line, and the configured ``prior`` ringed."""
    fig, axes = plt.subplots(1, len(curves), figsize=(4.8 * len(curves), 3.8), squeeze=False)
    for ax, c in zip(axes[0], curves, strict=True):
        x, y = np.asarray(c.priors), np.asarray(c.bayes)
        ax.plot(x, y, marker="o", ms=4, color="tab:blue", label="Bayes (formula 4)")
        ax.axhline(c.dumb, color="tab:orange", ls="--", label="dumb")
        here = np.flatnonzero(np.isclose(x, prior))
        if here.size:
            ax.plot(x[here], y[here], "o", ms=11, mfc="none", mec="k", label=f"the run's prior {prior:g}")
        if c.crossover is None:
            title = "Bayes beats dumb at no prior"
        else:
            ax.axvline(c.crossover, color="tab:green", ls=":", lw=1.5, label=f"crossover {c.crossover:g}")
            every = " (every prior)" if c.crossover == c.priors[0] else ""
            title = f"Bayes beats dumb from prior >= {c.crossover:g}{every}"
        ax.set_title(f"{c.sensor}: {title}", fontsize=10)
        ax.set_xlabel("Bayes prior P₋₁")
        ax.set_ylabel("mean |ΔP| to the reference (lower: closer)")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("The thesis's statistic against the prior (pooled over positions and draws)", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def arena_pictures(arena: str, seed: int, positions: Sequence[str], out_dir: Path) -> list[Path]:
    """Top and perspective pictures of the arena with every named position drawn, the robot at the first.

    Uses the simulator's offscreen renderer; returns the files written ([] if rendering is not available).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        from rescuemap.sim.render import render_arena, save_png
    except ImportError:  # pragma: no cover - the simulator is a dependency
        return []
    paths = []
    try:
        for p in positions[:1]:
            image = render_arena(arena, "both", seed=seed, robot_at=p, width=1400, height=560)
            path = out_dir / "arena.png"
            save_png(image, path)
            paths.append(path)
    except RescuemapError:
        return paths
    return paths
