"""Fixtures of the simulator tests."""

from __future__ import annotations

import pytest

from rescuemap.arenas import Arena

from ._helpers import wall_arena


@pytest.fixture
def wall() -> Arena:
    return wall_arena()
