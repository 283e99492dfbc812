"""Shared test setup: keep browser, renderer and matplotlib caches out of the user's home."""

from __future__ import annotations

import os
import tempfile

_home = tempfile.mkdtemp(prefix="rescuemap-test-home-")
for var in ("HOME", "XDG_CONFIG_HOME", "XDG_CACHE_HOME", "MPLCONFIGDIR"):
    os.environ.setdefault(f"RESCUEMAP_ORIG_{var}", os.environ.get(var, ""))
    os.environ[var] = _home
os.environ.setdefault("MPLBACKEND", "Agg")
