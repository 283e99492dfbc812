import tempfile
from pathlib import Path

import numpy as np
import pyoctomap
import pytest
from bag_scenes import scan_batches
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ArrayError, ConfigError, MapFormatError
from rescuemap.io.octomap_bt import bt_bytes, morton_codes, read_bt, write_bt
from rescuemap.io.pcd import lzf_decompress, read_pcd, write_pcd
from rescuemap.io.pointcloud2 import cloud_arrays, read_pointcloud2_bag, write_pointcloud2_bag
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap


def read_with_octomap(path: Path) -> pyoctomap.OcTree:
    tree = pyoctomap.OcTree(0.1)
    assert tree.readBinary(str(path)), "OctoMap refused the file"
    return tree


def octomap_states(tree: pyoctomap.OcTree, centres: np.ndarray) -> list[bool | None]:
    out: list[bool | None] = []
    for c in centres:
        node = tree.search(np.ascontiguousarray(c, dtype=np.float64))
        out.append(None if node is None else bool(tree.isNodeOccupied(node)))
    return out


def test_one_voxel_tree_byte_for_byte() -> None:
    data = bt_bytes([[0, 0, 0]], [True], 0.05)
    header, body = data.split(b"data\n", 1)
    assert header.startswith(b"# Octomap OcTree binary file\n")
    assert b"\nid OcTree\nsize 17\nres 0.05\n" in header
    # Key 32768 on each axis: child 7 at the root (bit 15 set), then child 0 for 15 levels; the last is the leaf.
    assert body == bytes([0x00, 0xC0]) + bytes([0x03, 0x00]) * 14 + bytes([0x02, 0x00])
    free = bt_bytes([[0, 0, 0]], [False], 0.05).split(b"data\n", 1)[1]
    assert free[-2:] == bytes([0x01, 0x00])


