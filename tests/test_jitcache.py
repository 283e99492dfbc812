"""numba's disk cache of the package's kernels: keyed by every source, written only when a kernel compiles."""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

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
    kernel: Any = fusion._fuse_array  # a numba dispatcher, typed in the package as the function it compiles
    cache = kernel._cache  # a kernel of the package, decorated at import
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


_KERNEL = """
from rescuemap._jitcache import kernel


@kernel
def twice_plus_one(x):
    return x * 2 + 1
"""
#: One type per process compiling the kernel at once: each its own signature, each its own entry of the cache.
_TYPES = ("int64", "float64", "float32", "int16")
_COMPILE = r"""
import sys, time
import numpy as np
import kern
t = getattr(np, sys.argv[1])
while time.time() < float(sys.argv[2]):  # all start compiling at the same moment
    time.sleep(0.001)
kern.twice_plus_one(t(3))
"""
_LOAD = r"""
import json, sys
import numpy as np
import kern
values = {name: repr(kern.twice_plus_one(getattr(np, name)(3))) for name in sys.argv[1:]}
f = kern.twice_plus_one
print(json.dumps({"values": values, "hits": sum(f.stats.cache_hits.values()), "misses": len(f.stats.cache_misses),
                  "signatures": sorted(str(s) for s in f.signatures)}))
"""


def _kernel_module(tmp_path: Path) -> dict[str, str]:
    """A module of one package kernel, outside the package (so numba's own locator under NUMBA_CACHE_DIR): the
    environment of a process that imports it, with a cold cache of its own."""
    (tmp_path / "kern.py").write_text(_KERNEL)
    src = str(Path(_jitcache.__file__).resolve().parents[1])
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), src]), "NUMBA_CACHE_DIR": str(tmp_path / "c")}


@pytest.mark.slow
def test_processes_compiling_a_kernel_at_once_leave_each_its_own_code(tmp_path: Path) -> None:
    """Two test workers on a fresh clone compile the same kernels at the same moment: every signature's entry
    names that signature's code (numba's own save named another's in one of three starts of six processes),
    and a later process loads each from the cache."""
    env = _kernel_module(tmp_path)
    start = f"{time.time() + 4.0:.3f}"  # after the interpreters and numba are up
    procs = [subprocess.Popen([sys.executable, "-c", _COMPILE, t, start], env=env, cwd=tmp_path) for t in _TYPES]
    assert [p.wait(timeout=300) for p in procs] == [0] * len(_TYPES)
    out = subprocess.run(
        [sys.executable, "-c", _LOAD, *_TYPES], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["values"] == {"int64": "7", "float64": "7.0", "float32": "7.0", "int16": "7"}
    assert report["hits"] == len(_TYPES) and report["misses"] == 0
    assert report["signatures"] == sorted(f"({t},)" for t in _TYPES)


def test_a_save_writes_the_code_before_the_index_names_it_and_under_the_kernels_lock(tmp_path: Path) -> None:
    """A process that reads the index between the two writes finds the code it names in place; a second save
    waits for the lock (held here by another open file, as another process would) and then takes the next
    free data file, not the first one's."""
    cache_file = _jitcache._LockedCacheFile(str(tmp_path), "k-1.py311", "stamp")
    saved_when_named: list[bool] = []
    original = cache_file._save_index

    def save_index(overloads: dict[object, str]) -> None:
        saved_when_named.append(all((tmp_path / name).exists() for name in overloads.values()))
        original(overloads)

    cache_file._save_index = save_index
    cache_file.save("sig-a", ("code", "a"))
    assert saved_when_named == [True]

    done = threading.Event()
    with open(tmp_path / "k-1.py311.nbi.lock", "ab") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)

        def save_and_tell() -> None:
            cache_file.save("sig-b", ("code", "b"))
            done.set()

        saver = threading.Thread(target=save_and_tell)
        saver.start()
        assert not done.wait(0.5)  # held by the lock
    assert done.wait(30)
    saver.join()
    assert saved_when_named == [True, True]
    assert cache_file._load_index() == {"sig-a": "k-1.py311.1.nbc", "sig-b": "k-1.py311.2.nbc"}
    assert cache_file.load("sig-a") == ("code", "a") and cache_file.load("sig-b") == ("code", "b")
    cache_file.save("sig-a", ("code", "a2"))  # compiled again: the same file, the index unchanged
    assert cache_file.load("sig-a") == ("code", "a2") and len(saved_when_named) == 2


def test_a_stale_index_is_replaced_whole(tmp_path: Path) -> None:
    """After a source changed, the old entries are gone from the index the first new save writes."""
    old = _jitcache._LockedCacheFile(str(tmp_path), "k-1.py311", "old")
    old.save("sig-a", ("code", "old"))
    new = _jitcache._LockedCacheFile(str(tmp_path), "k-1.py311", "new")
    assert new.load("sig-a") is None
    new.save("sig-b", ("code", "b"))
    assert new._load_index() == {"sig-b": "k-1.py311.1.nbc"} and old.load("sig-a") is None
