"""``rescuemap snapshot MAP --analysis DIR``: the analysis's layers drawn in the picture (a module of its own:
the snapshot starts its own browser, which cannot run beside the page tests' one)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from voxel_scenes import box_room

from rescuemap.analysis.analyze import analyze_map
from rescuemap.cli import main
from rescuemap.io.analysis_folder import write_analysis_folder
from rescuemap.viewer.overlays import COST_LETHAL, VOID_COLOUR

pytestmark = pytest.mark.slow


def test_cli_snapshot_with_the_analysis(private_home: Path, tmp_path: Path) -> None:
    m = box_room().map()
    path = m.save(tmp_path / "box.npz")
    write_analysis_folder(tmp_path / "out", analyze_map(m))
    out = tmp_path / "a.png"
    assert main(["snapshot", str(path), "--analysis", str(tmp_path / "out"), "--out", str(out),
                 "--view", "top", "--p-min", "0.95", "--width", "640", "--height", "480"]) == 0  # fmt: skip
    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    for colour in (COST_LETHAL, VOID_COLOUR):  # the box and the post as obstacles; the void's marker
        assert np.all(np.abs(img - np.array(colour)) <= 3, axis=2).sum() > 20, colour
    assert main(["snapshot", str(path), "--analysis", str(tmp_path / "none"), "--out", str(out)]) == 1
