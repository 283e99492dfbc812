"""The map viewer: time for a 5 M voxel map to open in headless Chromium, and for a filter change to redraw.

Ours: the default point budget (decimation above it). Baselines in the same run and the same browser: the
same map sent whole (budget = n, no decimation), and a small map (the fixed cost of the page). "Open" is from
the start of the server's preparation (decimation, wire form) to the first frame drawn. Every time ends with a
frame whose pixels were read back, so that frame is finished (a change is thus drawn twice: by the page, and
once more to be read). Rendering is software WebGL (SwiftShader): a GPU is faster.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from rescuemap.viewer import DEFAULT_POINT_BUDGET, MapLayer, ViewerServer
from rescuemap.viewer.browser import headless_page, wait_until_ready

NAME = "viewer"
BIG = 5_000_000
SMALL = 10_000


def _room(n: int, seed: int = 7) -> MapLayer:
    """n voxels on the floor and four walls of a 10 x 8 x 2.5 m room at 0.02 m, P uniform in [0, 1]."""
    rng = np.random.default_rng(seed)
    face = rng.integers(0, 5, n)
    u = rng.uniform(0, 1, n)
    v = rng.uniform(0, 1, n)
    x = np.where(face == 0, u * 10, np.where(face == 1, 0.0, np.where(face == 2, 10.0, u * 10)))
    y = np.where(face == 0, v * 8, np.where(face <= 2, u * 8, np.where(face == 3, 0.0, 8.0)))
    z = np.where(face == 0, 0.0, v * 2.5)
    centers = (np.floor(np.stack([x, y, z], axis=1) / 0.02) + 0.5) * 0.02
    return MapLayer(centers, rng.uniform(0, 1, n), 0.02, "bayes", f"room{n}")


def _finish(page: Any) -> None:
    """Wait until the page has applied what it was told and a frame of it is finished."""
    page.wait_for_function("() => !window.rescuemap.busy()", polling=10, timeout=120_000)
    page.evaluate("() => window.rescuemap.drawNow()")


def _open(page: Any, layer: MapLayer, budget: int) -> dict[str, float]:
    t0 = time.perf_counter()
    with ViewerServer([layer], budget=budget) as server:
        t1 = time.perf_counter()
        page.goto(server.url)
        wait_until_ready(page, 300)
        t2 = time.perf_counter()
        page.evaluate(
            "() => { const s = document.getElementById('pmin'); s.value = 0.5; s.dispatchEvent(new Event('input')); }"
        )
        _finish(page)
        t3 = time.perf_counter()
        shown = int(page.evaluate("() => window.rescuemap.shown(0)"))
        # the window cut to x <= 2.5 m: a decimated map fetches the voxels inside from the whole map
        page.evaluate(
            "() => { const x = document.getElementById('box-xmax'); x.value = 2.5;"
            " x.dispatchEvent(new Event('input')); const c = document.getElementById('box-on');"
            " c.checked = true; c.dispatchEvent(new Event('change')); }"
        )
        _finish(page)
        t4 = time.perf_counter()
        window_sent = int(float(page.text_content("#sent-0").replace(",", "")))
        page.goto("about:blank")
    return {"prepare_s": t1 - t0, "page_s": t2 - t1, "open_s": t2 - t0, "filter_s": t3 - t2,
            "window_s": t4 - t3, "shown": shown, "window_sent": window_sent}  # fmt: skip


def _median(runs: list[dict[str, float]], key: str) -> float:
    return float(statistics.median(r[key] for r in runs))


def run(quick: bool) -> dict[str, Any]:
    repeats = 1 if quick else 3
    big = _room(BIG)
    small = _room(SMALL)
    results: dict[str, list[dict[str, float]]] = {"ours": [], "whole": [], "small": []}
    with headless_page(1280, 800) as page:
        _open(page, small, DEFAULT_POINT_BUDGET)  # warm the browser (shader compile, caches)
        for _ in range(repeats):
            results["ours"].append(_open(page, big, DEFAULT_POINT_BUDGET))
            results["whole"].append(_open(page, big, BIG))
            results["small"].append(_open(page, small, DEFAULT_POINT_BUDGET))
    keys = ("prepare_s", "page_s", "open_s", "filter_s", "window_s")
    med = {k: {m: _median(v, m) for m in keys} for k, v in results.items()}
    o, w, s = med["ours"], med["whole"], med["small"]
    rows = [
        [f"open {BIG / 1e6:.0f} M voxels (budget {DEFAULT_POINT_BUDGET:,}), s", f"{o['open_s']:.2f}",
         f"{w['open_s']:.2f} (sent whole)", f"{w['open_s'] / o['open_s']:.1f}x faster; goal < 10 s"],
        ["  of which server preparation, s", f"{o['prepare_s']:.2f}", f"{w['prepare_s']:.2f}", ""],
        ["  of which page load + first frame, s", f"{o['page_s']:.2f}", f"{w['page_s']:.2f}", ""],
        ["filter change to frame drawn, s", f"{o['filter_s']:.3f}", f"{w['filter_s']:.3f} (sent whole)",
         f"{w['filter_s'] / o['filter_s']:.1f}x"],
        ["window cut x <= 2.5 m to frame drawn, s", f"{o['window_s']:.2f}", f"{w['window_s']:.2f} (sent whole)",
         "ours refetches the voxels inside at full density (250 ms debounce included)"],
        [f"open {SMALL:,} voxels (fixed cost), s", f"{s['open_s']:.2f}", "-",
         f"{o['open_s'] / s['open_s']:.1f}x of it"],
    ]  # fmt: skip
    return {
        "rows": rows,
        "data": {
            "voxels": BIG,
            "budget": DEFAULT_POINT_BUDGET,
            "repeats": repeats,
            "median": med,
            "runs": results,
            "renderer": "headless Chromium, SwiftShader (software WebGL)",
        },
    }
