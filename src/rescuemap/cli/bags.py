"""``rescuemap map-bag`` (a ROS bag of Range + tf in, a map out) and ``rescuemap record`` (a simulated scan out
as a ROS 2 bag of the same messages).

``record`` scans with the agent (:func:`rescuemap.agent.scan.run_scan`: command the PTZ, settle, read both sensors,
take the pose and the measured angles) over the agent's raster, and writes the scan's readings, noisy or ideal
(the same rays), with :func:`rescuemap.io.bags.write_readings_bag`; its ``--map-out`` is the map ``map-bag`` makes
of that bag with the same settings (the bag is read back and mapped by the same code).

Both deconvolve the sonar's sweep when the map's settings are the default preset's (its ``deconvolve``,
:mod:`rescuemap.mapping.presets`); ``map-bag --no-deconvolve`` fuses every echo as its cone, ``--deconvolve``
deconvolves whatever the preset.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from rescuemap.atomic import check_output
from rescuemap.checks import check_int, check_positive
from rescuemap.errors import BagError, ConfigError
from rescuemap.mapping.models import MODEL_CHOICES, choice_name
from rescuemap.mapping.presets import PRESETS, preset
from rescuemap.mapping.sensors import SONAR

from ._common import print_json, progress, raster_args, simulated_raster

if TYPE_CHECKING:  # the command line starts fast: the mapping stack is imported when a command runs
    from rescuemap.agent.replay import MapBagReport
    from rescuemap.io.bags import BagContents
    from rescuemap.mapping.voxelmap import VoxelMap

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``map-bag`` and ``record`` sub-commands."""
    p = sub.add_parser(
        "map-bag",
        help="build a map from the sensor_msgs/Range and tf messages of a ROS 1 or ROS 2 bag",
        description="Fuse the Range readings of a bag (ULTRASOUND as a sonar cone, INFRARED as a line) at the "
        "poses its /tf and /tf_static give, into a map file. By default every Range topic is used; "
        "--sonar-topic / --ir-topic pick some and say which model to use.",
    )
    p.add_argument("bag", help="ROS 1 .bag file or ROS 2 bag folder (sqlite3 or MCAP)")
    p.add_argument("--out", required=True, help="map file to write (.npz)")
    p.add_argument("--sonar-topic", action="append", default=[], metavar="T", help="a Range topic mapped as a "
                   "sonar cone (repeatable)")  # fmt: skip
    p.add_argument("--ir-topic", action="append", default=[], metavar="T", help="a Range topic mapped as an IR "
                   "line (repeatable)")  # fmt: skip
    p.add_argument("--preset", choices=tuple(PRESETS), default="default", help="default: log-odds with the sensor "
                   "model chosen by measurement and the sonar's deconvolution; thesis: the thesis's method (Bayes, "
                   "prior 0.98, murphy); spread: log-odds with the spread model, cones")  # fmt: skip
    p.add_argument("--method", choices=("bayes", "dumb", "logodds"), default=None, help="fusion (default: the "
                   "preset's)")  # fmt: skip
    p.add_argument("--model", choices=MODEL_CHOICES, default=None, help="inverse sensor model of every sensor "
                   "(default: the preset's)")  # fmt: skip
    p.add_argument("--fixed-frame", default=None, help="frame of the map (default: the root of the tf tree)")
    p.add_argument("--resolution", type=float, default=0.02, help="voxel edge in metres (default 0.02)")
    p.add_argument("--variance-sigmas", type=float, default=2.0, metavar="K", help="a Range message's variance "
                   "> 0 (Jazzy) gives its reading the error K*sqrt(variance) instead of 1%% of the distance; 0 "
                   "ignores the variance (default 2, the ~95%% band of a Gaussian)")  # fmt: skip
    p.add_argument("--error-fraction", type=float, default=SONAR.max_error_m / SONAR.max_range_m, metavar="F",
                   help="the error of a reading without a variance (every ROS 1 and Humble message) as a "
                   "fraction of its distance, the half width of Region I (default %(default)g: 1%% of the "
                   "distance); a noisier sensor declares its own")  # fmt: skip
    p.add_argument("--max-range", type=float, default=50.0, metavar="M", help="skip a message whose max_range "
                   "exceeds M metres (default 50)")  # fmt: skip
    p.add_argument("--max-error", type=float, default=1.0, metavar="M", help="skip a reading whose error from its "
                   "variance exceeds M metres (default 1)")  # fmt: skip
    p.add_argument("--max-reading-voxels", type=int, default=None, metavar="N", help="skip a reading whose "
                   "voxels, estimated before anything is allocated, exceed N (default 4194304: 512 MiB "
                   "per reading)")  # fmt: skip
    p.add_argument("--reorder", action="store_true", help="sort each topic by stamp instead of skipping "
                   "readings that arrive out of order")  # fmt: skip
    p.add_argument("--order", choices=("topics", "stamp"), default="topics", help="order of fusion: topics "
                   "(each topic whole, the sonar topics first, then the IR ones; default) or stamp (every topic "
                   "merged by header stamp, as a live stream arrives: the map rescuemap live --connect makes of "
                   "the same recording)")  # fmt: skip
    _deconvolve_args(p, "")
    p.add_argument("--force", action="store_true", help="replace an existing map file")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_map_bag)

    r = sub.add_parser(
        "record",
        help="run a simulated raster scan and write what the robot saw as a ROS 2 bag",
        description="Scan from a named position of an arena in the simulator and write the sonar and IR "
        "readings as sensor_msgs/Range, the base pose and PTZ joints on /tf and the sensor mounts on "
        "/tf_static. rescuemap map-bag on the bag gives the map that --map-out writes.",
    )
    r.add_argument("--out", required=True, help="bag to write (a ROS 2 folder)")
    r.add_argument("--arena", default="yellow", help="arena name (default yellow)")
    r.add_argument("--arena-seed", type=int, default=0, help="seed of the arena's debris (default 0)")
    r.add_argument("--position", default="1", help="named robot position (default 1)")
    raster_args(r)
    r.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    r.add_argument("--ideal", action="store_true", help="write the ideal readings of the same rays (no noise)")
    r.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3", help="ROS 2 storage (sqlite3)")
    r.add_argument("--distro", choices=("humble", "jazzy"), default="humble", help="message definitions (humble)")
    r.add_argument("--force", action="store_true", help="replace an existing bag (and --map-out file)")
    r.add_argument("--map-out", help="also write the map of the readings as the bag carries them (.npz)")
    r.add_argument("--preset", choices=tuple(PRESETS), default="default", help="for --map-out (as map-bag's)")
    r.add_argument("--method", choices=("bayes", "dumb", "logodds"), default=None, help="for --map-out (default: "
                   "the preset's)")  # fmt: skip
    r.add_argument("--resolution", type=float, default=0.02, help="for --map-out (default 0.02 m)")
    r.add_argument("--model", choices=MODEL_CHOICES, default=None, help="for --map-out: the inverse sensor "
                   "model (default: the preset's)")  # fmt: skip
    _deconvolve_args(r, "for --map-out: ")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=run_record)


