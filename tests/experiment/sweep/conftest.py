"""Shared set-up of the sweep's tests: a small sweep's configuration file."""

from __future__ import annotations

from pathlib import Path

import pytest

#: A sweep of 48 tasks (2 scenes x 3 noise draws x 8 variants): minutes on two workers, so that the kill test
#: always finds it at work; the command line's tests plan it and run it whole.
SMALL_SWEEP = """
[sweep]
arenas = ["yellow"]
positions = ["1", "2"]
noise_seeds = [0, 1]
noise_scales = [0.0, 1.0]
sensors = ["sonar", "ir"]
sensor_models = ["murphy", "bounded"]
resolutions_m = [0.1]

[scan]
step_rad = 0.2

[[fusion]]
method = "dumb"

[[fusion]]
method = "bayes"
"""


@pytest.fixture
def small_sweep(tmp_path: Path) -> Path:
    """:data:`SMALL_SWEEP` in a TOML file of ``tmp_path``."""
    path = tmp_path / "small.toml"
    path.write_text(SMALL_SWEEP)
    return path
