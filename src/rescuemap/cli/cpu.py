"""``rescuemap cpu``: the embedded proof. Runs the worst-case readings on the emulated integer-only CPU and
prints instructions per reading, data memory and the minimum clock, into an empty store and, at 0.02 m and
coarser, into a populated one (the thesis's raster of the box room built by the kernel first: JSON key
``populated_worst_case``); ``--model NAME`` picks the sensor model
the kernel runs (``default``, the model the map uses by default, unless named; the kernel implements
``murphy``, ``bounded`` and ``spread``; ``--bounded`` is ``--model bounded``; ``--model spread`` is ``Spread()``
with its default ``free_falloff``, and ``--free-falloff`` or ``--no-free-falloff`` sets it: a cone's Region II
with or without the angular fall-off; ``--line-band-share S`` sets its line's Region I to ``|r - A| <= S E``);
``--deconvolve`` also measures the sonar's deconvolution on the CPU (``deconvolve.asm``: the local planes, refined
as the desktop's, then the form of ``Deconvolution.form``: the virtual rays, JSON key ``deconvolved_worst_case``, or
the plane cone, one reading over the cone's voxels, ``deconvolved_plane_cone_worst_case``, and at 0.02 m and coarser
into the populated store, ``populated_deconvolved_worst_case`` or ``populated_plane_cone_worst_case``), as
``--model default``
does when the default preset deconvolves (with its settings and form); ``--deconvolve-form rays|plane_cone`` picks
the form whatever the settings' (so that both stay measurable); ``--export-asm FILE`` writes the
kernel's commented assembly; ``--isa`` prints the instruction set.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

from rescuemap.atomic import write_text_atomic
from rescuemap.cli._common import print_json
from rescuemap.embedded.isa import reference_markdown
from rescuemap.embedded.kernel import KERNEL_MODELS, kernel_deconvolution, kernel_model, kernel_source
from rescuemap.embedded.report import (
    PARTS,
    WorstCase,
    deconvolution_worst_case,
    finest_fitting_resolution,
    populated_deconvolution_worst_case,
    populated_worst_case,
    worst_case,
)
from rescuemap.errors import ConfigError
from rescuemap.mapping.deconvolve import FORMS, Deconvolution
from rescuemap.mapping.models import DEFAULT_MODEL, MODEL_CHOICES, Murphy, SensorModel, Spread

__all__ = ["register"]

#: Rates of the default table: the sonar's 5 Hz (thesis) and the PTZ raster's (project assumption: a stop
#: every #: 0.1 s, settling included).
DEFAULT_RATES = (5.0, 10.0)
DEFAULT_RESOLUTIONS = (0.02, 0.01)
#: The clock the goal is measured against (a 16 MHz part) and the rate (the sonar's).
BUDGET_HZ = 16e6
#: The finest grid whose populated worst case is measured: building the raster map at 0.01 m would take the
#: emulator minutes (about 8 times 1.1 M points).
POPULATED_FINEST_M = 0.02


def register(subparsers: Any) -> None:
    """Add the ``cpu`` sub-command."""
    p = subparsers.add_parser(
        "cpu",
        help="worst-case instructions and minimum clock of the mapping kernel on the emulated CPU",
        description=__doc__,
    )
    p.add_argument("--json", action="store_true", help='print {"cases": [...]} instead of the table')
    p.add_argument(
        "--resolution", type=float, nargs="+", default=list(DEFAULT_RESOLUTIONS), metavar="M",
        help="voxel edges in metres (default 0.02 0.01)",
    )  # fmt: skip
    p.add_argument(
        "--rate", type=float, nargs="+", default=list(DEFAULT_RATES), metavar="HZ",
        help="readings per second (default 5 = the sonar, 10 = the PTZ raster, a project assumption)",
    )  # fmt: skip
    p.add_argument(
        "--model", choices=MODEL_CHOICES, default=None,
        help=f"the sensor model the kernel runs (default: default, the map's, now {DEFAULT_MODEL}; the kernel "
        f"implements {', '.join(c.name for c in KERNEL_MODELS)})",
    )  # fmt: skip
    p.add_argument(
        "--bounded", action="store_true",
        help="the bounded sensor model (Region II (1 - m)/2, Region I 0.5 + m (max_occ - 0.5)): --model bounded",
    )  # fmt: skip
    p.add_argument(
        "--free-falloff", action=argparse.BooleanOptionalAction, default=None,
        help="the spread model's free_falloff: a cone's Region II with the angular fall-off, or without it "
        "(--no-free-falloff); default: Spread()'s",
    )  # fmt: skip
    p.add_argument(
        "--line-band-share", type=float, default=None, metavar="S",
        help="the spread model's line_band_share: a line's Region I is |r - A| <= S E, the end point's voxel "
        "always (0..1; default: the model's own)",
    )  # fmt: skip
    p.add_argument(
        "--deconvolve", action="store_true",
        help="also the sonar's deconvolution on the CPU (its local planes and virtual rays, Deconvolution()'s "
        "settings); implied by --model default when the default preset deconvolves, with its settings",
    )  # fmt: skip
    p.add_argument(
        "--deconvolve-form", choices=FORMS, default=None,
        help="with the deconvolution, how a deconvolved echo is fused: rays (its virtual rays, each a line reading) "
        "or plane_cone (one reading over its cone's voxels); default: the settings' form (Deconvolution.form)",
    )  # fmt: skip
    p.add_argument("--export-asm", metavar="FILE", help="write the kernel's commented assembly to FILE and stop")
    p.add_argument("--isa", action="store_true", help="print the instruction set (Markdown) and stop")
    p.set_defaults(func=_run)


def _mhz(hz: float) -> str:
    return f"{hz / 1e6:.2f} MHz"


def _table(cases: list[WorstCase]) -> list[str]:
    # the deconvolution's own column only where a case has it (the plane and, for the rays, their directions)
    deconv = any("deconvolution" in c.by_category for c in cases)
    head = ["sensor", "res m", "rate Hz", "instr/reading", "setup", "transform", *(["deconv"] if deconv else []),
            "cone|line", "search", "update", "points", "words/pt", "data words", "min clock"]  # fmt: skip
    rows = [head]
    for c in cases:
        cat = c.by_category
        geometry = cat.get("cone", 0) + cat.get("line", 0) + cat.get("plane cone", 0)
        rows.append([
            c.sensor, f"{c.resolution_m:g}", f"{c.rate_hz:g}", f"{c.instructions_per_reading:,}",
            f"{cat.get('setup', 0):,}", f"{cat.get('transform', 0):,}",
            *([f"{cat.get('deconvolution', 0):,}"] if deconv else []), f"{geometry:,}",
            f"{cat.get('search', 0):,}", f"{cat.get('update', 0):,}",
            f"{c.points:,}", f"{c.words_per_point:.2f}", f"{c.data_words:,}", _mhz(c.min_clock_hz),
        ])  # fmt: skip
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    out = ["  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)) for r in rows]
    out.insert(1, "  ".join("-" * w for w in widths))
    return out


def _parts(cases: list[WorstCase]) -> list[str]:
    out = ["Real parts: the fraction of the part's time the readings take (<= 1 keeps up), and whether the",
           "data in use fits its RAM. Cycles per instruction class are assumptions:"]  # fmt: skip
    for p in PARTS:
        cyc = ", ".join(f"{k} {v:g}" for k, v in p.cycles.items())
        out.append(f"  {p.name} ({p.ram_bytes // 1024} KB RAM): {cyc}; {p.note}")
    out.append("")
    for c in cases:
        loads = []
        for p in PARTS:
            load = c.parts[p.name]
            fits = c.data_words * 4 <= p.ram_bytes
            verdict = "keeps up" if load <= 1.0 else "too slow"
            loads.append(f"{p.name.split(' @')[0]}: {load:.2f} ({verdict}; RAM {'fits' if fits else 'too small'})")
        out.append(f"  {c.sensor} {c.resolution_m:g} m {c.rate_hz:g} Hz: " + "; ".join(loads))
    return out


def _populated_goal(cases: list[WorstCase], skipped: list[float]) -> list[str]:
    out = []
    for c in cases:
        if c.rate_hz == 5.0:
            ok = c.min_clock_hz <= BUDGET_HZ
            out.append(
                f"Goal, sonar at 5 Hz, {c.resolution_m:g} m, into a populated store: {_mhz(c.min_clock_hz)} needed, "
                + ("within" if ok else f"{c.min_clock_hz / BUDGET_HZ:.2f} x over")
                + f" a 16 MHz budget (worst case: {c.case})."
            )
    out.extend(f"Populated store at {r:g} m: not measured (finer than {POPULATED_FINEST_M:g} m)." for r in skipped)
    return out


def _goal(cases: list[WorstCase], *, model: SensorModel) -> list[str]:
    out = []
    for c in cases:
        if c.sensor == "sonar" and c.rate_hz == 5.0:
            ok = c.min_clock_hz <= BUDGET_HZ
            out.append(
                f"Goal, sonar at 5 Hz, {c.resolution_m:g} m: {_mhz(c.min_clock_hz)} needed, "
                + ("within" if ok else f"{c.min_clock_hz / BUDGET_HZ:.1f} x over")
                + f" a 16 MHz budget (worst case: {c.case})."
            )
            if not ok:
                scale = (c.min_clock_hz / BUDGET_HZ) ** (1.0 / 3.0)
                out.append(
                    f"  Extrapolated (voxels grow as 1/res^3): {c.resolution_m * scale:.4f} m would fit "
                    "16 MHz at 5 Hz, "
                    f"or {5.0 * BUDGET_HZ / c.min_clock_hz:.2f} readings/s at {c.resolution_m:g} m."
                )
                grid = tuple(round(c.resolution_m + k * 0.0025, 4) for k in range(1, 9))
                found = finest_fitting_resolution(BUDGET_HZ, 5.0, grid, model=model)
                if found is not None:
                    res, fit = found
                    out.append(
                        f"  Measured: the finest of {', '.join(f'{g:g}' for g in grid)} m that fits is {res:g} m "
                        f"({fit.instructions_per_reading:,} instructions, {_mhz(fit.min_clock_hz)} at 5 Hz)."
                    )
    return out


def _default_deconvolution() -> Deconvolution | None:
    """The default preset's deconvolution, if it has one (the field lands with the default preset's plumbing)."""
    from rescuemap.mapping import presets

    found = getattr(presets.preset("default"), "deconvolve", None)
    return found if isinstance(found, Deconvolution) else None


def _method(settings: Deconvolution) -> str:
    if settings.refine:
        return f"local planes refined by {settings.refine} Gauss-Newton steps, anchored to their echoes"
    return "first-order local planes (refine 0)"


def _deconvolution_lines(cases: list[WorstCase], settings: Deconvolution, model: SensorModel) -> list[str]:
    plane_cone = settings.form == "plane_cone"
    fused = (
        ["then the echo fused as one reading over its cone's voxels, each classified against the plane (the plane",
         "cone; an echo without a fitted plane is its cone)."]
        if plane_cone
        else ["then its virtual rays fused as line readings."]
    )  # fmt: skip
    out = [
        "The sonar deconvolved on the CPU (deconvolve.asm): a ring buffer of raster stops, each echo's local plane",
        f"from its neighbours ({_method(settings)}; max_rays {settings.max_rays}, error_scale "
        f"{settings.error_scale:g}, grazing_voxels {settings.grazing_voxels:g}, form {settings.form}),",
        *fused,
        "Worst case: a plane facing the axis near the max range.",
        "",
    ]
    out += _table(cases)
    out.append("")
    for c in cases:
        if c.rate_hz == 5.0:
            ok = c.min_clock_hz <= BUDGET_HZ
            out.append(
                f"Goal, deconvolved sonar at 5 Hz, {c.resolution_m:g} m: {_mhz(c.min_clock_hz)} needed, "
                + ("within" if ok else f"{c.min_clock_hz / BUDGET_HZ:.1f} x over")
                + f" a 16 MHz budget (worst case: {c.case}; deconvolution itself "
                + f"{c.by_phase.get('deconvolution', 0):,} instructions, "
                + ("the plane cone's voxels" if plane_cone else "the rays' lines")
                + " the rest)."
            )
            if not ok:
                grid = tuple(round(c.resolution_m + k * 0.005, 4) for k in range(1, 7))
                for res in grid:
                    fit = deconvolution_worst_case(res, (5.0,), model=model, settings=settings)[0]
                    if fit.min_clock_hz <= BUDGET_HZ:
                        out.append(
                            f"  Measured: the finest of {', '.join(f'{g:g}' for g in grid)} m that fits is {res:g} m "
                            f"({fit.instructions_per_reading:,} instructions, {_mhz(fit.min_clock_hz)} at 5 Hz)."
                        )
                        break
                else:
                    out.append(f"  Measured: none of {', '.join(f'{g:g}' for g in grid)} m fits.")
    return out


def _run(args: argparse.Namespace) -> int:
    if args.export_asm:
        path = Path(args.export_asm)
        write_text_atomic(path, kernel_source())
        print(f"wrote {path}")
        return 0
    if args.isa:
        print(reference_markdown(), end="")
        return 0
    if args.bounded and args.model not in (None, "bounded"):
        raise ConfigError(f"--bounded asks for the bounded model, but --model {args.model} was given")
    name = "bounded" if args.bounded else args.model or "default"
    chosen = kernel_model(name, free_falloff=args.free_falloff, line_band_share=args.line_band_share)
    settings = _default_deconvolution() if name == "default" else None
    if args.deconvolve and settings is None:
        settings = Deconvolution()
    if args.deconvolve_form is not None:
        if settings is None:
            raise ConfigError("--deconvolve-form needs the deconvolution (--deconvolve, or --model default)")
        settings = replace(settings, form=args.deconvolve_form)
    kernel_dc = None if settings is None else kernel_deconvolution(settings)
    bounded = type(chosen) is not Murphy
    for r in args.resolution:
        if not (0.005 <= r <= 1.0):
            raise ConfigError(f"--resolution must be within [0.005, 1] m, got {r}")
    for hz in args.rate:
        if not (0.0 < hz <= 1000.0):
            raise ConfigError(f"--rate must be within (0, 1000] Hz, got {hz}")
    cases: list[WorstCase] = []
    populated: list[WorstCase] = []
    deconvolved: list[WorstCase] = []
    populated_pc: list[WorstCase] = []
    skipped: list[float] = []
    for r in args.resolution:
        cases.extend(worst_case(r, tuple(args.rate), model=chosen))
        if kernel_dc is not None:
            deconvolved.extend(deconvolution_worst_case(r, tuple(args.rate), model=chosen, settings=kernel_dc))
        if r >= POPULATED_FINEST_M:
            populated.extend(populated_worst_case(r, tuple(args.rate), model=chosen))
            if kernel_dc is not None:
                populated_pc.extend(
                    populated_deconvolution_worst_case(r, tuple(args.rate), model=chosen, settings=kernel_dc)
                )
        else:
            skipped.append(r)
    if args.json:
        print_json({
            "model": name, "kernel_model": chosen.name, "bounded": bounded,
            "free_falloff": chosen.free_falloff if isinstance(chosen, Spread) else None,
            "line_band_share": chosen.line_band_share if isinstance(chosen, Spread) else None,
            "sensor_model": chosen.to_dict(),
            "cases": [c.to_dict() for c in cases],
            "populated_worst_case": [c.to_dict() for c in populated],
            "deconvolution": None if kernel_dc is None else {
                "method": _method(kernel_dc), "settings": kernel_dc.to_dict(),
            },
            # by form: today's virtual rays, and the plane cone beside them
            "deconvolved_worst_case": [c.to_dict() for c in deconvolved if c.sensor == "sonar deconvolved"],
            "deconvolved_plane_cone_worst_case": [c.to_dict() for c in deconvolved if c.sensor == "sonar plane cone"],
            "populated_deconvolved_worst_case": [c.to_dict() for c in populated_pc if c.sensor == "sonar deconvolved"],
            "populated_plane_cone_worst_case": [c.to_dict() for c in populated_pc if c.sensor == "sonar plane cone"],
        })  # fmt: skip
        return 0
    print("Emulated CPU: 32-bit, integer only, one cycle per instruction (thesis 3.5). Worst case: a sonar")
    print("reading just below max range (the largest cone), the IR's longest line; several orientations, store")
    print("empty (every voxel inserted) or holding the reading (every voxel updated): the largest. 'both' is one")
    print("PTZ raster stop (sonar + IR). Instructions counted as executed.")
    named = f"{name}, " if name == "default" else ""
    if isinstance(chosen, Spread):
        print(
            f"Sensor model: {named}spread (the bounded form; the cone's Region I keeps 1/n of its odds in favour, "
            f"n = 1 + (A sin(beta) / {chosen.footprint_m:g} m)^2; no-return weight {chosen.no_return_weight:g}; "
            + ("Region II with the angular fall-off" if chosen.free_falloff else "Region II's angular term 1")
            + ("" if chosen.line_band_share == 1.0 else f"; a line's Region I |r - A| <= {chosen.line_band_share:g} E")
            + ")."
        )
    elif bounded:
        print(f"Sensor model: {named}bounded (Region II (1 - m)/2, Region I 0.5 + m (max_occ - 0.5)).")
    else:
        print(f"Sensor model: {named}the book's, murphy (Region II 1 - m, Region I m max_occ).")
    print()
    for line in _table(cases):
        print(line)
    print()
    for line in _goal(cases, model=chosen):
        print(line)
    print()
    if populated:
        print("Into a populated store: the thesis's raster (72 x 72 stops, sonar and IR) of the box room mapped by the")
        print("kernel first, then the largest cone from the raster's sensor position in every orientation of a sweep")
        print("(every 45 degrees of yaw, tilts -85..85 degrees, and the orientations above); the costliest:")
        print()
        for line in _table(populated):
            print(line)
        print()
    for line in _populated_goal(populated, skipped):
        print(line)
    print()
    if kernel_dc is not None:
        for line in _deconvolution_lines(deconvolved, kernel_dc, chosen):
            print(line)
        print()
    if populated_pc:
        form = "plane cone" if kernel_dc is not None and kernel_dc.form == "plane_cone" else "virtual rays"
        print(f"The deconvolved sonar ({form}) into the populated store (the box room's raster map, then the worst")
        print("case's rasters from the raster's robot position, each into a copy of the store); the costliest:")
        print()
        for line in _table(populated_pc):
            print(line)
        print()
    for line in _parts(cases):
        print(line)
    return 0
