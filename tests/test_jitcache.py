"""numba's disk cache of the package's kernels: keyed by every source, written only when a kernel compiles."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rescuemap import _jitcache
from rescuemap.mapping import fusion


def _tree(root: Path) -> Path:
    (root / "pkg").mkdir()
    (root / "pkg" / "a.py").write_text("x = 1\n")
    (root / "pkg" / "b.py").write_text("y = 2\n")
    return root / "pkg"


def test_the_stamp_follows_every_source(tmp_path: Path) -> None:
    """A change to any source file, not only a kernel's own, gives another stamp: every cached kernel is stale."""
    pkg = _tree(tmp_path)
    first = _jitcache.digest_sources(pkg)
    assert first == _jitcache.digest_sources(pkg)
    (pkg / "b.py").write_text("y = 3  # a callee changed\n")
    assert _jitcache.digest_sources(pkg) != first
    assert _jitcache.source_digest() == _jitcache.digest_sources(Path(_jitcache.__file__).parent)


def test_package_kernels_use_the_source_keyed_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cache = fusion._fuse_array._cache  # a kernel of the package, decorated at import
    locator = cache._impl.locator
    assert isinstance(locator, _jitcache._PackageLocator)
    assert locator.get_source_stamp() == _jitcache.source_digest()
    assert Path(locator.get_cache_path()).is_relative_to(_jitcache.cache_root())
    assert Path(locator.get_cache_path()).name == "fusion"
    # NUMBA_CACHE_DIR (numba's config) wins over the user's cache folder.
    monkeypatch.setattr(_jitcache.config, "CACHE_DIR", str(tmp_path / "mine"))
    assert _jitcache.cache_root().is_relative_to(tmp_path / "mine")


_PROBE = r"""
import json, os, sys
before = dict(os.environ)
import rescuemap
from rescuemap import VoxelMap, occupancy, reading_voxels  # the lazy names load the mapping kernels
import rescuemap.embedded.machine, rescuemap.experiment.evaluate, rescuemap.io.pcd, rescuemap.io.bags
from rescuemap.mapping import _memory
after_import = {"env_changed": sorted(k for k in set(before) | set(os.environ) if before.get(k) != os.environ.get(k)),
                "malloc_tuned": _memory._done, "files": sorted(os.listdir(os.environ["XDG_CACHE_HOME"]))}
from rescuemap.io.pcd import lzf_decompress
lzf_decompress(bytes([2, 97, 98, 99]), 3)  # a small kernel compiles: now its cache is written
VoxelMap(resolution_m=0.1)
after_use = {"malloc_tuned": _memory._done, "files": sorted(os.listdir(os.environ["XDG_CACHE_HOME"]))}
print(json.dumps({"import": after_import, "use": after_use}))
"""


def test_importing_the_package_changes_nothing(tmp_path: Path) -> None:
    """`import rescuemap` (and its kernel modules) creates no file or folder, sets no environment variable and
    leaves the allocator alone; the first compiled kernel writes the cache, the first map tunes the allocator."""
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "RESCUEMAP_"))}
    env.update(HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"), MPLCONFIGDIR=str(home / "mpl"))
    (home / ".cache").mkdir()
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env=env, cwd=tmp_path, capture_output=True, text=True, check=True, timeout=300
    )
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["import"] == {"env_changed": [], "malloc_tuned": False, "files": []}
    assert sorted(p.name for p in home.iterdir()) == [".cache"]
    assert report["use"]["files"] == ["rescuemap"]
    assert report["use"]["malloc_tuned"] is True
    written = list((home / ".cache" / "rescuemap" / "numba").rglob("*.nbi"))
    assert [p.parent.name for p in written] == ["pcd"]
