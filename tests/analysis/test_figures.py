"""The analysis's figures: the function the experiment's report calls writes two pictures of a map."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image
from voxel_scenes import box_room

from rescuemap.analysis.figures import analysis_figures


def test_analysis_figures_draw_the_traversability_and_the_voids(tmp_path: Path) -> None:
    paths = analysis_figures(box_room().map(), tmp_path, prefix="p1", title="box room", robot_xyz_m=(0.5, 1.0, 0.0))
    assert [p.name for p in paths] == ["p1_traversability.png", "p1_voids.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p1_traversability.png", "p1_voids.png"]
    for p in paths:
        img = np.asarray(Image.open(p).convert("RGB"))
        assert img.shape[0] > 400 and img.shape[1] > 500
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50  # drawn, not blank
    voids = np.asarray(Image.open(paths[1]).convert("RGB")).astype(int)
    assert np.all(np.abs(voids - [255, 0, 255]) <= 40, axis=2).sum() > 100  # the void's box, in magenta
