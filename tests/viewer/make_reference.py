"""Regenerate the viewer's stored reference image ``tests/viewer/data/reference.png``.

Run from the repository root: ``.venv/bin/python tests/viewer/make_reference.py``. Look at the picture before
committing it: it is what the screenshot test compares every later rendering against.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from rescuemap.viewer import snapshot  # noqa: E402
from viewer.maps import REFERENCE_SIZE, REFERENCE_VIEW, sample_layer, save_as_map  # noqa: E402


def main() -> int:
    with tempfile.TemporaryDirectory() as folder:
        path = save_as_map(sample_layer(), Path(folder) / "test.npz")  # drawn from a real map file
        out = snapshot(
            path,
            HERE / "data" / "reference.png",
            view=REFERENCE_VIEW,
            width=REFERENCE_SIZE[0],
            height=REFERENCE_SIZE[1],
        )
    print(f"wrote {out.relative_to(HERE.parent.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
