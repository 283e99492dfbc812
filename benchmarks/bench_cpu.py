"""The emulated CPU: interpreter speed (compiled loop vs the same loop run by CPython) and the worst-case figures.

The interpreter runs the kernel's worst-case sonar reading (the largest cone) at 0.05 m with both engines: the
same code, the same instructions counted, so the ratio is the gain of compiling the loop. The worst-case
figures (instructions per reading, minimum clock at the sonar's 5 Hz) come from ``rescuemap cpu``'s own
function, beside the desktop kernel's voxel count for the same reading: the book's model's sonar and IR, and the
spread model's sonar beside them with each ``free_falloff`` (its line is the bounded form's, whose instructions
are the book's), and the sonar's worst case into the populated store at 0.02 m (the box room's raster map built
by the kernel, then the sweep of orientations) for each ``free_falloff``: ``populated_worst_case`` is the
default model's, ``populated_worst_case_spread`` both (the build's CPU seconds beside each).
"""

from __future__ import annotations

import statistics
import time
from typing import Any, Literal

from rescuemap.embedded.kernel import EmbeddedMapper, KernelConfig
from rescuemap.embedded.report import populated_worst_case, worst_case
from rescuemap.mapping.models import Spread, resolve_model

NAME = "cpu"


def _time_reading(config: KernelConfig, engine: Literal["numba", "python"], repeats: int) -> tuple[float, int]:
    program = config.program()
    times = []
    cycles = 0
    for _ in range(repeats):
        em = EmbeddedMapper(config, program=program)
        t0 = time.perf_counter()
        stats = em.reading("sonar", 5.0 - 2.0**-16, (0.0, 0.0, 0.0), (0.0, 0.0, 0.7), 0.0, 0.0, engine=engine)
        times.append(time.perf_counter() - t0)
        cycles = stats.cycles
    return statistics.median(times), cycles


def run(quick: bool) -> dict[str, Any]:
    config = KernelConfig(resolution_m=0.05, capacity=8192)
    _time_reading(config, "numba", 1)  # compile / load the cache
    t_jit, cycles = _time_reading(config, "numba", 5 if quick else 15)
    t_py, cycles_py = _time_reading(config, "python", 1 if quick else 3)
    assert cycles == cycles_py
    ips_jit, ips_py = cycles / t_jit, cycles / t_py
    ratio = f"{ips_jit / ips_py:.0f}x"
    rows: list[list[str]] = [
        ["interpreter, instructions/s (0.05 m cone)", f"{ips_jit:.3g}", f"{ips_py:.3g} (CPython)", ratio],
    ]
    data: dict[str, Any] = {
        "interpreter": {"instructions": cycles, "numba_s": t_jit, "python_s": t_py, "ratio": ips_jit / ips_py},
        "cases": [],
        "spread_cases": [],
        "populated_worst_case_spread": [],
    }
    default = resolve_model("default")
    for free_falloff in (True, False):
        c0 = time.process_time()
        model = Spread(free_falloff=free_falloff)
        (populated,) = populated_worst_case(0.02, (5.0,), model=model)
        rows.append([
            f"sonar worst case at 0.02 m into the raster map, spread free_falloff={str(free_falloff).lower()}: "
            "instructions/reading",
            f"{populated.instructions_per_reading:,}",
            f"{populated.store_points:,} points held",
            f"min clock {populated.min_clock_hz / 1e6:.2f} MHz at 5 Hz ({time.process_time() - c0:.1f} CPU s)",
        ])  # fmt: skip
        data["populated_worst_case_spread"].append(populated.to_dict())
        if model == default:
            data["populated_worst_case"] = populated.to_dict()
    if "populated_worst_case" not in data:  # a default other than spread
        data["populated_worst_case"] = populated_worst_case(0.02, (5.0,), model=default)[0].to_dict()
    for res in (0.02,) if quick else (0.02, 0.01):
        t0 = time.perf_counter()
        cases = worst_case(res, (5.0,), ("sonar", "ir"))
        elapsed = time.perf_counter() - t0
        for c in cases:
            rows.append([
                f"{c.sensor} worst case at {res} m: instructions/reading",
                f"{c.instructions_per_reading:,}",
                f"{c.points:,} voxels",
                f"min clock {c.min_clock_hz / 1e6:.2f} MHz at 5 Hz",
            ])  # fmt: skip
            data["cases"].append(c.to_dict())
        rows.append([f"worst-case search at {res} m, wall time", f"{elapsed:.2f} s", "", "all orientations"])
        for free_falloff in (True, False):
            (spread,) = worst_case(res, (5.0,), ("sonar",), model=Spread(free_falloff=free_falloff))
            rows.append([
                f"sonar worst case at {res} m, spread free_falloff={str(free_falloff).lower()}: instructions/reading",
                f"{spread.instructions_per_reading:,}",
                f"{spread.points:,} voxels",
                f"min clock {spread.min_clock_hz / 1e6:.2f} MHz at 5 Hz",
            ])  # fmt: skip
            data["spread_cases"].append(spread.to_dict())
    return {"rows": rows, "data": data}
