"""The experiment's choice of inverse sensor model: ``[fusion] sensor_model`` for the main runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from rescuemap.errors import ConfigError
from rescuemap.experiment.config import ExperimentConfig, load_config
from rescuemap.experiment.plan import plan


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
