"""nav2 maps read back as nav2's map_server reads them, by a reader of this test's own (PyYAML for the YAML,
Pillow for the image, nav2's map_io rules written out here), and the /map OccupancyGrid of the exported bag read
with rosbags; both compared cell by cell with the grid and with the 3D map's voxels."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from nav2_reader import map_server_reads
from PIL import Image
from voxel_scenes import Scene

from rescuemap.analysis.projection import Grid2D, project
from rescuemap.cli import main
from rescuemap.errors import ArrayError, ConfigError, MapFormatError
from rescuemap.io.nav2 import read_nav2, write_nav2
from rescuemap.io.pointcloud2 import write_pointcloud2_bag
from rescuemap.mapping.voxelmap import VoxelMap

R = 0.05


def scene() -> Scene:
    s = Scene(R).occupied((0, 0, -1), (12, 9, 0)).free((0, 0, 0), (12, 9, 8))
    s.occupied((3, 2, 0), (5, 3, 4)).occupied((8, 6, 1), (9, 7, 2)).set((6, 1, 2), (7, 2, 3), 0.55)
    return s.clear((11, 8, 0), (12, 9, 8)).clear((0, 8, 0), (3, 9, 8))


def from_voxels(m: VoxelMap, z0: float, z1: float, grid: Grid2D) -> np.ndarray:
    """What each cell of the grid must be, from the map's voxels (trinary)."""
    ijk, p = m.indices(), m.probabilities()
    cz = (ijk[:, 2] + 0.5) * R
    want = np.full((grid.height, grid.width), -1)
    i0 = round(grid.origin_xy_m[0] / R)
    j0 = round(grid.origin_xy_m[1] / R)
    for (i, j, _), pv, z in zip(ijk, p, cz, strict=True):
        if z0 <= z < z1:
            cell = (j - j0, i - i0)
            want[cell] = max(want[cell], 100 if pv > 0.5 else 0)
    return want


