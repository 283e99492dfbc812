"""Fixtures of the simulator tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from rescuemap.arenas import Arena

from ._helpers import wall_arena


@pytest.fixture(autouse=True)
def _private_home(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Mesa's shader cache and friends go to a temporary home, never the user's."""
    home: Path = tmp_path_factory.getbasetemp() / "home"
    home.mkdir(exist_ok=True)
    for var in ("HOME", "XDG_CONFIG_HOME", "XDG_CACHE_HOME", "MPLCONFIGDIR"):
        monkeypatch.setenv(var, str(home))


@pytest.fixture
def wall() -> Arena:
    return wall_arena()
