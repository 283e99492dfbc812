"""Numba's on-disk cache, keyed by the package's sources.

numba (``cache=True``) keys a compiled function by its own file's time stamp only: a kernel that calls a
kernel of another module (the map's insertion loop calls the sensor model, the store and the fusion rule)
keeps running the old callee, compiled in, after that other module changed. So the cache lives in a folder
named by a digest of every source file of the package (name, size, modification time): a changed source
means a fresh cache, for every kernel. The folder is under the user's cache (``$XDG_CACHE_HOME`` or
``~/.cache``), one per installed copy of the package; older digests of the same copy are removed after a day.

``NUMBA_CACHE_DIR``, when set, is left as the user set it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import time
from pathlib import Path

__all__ = ["use_source_keyed_cache"]

_PACKAGE = Path(__file__).resolve().parent
#: Seconds a cache folder of an older digest stays after its last change.
PRUNE_AFTER_S = 86_400.0


def _digest(root: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        st = path.stat()
        h.update(f"{path.relative_to(root)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def cache_dir(root: Path = _PACKAGE) -> Path:
    """The cache folder for the package's sources at ``root`` as they are now."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rescuemap" / "numba"
    copy = hashlib.sha256(str(root).encode()).hexdigest()[:12]
    return base / copy / _digest(root)


def use_source_keyed_cache(root: Path = _PACKAGE) -> Path | None:
    """Point numba's cache at :func:`cache_dir` (unless ``NUMBA_CACHE_DIR`` is set); returns the folder used."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    try:
        folder = cache_dir(root)
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # no writable cache home: numba's default (beside the sources) still works
    # Older digests of this copy go once they have been idle a day (a process started before an edit may still
    # be writing to one).
    for old in folder.parent.iterdir():
        try:
            idle = time.time() - old.stat().st_mtime
        except OSError:
            continue
        if old != folder and old.is_dir() and idle > PRUNE_AFTER_S:
            shutil.rmtree(old, ignore_errors=True)
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba was imported first: its settings are read already
        config.CACHE_DIR = str(folder)  # type: ignore[attr-defined]
    return folder
