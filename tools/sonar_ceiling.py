"""Issue 15, session 9: what one viewpoint's first echoes can show of the walls, the *carving ceiling*.

Every reading is one first echo ``A`` of a cone from (nearly) one origin per position. From the readings alone
(no truth) the tightest map any method can infer is their *carving* (a morphological opening): a voxel of a cone is
free if some reading whose cone holds it puts it in its Region II (``r < A - E``: that reading's echo came from
farther away), and a voxel of some reading's Region I that no reading carves is occupied. That map is the
library's :class:`~rescuemap.mapping.fusion.Carve` fusion with ``carves`` 1 over the ``constant`` model's regions
(the cones and lines of :func:`~rescuemap.mapping.sensor_model.beam_voxels`, the band ``E + res/2`` of every
log-odds map), built and judged as ``tools/compare_models.py`` builds and judges a map (its
:func:`raster_config`, :func:`raster_map`, :func:`judge_map`; the experiment's scan, visibility and seeded
readings), so its figures stand beside the table of "Choosing the default sensor model".

For each arena x position x seed cell and sensor (``--sensors``, default sonar and both) it writes rows of:

* ``carve``: the carving of the seed's noisy readings (each tolerated carve count ``k`` of ``--carves`` is a row
  ``carve_k``: occupied while fewer than ``k`` readings carve a voxel; ``carve_1`` is the carving);
* ``carve_s<s>_<k>`` (with ``--cone-error-scales``): the same with a cone's regions bounded by ``s E``
  (:attr:`~rescuemap.mapping.fusion.Carve.cone_error_scale`), the exploration behind the ``carve`` variant;
* ``carve_ideal``: the carving of the scan's ideal readings, the simulator's noise-free range of the same ray
  recorded beside each noisy one (``Scan.sonar_ideal_m``; the same for every seed), with ``E = 0`` as the
  experiment's reference maps take them: what the geometry alone allows;
* ``default`` (compare_models' variant: the default preset, its sonar deconvolved) and ``dumb``: two methods of
  the table, with the decomposition of their false positives (occupied voxels not within the tolerance of the own
  mask) into ``carvable`` (some noisy reading's Region II holds them: evidence weighting could remove them) and
  ``not_carvable`` (no reading's Region II does: the information limit of one viewpoint), and the precision they
  would have with the carvable ones gone (``precision_own_uncarved``).

Writes one JSON line per map to ``--out`` (resumed: the cells there are skipped), then prints the summary: the
mean of each figure over the cells with its 95 % bootstrap interval.

    PYTHONPATH=src python tools/sonar_ceiling.py --out ceiling.jsonl [--arenas yellow,orange,red]
        [--positions 1,2,3] [--seeds 1] [--sensors sonar,both] [--carves 1,2,3] [--cone-error-scales 0,0.25]
    PYTHONPATH=src python tools/sonar_ceiling.py --summary ceiling.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

sys.path.insert(0, str(Path(__file__).resolve().parent))

from compare_models import DECONVOLVED, VARIANTS, judge_map, raster_map, scene_pairs, scenes, variant_threshold
from compare_models import _read as read_rows

from rescuemap.experiment.metrics import dilate_keys, in_sorted
from rescuemap.experiment.stats import mean_ci
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.visibility import VISIBILITY_VERSION
from rescuemap.mapping.fusion import Carve
from rescuemap.mapping.voxelmap import VoxelMap

#: The methods whose false positives are decomposed (compare_models' variants).
METHODS = ("default", "dumb")
#: The model whose regions a carve map is made of: its Region I lies above 0.5 and its Region II below everywhere.
REGIONS = "constant"
FIGURES = (("f1_own", "F1 own", 3), ("precision_own", "precision own", 3), ("completeness_own", "completeness own", 3),
           ("false_free_rate", "false_free_rate", 4), ("occupied_voxels", "occupied", 0),
           ("false_positive", "false positives", 0), ("carvable_share", "carvable share", 3),
           ("precision_own_uncarved", "precision own uncarved", 3), ("fp_on_surface_share", "FP on a surface", 3),
           ("fp_in_air_share", "FP > 3 voxels from one", 3))  # fmt: skip


def carved_keys(carve: VoxelMap) -> NDArray[np.int64]:
    """The voxels of a carve map that some reading's Region II holds (ascending)."""
    _, carves = Carve.counts(carve.values)
    keys: NDArray[np.int64] = carve.keys[carves > 0]
    return keys


