"""The experiment's choice of inverse sensor model: ``[fusion] sensor_model`` for the main runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig, load_config
from rescuemap.experiment.plan import plan
from rescuemap.mapping.fusion import Bayes
from rescuemap.mapping.models import DEFAULT_MODEL


def test_the_main_runs_take_the_configured_model_and_the_variants_keep_theirs(tmp_path: Path) -> None:
    assert ExperimentConfig().fusion.sensor_model == "murphy"  # the thesis's
    path = tmp_path / "c.toml"
    path.write_text('[fusion]\nsensor_model = "elfes"\n')
    config = load_config(path)
    keys = plan(config)
    assert {k.sensor_model(config) for k in keys if k.main} == {"elfes"}
    bounded = next(k for k in keys if k.variant == "logodds_bounded")
    assert bounded.bounded and bounded.sensor_model(config) == "bounded"
    assert next(k for k in keys if k.variant == "bayes_prior0.5").sensor_model(config) == "elfes"


def test_an_unknown_model_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('[fusion]\n\nsensor_model = "octomap"\n')
    with pytest.raises(ConfigError, match=r"c\.toml:3: \[fusion\] sensor_model must be one of murphy, bounded"):
        load_config(path)


def test_the_default_and_octomaps_model_run_beside_the_thesis_methods() -> None:
    config = ExperimentConfig()
    keys = [k for k in plan(config) if k.seed == 0]
    default = [k for k in keys if k.variant == "default"]
    constant = [k for k in keys if k.variant == "constant"]
    assert len(default) == len(constant) == len(config.positions) * len(config.sensors)
    assert {k.method for k in default + constant} == {"logodds"}
    assert {k.sensor_model(config) for k in default} == {DEFAULT_MODEL}  # records carry the chosen model's name
    assert {k.sensor_model(config) for k in constant} == {"constant"}
    # The thesis's runs are untouched: Bayes with the prior 0.98 and Murphy's model.
    bayes = next(k for k in keys if k.variant == "bayes")
    assert bayes.sensor_model(config) == "murphy" and bayes.fusion(config) == Bayes(prior=0.98)


def test_default_is_accepted_as_the_configured_model_and_built_as_itself(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('[fusion]\nsensor_model = "default"\n')
    config = load_config(path)
    main = [k for k in plan(config) if k.main]
    # Records name the model (spread); the maps are built of "default" (its thin line band, resolve_model).
    assert {k.sensor_model(config) for k in main} == {DEFAULT_MODEL}
    assert {k.model_choice(config) for k in main} == {"default"}