def _deconvolve_args(p: argparse.ArgumentParser, what: str) -> None:
    deconv = p.add_mutually_exclusive_group()
    deconv.add_argument("--deconvolve", dest="deconvolve", action="store_true", default=None, help=f"{what}fuse "
                        "each sonar echo that has a local plane (fitted from its neighbours in a raster) as the "
                        "virtual line readings of that plane within its cone, not as a cone; echoes without one, "
                        "and no-returns, stay cones (default: on for the default preset's method and model, off "
                        "for any other)")  # fmt: skip
    deconv.add_argument("--no-deconvolve", dest="deconvolve", action="store_false", help=f"{what}fuse every sonar "
                        "echo as its cone, whatever the preset")  # fmt: skip


def _kinds(args: argparse.Namespace) -> dict[str, str | None]:
    both = set(args.sonar_topic) & set(args.ir_topic)
    if both:
        raise ConfigError(f"topic(s) {', '.join(sorted(both))} given as both --sonar-topic and --ir-topic")
    kinds: dict[str, str | None] = dict.fromkeys(args.sonar_topic, "cone")
    kinds.update(dict.fromkeys(args.ir_topic, "line"))
    return kinds


def _print_summary(report: MapBagReport, vmap: VoxelMap, out: Path) -> None:
    from rescuemap.agent.replay import SKIP_REASONS

    d = report.to_dict()
    print(f"bag {d['bag']} ({d['storage']}), fixed frame {d['fixed_frame']}")
    for t in d["topics"]:
        first = t["first_skipped"]
        skipped = ", ".join(f"{k} {v}" + (f" (first: message {first[k]})" if k in first else "")
                            for k, v in sorted(t["skipped"].items())) or "none"  # fmt: skip
        print(f"  {t['topic']}: {t['kind']}, frame {', '.join(t['frames']) or '-'}: {t['messages']} messages, "
              f"{t['fused']} fused ({t['no_return']} no return), skipped: {skipped}")  # fmt: skip
    total = sum(d["skipped"].values())
    print(f"readings fused {d['fused']}, skipped {total}")
    lim = d["limits"]
    print(f"  limits per reading: --max-range {lim['max_range_m']:g} m, --max-error {lim['max_error_m']:g} m, "
          f"--max-reading-voxels {lim['max_reading_voxels']}")  # fmt: skip
    if d["variance_used"]:
        print(f"  {d['variance_used']} with their own error from the message's variance "
              f"(E = {d['variance_sigmas']:g} sqrt(variance))")  # fmt: skip
    for k, v in d["skipped"].items():
        why = SKIP_REASONS.get(k, {"invalid": "NaN (REP 117: invalid)", "too_close": "-Inf (REP 117: too close)",
                                   "out_of_range": "outside [min_range, max_range]"}.get(k, ""))  # fmt: skip
        print(f"  {k}: {v}  ({why})")
    if "deconvolve" in d:
        dec = d["deconvolve"]
        print(f"deconvolved {dec['deconvolved']} of {dec['echoes']} sonar echoes into {dec['rays']} virtual rays; "
              f"stayed cones: {dec['cones']} echoes without a local plane, {dec['no_return']} no-returns")  # fmt: skip
        for c in dec["sensors"] if len(dec["sensors"]) > 1 else ():
            print(f"  {c['sensor']}: {c['deconvolved']} of {c['echoes']} into {c['rays']} rays, {c['cones']} cones, "
                  f"{c['no_return']} no-returns")  # fmt: skip
    if d["tf_rejected"] or d["tf_repeated"] or d["tf_renormalized"]:
        refused = ", ".join(f"{k} {v}" for k, v in d["tf_rejected"].items()) or "none"
        print(f"tf: refused {refused}; repeated stamps dropped {d['tf_repeated']}; quaternions renormalised "
              f"{d['tf_renormalized']}")  # fmt: skip
    print(f"wrote {out} ({len(vmap)} voxels, {vmap.resolution_m} m, {vmap.method}, model {choice_name(vmap.model)})")


