"""The command line's outputs: one policy for existing files (refuse unless --force), private permissions, OS
errors as one-line messages checked before the work starts, and what an import dropped (issue 16)."""

from pathlib import Path

import pytest

from rescuemap.cli import main
from rescuemap.mapping.voxelmap import VoxelMap

XYZ = b"property float x\nproperty float y\nproperty float z\n"


def _cloud(path: Path) -> Path:
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 4\n" + XYZ + b"end_header\n"
                     b"0 0 0\nnan 1 1\n1 inf 2\n0.5 0.5 0.5\n")  # fmt: skip
    return path


def test_import_says_how_many_nan_points_it_dropped(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = _cloud(tmp_path / "c.ply")
    assert main(["import", str(src), "--out", str(tmp_path / "m.npz"), "--resolution", "0.1"]) == 0
    assert "(2 voxels from 2 points of c.ply, 0.1 m; 2 points with a NaN or infinite coordinate dropped)" in (
        capsys.readouterr().out
    )
    assert VoxelMap.load(tmp_path / "m.npz").metadata["dropped_points"] == 2
