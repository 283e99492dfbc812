"""``rescuemap calibrate``: refit the learned inverse sensor model for another sensor, on simulator labels.

The agent scans the training scenes (``--train ARENA:POSITION``, repeatable) with the sensor described by the
options (sonar beam width, both sensors' range, noise), every voxel each reading touches is labelled from the
true geometry, a logistic model per beam kind and region is fitted and then calibrated for fusion on the
training scenes' maps (:func:`rescuemap.experiment.calibrate.calibrate`); the held-out scenes (``--heldout``)
score the fit. The fusion calibration keeps the training maps' mean held-out false-free rate within
``--max-false-free-rate``, and depends on how densely the raster samples a surface (``--step-factor``: 1, the
experiment's own raster, by default). The model is written atomically as a learned-model file
(:mod:`rescuemap.mapping.models.learned`), which ``VoxelMap(model=read_learned(path)[0])`` uses.

While it runs, what is done is kept beside the output (``OUT.progress.json``, rewritten atomically after the
fit and after each offset tried) and removed once the output is written: ``--resume`` goes on with an
interrupted run of the same settings, redoing neither the fit nor a trial it recorded.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path

from rescuemap.errors import ConfigError

from ._common import print_json

__all__ = ["register"]

_TRAIN = ("yellow:1", "yellow:2", "orange:1", "orange:2")
_HELDOUT = ("yellow:3", "orange:3", "red:1", "red:2", "red:3")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``calibrate`` sub-command."""
    from rescuemap.experiment.calibrate import MAX_FALSE_FREE_RATE  # here: only this command pays for the import

    p = sub.add_parser("calibrate", help="fit the learned inverse sensor model on simulator labels",
                       description=__doc__.split("\n\n")[1].replace("\n", " "))  # fmt: skip
    p.add_argument("--out", required=True, help="learned-model file to write (.json)")
    p.add_argument("--train", action="append", metavar="ARENA:POS", help=f"a training scene (default "
                   f"{' '.join(_TRAIN)})")  # fmt: skip
    p.add_argument("--heldout", action="append", metavar="ARENA:POS", help=f"a held-out scene (default "
                   f"{' '.join(_HELDOUT)})")  # fmt: skip
    p.add_argument("--beam-deg", type=float, default=None, help="the sonar's full beam angle in degrees "
                   "(default the thesis's 5)")  # fmt: skip
    p.add_argument("--max-range", type=float, default=None, help="both sensors' max range, metres (default 5)")
    p.add_argument("--noise-scale", type=float, default=1.0, help="multiplies the sensors' error curve (default 1)")
    p.add_argument("--noise-kind", choices=("uniform", "gaussian"), default="uniform", help="noise (uniform)")
    p.add_argument("--resolution", type=float, default=0.02, help="voxel edge in metres (default 0.02)")
    p.add_argument("--step-factor", type=float, default=1.0, help="the raster's step times this (default 1: the "
                   "experiment's)")  # fmt: skip
    p.add_argument("--max-false-free-rate", type=float, default=MAX_FALSE_FREE_RATE, help="the held-out "
                   f"false-free rate no training map may exceed (default {MAX_FALSE_FREE_RATE})")  # fmt: skip
    p.add_argument("--no-return-weight", type=float, default=1.0, help="weight of a no-return reading (1)")
    p.add_argument("--force", action="store_true", help="replace an existing file (and start afresh)")
    p.add_argument("--resume", action="store_true", help="go on with an interrupted run of the same settings")
    p.add_argument("--json", action="store_true", help="print the fit's scores as JSON")
    p.set_defaults(func=run_calibrate)


def _scenes(values: list[str] | None, default: tuple[str, ...], option: str) -> list[tuple[str, str]]:
    out = []
    for v in values or default:
        arena, sep, position = v.partition(":")
        if not (sep and arena and position):
            raise ConfigError(f"{option} must be ARENA:POSITION, got {v!r}")
        out.append((arena, position))
    return out


