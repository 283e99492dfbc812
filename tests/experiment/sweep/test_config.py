"""A sweep's configuration: the default round trip, the axes as data, and errors that name the file and line."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from rescuemap.errors import ConfigError
from rescuemap.experiment.sweep.config import (
    SENSOR_MODELS,
    FusionSpec,
    SweepConfig,
    load_sweep_config,
    parse_sweep_config,
    sweep_from_dict,
    sweep_toml,
)
from rescuemap.experiment.sweep.plan import SweepTask, methods, plan, variants
from rescuemap.mapping.fusion import Bayes, Dumb, LogOdds
from rescuemap.mapping.models import DEFAULT_MODEL, MODEL_CHOICES, resolve_model
from rescuemap.mapping.presets import DEFAULT_DECONVOLUTION, preset_deconvolution

README = Path(__file__).resolve().parents[3] / "README.md"


def test_the_default_prints_and_reads_back() -> None:
    text = sweep_toml()
    assert parse_sweep_config(text) == SweepConfig()
    assert sweep_from_dict(SweepConfig().to_dict()) == SweepConfig()
    assert "noise_scales = [0.0, 0.5, 1.0, 2.0]" in text and "# multiples of the error curve" in text


def test_the_fusion_axis_expands_lists_and_keeps_only_what_differs_from_a_methods_defaults() -> None:
    c = parse_sweep_config(
        '[[fusion]]\nmethod = "bayes"\nprior = [0.98, 0.5, 0.7]\n'
        '[[fusion]]\nmethod = "logodds"\nclamp_min = [0.12, 0.2]\nclamp_max = 0.971\n'
    )
    assert [f.label for f in c.fusions] == [
        "bayes", "bayes(prior=0.5)", "bayes(prior=0.7)", "logodds(clamp_min=0.12)", "logodds(clamp_min=0.2)",
    ]  # fmt: skip
    assert [f.fusion for f in c.fusions] == [
        Bayes(0.98), Bayes(0.5), Bayes(0.7), LogOdds(0.12, 0.971, 0.5), LogOdds(0.2, 0.971, 0.5),
    ]  # fmt: skip
    assert c.fusions[1].slug == "bayes-prior0.5" and FusionSpec("dumb").fusion == Dumb()


def test_every_model_of_the_package_is_an_axis_entry_and_a_new_one_is_one_entry(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert set(MODEL_CHOICES) <= set(SENSOR_MODELS)  # murphy, bounded, constant, elfes, learned, default
    monkeypatch.setitem(SENSOR_MODELS, "mine", {"model": "elfes"})
    c = parse_sweep_config(
        '[sweep]\narenas = ["yellow"]\npositions = ["1"]\nsensor_models = ["mine", "murphy", "murphy_ir_literal"]\n'
    )
    keys = {t.variant.sensor_model: t.run_key() for t in plan(c)}
    assert keys["mine"].model == "elfes" and keys["murphy"].model == "murphy" and not keys["murphy"].ir_literal
    assert keys["murphy_ir_literal"].ir_literal and keys["murphy_ir_literal"].model == "murphy"


def test_presets_add_their_fusion_and_model_beside_the_product() -> None:
    c = parse_sweep_config(
        '[sweep]\narenas = ["yellow"]\npositions = ["1"]\nsensors = ["ir"]\nsensor_models = ["murphy"]\n'
        'presets = ["default", "thesis"]\n[[fusion]]\nmethod = "dumb"\n'
    )
    assert [m for f, m in methods(c)] == ["murphy", "default", "murphy"]
    assert [v.method for v in variants(c)] == ["dumb · murphy", "logodds · default", "bayes · murphy"]
    by_method = {t.variant.method: t for t in plan(c)}
    thesis, default = by_method["bayes · murphy"], by_method["logodds · default"]
    assert thesis.run_key().fusion(thesis.experiment(c)) == Bayes(0.98)
    assert thesis.run_key().sensor_model(thesis.experiment(c)) == "murphy"
    assert default.run_key().fusion(default.experiment(c)) == LogOdds()
    # "default" is resolved to the model chosen by measurement; the map is built of "default" itself (the thin
    # line band), and its run is the default preset's, which deconvolves the sonar (the experiment's run_one).
    assert default.run_key().sensor_model(default.experiment(c)) == DEFAULT_MODEL
    choice = default.run_key().model_choice(default.experiment(c))
    assert choice == "default" and preset_deconvolution("logodds", resolve_model(choice)) is DEFAULT_DECONVOLUTION
    assert thesis.run_key().model_choice(thesis.experiment(c)) == "murphy"
    with pytest.raises(ConfigError, match=r"s\.toml:2: \[sweep\] presets must be one of default, thesis, spread"):
        parse_sweep_config('[sweep]\npresets = ["fast"]\n', "s.toml")


def test_the_readmes_cluster_sweep_is_a_valid_configuration() -> None:
    blocks = re.findall(r"```toml\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)
    cluster = [b for b in blocks if "[sweep]" in b]
    assert cluster, "the README shows a sweep meant for a cluster"
    c = parse_sweep_config(cluster[-1], "README.md")
    assert len(plan(c)) > 10 * len(plan(SweepConfig()))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[sweep]\nnoise_scales = [0, 11]\n", r"s\.toml:2: \[sweep\] noise_scales: \[noise\] error_scale must be"),
        ('[sweep]\narenas = ["blue"]\n', r"s\.toml:2: \[sweep\] arenas must be one of yellow, orange, red; got 'blue'"),
        ('[sweep]\npositions = ["1", "9"]\n', r"s\.toml:2: \[sweep\] positions: arena 'yellow' has no position '9'"),
        ('[sweep]\nsensors = ["ir", "ir"]\n', r"s\.toml:2: \[sweep\] sensors lists 'ir' twice"),
        ("[sweep]\nnoise_seeds = []\n", r"s\.toml:2: \[sweep\] noise_seeds must list at least one value"),
        ("[sweep]\nresolutions_m = 0.05\n", r"s\.toml:2: \[sweep\] resolutions_m must be a list, got 0\.05"),
        ('[sweep]\nsensor_models = ["gauss"]\n', r"s\.toml:2: \[sweep\] sensor_models must be one of murphy, "),
        ("[sweep]\nworkers = 2\n", r"s\.toml:2: unknown key 'workers' in \[sweep\]"),
        ("[scan]\nstep_rad = -1\n", r"s\.toml:2: \[scan\] step_rad must be within"),
        ("[map]\nmax_occupied = 0.3\n", r"s\.toml:2: \[map\] max_occupied must be within \[0\.5, 1\.0\]"),
        ("[noise]\nseed = 1\n", r"s\.toml:1: unknown section \[noise\]"),
        ("seed = 1\n", r"s\.toml: seed = 1 is outside a section"),
        (
            '[[fusion]]\nmethod = "dumb"\n[[fusion]]\nmethod = "bayes"\nclamp = 3\n',
            r"s\.toml:5: \[\[fusion\]\] bayes has no parameter 'clamp'; its parameters: prior",
        ),
        ('[[fusion]]\nmethod = "bayes"\nprior = [0.5, 1.5]\n', r"s\.toml:3: \[\[fusion\]\] bayes: bayes\.prior must"),
        (
            '[[fusion]]\nmethod = "bayes"\n[[fusion]]\nmethod = "bayes"\nprior = 0.98\n',
            r"\[\[fusion\]\] lists 'bayes' twice",
        ),
        ('[[fusion]]\nmethod = "kalman"\n', r"s\.toml:1: \[\[fusion\]\] method must be one of dumb, bayes, logodds"),
        ("[[fusion]]\nprior = 0.5\n", r's\.toml:1: \[\[fusion\]\] needs method = "NAME"'),
        ("[sweep\n", r"s\.toml: not valid TOML"),
    ],
)
def test_errors_name_the_file_line_and_key(text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_sweep_config(text, "s.toml")


def test_an_unreadable_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"none\.toml: cannot read the sweep's configuration"):
        load_sweep_config(tmp_path / "none.toml")


def test_a_task_reads_back_from_its_factors() -> None:
    c = parse_sweep_config('[sweep]\narenas = ["orange"]\npositions = ["2"]\n[[fusion]]\nmethod = "logodds"\n')
    for task in plan(c)[:5]:
        assert SweepTask.from_params(task.params()) == task
    with pytest.raises(ConfigError, match="incomplete or malformed"):
        SweepTask.from_params({"arena": "orange"})
