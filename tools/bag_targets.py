"""Issue 15's bag targets: build bags of both kinds (``tests/support/target_bags.py``), map each with
``rescuemap map-bag BAG --out m.npz`` and ``rescuemap export m.npz --format ply --out m.ply`` under each preset
and model, and print the share of exported occupied points within 0.10 m of a true surface (target >= 95 %) and
the share of true hit points within 0.10 m of an exported point (target >= 90 %).

The bags vary: bag A (PTZ raster, ideal) over beam widths and room sizes, bag B (corridor, noise and misses)
over seeds (0-7), beam widths, corridor widths and leg lengths. One JSON line per (bag, variant) goes to
``--out``. A variant is the command line's options, or a model the command line cannot name (a parameter of
its own, as ``spread_falloff``'s ``free_falloff``): that map is built by what ``map-bag`` runs with its defaults
(:func:`~rescuemap.io.bags.read_bag`, :func:`~rescuemap.agent.replay.map_bag`, log-odds at 0.02 m) and
exported by the command line as the others, at the threshold of the model's preset.

    PYTHONPATH=src python tools/bag_targets.py --out bag_targets.jsonl [--variants default thesis ...]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "support"))

from target_bags import TargetBag, cloud_scores, corridor_bag, ptz_room_bag

from rescuemap.agent.replay import map_bag
from rescuemap.arenas.synthetic import BoxRoom
from rescuemap.cli import main as cli
from rescuemap.io.bags import read_bag
from rescuemap.io.ply import read_ply
from rescuemap.mapping.models import SensorModel, Spread
from rescuemap.mapping.voxelmap import VoxelMap

#: name -> extra map-bag arguments, or the model of a log-odds map built through the Python API.
VARIANTS: dict[str, list[str] | SensorModel] = {
    "default": [],
    "thesis": ["--preset", "thesis"],
    "dumb": ["--method", "dumb"],
    "constant": ["--model", "constant"],
    "bounded": ["--model", "bounded"],
    "murphy": ["--model", "murphy"],
    "elfes": ["--model", "elfes"],
    "learned": ["--model", "learned"],
    "spread": ["--preset", "spread"],
    "spread_falloff": Spread(free_falloff=True),  # session 7's default: Region II with the angular fall-off
    "deconvolve": ["--deconvolve"],  # the default's map with the sonars' echoes as their virtual rays
}


def bags(folder: Path, quick: bool) -> list[tuple[str, TargetBag]]:
    """The bags of the run: (label, bag)."""
    out: list[tuple[str, TargetBag]] = []
    boxes = (((3.5, 1.0, 0.0), (4.3, 2.0, 0.6)), ((1.8, 3.2, 0.0), (2.2, 3.6, 1.2)), ((4.5, 3.5, 0.0), (5.2, 4.0, 0.3)))
    rooms = {"room4x3": BoxRoom(), "room6x5": BoxRoom(size_m=(6.0, 5.0, 1.5), obstacles=boxes)}
    a_cases = [("room4x3", 5.0)] if quick else [("room4x3", 5.0), ("room4x3", 2.0), ("room6x5", 5.0), ("room4x3", 10.0)]
    for room, beam in a_cases:
        label = f"A {room} beam {beam:g}"
        base = (1.0, 1.2, 0.3) if room == "room4x3" else (2.0, 2.5, -0.4)
        out.append((label, ptz_room_bag(folder / label.replace(" ", "_"), room=rooms[room], beam_deg=beam,
                                        step_deg=beam / 2, base_xy_yaw=base)))  # fmt: skip
    legs = (6.0, 5.0)
    b_cases = [(0, 15.0, 1.5, legs)] if quick else [
        (0, 15.0, 1.5, legs), (1, 15.0, 1.5, legs), (2, 30.0, 1.5, legs), (3, 15.0, 2.0, legs), (4, 5.0, 1.2, legs),
        (5, 20.0, 1.8, legs), (6, 30.0, 2.0, legs), (7, 25.0, 1.5, (8.0, 4.0))]  # fmt: skip
    for seed, beam, width, legs_m in b_cases:
        label = f"B seed {seed} beam {beam:g} width {width:g}" + (
            "" if legs_m == legs else " legs {:g}x{:g}".format(*legs_m)
        )
        out.append((label, corridor_bag(folder / (label.replace(" ", "_") + ".bag"), seed=seed, beam_deg=beam,
                                        width_m=width, legs_m=legs_m)))  # fmt: skip
    return out


def measure(bag: TargetBag, variant: str, folder: Path) -> dict[str, float]:
    """Map and export ``bag`` under ``variant`` with the command line; the two scores and the cloud's size."""
    m = folder / f"{bag.path.name}.{variant}.npz"
    ply = folder / f"{bag.path.name}.{variant}.ply"
    t0 = time.perf_counter()
    how = VARIANTS[variant]
    with contextlib.redirect_stdout(io.StringIO()):
        if isinstance(how, SensorModel):
            vmap = VoxelMap(0.02, "logodds", model=how)
            map_bag(read_bag(bag.path), vmap)
            vmap.save(m)
            code = 0
        else:
            code = cli(["map-bag", str(bag.path), "--out", str(m), "--no-progress", "--force", *how])
        code |= cli(["export", str(m), "--format", "ply", "--out", str(ply), "--force"])
    if code:
        raise SystemExit(f"{bag.path}: rescuemap failed under {variant}")
    cloud = read_ply(ply).points
    on_surface, covered = cloud_scores(cloud, bag.surfaces, bag.hits)
    return {"on_surface": on_surface, "covered": covered, "points": int(cloud.shape[0]),
            "seconds": time.perf_counter() - t0}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--quick", action="store_true", help="one bag of each kind")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp, a.out.open("w") as f:
        folder = Path(tmp)
        print("| bag | variant | on surface | hits covered | points | s |")
        print("|---|---|---|---|---|---|")
        for label, bag in bags(folder, a.quick):
            for variant in a.variants:
                r = measure(bag, variant, folder)
                f.write(json.dumps({"bag": label, "variant": variant, **r}) + "\n")
                f.flush()
                print(f"| {label} | {variant} | {r['on_surface']:.3f} | {r['covered']:.3f} | {r['points']:,} | "
                      f"{r['seconds']:.1f} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
