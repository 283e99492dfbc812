from pathlib import Path

import numpy as np
import pytest

from rescuemap.errors import ArrayError, MapFormatError
from rescuemap.io.ply import read_ply, write_ply


@pytest.mark.parametrize("ascii", [False, True])
def test_round_trip_and_other_readers(tmp_path: Path, ascii: bool) -> None:
    plyfile = pytest.importorskip("plyfile")
    rng = np.random.default_rng(0)
    pts = rng.uniform(-3, 3, (500, 3))
    p = rng.uniform(0, 1, 500)
    path = write_ply(tmp_path / "m.ply", pts, p, ascii=ascii)
    got, prob, _ = read_ply(path)
    np.testing.assert_allclose(got, pts.astype(np.float32), rtol=1e-6)
    assert prob is not None
    np.testing.assert_allclose(prob, p.astype(np.float32), rtol=1e-6)
    # Another tool's reader (plyfile, as used by Open3D/trimesh users) sees the same vertices and field.
    v = plyfile.PlyData.read(str(path))["vertex"]
    np.testing.assert_allclose(np.column_stack([v["x"], v["y"], v["z"]]), pts.astype(np.float32), rtol=1e-6)
    np.testing.assert_allclose(v["probability"], p.astype(np.float32), rtol=1e-6)


def test_points_only_and_errors(tmp_path: Path) -> None:
    path = write_ply(tmp_path / "p.ply", [[0.0, 1.0, 2.0]])
    pts, prob, _ = read_ply(path)
    assert prob is None and pts.tolist() == [[0.0, 1.0, 2.0]]
    raw = write_ply(tmp_path / "t.ply", np.zeros((100, 3)), np.zeros(100)).read_bytes()
    (tmp_path / "cut.ply").write_bytes(raw[:-10])
    with pytest.raises(MapFormatError, match=r"cut\.ply: truncated"):
        read_ply(tmp_path / "cut.ply")
    (tmp_path / "bad.ply").write_bytes(b"hello")
    with pytest.raises(MapFormatError, match="not a PLY file"):
        read_ply(tmp_path / "bad.ply")
    with pytest.raises(ArrayError, match="PLY points must be finite, got nan at flat index 0"):
        write_ply(tmp_path / "nan.ply", [[np.nan, 0.0, 0.0]])
    assert not (tmp_path / "nan.ply").exists()


def test_write_refuses_bad_arrays(tmp_path: Path) -> None:
    with pytest.raises(ArrayError, match=r"PLY points must have shape \(n, 3\), got \(2, 2\)"):
        write_ply(tmp_path / "a.ply", [[0.0, 1.0], [2.0, 3.0]])
    with pytest.raises(ArrayError, match="2 points but 1 probabilities"):
        write_ply(tmp_path / "b.ply", np.zeros((2, 3)), [0.5])
    with pytest.raises(ArrayError, match=r"PLY probability must have shape \(n,\), got \(2, 1\)"):
        write_ply(tmp_path / "c.ply", np.zeros((2, 3)), [[0.5], [0.5]])
    assert not list(tmp_path.iterdir())


def test_read_refuses_a_header_that_ends_badly(tmp_path: Path) -> None:
    path = tmp_path / "h.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header")
    with pytest.raises(MapFormatError, match=r"h\.ply: vertex element lacks x, y, z"):
        read_ply(path)
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n")
    with pytest.raises(MapFormatError, match=r"h\.ply: not a PLY file \(no 'ply' magic or no end_header line\)"):
        read_ply(path)
    path.write_bytes(
        b"ply\nformat ascii 1.0\nelement vertex -2\nproperty float x\nproperty float y\nproperty float z\n"
        b"end_header\n1 2 3\n"
    )
    with pytest.raises(MapFormatError, match=r"h\.ply: the vertex element announces -2 vertices"):
        read_ply(path)


XYZ = b"property float x\nproperty float y\nproperty float z\n"


@pytest.mark.parametrize("fmt", [b"ascii", b"binary_little_endian"])
def test_a_file_that_stops_at_end_header(tmp_path: Path, fmt: bytes) -> None:
    path = tmp_path / "e.ply"
    path.write_bytes(b"ply\nformat " + fmt + b" 1.0\nelement vertex 0\n" + XYZ + b"end_header")
    pts, prob, dropped = read_ply(path)
    assert pts.shape == (0, 3) and prob is None and dropped == 0
    path.write_bytes(b"ply\nformat " + fmt + b" 1.0\nelement vertex 2\n" + XYZ + b"end_header")
    with pytest.raises(MapFormatError, match=r"e\.ply: truncated: 2 vertices"):
        read_ply(path)


def test_a_property_named_twice_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "d.ply"
    body = np.zeros(4, "<f4").tobytes()
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 1\n" + XYZ + b"property float x\n"
                     b"end_header\n" + body)  # fmt: skip
    with pytest.raises(MapFormatError, match=r"d\.ply: the vertex element names a property twice: x"):
        read_ply(path)


def test_points_with_a_nan_coordinate_are_dropped_and_counted(tmp_path: Path) -> None:
    path = tmp_path / "n.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 4\n" + XYZ + b"end_header\n"
                     b"0 0 0\nnan 1 1\n1 inf 2\n3 4 5\n")  # fmt: skip
    pts, prob, dropped = read_ply(path)
    assert pts.tolist() == [[0.0, 0.0, 0.0], [3.0, 4.0, 5.0]] and prob is None and dropped == 2