def decompose(m: VoxelMap, threshold: float, near_own: NDArray[np.int64], carved: NDArray[np.int64],
              truth: Truth | None = None) -> dict[str, Any]:  # fmt: skip
    """``m``'s false positives (occupied at P > ``threshold``, not among ``near_own``, the own mask grown by the
    tolerance) split into those some reading carves (among ``carved``) and those none does.

    ``precision_own_uncarved`` is the precision against the own mask with the carvable false positives removed
    (the true positives kept): what evidence weighting alone could give this map. With ``truth``, where the
    false positives lie: the share on a true surface (within a voxel of one, but not of a first echo's:
    ``fp_on_surface_share``) and the share more than three voxels from any (``fp_in_air_share``).
    """
    occ = m.keys[m.probabilities() > threshold]
    fp = occ[~in_sorted(near_own, occ)]
    carvable = int(np.count_nonzero(in_sorted(carved, fp)))
    kept = occ.size - carvable
    out = {"false_positive": int(fp.size), "carvable": carvable, "not_carvable": int(fp.size) - carvable,
           "carvable_share": carvable / fp.size if fp.size else 0.0,
           "precision_own_uncarved": (occ.size - fp.size) / kept if kept else 0.0}  # fmt: skip
    if truth is not None:
        d = truth.distance_at(fp) / m.resolution_m
        out["fp_on_surface_share"] = float(np.mean(d <= 1.0 + 1e-9)) if fp.size else 0.0
        out["fp_in_air_share"] = float(np.mean(d > 3.0 + 1e-9)) if fp.size else 0.0
    return out


def with_carves(carve: VoxelMap, k: int) -> VoxelMap:
    """The same tallies read with ``k`` tolerated carves (a copy: a map's probabilities are cached by identity)."""
    out = carve.copy()
    out.fusion = Carve(carves=k)
    return out


def run(out: Path, *, arenas: list[str], positions: list[str] | None, seeds: int, sensors: list[str],
        carves: list[int], scales: list[float], resolution_m: float, step_factor: float) -> None:  # fmt: skip
    done = read_rows(out)
    if {(r["step_factor"], r["resolution_m"], r["visibility_version"]) for r in done} - {
        (step_factor, resolution_m, VISIBILITY_VERSION)
    }:
        raise SystemExit(f"{out} holds rows of another raster, grid or visibility version: use another --out")
    have = {(r["arena"], str(r["position"]), int(r["seed"]), r["sensor"]) for r in done}
    if done and not out.read_text().endswith("\n"):  # a line cut short by a kill: dropped, the rest kept
        out.write_text("".join(json.dumps(r) + "\n" for r in done))
    with out.open("a") as f:

        def todo(arena: str, position: str) -> list[tuple[int, str]]:
            return [(s, se) for s in range(seeds) for se in sensors if (arena, position, s, se) not in have]

        for sc, cells in scenes(scene_pairs(arenas, positions), todo, seeds=seeds, step_factor=step_factor,
                                resolution_m=resolution_m):  # fmt: skip
            ideal: dict[str, VoxelMap] = {}
            for seed, sensor in cells:
                base = {"arena": sc.arena, "position": sc.position, "seed": seed, "sensor": sensor,
                        "step_factor": step_factor, "resolution_m": resolution_m}  # fmt: skip
                if sensor not in ideal:  # the ideal readings are every seed's
                    ideal[sensor] = raster_map(sc.cfg, sc.seeded(seed), sensor, Carve(), REGIONS, bounds=sc.bounds,
                                               ideal=True)  # fmt: skip
                carve = raster_map(sc.cfg, sc.seeded(seed), sensor, Carve(), REGIONS, bounds=sc.bounds)
                carved = carved_keys(carve)
                near_own = dilate_keys(sc.vis.mask_of(sensor), sc.cfg.evaluation.tolerance_voxels)
                maps = {f"carve_{k}": with_carves(carve, k) for k in carves} | {"carve_ideal": ideal[sensor]}
                for scale in scales:  # narrower cone bands (Carve.cone_error_scale), each at every k
                    narrow = raster_map(sc.cfg, sc.seeded(seed), sensor, Carve(cone_error_scale=scale), REGIONS,
                                        bounds=sc.bounds)  # fmt: skip
                    maps |= {f"carve_s{scale:g}_{k}": with_carves(narrow, k) for k in carves}
                for method in METHODS:
                    fusion, model = VARIANTS[method]
                    # ``default`` as the default preset builds it: its sonar deconvolved (compare_models' rows).
                    maps[method] = raster_map(sc.cfg, sc.seeded(seed), sensor, fusion, model, bounds=sc.bounds,
                                              deconvolve=DECONVOLVED.get(method))  # fmt: skip
                for method, m in maps.items():
                    threshold = variant_threshold(*((m.fusion, REGIONS) if m.fusion.name == "carve"
                                                    else VARIANTS[method]))  # fmt: skip
                    judged = judge_map(sc.cfg, m, sensor, threshold, truth=sc.truth, vis=sc.vis)
                    row = {**base, "method": method, **judged,
                           **decompose(m, threshold, near_own, carved, sc.truth)}  # fmt: skip
                    f.write(json.dumps(row) + "\n")
                f.flush()


