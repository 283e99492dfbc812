"""``rescuemap calibrate``: a learned model fitted on simulator labels, written as a checked file."""

from pathlib import Path

import pytest

from rescuemap.cli import main
from rescuemap.mapping.models import Learned
from rescuemap.mapping.models.learned import read_learned


def test_bad_scenes_and_an_existing_file_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.json"
    assert main(["calibrate", "--out", str(out), "--train", "yellow"]) == 1
    assert "--train must be ARENA:POSITION, got 'yellow'" in capsys.readouterr().err
    assert main(["calibrate", "--out", str(out), "--train", "yellow:1", "--heldout", "yellow:1"]) == 1
    assert "scenes both trained on and held out: [('yellow', '1')]" in capsys.readouterr().err
    assert main(["calibrate", "--out", str(out), "--max-false-free-rate", "1.5"]) == 1
    assert "--max-false-free-rate must be within [0, 1], got 1.5" in capsys.readouterr().err
    out.write_text("{}")
    assert main(["calibrate", "--out", str(out)]) == 1
    assert "exists already (give --force to replace it)" in capsys.readouterr().err


@pytest.mark.slow
def test_calibrate_fits_a_wide_sonar_and_scores_the_heldout_scene(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "m.json"
    # A 20-degree sonar (a ring's), on a coarse grid and raster to keep it quick.
    args = ["calibrate", "--out", str(out), "--train", "yellow:1", "--train", "yellow:2", "--heldout", "yellow:3",
            "--beam-deg", "20", "--resolution", "0.05", "--step-factor", "8", "--no-return-weight", "0.5"]  # fmt: skip
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out}" in printed and "cone: Region I offset" in printed and "cone offset +0.00: f1_own" in printed
    model, table = read_learned(out)
    assert isinstance(model, Learned) and model.no_return_weight == 0.5
    assert table["sensor"]["sonar"]["half_angle_rad"] == pytest.approx(0.1745329252)
    assert table["sensor"]["step_factor"] == 8.0
    assert table["fit"]["train"] == [["yellow", "1"], ["yellow", "2"]] and table["fit"]["heldout"] == [["yellow", "3"]]
    scores = table["fit"]["scores"]["cone_occupied"]["heldout"]
    assert scores["samples"] > 100 and scores["auc"] > 0.5  # ranks better than a coin on the unseen scene
    for kind in ("cone", "line"):
        fusion = table["fit"]["fusion"][kind]
        tried = {b: (f1, ffr) for b, f1, ffr in fusion["tried"]}
        assert fusion["max_false_free_rate"] == 0.01
        allowed = [f1 for f1, ffr in tried.values() if ffr <= 0.01]
        # the chosen offset is the best tried within the false-free bound (a 20-degree cone at 0.05 m: 0.26
        # measured at step 2), and the search went half and a quarter step either side of it
        assert fusion["bound_met"] and tried[fusion["offset"]] == (fusion["f1_own"], fusion["false_free_rate"])
        assert fusion["f1_own"] == max(allowed) > 0.2
        assert len(tried) >= 9
