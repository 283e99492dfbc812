"""Shared set-up of the sweep's tests: a small sweep's configuration file."""

from __future__ import annotations

from pathlib import Path

import pytest

from ._configs import sweep_toml

#: A sweep of 48 tasks (2 scenes x 3 noise draws x 8 variants): minutes on two workers, so that the kill test
#: always finds it at work; the command line's tests plan it and run it whole.
SMALL_SWEEP = sweep_toml(["1", "2"], 0.1, 0.2)


@pytest.fixture
def small_sweep(tmp_path: Path) -> Path:
    """:data:`SMALL_SWEEP` in a TOML file of ``tmp_path``."""
    path = tmp_path / "small.toml"
    path.write_text(SMALL_SWEEP)
    return path