def _new_map(args: argparse.Namespace) -> VoxelMap:
    """The empty map of ``--resolution``, ``--preset`` and the ``--method`` and ``--model`` that override it."""
    from rescuemap.mapping.voxelmap import VoxelMap

    chosen = preset(args.preset)
    return VoxelMap(args.resolution, args.method or chosen.method, model=args.model or chosen.model)


def _deconvolve(args: argparse.Namespace) -> bool | Literal["default"]:
    """:func:`~rescuemap.agent.replay.map_bag`'s ``deconvolve`` of ``--deconvolve`` / ``--no-deconvolve``: the
    map's own (its preset's) unless one is given."""
    return "default" if args.deconvolve is None else bool(args.deconvolve)


def _refuse_a_robot_that_never_moves(contents: BagContents) -> None:
    """Refuse a bag whose sensor frames reach the root of their tf tree through static transforms only.

    That is what a recording without its ``/tf`` looks like (``ros2 bag record`` of the sensors and
    ``/tf_static``): the mounts make a tree whose root is a frame of the robot, and every reading would be fused
    at one pose, a map of nothing, written without a word. A sensor that truly stands still is mapped with
    ``--fixed-frame``, which skips this check.

    Raises:
        BagError: every sensor frame's chain to the root is static, naming the root and the way out.
    """
    import numpy as np

    from rescuemap.agent.stream import pick_fixed_frame

    frames = sorted({f for s in contents.ranges.values() for f in s.frame_ids})
    try:
        root = pick_fixed_frame(contents.tf, frames, None)
    except BagError:
        return  # map_bag says what is wrong with the frames, topic by topic
    always = np.iinfo(np.int64).max
    if frames and all(contents.tf.latest_common_time(root, f) == always for f in frames):
        why = "the bag has no /tf topic" if "/tf" not in contents.topics else "/tf moves none of them"
        raise BagError(f"the sensor frames ({', '.join(frames)}) reach {root!r}, the root of their tf tree, by "
                       f"static transforms only ({why}): every reading would be mapped at one pose; give "
                       f"--fixed-frame {root} to map a sensor that does not move")  # fmt: skip


