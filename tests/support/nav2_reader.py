"""An independent reader of nav2 maps for the tests: PyYAML for the YAML, Pillow for the image, and the rules
of nav2's ``map_io.cpp`` (``loadMapFromFile``) written out here, not taken from :mod:`rescuemap.io.nav2`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from PIL import Image


def map_server_reads(yaml_path: Path, *, free_thresh: float | None = None) -> tuple[np.ndarray, dict[str, Any]]:
    """The OccupancyGrid data (rows from the lowest y) nav2's map_io.cpp loadMapFromFile gives for a map, and
    its YAML; ``free_thresh`` overrides the file's (to show what an older threshold does)."""
    doc = yaml.safe_load(yaml_path.read_text())
    img = Image.open(yaml_path.parent / doc["image"])
    has_alpha = "A" in img.getbands()
    rgba = np.asarray(img.convert("RGBA"), dtype=np.float64)
    mode = doc.get("mode", "trinary")
    channels = [rgba[..., 0], rgba[..., 1], rgba[..., 2]]
    if mode == "trinary" and has_alpha:
        channels.append(rgba[..., 3])  # map_io averages alpha in, in trinary mode
    shade: NDArray[np.float64] = np.sum(channels, axis=0) / len(channels) / 255.0
    occ = shade if doc["negate"] else 1.0 - shade
    occ_th = doc["occupied_thresh"]
    free = doc["free_thresh"] if free_thresh is None else free_thresh
    h, w = occ.shape
    data = np.empty((h, w), dtype=np.int64)
    for y in range(h):
        for x in range(w):
            p = occ[y, x]
            if mode == "trinary":
                cell = 100 if occ_th < p else (0 if p < free else -1)
            elif has_alpha and rgba[y, x, 3] != 255:
                cell = -1
            else:
                cell = 100 if occ_th < p else (0 if p < free else int(np.rint((p - free) / (occ_th - free) * 100)))
            data[h - y - 1, x] = cell  # msg.data[width * (height - y - 1) + x]
    return data, doc
