"""Fuzzing the parsers (issue 16): seeded mutations and truncations of a map file, a PLY, a PCD, an OctoMap
``.bt`` and ROS bags (ROS 1 and MCAP), each read as a user's command would read it.

Every case must end in a result or in one of the project's own errors (:class:`~rescuemap.errors.RescuemapError`),
never in another exception, and leave no file behind. ``make test`` runs a few thousand cases in well under a
minute; ``make fuzz`` sets ``RESCUEMAP_FUZZ_SCALE`` (default 1) for a campaign that many times longer, with
other seeds (``RESCUEMAP_FUZZ_SEED``). What a campaign finds becomes a test case of its own
(``test_findings``), and the failure message of a case gives the seed and case number that rebuild it.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from rescuemap.errors import RescuemapError
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.voxelmap import VoxelMap

sys.path.insert(0, str(Path(__file__).parents[1] / "support"))

# A warning on the user's terminal is a finding too.
pytestmark = pytest.mark.filterwarnings("error")

SCALE = max(1, int(os.environ.get("RESCUEMAP_FUZZ_SCALE", "1")))
SEED = int(os.environ.get("RESCUEMAP_FUZZ_SEED", "16"))


def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    """One seeded mutation: flipped bytes, a truncation, inserted or deleted bytes, a copied slice, or a
    number in the text replaced by a hostile one (headers of PLY, PCD and .bt are text)."""
    b = bytearray(data)
    kind = int(rng.integers(0, 7))
    if kind == 0 or not b:  # one to three flipped bytes
        for i in rng.integers(0, max(len(b), 1), int(rng.integers(1, 4))):
            if b:
                b[i] ^= int(rng.integers(1, 256))
    elif kind == 1:  # truncated
        del b[int(rng.integers(0, len(b))) :]
    elif kind == 2:  # random bytes inserted
        at = int(rng.integers(0, len(b) + 1))
        b[at:at] = rng.bytes(int(rng.integers(1, 16)))
    elif kind == 3:  # a slice deleted
        at = int(rng.integers(0, len(b)))
        del b[at : at + int(rng.integers(1, 64))]
    elif kind == 4:  # a slice copied elsewhere
        a, n = int(rng.integers(0, len(b))), int(rng.integers(1, 64))
        at = int(rng.integers(0, len(b)))
        b[at:at] = b[a : a + n]
    elif kind == 5:  # a header number replaced by a hostile one
        digits = [i for i, c in enumerate(b[:2048]) if chr(c).isdigit()]
        if digits:
            at = digits[int(rng.integers(0, len(digits)))]
            end = at
            while end < len(b) and chr(b[end]).isdigit():
                end += 1
            hostile = [
                b"0",
                b"-1",
                b"-5",
                b"99999999999",
                b"1e11",
                b"nan",
                b"inf",
                b"4294967295",
                b"18446744073709551616",
            ]
            b[at:end] = hostile[int(rng.integers(0, len(hostile)))]
    else:  # the whole tail overwritten with noise
        at = int(rng.integers(0, len(b)))
        b[at:] = rng.bytes(len(b) - at)
    return bytes(b)


def fuzz(tmp_path: Path, name: str, seed_file: bytes, read: Callable[[Path], object], cases: int, seed: int) -> int:
    """Run ``cases`` mutations of ``seed_file`` through ``read``; returns how many were refused."""
    rng = np.random.default_rng(seed)
    work = tmp_path / "cases"
    work.mkdir()
    path = work / name
    refused = 0
    for case in range(cases):
        path.write_bytes(mutate(seed_file, rng))
        try:
            read(path)
        except RescuemapError:
            refused += 1
        except Exception as err:  # a finding: keep the input for a test case of its own
            keep = tmp_path / f"finding-{seed}-{case}-{name}"
            keep.write_bytes(path.read_bytes())
            raise AssertionError(f"case {case} of seed {seed} ({keep}) raised {type(err).__name__}: {err}") from err
        left = sorted(p.name for p in work.iterdir())
        assert left == [name], f"case {case} of seed {seed} left files behind: {left}"
    return refused


def _map_file(tmp_path: Path) -> bytes:
    m = VoxelMap(0.05, {"name": "bayes", "prior": 0.5}, bounds_m=((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)),
                 metadata={"position": 2})  # fmt: skip
    ijk = np.array([[i, j, k] for i in range(-2, 3) for j in range(3) for k in (-1, 0, 4)])
    m.update_voxels(pack_keys(ijk), np.linspace(0.05, 0.95, len(ijk)))
    return m.save(tmp_path / "seed.npz").read_bytes()


def _clouds(tmp_path: Path) -> dict[str, bytes]:
    from rescuemap.io.pcd import write_pcd
    from rescuemap.io.ply import write_ply

    rng = np.random.default_rng(1)
    pts, p = rng.uniform(-2, 2, (40, 3)), rng.uniform(0, 1, 40)
    return {
        "b.ply": write_ply(tmp_path / "b.ply", pts, p).read_bytes(),
        "a.ply": write_ply(tmp_path / "a.ply", pts, p, ascii=True).read_bytes(),
        "b.pcd": write_pcd(tmp_path / "b.pcd", pts, p).read_bytes(),
        "a.pcd": write_pcd(tmp_path / "a.pcd", pts, p, ascii=True).read_bytes(),
    }


def _load_map(path: Path) -> object:
    return VoxelMap.load(path)


def test_map_files(tmp_path: Path) -> None:
    seed_file = _map_file(tmp_path)
    assert fuzz(tmp_path, "m.npz", seed_file, _load_map, 1000 * SCALE, SEED) > 700 * SCALE


@pytest.mark.parametrize("name", ["b.ply", "a.ply", "b.pcd", "a.pcd"])
def test_point_clouds(tmp_path: Path, name: str) -> None:
    from rescuemap.io.pcd import read_pcd
    from rescuemap.io.ply import read_ply

    seed_file = _clouds(tmp_path)[name]
    read = read_ply if name.endswith(".ply") else read_pcd
    assert fuzz(tmp_path, name, seed_file, read, 500 * SCALE, SEED) > 50 * SCALE


def _read_tree(path: Path) -> object:
    from rescuemap.io.octomap_bt import read_bt

    tree = read_bt(path)
    return tree.voxels(limit=1_000_000)


def test_octomap_trees(tmp_path: Path) -> None:
    from rescuemap.io.octomap_bt import bt_bytes

    ijk = np.array([[i, j, k] for i in range(4) for j in range(3) for k in (0, 5)])
    seed_file = bt_bytes(ijk, np.arange(len(ijk)) % 3 == 0, 0.05)
    assert fuzz(tmp_path, "t.bt", seed_file, _read_tree, 1000 * SCALE, SEED) > 300 * SCALE


def _bag(tmp_path: Path, storage: str) -> Path:
    from bag_scenes import range_msg, tf_msg

    from rescuemap.io.bags import open_bag

    path = tmp_path / ("seed.bag" if storage == "ros1" else "seed")
    t0 = 10**18
    ident = (0.0, 0.0, 0.0, 1.0)
    with open_bag(path, storage=storage) as bw:  # type: ignore[arg-type]
        bw.write("/tf_static", "tf2_msgs/msg/TFMessage", tf_msg(bw, [(t0, "base_link", "sonar", (0.1, 0, 0.2), ident)]),
                 t0, latched=True)  # fmt: skip
        for k in range(4):
            t = t0 + k * 10**8
            bw.write("/tf", "tf2_msgs/msg/TFMessage", tf_msg(bw, [(t, "world", "base_link", (k, 1, 0), ident)]), t)
            bw.write("/sonar", "sensor_msgs/msg/Range", range_msg(bw, t, "sonar", 0, 0.3, 0.0, 5.0, 1.0 + k), t + 1)
    return path if storage == "ros1" else next(path.glob("*.mcap"))


def _map_bag(path: Path) -> object:
    from rescuemap.agent.replay import map_bag
    from rescuemap.io.bags import read_bag

    return map_bag(read_bag(path), VoxelMap(0.05))


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_bags(tmp_path: Path, storage: str) -> None:
    seed = _bag(tmp_path, storage)
    if storage == "ros1":
        assert fuzz(tmp_path, "b.bag", seed.read_bytes(), _map_bag, 200 * SCALE, SEED) > 20 * SCALE
        return
    # A ROS 2 MCAP bag is a folder: its metadata.yaml is kept, the .mcap file mutated.
    rng_seed = SEED
    work = tmp_path / "bagdir"
    work.mkdir()
    (work / "metadata.yaml").write_bytes((seed.parent / "metadata.yaml").read_bytes())
    raw = seed.read_bytes()
    rng = np.random.default_rng(rng_seed)
    refused = 0
    for case in range(200 * SCALE):
        (work / seed.name).write_bytes(mutate(raw, rng))
        try:
            _map_bag(work)
        except RescuemapError:
            refused += 1
        except Exception as err:
            raise AssertionError(f"case {case} of seed {rng_seed} raised {type(err).__name__}: {err}") from err
        assert sorted(p.name for p in work.iterdir()) == sorted(["metadata.yaml", seed.name])
    assert refused > 20 * SCALE


def test_findings(tmp_path: Path) -> None:
    """What the campaigns found, each kept as a case of its own."""
    import warnings

    from rescuemap.io.pcd import read_pcd
    from rescuemap.io.ply import read_ply

    # 1. A flipped byte made a signalling NaN (float32 0x7f800001): widening it warned "invalid value encountered
    #    in cast" on the user's terminal; it is a NaN point like any other, dropped and counted in silence.
    snan = np.array([0x7F800001, 0, 0, 0x3F800000, 0x3F800000, 0x3F800000], "<u4").tobytes()
    ply = tmp_path / "s.ply"
    ply.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                    b"property float z\nend_header\n" + snan)  # fmt: skip
    pcd = tmp_path / "s.pcd"
    pcd.write_bytes(b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n"
                    b"DATA binary\n" + snan)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for read, path in ((read_ply, ply), (read_pcd, pcd)):
            pts, _, dropped = read(path)
            assert pts.tolist() == [[1.0, 1.0, 1.0]] and dropped == 1
    # 2. A mutated bag gave a quaternion component of 1e200: squaring it for the norm warned "overflow"; it is a
    #    quaternion off unit norm, refused and counted like any other.
    from rescuemap.io.bags.tf import TfBuffer

    tf = TfBuffer()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert tf.add("world", "base_link", [1], [0.0, 0.0, 0.0], [1e200, 0.0, 0.0, 1.0], static=False) == 0
    assert tf.rejected["denormalized_quaternion"] == 1
