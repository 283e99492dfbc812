"""One hierarchy of errors for the whole toolkit.

Every error the library raises on purpose derives from :class:`RescuemapError`; the CLI turns them into a
one-line message and exit code 1. Messages name the field, the value and, where there is one, the file. The
classes say what kind of input was wrong: a configuration value (:class:`ConfigError`), an array
(:class:`ArrayError`), a reading (:class:`ReadingError`), a pose (:class:`PoseError`), a file
(:class:`MapFormatError`, :class:`BagError`), a live stream (:class:`StreamError`), a request to the viewer
(:class:`RequestError`), a map that cannot be analysed (:class:`AnalysisError`); or what failed
(:class:`SimulationError`, :class:`AssemblyError`, :class:`MachineError`, :class:`EngineError`). Those that
are about a bad value are also ``ValueError``.
"""

from __future__ import annotations

__all__ = [
    "AnalysisError",
    "ArrayError",
    "AssemblyError",
    "BagError",
    "ConfigError",
    "EngineError",
    "MachineError",
    "MapFormatError",
    "PoseError",
    "ReadingError",
    "RequestError",
    "RescuemapError",
    "SimulationError",
    "StreamError",
]


class RescuemapError(Exception):
    """Base of every error rescuemap raises on purpose."""


class ConfigError(RescuemapError, ValueError):
    """A configuration value (dataclass field, TOML key, CLI option) is missing or out of range."""


class ArrayError(RescuemapError, ValueError):
    """An input array has the wrong shape, dtype or length, or holds values it must not (NaN where finite
    values are needed, an index outside the range it must lie in, a voxel twice). Raised by the library's
    array-taking functions; a configuration value is a :class:`ConfigError`, a reading that cannot be used a
    :class:`ReadingError`, a bad pose a :class:`PoseError`."""


class RequestError(RescuemapError, ValueError):
    """An HTTP request to the viewer's server is malformed (a query parameter missing, unknown or out of range)."""


class ReadingError(RescuemapError, ValueError):
    """A range reading cannot be used: where strict handling was asked for, or where the interface takes only
    classified readings (the embedded kernel, a single reading's model)."""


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


class AnalysisError(RescuemapError, ValueError):
    """A map cannot be analysed (2D projection, terrain, voids): it is too small, or it holds no ground."""


class EngineError(RescuemapError):
    """The distributed engine failed: no scheduler answers at the address given, the cluster went away, or a
    task kept killing the workers that ran it."""


class BagError(RescuemapError):
    """A ROS bag is unreadable or lacks what mapping needs (topics, transforms)."""


class StreamError(RescuemapError):
    """A live stream failed: its server could not be reached, was lost beyond the retries, or speaks another
    protocol."""
