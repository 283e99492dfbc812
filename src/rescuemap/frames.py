"""The short import path of :mod:`rescuemap.geometry.frames` (the PTZ chain and poses), kept for users' code."""

from rescuemap.geometry.frames import *  # noqa: F403
from rescuemap.geometry.frames import __all__ as __all__
