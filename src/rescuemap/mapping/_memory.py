"""Memory for the map store: arrays that grow in place, and freed large arrays given back to the system.

**Growing in place** (:class:`GrowingArray`). The store's value pool and brick arrays only ever grow, keeping
what they hold. A copy into a larger array reads the old pages and writes, and so page-faults, as many fresh
ones, for memory the next growth drops again: 13-16 % of a map's build (the README's "Benchmarks"). An array
here lives in an anonymous mapping of its own, which grows by ``mremap(MREMAP_MAYMOVE)`` (Python's
``mmap.resize`` on Linux): the kernel moves the page tables, nothing is copied, and the new part stays
unbacked until it is written, as glibc's ``realloc`` does for a large block (``ndarray.resize`` would zero-fill
it, making it all resident). A mapping cannot grow while any view of it exists (``mmap`` refuses with
``BufferError``), so a stale view can never point at memory that moved: the owner drops its own view, grows
the mapping and takes a new one; if a view is still held elsewhere, or the platform has no ``mremap``, the
values are copied into a new mapping instead, and the old one lives on as long as that view. A mapping is
unmapped when its last view goes.

**The allocator.** glibc raises its mmap threshold dynamically each time a large block is freed, after which
blocks of that size come from the heap and stay resident when freed: a map's process then holds up to twice its
live memory. Fixing the threshold at 1 MiB keeps large arrays on mmap, released on free. Set
``RESCUEMAP_KEEP_MALLOC=1`` to leave the allocator alone.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import mmap
import os
import sys

import numpy as np
from numpy.typing import DTypeLike, NDArray

__all__ = ["GrowingArray", "fix_mmap_threshold"]

#: Whether :meth:`GrowingArray.resize` may remap in place (False: always a copy into a new mapping; tests force
#: that path with it).
IN_PLACE = hasattr(mmap.mmap, "resize") and sys.platform.startswith("linux")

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


#: Mappings from this size on are advised to use transparent huge pages, as numpy advises its own large arrays.
HUGE_FROM = 1 << 22


def _advise(m: mmap.mmap) -> None:
    # numpy's allocator asks for huge pages on arrays from 4 MiB (where the system leaves THP to madvise): a
    # large pool written page by page would otherwise fault 512 times as often as the numpy arrays it replaces.
    if len(m) >= HUGE_FROM and hasattr(mmap, "MADV_HUGEPAGE"):
        with contextlib.suppress(OSError):
            m.madvise(mmap.MADV_HUGEPAGE)


def _mapping(nbytes: int) -> mmap.mmap:
    """A private anonymous mapping of ``nbytes`` (zero-filled, unbacked until written)."""
    try:
        m = mmap.mmap(-1, max(nbytes, 1), flags=mmap.MAP_PRIVATE)
    except OSError as e:
        raise MemoryError(f"cannot map {nbytes} bytes for the map store: {e}") from e
    _advise(m)
    return m


class GrowingArray:
    """A C-ordered array of ``rows`` (1-D) or ``rows x width`` (2-D) of ``dtype``, zero-filled, that grows by rows
    keeping its contents (see the module docstring). :attr:`array` is the current view: take it again after each
    :meth:`resize` (an earlier view keeps its old rows, never the new ones)."""

    __slots__ = ("_map", "_row_bytes", "array", "dtype", "width")

    def __init__(self, rows: int, dtype: DTypeLike, width: int = 0) -> None:
        self.dtype = np.dtype(dtype)
        self.width = width
        self._row_bytes = self.dtype.itemsize * max(width, 1)
        self._map = _mapping(rows * self._row_bytes)
        self.array: NDArray[np.generic] = self._view(rows)

    def _view(self, rows: int) -> NDArray[np.generic]:
        flat = np.frombuffer(self._map, self.dtype, count=rows * max(self.width, 1))
        return flat.reshape(rows, self.width) if self.width else flat

    @property
    def rows(self) -> int:
        """Rows of the current view."""
        return int(self.array.shape[0])

    def resize(self, rows: int) -> None:
        """Room for ``rows`` rows (at least the current ones), the current rows kept and the new ones zero.

        Raises MemoryError when the system refuses the memory, with the array as it was.
        """
        old = self.rows
        if rows < old:
            raise ValueError(f"a GrowingArray grows only: {rows} rows asked for, {old} held")
        nbytes = rows * self._row_bytes
        if IN_PLACE:
            self.array = np.empty(0, self.dtype)  # our own view must go before the mapping may move
            try:
                self._map.resize(max(nbytes, 1))
                _advise(self._map)
                self.array = self._view(rows)
                return
            except BufferError:  # a view is held elsewhere: copy, and leave that view its own mapping
                pass
            except OSError as e:
                self.array = self._view(old)
                raise MemoryError(f"cannot grow the map store's array to {nbytes} bytes: {e}") from e
            self.array = self._view(old)
        kept = self.array
        self._map = _mapping(nbytes)
        self.array = self._view(rows)
        self.array[:old] = kept
