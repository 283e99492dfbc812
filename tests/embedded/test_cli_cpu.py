"""``rescuemap cpu`` end to end, and the worst-case figures behind it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rescuemap.cli import main
from rescuemap.embedded.kernel import kernel_bounded, kernel_source
from rescuemap.embedded.report import PARTS, instruction_class, worst_case
from rescuemap.errors import ConfigError
from rescuemap.mapping import models
from rescuemap.mapping.deconvolve import Deconvolution
from rescuemap.mapping.models import DEFAULT_MODEL, Bounded, Spread


def test_worst_case_figures_are_consistent() -> None:
    cases = worst_case(0.05, (5.0, 10.0))
    assert [(c.sensor, c.rate_hz) for c in cases] == [
        ("sonar", 5.0), ("sonar", 10.0), ("ir", 5.0), ("ir", 10.0), ("both", 5.0), ("both", 10.0)
    ]  # fmt: skip
    by = {(c.sensor, c.rate_hz): c for c in cases}
    for c in cases:
        assert sum(c.by_category.values()) == c.instructions_per_reading
        assert sum(c.by_phase.values()) == c.instructions_per_reading
        assert sum(c.by_class.values()) == c.instructions_per_reading
        assert c.min_clock_hz == c.instructions_per_reading * c.rate_hz
        assert c.words_per_point == 4
    sonar, ir, both = by["sonar", 5.0], by["ir", 5.0], by["both", 5.0]
    assert both.instructions_per_reading == sonar.instructions_per_reading + ir.instructions_per_reading
    # the largest cone at 0.05 m: about pi (5.05 tan b)^2 5.05 / 3 / res^3 = 2,000 voxels
    assert 1500 < sonar.points < 2600
    assert sonar.by_category["cone"] > sonar.by_category["transform"]
    assert set(sonar.parts) == {p.name for p in PARTS}


def test_worst_case_refuses_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="sensor must be one of sonar, ir, both; got 'lidar'"):
        worst_case(0.05, (5.0,), ("sonar", "lidar"))
    with pytest.raises(ConfigError, match=r"rate_hz must be > 0, got 0\.0"):
        worst_case(0.05, (0.0,))
    with pytest.raises(ConfigError, match=r"resolution_m must be > 0, got 0\.0"):
        worst_case(0.0)


def test_instruction_classes() -> None:
    assert instruction_class("mulq") == "mul"
    assert instruction_class("divq") == "div"
    assert instruction_class("hyp") == "sqrt"
    assert instruction_class("atan2") == "trig"
    assert instruction_class("wle") == "simple"


def test_cpu_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["cpu", "--json", "--resolution", "0.05", "--rate", "5", "20"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["cases"]) == 6
    for rec in out["cases"]:
        for key in (
            "sensor",
            "resolution_m",
            "rate_hz",
            "instructions_per_reading",
            "data_words",
            "min_clock_hz",
        ):
            assert key in rec
        assert rec["resolution_m"] == 0.05
        assert rec["min_clock_hz"] == rec["instructions_per_reading"] * rec["rate_hz"]
    # the populated worst case: the sonar at each rate, into the box room's raster map
    populated = out["populated_worst_case"]
    assert [(c["sensor"], c["rate_hz"]) for c in populated] == [("sonar", 5.0), ("sonar", 20.0)]
    for rec in populated:
        assert rec["store_points"] == 75_433 and rec["store_columns"] == 3_582  # the default model's raster map
        assert "into the box room's raster map (75,433 points, 3,582 columns)" in rec["case"]
        assert rec["min_clock_hz"] == rec["instructions_per_reading"] * rec["rate_hz"]


def test_cpu_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["cpu", "--resolution", "0.05", "--rate", "5"]) == 0
    out = capsys.readouterr().out
    assert "instr/reading" in out
    assert "min clock" in out
    assert "Goal, sonar at 5 Hz, 0.05 m:" in out
    assert "Goal, sonar at 5 Hz, 0.05 m, into a populated store: " in out
    assert "Cortex-M4 @ 168 MHz" in out


def test_cpu_export_asm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "sub" / "kernel.asm"
    assert main(["cpu", "--export-asm", str(target)]) == 0
    assert target.read_text(encoding="utf-8") == kernel_source()
    assert "wrote" in capsys.readouterr().out


def test_cpu_isa(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["cpu", "--isa"]) == 0
    out = capsys.readouterr().out
    for row in ("| `ifge2 a b f g` |", "| `mov c a` |", "| `mv a c` |"):
        assert row in out


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["cpu", "--resolution", "0.001"], "--resolution must be within"),
        (["cpu", "--rate", "0"], r"--rate must be within \(0, 1000\] Hz"),
    ],
)
def test_cpu_bad_options(argv: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "rescuemap: error:" in err
    import re

    assert re.search(match, err)


@pytest.mark.slow
def test_cpu_default_table_quotes_the_goal(capsys: pytest.CaptureFixture[str]) -> None:
    """The defaults (0.02 and 0.01 m): the goal within 16 MHz at 0.02 m and 5 Hz into an empty store and into the
    populated one (measured at 0.02 m only: the raster map at 0.01 m would take the emulator minutes)."""
    assert main(["cpu", "--json", "--resolution", "0.02", "--rate", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    sonar_002 = next(c for c in out["cases"] if c["sensor"] == "sonar" and c["resolution_m"] == 0.02)
    assert sonar_002["min_clock_hz"] <= 16e6
    (populated,) = out["populated_worst_case"]
    assert populated["resolution_m"] == 0.02
    assert populated["instructions_per_reading"] > sonar_002["instructions_per_reading"] - 100_000
    assert populated["min_clock_hz"] <= 16e6


def test_cpu_bounded(capsys: pytest.CaptureFixture[str]) -> None:
    """``--bounded`` (``--model bounded``) runs the bounded model: the same keys as the book's (``--model
    murphy``), plus ``bounded``; the same worst-case instructions (the two forms differ in the model's constants
    only)."""
    assert main(["cpu", "--json", "--bounded", "--resolution", "0.05", "--rate", "5"]) == 0
    bounded = json.loads(capsys.readouterr().out)["cases"]
    assert main(["cpu", "--json", "--model", "murphy", "--resolution", "0.05", "--rate", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    book = out["cases"]
    assert (out["model"], out["bounded"]) == ("murphy", False)
    assert [c["sensor"] for c in bounded] == ["sonar", "ir", "both"]
    for b, k in zip(bounded, book, strict=True):
        assert set(b) == set(k)
        assert b["bounded"] is True and k["bounded"] is False
        assert b["instructions_per_reading"] == k["instructions_per_reading"]
        assert b["instructions_per_reading"] > 0
    assert main(["cpu", "--bounded", "--resolution", "0.05", "--rate", "5"]) == 0
    out = capsys.readouterr().out
    assert "Sensor model: bounded" in out
    assert "Goal, sonar at 5 Hz, 0.05 m:" in out


def test_cpu_spread(capsys: pytest.CaptureFixture[str]) -> None:
    """``--model spread --free-falloff``: the bounded form with its cone's Region I spread over the arc, run by
    the same instructions as the book's model (the spread step runs in every form, as a division by 1 in the
    others): the same worst-case instructions and minimum clock, the data memory but the constant pool's words
    of its own constants (SPQ, and the bounded form's OCC and F2), and records naming the model."""
    assert main(["cpu", "--json", "--model", "spread", "--free-falloff", "--resolution", "0.05", "--rate", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["model"], out["kernel_model"], out["bounded"]) == ("spread", "spread", True)
    assert main(["cpu", "--json", "--model", "murphy", "--resolution", "0.05", "--rate", "5"]) == 0
    book = json.loads(capsys.readouterr().out)["cases"]
    assert [c["sensor"] for c in out["cases"]] == ["sonar", "ir", "both"]
    for s, k in zip(out["cases"], book, strict=True):
        assert (s["model"], s["bounded"], k["model"]) == ("spread", True, "murphy")
        for key in ("instructions_per_reading", "min_clock_hz", "points"):
            assert s[key] == k[key] > 0
        assert 0 <= s["data_words"] - k["data_words"] <= 3
    assert main(["cpu", "--model", "spread", "--free-falloff", "--resolution", "0.05", "--rate", "5"]) == 0
    text = capsys.readouterr().out
    assert "Sensor model: spread (the bounded form; the cone's Region I keeps 1/n of its odds in favour, " in text
    assert "n = 1 + (A sin(beta) / 0.2 m)^2; no-return weight 0.25; Region II with" in text
    assert "Goal, sonar at 5 Hz, 0.05 m:" in text and "instr/reading" in text


def test_cpu_spread_with_and_without_the_free_falloff(capsys: pytest.CaptureFixture[str]) -> None:
    """``--model spread`` is ``Spread()`` with its default ``free_falloff``; ``--free-falloff`` runs the cone's
    Region II with the angular fall-off (the book's instructions), ``--no-free-falloff`` without it: fewer
    instructions (6 a Region II voxel), the same voxels. The records carry the value."""
    runs = {}
    for flag in ("", "--free-falloff", "--no-free-falloff"):
        argv = ["cpu", "--json", "--model", "spread", *([flag] if flag else []), "--resolution", "0.05", "--rate", "5"]
        assert main(argv) == 0
        runs[flag] = json.loads(capsys.readouterr().out)
    assert runs[""]["free_falloff"] is Spread().free_falloff
    assert runs[""]["cases"] == runs["--free-falloff" if Spread().free_falloff else "--no-free-falloff"]["cases"]
    on, off = runs["--free-falloff"], runs["--no-free-falloff"]
    assert (on["free_falloff"], off["free_falloff"]) == (True, False)
    assert {c["free_falloff"] for c in on["cases"]} == {True} and {c["free_falloff"] for c in off["cases"]} == {False}
    sonar_on, sonar_off = on["cases"][0], off["cases"][0]
    assert sonar_on["sensor"] == sonar_off["sensor"] == "sonar"
    assert sonar_off["points"] == sonar_on["points"]
    # the same worst cone; most of it is Region II, whose P takes 6 instructions fewer a voxel (a third of them)
    assert sonar_off["case"] == sonar_on["case"]
    saved = sonar_on["by_phase"]["P"] - sonar_off["by_phase"]["P"]
    assert saved % 6 == 0 and saved > 0.3 * sonar_on["by_phase"]["P"]
    assert sonar_on["instructions_per_reading"] - sonar_off["instructions_per_reading"] == saved
    # the IR's line is the same either way; the records name the model's value
    ir_off = off["cases"][1]
    assert on["cases"][1] == {
        **ir_off,
        "free_falloff": True,
        "sensor_model": {**ir_off["sensor_model"], "free_falloff": True},
    }
    assert (on["sensor_model"], off["sensor_model"]) == (
        Spread(free_falloff=True).to_dict(),
        Spread(free_falloff=False).to_dict(),
    )
    (pop_on,), (pop_off,) = on["populated_worst_case"], off["populated_worst_case"]
    assert pop_off["instructions_per_reading"] < pop_on["instructions_per_reading"]
    assert main(["cpu", "--model", "spread", "--no-free-falloff", "--resolution", "0.05", "--rate", "5"]) == 0
    assert "no-return weight 0.25; Region II's angular term 1)." in capsys.readouterr().out


def test_cpu_spread_with_a_thin_line_band(capsys: pytest.CaptureFixture[str]) -> None:
    """``--line-band-share 0``: the line's Region I is its end point's voxel alone; the JSON carries the share (top
    level and in every record's ``sensor_model``), the cone's figures are the whole band's, the IR's line fuses
    fewer voxels."""
    runs = {}
    for share in ("0", "1"):
        argv = ["cpu", "--json", "--model", "spread", "--line-band-share", share, "--resolution", "0.05", "--rate", "5"]
        assert main(argv) == 0
        runs[share] = json.loads(capsys.readouterr().out)
    thin, whole = runs["0"], runs["1"]
    assert (thin["line_band_share"], whole["line_band_share"]) == (0.0, 1.0)
    assert (
        thin["sensor_model"] == Spread(line_band_share=0.0).to_dict() and thin["sensor_model"]["line_band_share"] == 0
    )
    assert {c["sensor_model"]["line_band_share"] for c in thin["cases"]} == {0.0}
    assert thin["cases"][0] == {**whole["cases"][0], "sensor_model": thin["cases"][0]["sensor_model"]}
    assert thin["cases"][1]["sensor"] == "ir"
    assert thin["cases"][1]["points"] < whole["cases"][1]["points"]
    assert main(["cpu", "--model", "spread", "--line-band-share", "0.5", "--resolution", "0.05", "--rate", "5"]) == 0
    assert "; a line's Region I |r - A| <= 0.5 E)." in capsys.readouterr().out


def test_cpu_deconvolve(capsys: pytest.CaptureFixture[str]) -> None:
    """``--deconvolve``: the deconvolved sonar's worst case beside the kernel's, the JSON naming the method and the
    settings (``Deconvolution()``'s: refined planes); without the flag, none."""
    argv = ["cpu", "--json", "--model", "spread", "--line-band-share", "0", "--resolution", "0.05", "--rate", "5"]
    assert main([*argv, "--deconvolve"]) == 0
    out = json.loads(capsys.readouterr().out)
    (case,) = out["deconvolved_worst_case"]
    assert case["sensor"] == "sonar deconvolved" and case["instructions_per_reading"] == 1422078
    assert case["sensor_model"] == Spread(line_band_share=0.0).to_dict()
    assert out["deconvolution"] == {
        "method": "local planes refined by 5 Gauss-Newton steps, anchored to their echoes",
        "settings": Deconvolution().to_dict(),
    }
    assert main(argv) == 0
    plain = json.loads(capsys.readouterr().out)
    assert plain["deconvolution"] is None and plain["deconvolved_worst_case"] == []
    assert main(["cpu", "--deconvolve", "--model", "spread", "--resolution", "0.05", "--rate", "5"]) == 0
    text = capsys.readouterr().out
    assert "Goal, deconvolved sonar at 5 Hz, 0.05 m: " in text and "within a 16 MHz budget" in text
    assert "(local planes refined by 5 Gauss-Newton steps, anchored to their echoes; max_rays 400" in text


def test_cpu_default_deconvolves_when_the_default_preset_does(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--model default`` reads the default preset's ``deconvolve`` (``getattr``: the field may not exist yet)."""
    from rescuemap.cli import cpu

    monkeypatch.setattr(cpu, "_default_deconvolution", lambda: Deconvolution(refine=0, max_rays=100))
    assert main(["cpu", "--json", "--model", "default", "--resolution", "0.05", "--rate", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["deconvolution"]["method"] == "first-order local planes (refine 0)"
    assert out["deconvolution"]["settings"]["max_rays"] == 100 and len(out["deconvolved_worst_case"]) == 1
    assert main(["cpu", "--json", "--model", "spread", "--resolution", "0.05", "--rate", "5"]) == 0
    assert json.loads(capsys.readouterr().out)["deconvolution"] is None


@pytest.mark.parametrize("default", ["bounded", "spread"])
def test_cpu_default_follows_the_default_model(
    default: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--model default`` runs whichever of the kernel's models ``DEFAULT_MODEL`` names."""
    monkeypatch.setattr(models, "DEFAULT_MODEL", default)
    assert main(["cpu", "--json", "--model", "default", "--resolution", "0.05", "--rate", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["model"], out["kernel_model"], out["bounded"]) == ("default", default, True)
    assert {c["model"] for c in out["cases"]} == {default}
    assert main(["cpu", "--resolution", "0.05", "--rate", "5"]) == 0
    assert f"Sensor model: default, {default} (" in capsys.readouterr().out


def test_cpu_runs_the_default_model_by_default(capsys: pytest.CaptureFixture[str]) -> None:
    """No ``--model`` is ``--model default``: the model the map uses by default, in the kernel's form of it."""
    assert main(["cpu", "--json", "--resolution", "0.05", "--rate", "5"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert main(["cpu", "--json", "--model", "default", "--resolution", "0.05", "--rate", "5"]) == 0
    named = json.loads(capsys.readouterr().out)
    assert plain["model"] == named["model"] == "default"
    assert plain["bounded"] is named["bounded"] is kernel_bounded(DEFAULT_MODEL)
    assert plain["cases"] == named["cases"]
    assert main(["cpu", "--model", "default", "--resolution", "0.05", "--rate", "5"]) == 0
    assert "Sensor model: default, " in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--model", "constant"], "the embedded kernel implements the murphy, bounded, spread models, not 'constant'"),
        (["--model", "learned"], "the embedded kernel implements the murphy, bounded, spread models, not 'learned'"),
        (["--model", "elfes"], "the embedded kernel implements the murphy, bounded, spread models, not 'elfes'"),
        (["--bounded", "--model", "murphy"], "--bounded asks for the bounded model, but --model murphy was given"),
        (
            ["--model", "murphy", "--no-free-falloff"],
            "free_falloff is a parameter of the spread model, not of 'murphy'",
        ),
        (
            ["--model", "bounded", "--line-band-share", "0"],
            "line_band_share is a parameter of the spread model, not of 'bounded'",
        ),
        (["--model", "spread", "--line-band-share", "1.5"], "line_band_share must be"),
    ],
)
def test_cpu_refuses_a_model_the_kernel_does_not_run(
    argv: list[str], match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["cpu", *argv, "--resolution", "0.05"]) == 1
    assert match in capsys.readouterr().err


def test_kernel_bounded_names_the_form_and_refuses_a_weighted_no_return() -> None:
    assert kernel_bounded("murphy") is False
    assert kernel_bounded("bounded") is True
    assert kernel_bounded(Bounded(max_occupied=0.9)) is True
    with pytest.raises(ConfigError, match=r"weights a no-return by 2\^-k .*not 0\.2"):
        kernel_bounded(Bounded(no_return_weight=0.2))
    assert kernel_bounded(Bounded(no_return_weight=0.25)) is True
    assert kernel_bounded("spread") is True  # the bounded form, its cone's Region I spread
    assert kernel_bounded(Spread(no_return_weight=1.0)) is True


def test_worst_case_runs_every_orientation_from_the_floor() -> None:
    """No orientation is skipped: straight up and straight down from a robot on the floor are measured."""
    from rescuemap.embedded.kernel import KernelConfig
    from rescuemap.embedded.report import ORIENTATIONS, _runs

    runs = _runs(KernelConfig(resolution_m=0.05, capacity=8192), "sonar")
    assert len(runs) == 2 * len(ORIENTATIONS)
    assert {"straight up, empty store", "straight down, empty store", "critical, empty store"} <= {r.case for r in runs}


def test_cpu_deconvolve_form(capsys: pytest.CaptureFixture[str]) -> None:
    """``--deconvolve-form plane_cone``: the plane cone's worst case under its own JSON key, beside the rays' (then
    empty), the settings naming the form; the text says which form; the flag needs the deconvolution."""
    argv = ["cpu", "--json", "--model", "spread", "--line-band-share", "0", "--resolution", "0.05", "--rate", "5"]
    assert main([*argv, "--deconvolve", "--deconvolve-form", "plane_cone"]) == 0
    out = json.loads(capsys.readouterr().out)
    (case,) = out["deconvolved_plane_cone_worst_case"]
    assert case["sensor"] == "sonar plane cone" and case["instructions_per_reading"] == 280269  # grazing_voxels 1
    assert out["deconvolved_worst_case"] == []
    assert out["deconvolution"]["settings"] == Deconvolution(form="plane_cone").to_dict()
    (pop,) = out["populated_plane_cone_worst_case"]  # 0.05 m: the room's raster map is small
    assert pop["sensor"] == "sonar plane cone" and pop["store_points"] > 50000 and "into the box room" in pop["case"]
    assert main([*argv, "--deconvolve", "--deconvolve-form", "rays"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["deconvolved_plane_cone_worst_case"] == [] and len(out["deconvolved_worst_case"]) == 1
    assert out["populated_plane_cone_worst_case"] == []
    (pop,) = out["populated_deconvolved_worst_case"]  # the rays into the room's raster map
    assert pop["sensor"] == "sonar deconvolved" and pop["store_points"] > 50000 and "virtual rays" in pop["case"]
    assert pop["instructions_per_reading"] >= out["deconvolved_worst_case"][0]["instructions_per_reading"] // 2
    assert main(["cpu", "--model", "spread", "--resolution", "0.05", "--rate", "5", "--deconvolve",
                 "--deconvolve-form", "plane_cone"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "form plane_cone)," in text and "the plane cone's voxels the rest)." in text
    assert main([*argv, "--deconvolve-form", "plane_cone"]) == 1
    assert "--deconvolve-form needs the deconvolution" in capsys.readouterr().err
