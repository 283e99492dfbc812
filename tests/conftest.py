"""Shared test setup: keep browser, renderer and matplotlib caches out of the user's home."""

from __future__ import annotations

import os
import tempfile

_home = tempfile.mkdtemp(prefix="rescuemap-test-home-")
# numba's compiled kernels are kept across test runs in the user's own cache (keyed by every source, see
# rescuemap._jitcache), unless NUMBA_CACHE_DIR says where: a cold compile of every kernel costs a minute.
_cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(_cache, "rescuemap", "numba-tests"))
for var in ("HOME", "XDG_CONFIG_HOME", "XDG_CACHE_HOME", "MPLCONFIGDIR"):
    os.environ.setdefault(f"RESCUEMAP_ORIG_{var}", os.environ.get(var, ""))
    os.environ[var] = _home
os.environ.setdefault("MPLBACKEND", "Agg")
