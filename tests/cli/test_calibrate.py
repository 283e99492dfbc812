"""``rescuemap calibrate``: a learned model fitted on simulator labels, written as a checked file; an interrupted
run resumed."""

from pathlib import Path

import pytest

import rescuemap.experiment.calibrate as calibration
from rescuemap.cli import main
from rescuemap.cli.calibrate import _HELDOUT, _scenes
from rescuemap.experiment.calibrate import Progress, progress_path, run_settings
from rescuemap.experiment.config import ExperimentConfig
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


def test_an_interrupted_run_is_refused_without_resume_and_resumed_only_with_its_own_settings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "m.json"
    # The progress of a run of the default settings but one training scene (refused before any work is done)
    heldout = _scenes(None, _HELDOUT, "--heldout")
    run = run_settings(ExperimentConfig(), [("yellow", "1")], heldout, no_return_weight=1.0, max_false_free_rate=0.01)
    Progress(progress_path(out), run).save()
    assert main(["calibrate", "--out", str(out)]) == 1
    assert "m.json.progress.json holds an interrupted calibration into" in capsys.readouterr().err
    assert main(["calibrate", "--out", str(out), "--resume"]) == 1
    assert "the progress of a calibration with other settings (train differ)" in capsys.readouterr().err
    assert main(["calibrate", "--out", str(out), "--resume", "--train", "yellow:1", "--beam-deg", "20"]) == 1
    assert "(config differ)" in capsys.readouterr().err
    assert not out.exists()


#: A 20-degree sonar (a ring's) on a coarse grid and raster, one training scene: what its calibration chose,
#: measured on an uninterrupted run: per beam kind (offset, f1_own, false_free_rate, offsets tried).
WIDE = ["--train", "yellow:1", "--heldout", "yellow:3", "--beam-deg", "20", "--resolution", "0.05", "--step-factor",
        "8", "--no-return-weight", "0.5"]  # fmt: skip
WIDE_CHOSEN = {"cone": (1.75, 0.6006, 0.0018, 11), "line": (1.5, 1.0, 0.0, 11)}


@pytest.mark.slow
def test_a_wide_sonar_is_fitted_and_a_run_interrupted_at_its_fourth_offset_resumes_to_the_same_choice(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "m.json"
    judged: list[int] = []
    interrupt = [True]
    real = calibration._trial

    def trial(*args: object, **kwargs: object) -> calibration.Trial:
        if len(judged) == 3 and interrupt[0]:
            raise KeyboardInterrupt  # as a Ctrl-C during the fourth offset's maps
        judged.append(1)
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(calibration, "_trial", trial)
    assert main(["calibrate", "--out", str(out), *WIDE]) == 130
    kept = progress_path(out)
    assert not out.exists() and kept.exists()
    assert "rescuemap: interrupted" in capsys.readouterr().err
    interrupt[0] = False
    assert main(["calibrate", "--out", str(out), "--resume", *WIDE]) == 0
    printed = capsys.readouterr().out
    assert f"resuming {kept}: fit done, 3 offset(s) tried" in printed and f"wrote {out}" in printed
    assert "scanned yellow position 3" not in printed  # the held-out scene was labelled before the interruption
    assert "line offset -1.00" not in printed and "line offset +2.00: f1_own" in printed  # the first 3 not again
    assert not kept.exists()
    model, table = read_learned(out)
    assert isinstance(model, Learned) and model.no_return_weight == 0.5
    assert table["sensor"]["sonar"]["half_angle_rad"] == pytest.approx(0.1745329252)
    assert table["sensor"]["step_factor"] == 8.0
    assert table["fit"]["train"] == [["yellow", "1"]] and table["fit"]["heldout"] == [["yellow", "3"]]
    assert table["fit"]["visibility"]["version"] == 5 and table["fit"]["visibility"]["masks"].startswith("first echo")
    scores = table["fit"]["scores"]["cone_occupied"]["heldout"]
    assert scores["samples"] > 1000 and scores["auc"] > 0.7  # ranks better than a coin on the unseen scene
    for kind, (offset, f1, ffr, n) in WIDE_CHOSEN.items():
        fusion = table["fit"]["fusion"][kind]
        tried = {b: (f1, ffr) for b, f1, ffr in fusion["tried"]}
        assert (fusion["offset"], fusion["f1_own"], fusion["false_free_rate"], len(tried)) == (offset, f1, ffr, n)
        # the best tried within the false-free bound, and half and a quarter step either side of it tried
        assert fusion["bound_met"] and fusion["max_false_free_rate"] == 0.01
        assert f1 == max(v for v, r in tried.values() if r <= 0.01)
        assert {offset - 0.25, offset + 0.25} <= set(tried)
    assert len(judged) == sum(n for *_, n in WIDE_CHOSEN.values())  # every offset judged once, over both runs