def run_calibrate(args: argparse.Namespace) -> int:
    """Entry point of ``rescuemap calibrate``.

    Raises:
        ConfigError: the output exists without ``--force``, a scene is malformed, unknown or in both lists, or
            an option is out of range.
    """
    from rescuemap.experiment.calibrate import Progress, calibrate, progress_path, run_settings
    from rescuemap.experiment.config import ExperimentConfig
    from rescuemap.mapping.models.learned import write_learned

    out = Path(args.out)
    if out.exists() and not args.force:
        raise ConfigError(f"{out} exists already (give --force to replace it)")
    kept = progress_path(out)
    if kept.exists() and not (args.resume or args.force):
        raise ConfigError(f"{kept} holds an interrupted calibration into {out}: give --resume to go on with it, "
                          "or --force to start afresh")  # fmt: skip
    if not (math.isfinite(args.step_factor) and args.step_factor >= 1.0):
        raise ConfigError(f"--step-factor must be a number >= 1, got {args.step_factor}")
    bound = args.max_false_free_rate
    if not (math.isfinite(bound) and 0.0 <= bound <= 1.0):
        raise ConfigError(f"--max-false-free-rate must be within [0, 1], got {bound}")
    train = _scenes(args.train, _TRAIN, "--train")
    heldout = _scenes(args.heldout, _HELDOUT, "--heldout")
    base = ExperimentConfig()
    sonar, ir = base.sonar, base.ir
    if args.beam_deg is not None:
        sonar = replace(sonar, half_angle_rad=math.radians(args.beam_deg) / 2)
    if args.max_range is not None:
        sonar = replace(sonar, max_range_m=args.max_range)
        ir = replace(ir, max_range_m=args.max_range)
    config = replace(
        base, sonar=sonar, ir=ir, scan=replace(base.scan, step_rad=base.scan.step_rad * args.step_factor),
        map=replace(base.map, resolution_m=args.resolution),
        noise=replace(base.noise, error_scale=args.noise_scale, kind=args.noise_kind),
    )  # fmt: skip
    quiet = bool(args.json)
    run = run_settings(config, train, heldout, no_return_weight=args.no_return_weight, max_false_free_rate=bound)
    if args.resume and kept.exists():
        progress = Progress.load(kept, run)
        if not quiet:
            done = sum(map(len, progress.trials.values()))
            print(f"resuming {kept}: fit {'done' if progress.fitted else 'not done'}, {done} offset(s) tried",
                  flush=True)  # fmt: skip
    else:
        progress = Progress(kept, run)  # written at the fit's end: a run refused before that leaves nothing
    model, fit = calibrate(
        config, train, heldout, no_return_weight=args.no_return_weight, max_false_free_rate=bound, progress=progress,
        on_scene=None if quiet else lambda a, p: print(f"scanned {a} position {p}", flush=True),
        on_trial=None if quiet else lambda k, b, t: print(f"  {k} offset {b:+.2f}: f1_own {t.f1_own:.4f}, "
                                                          f"false_free_rate {t.false_free_rate:.4f}", flush=True),
    )  # fmt: skip
    sensor = {
        "sonar": {"half_angle_rad": sonar.half_angle_rad, "max_range_m": sonar.max_range_m,
                  "max_error_m": sonar.max_error_m},
        "ir": {"max_range_m": ir.max_range_m, "max_error_m": ir.max_error_m},
        "noise": {"kind": args.noise_kind, "error_scale": args.noise_scale},
        "step_factor": args.step_factor,
    }  # fmt: skip
    write_learned(out, model, sensor=sensor, fit=fit)
    kept.unlink(missing_ok=True)
    if args.json:
        print_json({"out": str(out), "model": model.to_dict(), "fit": fit})
    else:
        for name, s in fit["scores"].items():
            h = s["heldout"]
            print(f"  {name}: held-out AUC {h.get('auc', float('nan')):.3f} over {h['samples']} voxels")
        for kind, f in fit["fusion"].items():
            print(f"  {kind}: Region I offset {f['offset']:+.2f}, f1_own of the training {f['sensor']} maps "
                  f"{f['f1_own']:.3f}, false_free_rate {f['false_free_rate']:.4f}"
                  + ("" if f["bound_met"] else f" (above the bound {bound}: no offset tried meets it)"))  # fmt: skip
        print(f"wrote {out}")
    return 0