def run_map_bag(args: argparse.Namespace) -> int:
    """Entry point of ``rescuemap map-bag``.

    Raises:
        ConfigError: an option is out of range (``--variance-sigmas``, ``--max-range``, ``--max-error``,
            ``--max-reading-voxels``, a topic given for both sensors).
        BagError: the bag is unreadable, has no ``sensor_msgs/Range`` topic, or no reading could be fused.
    """
    from rescuemap.agent.replay import map_bag
    from rescuemap.io.bags import read_bag
    from rescuemap.mapping.beams import MAX_READING_VOXELS

    kinds = _kinds(args)
    if not (math.isfinite(args.variance_sigmas) and args.variance_sigmas >= 0):  # before a long read, not after
        raise ConfigError(f"--variance-sigmas must be a finite number >= 0 (0 ignores the variance), got "
                          f"{args.variance_sigmas}")  # fmt: skip
    if not (math.isfinite(args.error_fraction) and 0 <= args.error_fraction < 1):
        raise ConfigError(f"--error-fraction must be a finite number in [0, 1) (the error as a share of the "
                          f"distance), got {args.error_fraction}")  # fmt: skip
    max_range = check_positive("--max-range", args.max_range)
    max_error = check_positive("--max-error", args.max_error)
    max_voxels = check_int("--max-reading-voxels", args.max_reading_voxels or MAX_READING_VOXELS, 1, 2**62)
    vmap = _new_map(args)
    check_output(args.out, force=args.force)
    quiet = args.no_progress or not sys.stderr.isatty()
    bar: Any = None

    def total(n: int) -> None:
        nonlocal bar
        bar = progress(n, "reading", "msg", disable=quiet)

    def step(k: int) -> None:
        if bar is not None:
            bar.update(k)

    try:
        contents = read_bag(args.bag, topics=list(kinds) or None, progress=step, on_total=total)
    finally:
        if bar is not None:
            bar.close()
    if not contents.ranges:
        listed = ", ".join(f"{t} ({ty})" for t, ty in sorted(contents.topics.items())) or "none"
        raise BagError(f"{args.bag}: no sensor_msgs/Range topics (topics: {listed})")
    n = sum(len(s) for s in contents.ranges.values())
    try:
        if args.fixed_frame is None:
            _refuse_a_robot_that_never_moves(contents)
        with progress(n, "fusing", disable=quiet) as fbar:
            report = map_bag(contents, vmap, kinds=kinds, fixed_frame=args.fixed_frame, reorder=args.reorder,
                             order=args.order, variance_sigmas=args.variance_sigmas, error_fraction=args.error_fraction,
                             progress=fbar.update,
                             max_range_m=max_range, max_error_m=max_error,
                             max_reading_voxels=max_voxels, deconvolve=_deconvolve(args))  # fmt: skip
    except BagError as err:  # the bag's own faults (frames, tf) name the bag, as its reading errors do
        raise BagError(f"{args.bag}: {err}") from err
    if report.fused == 0:
        raise BagError(f"{args.bag}: no reading could be fused (skipped: {report.skipped or 'none'}); no map written")
    vmap.metadata.update({"source": "map-bag", "bag": report.bag, "fixed_frame": report.fixed_frame,
                          "topics": [t.topic for t in report.topics]})  # fmt: skip
    if report.deconvolution is not None:  # only then: a map made without it keeps the metadata it always had
        vmap.metadata["deconvolve"] = report.to_dict()["deconvolve"]
    out = vmap.save(args.out)
    if args.json:
        print_json(report.to_dict() | {"out": str(out), "voxels": len(vmap)})
    else:
        _print_summary(report, vmap, out)
    return 0


