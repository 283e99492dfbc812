import json
from pathlib import Path

import numpy as np
import pyoctomap
import pytest
from bag_scenes import scan_batches

from rescuemap.agent.replay import recorded_spec
from rescuemap.cli import main
from rescuemap.io.bags import as_recorded, open_bag, write_readings_bag
from rescuemap.io.pcd import read_pcd
from rescuemap.io.ply import read_ply
from rescuemap.io.pointcloud2 import cloud_arrays, read_pointcloud2_bag
from rescuemap.mapping.models import resolve_model
from rescuemap.mapping.presets import DEFAULT_DECONVOLUTION
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap


@pytest.fixture(scope="module")
def scan_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_readings_bag(tmp_path_factory.mktemp("bags") / "scan", scan_batches(np.pi / 12))


def test_map_bag_prints_its_summary_and_writes_the_map(
    scan_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "m.npz"
    assert main(["map-bag", str(scan_bag), "--out", str(out), "--resolution", "0.05", "--method", "dumb"]) == 0
    text = capsys.readouterr().out
    assert "bag scan (sqlite3), fixed frame world" in text
    assert "/sonar: sonar cone (ULTRASOUND), frame sonar: 169 messages, 169 fused" in text
    assert "/ir: IR line (INFRARED), frame ir: 169 messages, 169 fused" in text
    assert "readings fused 338, skipped 0" in text
    m = VoxelMap.load(out)
    ref = VoxelMap(0.05, "dumb", model="default")  # the default preset's model (the dumb method's values are 0/1)
    for b, spec in zip(scan_batches(np.pi / 12), (SONAR, IR), strict=True):
        r = as_recorded(b)
        ref.insert_readings(recorded_spec(spec), r.sensor2world, r.distance_m)
    assert m == ref
    assert m.metadata["fixed_frame"] == "world" and m.metadata["bag"] == "scan"


def test_map_bag_takes_the_sensor_model_by_name(
    scan_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "m.npz"
    args = ["map-bag", str(scan_bag), "--out", str(out), "--resolution", "0.05", "--method", "logodds"]
    assert main([*args, "--model", "elfes", "--no-progress"]) == 0
    assert "logodds, model elfes)" in capsys.readouterr().out
    m = VoxelMap.load(out)
    ref = VoxelMap(0.05, "logodds", model="elfes")
    for b, spec in zip(scan_batches(np.pi / 12), (SONAR, IR), strict=True):
        r = as_recorded(b)
        ref.insert_readings(recorded_spec(spec), r.sensor2world, r.distance_m)
    assert m == ref
    assert main([*args, "--no-progress", "--force"]) == 0  # the default model: another map of the same readings
    assert VoxelMap.load(out) != m and VoxelMap.load(out).model == resolve_model("default")
    # The thesis's method, one flag away: Bayes with the prior 0.98 and Murphy's model.
    assert (
        main(["map-bag", str(scan_bag), "--out", str(out), "--resolution", "0.05", "--preset", "thesis", "--force"])
        == 0
    )
    thesis = VoxelMap(0.05, "bayes", model="murphy")
    for b, spec in zip(scan_batches(np.pi / 12), (SONAR, IR), strict=True):
        r = as_recorded(b)
        thesis.insert_readings(recorded_spec(spec), r.sensor2world, r.distance_m)
    assert VoxelMap.load(out) == thesis
    with pytest.raises(SystemExit):
        main([*args, "--model", "octomap"])
    assert "invalid choice: 'octomap'" in capsys.readouterr().err


def test_map_bag_json_and_topic_choice(scan_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.npz"
    args = ["map-bag", str(scan_bag), "--out", str(out), "--resolution", "0.05", "--sonar-topic", "/sonar", "--json"]
    assert main([*args, "--no-progress"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [t["topic"] for t in d["topics"]] == ["/sonar"]
    assert d["fused"] == 169 and d["skipped"] == {} and d["voxels"] == len(VoxelMap.load(out))


def test_map_bag_errors_write_nothing(scan_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.npz"
    assert main(["map-bag", str(scan_bag), "--out", str(out), "--fixed-frame", "odom"]) == 1
    assert (
        f"rescuemap: error: {scan_bag}: frame 'odom' (the fixed frame) is not in the tf tree" in capsys.readouterr().err
    )
    assert main(["map-bag", str(scan_bag), "--out", str(out), "--sonar-topic", "/ir", "--ir-topic", "/ir"]) == 1
    assert "given as both --sonar-topic and --ir-topic" in capsys.readouterr().err
    assert main(["map-bag", str(tmp_path / "nothing"), "--out", str(out)]) == 1
    assert "no such bag" in capsys.readouterr().err
    with open_bag(tmp_path / "empty") as bw:
        bw.connection("/chatter", "std_msgs/msg/String")
    assert main(["map-bag", str(tmp_path / "empty"), "--out", str(out)]) == 1
    assert "no sensor_msgs/Range topics (topics: /chatter (std_msgs/msg/String))" in capsys.readouterr().err
    assert not out.exists()


def test_map_bag_refuses_to_write_a_map_of_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from bag_scenes import range_msg, tf_msg

    bag, out = tmp_path / "early", tmp_path / "m.npz"
    ident = (0.0, 0.0, 0.0, 1.0)
    with open_bag(bag) as bw:
        bw.write("/tf_static", "tf2_msgs/msg/TFMessage", tf_msg(bw, [(5, "base_link", "sonar", (0, 0, 0), ident)]), 5)
        for t in (100, 200):
            bw.write("/tf", "tf2_msgs/msg/TFMessage", tf_msg(bw, [(t, "world", "base_link", (0, 0, 0), ident)]), t)
        bw.write("/sonar", "sensor_msgs/msg/Range", range_msg(bw, 50, "sonar", 0, 0.1, 0.0, 5.0, 1.0), 50)
    assert main(["map-bag", str(bag), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "no reading could be fused (skipped: {'no_transform_at_stamp': 1}); no map written" in err
    assert not out.exists()


def test_export_and_import_every_format(scan_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "m.npz"
    assert main(["map-bag", str(scan_bag), "--out", str(src), "--resolution", "0.05", "--method", "logodds"]) == 0
    m = VoxelMap.load(src)
    p = m.probabilities()
    occ = p > 0.6
    for fmt, name in (("ply", "m.ply"), ("pcd", "m.pcd"), ("bt", "m.bt"), ("pointcloud2-bag", "m_cloud")):
        assert main(["export", str(src), "--format", fmt, "--out", str(tmp_path / name), "--threshold", "0.6"]) == 0
    assert (
        f"wrote {tmp_path / 'm.bt'} (bt: {occ.sum()} occupied and {(~occ).sum()} free voxels" in capsys.readouterr().out
    )
    for reader, name in ((read_ply, "m.ply"), (read_pcd, "m.pcd")):
        pts, prob, _ = reader(tmp_path / name)
        np.testing.assert_allclose(pts, m.centers()[occ], atol=1e-6)
        np.testing.assert_allclose(prob, p[occ], atol=1e-7)  # type: ignore[arg-type]
    tree = pyoctomap.OcTree(0.1)
    assert tree.readBinary(str(tmp_path / "m.bt"))
    ((frame, msg),) = read_pointcloud2_bag(tmp_path / "m_cloud")
    assert frame == "world" and msg.width == occ.sum()
    np.testing.assert_allclose(cloud_arrays(msg)[0], m.centers()[occ], atol=1e-6)
    # The PLY of every voxel imports back as the same probabilities on the same voxels.
    assert main(["export", str(src), "--format", "ply", "--all", "--out", str(tmp_path / "all.ply")]) == 0
    assert main(["import", str(tmp_path / "all.ply"), "--out", str(tmp_path / "back.npz"), "--resolution", "0.05",
                 "--method", "logodds"]) == 0  # fmt: skip
    back = VoxelMap.load(tmp_path / "back.npz")
    np.testing.assert_array_equal(back.keys, m.keys)
    np.testing.assert_allclose(back.probabilities(), p, atol=1e-6)
    # An OctoMap tree imports as its occupied and free voxels.
    assert main(["import", str(tmp_path / "m.bt"), "--out", str(tmp_path / "tree.npz")]) == 0
    tree = VoxelMap.load(tmp_path / "tree.npz")
    np.testing.assert_array_equal(tree.keys, m.keys)
    np.testing.assert_array_equal(tree.probabilities() > 0.5, occ)
    assert main(["import", str(tmp_path / "m.bt"), "--out", str(tmp_path / "x.npz"), "--resolution", "0.1"]) == 1
    assert "is a tree of 0.05 m voxels; --resolution 0.1 differs" in capsys.readouterr().err


def test_import_a_cloud_without_probabilities(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rescuemap.io.pcd import write_pcd

    pts = np.array([[0.01, 0.01, 0.01], [0.015, 0.012, 0.019], [1.0, 1.0, 1.0]])
    write_pcd(tmp_path / "ref.pcd", pts)
    assert main(["import", str(tmp_path / "ref.pcd"), "--out", str(tmp_path / "r.npz"), "--resolution", "0.1"]) == 0
    assert "wrote" in capsys.readouterr().out
    r = VoxelMap.load(tmp_path / "r.npz")
    assert len(r) == 2 and np.all(r.probabilities() == 1.0)
    assert main(["import", str(tmp_path / "ref.xyz"), "--out", str(tmp_path / "x.npz")]) == 1
    assert "cannot tell the format from the extension '.xyz'" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "r.npz"), "--format", "ply", "--out", str(tmp_path / "x.ply"),
                 "--threshold", "1.5"]) == 1  # fmt: skip
    assert "--threshold must be within [0.0, 1.0], got 1.5" in capsys.readouterr().err


@pytest.mark.slow
def test_a_simulated_run_and_its_replayed_bag_give_the_same_map(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag, live, replay = tmp_path / "run", tmp_path / "live.npz", tmp_path / "replay.npz"
    assert main(["record", "--out", str(bag), "--step-deg", "5", "--tilt-deg", "-30", "60", "--map-out", str(live),
                 "--resolution", "0.05", "--no-progress"]) == 0  # fmt: skip
    assert main(["map-bag", str(bag), "--out", str(replay), "--resolution", "0.05", "--no-progress"]) == 0
    a, b = VoxelMap.load(live), VoxelMap.load(replay)
    assert len(a) > 1000
    assert a == b
    text = capsys.readouterr().out
    assert "wrote" in text and "readings fused 1406, skipped 0" in text
    assert main(["record", "--out", str(bag), "--step-deg", "15"]) == 1
    assert "exists already (give --force to replace it)" in capsys.readouterr().err
    # The ideal readings of the same rays: another bag, another map, the same voxels seen from the same poses.
    ideal, ideal_map = tmp_path / "ideal", tmp_path / "ideal.npz"
    assert main(["record", "--out", str(ideal), "--step-deg", "5", "--tilt-deg", "-30", "60", "--ideal",
                 "--map-out", str(ideal_map), "--resolution", "0.05", "--no-progress"]) == 0  # fmt: skip
    assert main(["map-bag", str(ideal), "--out", str(replay), "--resolution", "0.05", "--no-progress"]) == 1
    assert f"--out {replay} exists already (give --force to replace it)" in capsys.readouterr().err
    assert main(["map-bag", str(ideal), "--out", str(replay), "--resolution", "0.05", "--no-progress", "--force"]) == 0
    assert VoxelMap.load(ideal_map) == VoxelMap.load(replay) != a
    assert main(["record", "--out", str(tmp_path / "x"), "--pan-deg", "-100", "0"]) == 1
    assert "pan_min_rad must be within" in capsys.readouterr().err


def test_model_default_is_accepted_and_is_the_default_presets(
    scan_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = ["map-bag", str(scan_bag), "--resolution", "0.05", "--no-progress"]
    assert main([*base, "--out", str(tmp_path / "a.npz")]) == 0
    assert main([*base, "--out", str(tmp_path / "d.npz"), "--model", "default"]) == 0
    a, d = VoxelMap.load(tmp_path / "a.npz"), VoxelMap.load(tmp_path / "d.npz")
    assert a == d and d.model == resolve_model("default") and a.deconvolved == d.deconvolved == DEFAULT_DECONVOLUTION
    # The default model under the thesis's fusion is no preset that deconvolves: cones, nothing recorded.
    assert main([*base, "--out", str(tmp_path / "b.npz"), "--method", "bayes", "--model", "default"]) == 0
    b = VoxelMap.load(tmp_path / "b.npz")
    assert b.model == resolve_model("default") and b.method == "bayes" and b.deconvolved is None
    assert "model spread)" in capsys.readouterr().out


def test_record_map_out_is_map_bags_map_deconvolved_by_default(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A raster a half beam apart (the sonar's 2.5 degrees, 9 x 5 stops): map-bag's deconvolution has neighbours."""
    bag = tmp_path / "run"
    small = ["--pan-deg", "-10", "10", "--tilt-deg", "-5", "5", "--step-deg", "2.5", "--resolution", "0.05"]
    args = ["record", "--out", str(bag), *small, "--no-progress", "--map-out", str(tmp_path / "rec.npz")]
    assert main([*args, "--model", "default"]) == 0
    rec = VoxelMap.load(tmp_path / "rec.npz")
    assert rec.deconvolved == DEFAULT_DECONVOLUTION and rec.model == resolve_model("default")
    assert main(["map-bag", str(bag), "--out", str(tmp_path / "bag.npz"), "--resolution", "0.05",
                 "--no-progress"]) == 0  # fmt: skip
    assert "deconvolved" in capsys.readouterr().out
    assert VoxelMap.load(tmp_path / "bag.npz") == rec
    # --no-deconvolve, on both: the cone map, the same again, and another map than the default's.
    assert main([*args, "--force", "--no-deconvolve"]) == 0
    cones = VoxelMap.load(tmp_path / "rec.npz")
    assert cones.deconvolved is None and cones != rec
    assert main(["map-bag", str(bag), "--out", str(tmp_path / "bag.npz"), "--resolution", "0.05", "--no-progress",
                 "--force", "--no-deconvolve"]) == 0  # fmt: skip
    assert VoxelMap.load(tmp_path / "bag.npz") == cones