def summarise(paths: list[Path]) -> None:
    rows = [r for path in paths for r in read_rows(path)]
    by: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by[r["sensor"], r["method"]].append(r)
    cells = sorted({(r["arena"], str(r["position"]), int(r["seed"])) for r in rows})
    print(f"means over {len(cells)} arena x position x seed cells, each with its 95 % bootstrap interval")
    print("| sensor | method | cells | " + " | ".join(t for _, t, _ in FIGURES) + " |")
    print("|---|---|---|" + "---|" * len(FIGURES))
    for (sensor, method), rs in sorted(by.items()):
        figures = [mean_ci([float(r.get(k, np.nan)) for r in rs]).text(d) for k, _, d in FIGURES]
        print(f"| {sensor} | {method} | {len(rs)} | {' | '.join(figures)} |")


def _names(text: str) -> list[str]:
    return [t for t in text.split(",") if t]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="JSON lines, appended to (resumed) if they exist")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--resolution", type=float, default=0.02)
    p.add_argument("--step-factor", type=float, default=1.0, help="the raster's step times this (1: the experiment's)")
    p.add_argument("--arenas", type=_names, default=["yellow", "orange", "red"])
    p.add_argument("--positions", type=_names, default=None, help="default: each arena's positions")
    p.add_argument("--sensors", type=_names, default=["sonar", "both"])
    p.add_argument("--carves", type=lambda t: [int(k) for k in _names(t)], default=[1, 2, 3],
                   help="the tolerated carve counts k to judge the noisy carving at")  # fmt: skip
    p.add_argument(
        "--cone-error-scales",
        type=lambda t: [float(x) for x in _names(t)],
        default=[],
        help="also the carvings whose cone regions are bounded by these shares of E (e.g. 0,0.25,0.5)",
    )
    p.add_argument("--summary", type=Path, nargs="+", default=None, help="summarise these files (no run)")
    a = p.parse_args()
    if a.summary:
        summarise(a.summary)
        return
    if a.out is None:
        p.error("--out is required unless --summary is given")
    bad = [s for s in a.sensors if s not in ("sonar", "ir", "both")]
    if bad:
        p.error(f"unknown sensor(s) {', '.join(bad)}: choose from sonar, ir, both")
    run(a.out, arenas=a.arenas, positions=a.positions, seeds=a.seeds, sensors=a.sensors, carves=a.carves,
        scales=a.cone_error_scales, resolution_m=a.resolution, step_factor=a.step_factor)  # fmt: skip
    summarise([a.out])


if __name__ == "__main__":
    main()
