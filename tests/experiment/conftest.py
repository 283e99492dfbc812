"""The 0.4 m cube the truth and evaluation tests measure against."""

from __future__ import annotations

import pytest

from rescuemap.arenas import Arena, Box, NamedPosition
from rescuemap.experiment.truth import Truth

RES = 0.1
BOUNDS = ((0.0, 0.0, 0.0), (2.5, 2.5, 2.5))


def box_arena() -> Arena:
    """A 0.4 m cube resting on nothing, corners on the 0.1 m grid: (1, 1, 1) to (1.4, 1.4, 1.4) m."""
    shapes = [Box("cube", center=(1.2, 1.2, 1.2), half_size=(0.2, 0.2, 0.2), kind="wall")]
    return Arena("cube", 0, "test", shapes, [NamedPosition("1", 0.0, 0.0, 0.0)], extent=(0, 0, 3, 3))


@pytest.fixture(scope="session")
def truth() -> Truth:
    """The cube's truth on the 0.1 m grid of :data:`BOUNDS` (immutable: shared by the tests)."""
    return Truth.from_arena(box_arena(), RES, BOUNDS)
