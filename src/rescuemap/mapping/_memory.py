"""Make freed large arrays go back to the operating system (glibc only).

The map store replaces its value pool and brick arrays by larger copies as they grow. glibc raises its mmap threshold
dynamically each time a large block is freed, after which blocks of that size come from the heap and stay
resident when freed: a map's process then holds up to twice its live memory. Fixing the threshold at 1 MiB
keeps large arrays on mmap, released on free. Set ``RESCUEMAP_KEEP_MALLOC=1`` to leave the allocator alone.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

__all__ = ["fix_mmap_threshold"]

_M_MMAP_THRESHOLD = -3
_done = False


def fix_mmap_threshold(threshold_bytes: int = 1 << 20) -> bool:
    """Set glibc's M_MMAP_THRESHOLD once; returns whether it was set."""
    global _done
    if _done or not sys.platform.startswith("linux") or os.environ.get("RESCUEMAP_KEEP_MALLOC") == "1":
        return _done
    name = ctypes.util.find_library("c")
    if not name:
        return False
    try:
        libc = ctypes.CDLL(name)
        _done = bool(libc.mallopt(_M_MMAP_THRESHOLD, int(threshold_bytes)))
    except (OSError, AttributeError):
        return False
    return _done
