"""The short import path of :mod:`rescuemap.mapping.voxelmap` (the sparse voxel map), kept for users' code."""

from rescuemap.mapping.voxelmap import *  # noqa: F403
from rescuemap.mapping.voxelmap import __all__ as __all__