def run_record(args: argparse.Namespace) -> int:
    """Entry point of ``rescuemap record``.

    Raises:
        ConfigError: the output exists and ``--force`` is not given, an option is out of range, or
            ``--ideal`` is asked of a scan without ideal readings.
    """
    from rescuemap.agent.replay import map_bag
    from rescuemap.agent.scan import run_scan
    from rescuemap.io.bags import read_bag, write_readings_bag

    out = check_output(args.out, force=args.force, folder=True)
    # The map's settings and output are checked before the scan, not after the bag is written.
    vmap = _new_map(args) if args.map_out else None
    if args.map_out:
        check_output(args.map_out, force=args.force, option="--map-out")
    backend, pans, tilts, settle = simulated_raster(args)
    n = pans.size
    with progress(n, "scanning", "stop", disable=args.no_progress or not sys.stderr.isatty()) as bar:
        scan = run_scan(backend, pans, tilts, position=args.position, settle_timeout_s=settle,
                        on_stop=lambda _: bar.update(1))  # fmt: skip
    if args.ideal and not scan.has_ideal:
        raise ConfigError("the simulator gave no ideal readings for this scan")
    batches = [scan.batch("sonar", ideal=args.ideal), scan.batch("ir", ideal=args.ideal)]
    specs = {backend.sonar.name: backend.sonar, backend.ir.name: backend.ir}
    # No variances: the simulator's readings carry no error estimate of their own, so a Jazzy bag says 0
    # ("unknown") and map-bag uses the error curve, as --map-out does.
    write_readings_bag(out, batches, specs=specs, ptz=backend.ptz, storage=args.storage, distro=args.distro,
                       overwrite=args.force)  # fmt: skip
    noise = "ideal" if args.ideal else f"noise seed {args.seed}"
    print(f"wrote {out} ({n} PTZ stops, {2 * n} Range messages, {args.storage}, {args.distro}; arena "
          f"{args.arena} position {args.position}, {noise})")  # fmt: skip
    if vmap is not None:
        # The bag as map-bag reads it: the map is map-bag's of this bag by construction (deconvolved or not).
        map_bag(read_bag(out), vmap, deconvolve=_deconvolve(args))
        vmap.metadata.update({"source": "record", "arena": args.arena, "position": args.position})
        vmap.save(args.map_out)
        print(f"wrote {args.map_out} ({len(vmap)} voxels, {vmap.resolution_m} m, {vmap.method}, model "
              f"{choice_name(vmap.model)})")  # fmt: skip
    return 0