def test_trinary_map_reads_back_as_the_3d_map(tmp_path: Path) -> None:
    m = scene().map()
    grid = project(m)
    files = write_nav2(tmp_path, grid)
    assert files.yaml == tmp_path / "map.yaml" and files.image == tmp_path / "map.pgm"
    assert files.image.read_bytes()[:2] == b"P5"  # 8-bit binary PGM
    data, doc = map_server_reads(files.yaml)
    assert list(doc) == ["image", "mode", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"]
    assert doc == {"image": "map.pgm", "mode": "trinary", "resolution": R, "origin": [0.0, 0.0, 0.0], "negate": 0,
                   "occupied_thresh": 0.65, "free_thresh": 0.196}  # fmt: skip
    np.testing.assert_array_equal(data, grid.data)
    assert grid.z_range_m is not None
    np.testing.assert_array_equal(data, from_voxels(m, *grid.z_range_m, grid))
    assert {-1, 0, 100} == set(np.unique(data).tolist())
    np.testing.assert_array_equal(read_nav2(files.yaml).data, data)  # our reader agrees
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.pgm", "map.yaml"]  # no temporary left


def test_with_the_older_free_thresh_unknown_would_read_as_free(tmp_path: Path) -> None:
    """Why the trinary YAML says 0.196: nav2's map_saver writes unknown as 205, p = 0.196, which a free_thresh of
    0.25 reads as free (fixed in nav2's map_saver by navigation2#5278)."""
    grid = project(scene().map())
    files = write_nav2(tmp_path, grid)
    old, _ = map_server_reads(files.yaml, free_thresh=0.25)
    unknown = grid.data == -1
    assert unknown.sum() > 0 and np.all(old[unknown] == 0)


def test_scale_map_carries_every_value_and_unknown(tmp_path: Path) -> None:
    values = np.arange(-1, 101).reshape(6, 17).astype(np.int8)
    grid = Grid2D(values, 0.1, (-1.5, 2.25))
    files = write_nav2(tmp_path, grid, mode="scale", name="cost")
    assert files.image.name == "cost.png" and Image.open(files.image).mode == "LA"
    data, doc = map_server_reads(files.yaml)
    assert doc["mode"] == "scale" and doc["origin"] == [-1.5, 2.25, 0.0]
    assert (doc["occupied_thresh"], doc["free_thresh"]) == (0.65, 0.25)
    np.testing.assert_array_equal(data, values)
    np.testing.assert_array_equal(read_nav2(files.yaml).data, values)
    m = scene().map()
    g = project(m, mode="scale")
    data, _ = map_server_reads(write_nav2(tmp_path / "s", g, mode="scale").yaml)
    np.testing.assert_array_equal(data, g.data)
    assert data[1, 6] == 55  # the voxel of P 0.55, in percent


def test_bad_names_and_files(tmp_path: Path) -> None:
    grid = Grid2D(np.zeros((2, 2), np.int8), R, (0.0, 0.0))
    with pytest.raises(ArrayError, match="must be a plain file name"):
        write_nav2(tmp_path, grid, name="../map")
    with pytest.raises(ConfigError, match="mode must be one of trinary, scale"):
        write_nav2(tmp_path, grid, mode="raw")
    (tmp_path / "f").write_text("")
    with pytest.raises(ConfigError, match="is a file: a nav2 map is written into a folder"):
        write_nav2(tmp_path / "f", grid)
    with pytest.raises(MapFormatError, match="no such map YAML"):
        read_nav2(tmp_path / "none.yaml")
    (tmp_path / "a.yaml").write_text("image: a.pgm\nresolution: 0.05\n")
    with pytest.raises(MapFormatError, match="lacks origin, occupied_thresh, free_thresh"):
        read_nav2(tmp_path / "a.yaml")
    (tmp_path / "b.yaml").write_text(
        "image: b.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    with pytest.raises(MapFormatError, match=r"its image b\.pgm does not exist"):
        read_nav2(tmp_path / "b.yaml")


def read_map_topic(bag: Path) -> tuple[Any, Any]:
    """The one message on /map and its connection (rosbags builds both types at run time)."""
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/map"]
        assert [c.msgtype for c in conns] == ["nav_msgs/msg/OccupancyGrid"]
        ((conn, _, raw),) = list(reader.messages(connections=conns))
        return reader.deserialize(raw, conn.msgtype), conn


def test_the_bag_carries_the_same_grid_on_map(tmp_path: Path) -> None:
    grid = project(scene().map())
    bag = write_pointcloud2_bag(tmp_path / "bag", np.zeros((1, 3)), [0.9], frame_id="world", stamp_ns=5, grid=grid)
    msg, _ = read_map_topic(bag)
    assert msg.header.frame_id == "world" and msg.header.stamp.nanosec == 5
    assert (msg.info.width, msg.info.height) == (grid.width, grid.height)
    assert msg.info.resolution == pytest.approx(R) and msg.info.origin.position.x == grid.origin_xy_m[0]
    assert msg.info.origin.orientation.w == 1.0
    np.testing.assert_array_equal(np.asarray(msg.data).reshape(grid.height, grid.width), grid.data)
    meta = (bag / "metadata.yaml").read_text()
    assert "durability: transient_local" in meta[meta.index("name: /map") :].split("name:")[1]


def test_cli_export_nav2_and_bag_agree_cell_by_cell(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    m = scene().map()
    path = m.save(tmp_path / "m.npz")
    assert main(["export", str(path), "--format", "nav2", "--out", str(tmp_path / "nav2")]) == 0
    assert main(["export", str(path), "--format", "pointcloud2-bag", "--out", str(tmp_path / "bag")]) == 0
    out = capsys.readouterr().out
    assert "map.yaml and map.pgm" in out and "/map: 12 x 9 cells of 0.05 m" in out
    data, _ = map_server_reads(tmp_path / "nav2" / "map.yaml")
    msg, _ = read_map_topic(tmp_path / "bag")
    np.testing.assert_array_equal(np.asarray(msg.data).reshape(data.shape), data)
    grid = project(m)
    assert grid.z_range_m is not None
    np.testing.assert_array_equal(data, from_voxels(m, *grid.z_range_m, grid))
    # Heights of the user's, and outside the map: refused with its extent.
    assert main(["export", str(path), "--format", "nav2", "--out", str(tmp_path / "n2"), "--z-min", "0.1",
                 "--z-max", "0.2", "--mode", "scale"]) == 0  # fmt: skip
    data, _ = map_server_reads(tmp_path / "n2" / "map.yaml")
    g2 = project(m, z_min_m=0.1, z_max_m=0.2, mode="scale")
    np.testing.assert_array_equal(data, g2.data)
    assert main(["export", str(path), "--format", "nav2", "--out", str(tmp_path / "n3"), "--z-max", "9"]) == 1
    err = capsys.readouterr().err
    assert (
        err.count("\n") == 1 and "z_max_m 9.0 m lies outside the map's extent" in err and "z [-0.050, 0.400] m" in err
    )