def test_eight_like_siblings_merge_into_one_leaf(tmp_path: Path) -> None:
    block = np.stack(np.meshgrid(*[np.arange(2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    assert b"size 16\n" in bt_bytes(block, np.ones(8, bool), 0.1)  # root, 14 inner, one leaf at depth 15
    mixed = np.ones(8, bool)
    mixed[3] = False
    assert b"size 24\n" in bt_bytes(block, mixed, 0.1)  # root, 15 inner, 8 leaves
    path = write_bt(tmp_path / "m.bt", block, mixed, 0.1)
    tree = read_with_octomap(path)
    assert tree.size() == 24 and tree.getResolution() == pytest.approx(0.1)
    assert octomap_states(tree, (block + 0.5) * 0.1) == mixed.tolist()


def test_octomap_reads_back_every_voxel_of_a_scanned_map(tmp_path: Path) -> None:
    m = VoxelMap(0.05, "logodds")
    for b, spec in zip(scan_batches(np.pi / 18), (SONAR, IR), strict=True):
        m.insert_readings(spec, b.sensor2world, b.distance_m)
    occ = m.probabilities() > 0.5
    assert 0 < occ.sum() < len(m)
    tree = read_with_octomap(write_bt(tmp_path / "scan.bt", m.indices(), occ, m.resolution_m))
    assert octomap_states(tree, m.centers()) == occ.tolist()
    assert tree.search(np.array([50.0, 50.0, 50.0])) is None  # unknown stays unknown
    # OctoMap's own writer gives a tree of the same size (it prunes the same way).
    again = tmp_path / "again.bt"
    tree.writeBinary(str(again))
    assert read_with_octomap(again).size() == tree.size()


def test_an_empty_map_is_an_empty_tree(tmp_path: Path) -> None:
    tree = read_with_octomap(write_bt(tmp_path / "e.bt", np.zeros((0, 3), np.int64), [], 0.02))
    assert tree.size() == 0


def test_bt_refuses_what_octomap_cannot_hold() -> None:
    with pytest.raises(ArrayError, match=r"voxel indices must lie within \[-32768, 32767\] .*\(got 0 \.\. 40000\)"):
        morton_codes([[40000, 0, 0]])
    with pytest.raises(ArrayError, match=r"voxel indices must have shape \(n, 3\), got \(2, 2\)"):
        morton_codes([[1, 2], [3, 4]])
    with pytest.raises(ArrayError, match="a voxel appears more than once"):
        bt_bytes([[1, 2, 3], [1, 2, 3]], [True, False], 0.05)
    with pytest.raises(ArrayError, match="2 voxels but 1 occupancy flags"):
        bt_bytes([[1, 2, 3], [1, 2, 4]], [True], 0.05)
    with pytest.raises(ArrayError, match=r"occupancy flags must have shape \(n,\), got \(1, 2\)"):
        bt_bytes([[1, 2, 3], [1, 2, 4]], [[True, False]], 0.05)
    with pytest.raises(ConfigError, match=r"resolution_m must be > 0, got 0\.0"):
        bt_bytes([[1, 2, 3]], [True], 0.0)
    with pytest.raises(ConfigError, match="resolution_m must be finite, got inf"):
        bt_bytes([[1, 2, 3]], [True], float("inf"))


def test_bt_header_holds_a_plain_number_for_a_numpy_resolution() -> None:
    assert b"\nres 0.05\ndata\n" in bt_bytes([[0, 0, 0]], [True], np.float64(0.05))


def test_bt_expands_leaves_up_to_a_limit(tmp_path: Path) -> None:
    block = np.stack(np.meshgrid(*[np.arange(2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    tree = read_bt(write_bt(tmp_path / "b.bt", block, np.ones(8, bool), 0.1))  # one leaf of 2 x 2 x 2 voxels
    assert tree.voxel_count == 8 and tree.voxels(limit=8)[0].shape == (8, 3)
    with pytest.raises(ConfigError, match="the tree's leaves cover 8 voxels, more than 7"):
        tree.voxels(limit=7)


@pytest.mark.parametrize("ascii", [False, True])
def test_pcd_round_trip(tmp_path: Path, ascii: bool) -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-5, 5, (500, 3)).astype(np.float32).astype(np.float64)
    prob = rng.uniform(0, 1, 500).astype(np.float32).astype(np.float64)
    path = write_pcd(tmp_path / "c.pcd", pts, prob, ascii=ascii)
    text = path.read_bytes()[:400]
    assert b"FIELDS x y z probability\n" in text and b"POINTS 500\n" in text
    got, gp, _ = read_pcd(path)
    np.testing.assert_allclose(got, pts, rtol=1e-6)
    np.testing.assert_allclose(gp, prob, rtol=1e-6)  # type: ignore[arg-type]


def test_pcd_as_pcl_writes_it(tmp_path: Path) -> None:
    # PCL's documentation example layout: rgb packed in a float, and an organised cloud with a NaN point.
    path = tmp_path / "pcl.pcd"
    path.write_text(
        "# .PCD v.7 - Point Cloud Data file format\nVERSION .7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\n"
        "COUNT 1 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n"
        "0.93773 0.33763 0 4.2108e+06\n0.90805 0.35641 0 4.2108e+06\nnan nan nan 0\n"
    )
    pts, prob, dropped = read_pcd(path)
    assert prob is None and dropped == 1
    np.testing.assert_allclose(pts, [[0.93773, 0.33763, 0], [0.90805, 0.35641, 0]])


def test_lzf_literal_and_back_reference() -> None:
    assert lzf_decompress(bytes([0x00, 0x61, 0xE0, 0x00, 0x00]), 10) == b"a" * 10
    assert lzf_decompress(bytes([0x02]) + b"abc" + bytes([0x20, 0x02]), 6) == b"abcabc"
    with pytest.raises(MapFormatError, match="decompresses to -1 bytes"):
        lzf_decompress(bytes([0x20, 0x05]), 6)  # a reference before the start


def test_pcd_binary_compressed(tmp_path: Path) -> None:
    pts = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], np.float32)
    plain = pts[:, 0].tobytes() + pts[:, 1].tobytes() + pts[:, 2].tobytes()  # fields one after another
    lzf = bytes([len(plain) - 1]) + plain  # one literal run
    head = (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n"
            b"DATA binary_compressed\n")  # fmt: skip
    path = tmp_path / "c.pcd"
    path.write_bytes(head + np.array([len(lzf), len(plain)], "<u4").tobytes() + lzf)
    np.testing.assert_array_equal(read_pcd(path)[0], pts)
    path.write_bytes(head + np.array([len(lzf), len(plain) + 4], "<u4").tobytes() + lzf)
    with pytest.raises(MapFormatError, match=r"binary_compressed sizes \(25 -> 28 bytes\) do not fit 2 points"):
        read_pcd(path)


def test_pcd_refuses_bad_arrays(tmp_path: Path) -> None:
    with pytest.raises(ArrayError, match=r"PCD points must be finite, got nan at flat index 4"):
        write_pcd(tmp_path / "nan.pcd", [[0.0, 0.0, 0.0], [0.0, np.nan, 0.0]])
    with pytest.raises(ArrayError, match=r"PCD points must have shape \(n, 3\), got \(4,\)"):
        write_pcd(tmp_path / "flat.pcd", [0.0, 1.0, 2.0, 3.0])
    with pytest.raises(ArrayError, match="2 points but 3 probabilities"):
        write_pcd(tmp_path / "p.pcd", np.zeros((2, 3)), [0.1, 0.2, 0.3])
    assert not list(tmp_path.iterdir())


def test_pcd_corrupt_compressed_body(tmp_path: Path) -> None:
    head = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nPOINTS 1\n"
    head += b"DATA binary_compressed\n"
    path = tmp_path / "z.pcd"
    path.write_bytes(head + np.array([2, 12], "<u4").tobytes() + bytes([0x20, 0x05]))
    with pytest.raises(MapFormatError, match=r"z.pcd: corrupt LZF data \(LZF data decompresses to -1 bytes"):
        read_pcd(path)


def test_pcd_faults(tmp_path: Path) -> None:
    path = write_pcd(tmp_path / "c.pcd", np.zeros((10, 3)), np.zeros(10))
    path.write_bytes(path.read_bytes()[:-8])
    with pytest.raises(MapFormatError, match=r"c.pcd: truncated: 10 points need 160 bytes, body has 152"):
        read_pcd(path)
    path.write_text("VERSION 0.7\nFIELDS a b\nSIZE 4 4\nTYPE F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2\n")
    with pytest.raises(MapFormatError, match=r"lack x, y, z"):
        read_pcd(path)
    path.write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA zip\n")
    with pytest.raises(MapFormatError, match="unknown PCD DATA kind 'zip'"):
        read_pcd(path)
    path.write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n")
    with pytest.raises(MapFormatError, match="malformed PCD header"):
        read_pcd(path)
    path.write_text("hello\n")
    with pytest.raises(MapFormatError, match=r"c.pcd: not a PCD file \(no DATA line\)"):
        read_pcd(path)
    path.write_text("VERSION 0.7")
    with pytest.raises(MapFormatError, match="header ends before its DATA line"):
        read_pcd(path)
    path.write_text(
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 0 1\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2\n"
    )
    with pytest.raises(MapFormatError, match=r"c.pcd: malformed PCD header .*POINTS 1 and COUNT 1 0 1 must be"):
        read_pcd(path)
    path.write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 3\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA binary\n")
    with pytest.raises(MapFormatError, match=r"c.pcd: malformed PCD header .*TYPE and SIZE F3 are not among"):
        read_pcd(path)


def test_pcd_compressed_sizes_beyond_what_lzf_can_give_are_refused_unallocated(tmp_path: Path) -> None:
    n = 1 << 28  # 3 GiB of points from a file of a few bytes
    head = (f"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\n"
            "DATA binary_compressed\n").encode()  # fmt: skip
    path = tmp_path / "big.pcd"
    path.write_bytes(head + np.array([4, 12 * n], "<u4").tobytes() + bytes([0xE0, 0xFF, 0x00, 0x00]))
    with pytest.raises(MapFormatError, match=r"big.pcd: binary_compressed sizes \(4 -> 3221225472 bytes\) do not fit"):
        read_pcd(path)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_pointcloud2_bag_round_trip(tmp_path: Path, storage: str) -> None:
    pts = np.array([[0.025, 0.075, 1.125], [-1.0, 2.0, 0.5]])
    path = write_pointcloud2_bag(tmp_path / "pc", pts, [0.9, 0.6], frame_id="map", stamp_ns=7, storage=storage)  # type: ignore[arg-type]
    ((frame, msg),) = read_pointcloud2_bag(path)
    assert frame == "map" and msg.width == 2 and msg.point_step == 16 and msg.header.stamp.nanosec == 7
    assert [f.name for f in msg.fields] == ["x", "y", "z", "probability"]
    got, extra = cloud_arrays(msg)
    np.testing.assert_allclose(got, pts, rtol=1e-7)
    np.testing.assert_allclose(extra["probability"], [0.9, 0.6], rtol=1e-7)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 300), st.floats(0.0, 1.0), st.sampled_from([0.01, 0.05, 0.2]))
def test_octomap_agrees_on_every_voxel_of_random_trees(seed: int, n: int, p_occ: float, res: float) -> None:
    rng = np.random.default_rng(seed)
    # Clustered voxels (whole blocks, so that pruning happens) around a random place, some far apart.
    corner = rng.integers(-30000, 30000, 3)
    ijk = np.unique(corner + rng.integers(0, 6, (n, 3)), axis=0)
    block = corner + 8 + np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    ijk = np.unique(np.concatenate([ijk, block, [[-32768, -32768, -32768], [32767, 32767, 32767]]]), axis=0)
    occ = rng.random(len(ijk)) < p_occ
    with tempfile.TemporaryDirectory() as tmp:
        path = write_bt(Path(tmp) / "t.bt", ijk, occ, res)
        tree = read_with_octomap(path)
        ours = read_bt(path)
    assert octomap_states(tree, (ijk + 0.5) * res) == occ.tolist()
    # Our reader gives the same voxels back (from leaves of 1, 2, 4 ... voxels a side).
    v, o = ours.voxels()
    a, b = np.lexsort(v.T[::-1]), np.lexsort(ijk.T[::-1])
    np.testing.assert_array_equal(v[a], ijk[b])
    np.testing.assert_array_equal(o[a], occ[b])
    assert ours.resolution_m == res and ours.voxel_count == len(ijk)


def test_read_a_tree_octomap_wrote_itself(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    tree = pyoctomap.OcTree(0.1)
    tree.insertPointCloud(np.ascontiguousarray(rng.uniform(-1, 1, (500, 3))), np.zeros(3), 3.0)
    path = tmp_path / "octomap.bt"
    tree.writeBinary(str(path))
    back = read_with_octomap(path)
    ours = read_bt(path)
    assert ours.resolution_m == pytest.approx(0.1)
    assert len(ours.size) == back.getNumLeafNodes() and ours.size.max() > 1  # OctoMap pruned free space
    v, o = ours.voxels()
    assert octomap_states(back, (v + 0.5) * 0.1) == o.tolist()


def test_read_bt_faults(tmp_path: Path) -> None:
    good = bt_bytes([[0, 0, 0], [5, 5, 5]], [True, False], 0.05)
    path = tmp_path / "t.bt"
    path.write_bytes(good[:-4])
    with pytest.raises(MapFormatError, match=r"t.bt: truncated or corrupt tree \(\d+ nodes read, header says 20\)"):
        read_bt(path)
    path.write_bytes(good.replace(b"size 20", b"size 21"))
    with pytest.raises(MapFormatError, match="header says 21"):
        read_bt(path)
    path.write_bytes(b"# Octomap OcTree file\nid OcTree\n")
    with pytest.raises(MapFormatError, match="not an OctoMap binary file"):
        read_bt(path)
    path.write_bytes(good.replace(b"res 0.05", b"res -1"))
    with pytest.raises(MapFormatError, match=r"header needs id OcTree, size >= 0 and res > 0"):
        read_bt(path)
    path.write_bytes(good.split(b"data\n")[0])
    with pytest.raises(MapFormatError, match="header ends before its 'data' line"):
        read_bt(path)
    path.write_bytes(good.replace(b"size 20", b"size 100000000000"))
    with pytest.raises(MapFormatError, match=r"t.bt: truncated or corrupt tree \(header says 100000000000 nodes, \d+ "
                       r"words of tree data hold at most \d+\)"):  # fmt: skip
        read_bt(path)
    for res in (b"inf", b"nan"):
        path.write_bytes(good.replace(b"res 0.05", b"res " + res))
        with pytest.raises(MapFormatError, match=r"header needs id OcTree, size >= 0 and res > 0"):
            read_bt(path)
