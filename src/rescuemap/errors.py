"""One hierarchy of errors for the whole toolkit.

Every error the library raises on purpose derives from :class:`RescuemapError`; the CLI turns them into a
one-line message and exit code 1. Messages name the field, the value and, where there is one, the file.
"""

from __future__ import annotations

__all__ = [
    "AssemblyError",
    "BagError",
    "ConfigError",
    "MachineError",
    "MapFormatError",
    "PoseError",
    "ReadingError",
    "RescuemapError",
    "SimulationError",
]


class RescuemapError(Exception):
    """Base of every error rescuemap raises on purpose."""


class ConfigError(RescuemapError, ValueError):
    """A configuration value (dataclass field, TOML key, CLI option) is missing or out of range."""


class ReadingError(RescuemapError, ValueError):
    """A range reading cannot be used (and strict handling was asked for)."""


class PoseError(RescuemapError, ValueError):
    """A pose or transform is not finite, not rigid, or its rotation has zero norm."""


class MapFormatError(RescuemapError):
    """A map file is truncated, corrupt, of an unknown version, or not a map file at all."""


class SimulationError(RescuemapError):
    """The simulator failed: unstable state, bad model, a pose inside a wall."""


class AssemblyError(RescuemapError):
    """The embedded assembler rejected a program; the message carries the line number."""


class MachineError(RescuemapError):
    """The emulated CPU stopped: bad address, division by zero, instruction limit."""


class BagError(RescuemapError):
    """A ROS bag is unreadable or lacks what mapping needs (topics, transforms)."""
