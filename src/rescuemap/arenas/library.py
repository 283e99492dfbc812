"""The registry of arenas: ``get_arena(name, seed)`` and ``list_arenas()``."""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

from rescuemap.checks import check_int
from rescuemap.errors import ConfigError

from . import orange, red, yellow
from .arena import Arena

__all__ = ["REQUIRED_POSITIONS", "describe_arena", "get_arena", "list_arenas"]

#: The positions of the thesis's experiment; every arena has them.
REQUIRED_POSITIONS = ("1", "2", "3")

_BUILDERS: dict[str, tuple[Callable[[int], Arena], str]] = {
    "yellow": (yellow.build, yellow.DESCRIPTION),
    "orange": (orange.build, orange.DESCRIPTION),
    "red": (red.build, red.DESCRIPTION),
}


def list_arenas() -> tuple[str, ...]:
    """Names of the arenas, easiest first."""
    return tuple(_BUILDERS)


def describe_arena(name: str) -> str:
    """One line about the arena ``name``.

    Raises:
        ConfigError: no arena is called ``name`` (the message lists the known ones).
    """
    return _BUILDERS[_check_name(name)][1]


def _check_name(name: str) -> str:
    if name not in _BUILDERS:
        raise ConfigError(f"unknown arena {name!r}; known arenas: {', '.join(_BUILDERS)}")
    return name


def get_arena(name: str, seed: int = 0) -> Arena:
    """The arena ``name`` with its variable parts drawn from ``seed`` (an integer in [0, 2**32)).

    Arenas are built once per (name, seed) and shared: treat them as read-only.

    Raises:
        ConfigError: no arena is called ``name`` (the message lists the known ones), or ``seed`` is not an
            integer in [0, 2**32).
    """
    _check_name(name)
    check_int("arena seed", seed, 0, 2**32 - 1)
    return _build(name, seed)


@lru_cache(maxsize=16)
def _build(name: str, seed: int) -> Arena:
    arena = _BUILDERS[name][0](seed)
    missing = [p for p in REQUIRED_POSITIONS if p not in arena.positions]
    if missing:  # pragma: no cover - a programming error in an arena module
        raise ConfigError(f"arena {name!r} lacks the required positions {missing}")
    return arena
