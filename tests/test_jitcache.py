import os
from pathlib import Path

import numba.core.config
import pytest

from rescuemap import _jitcache


def _tree(root: Path) -> Path:
    (root / "pkg").mkdir()
    (root / "pkg" / "a.py").write_text("x = 1\n")
    (root / "pkg" / "b.py").write_text("y = 2\n")
    return root / "pkg"


def test_the_folder_follows_every_source(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A change to any source file, not only a kernel's own, gives another cache folder."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    pkg = _tree(tmp_path)
    first = _jitcache.cache_dir(pkg)
    assert first == _jitcache.cache_dir(pkg)
    assert first.is_relative_to(tmp_path / "cache" / "rescuemap" / "numba")
    (pkg / "b.py").write_text("y = 3  # a callee changed\n")
    second = _jitcache.cache_dir(pkg)
    assert second != first and second.parent == first.parent


def test_user_setting_wins_and_old_folders_are_pruned(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The session's own cache folder comes back after the test (monkeypatch undoes both).
    monkeypatch.setattr(numba.core.config, "CACHE_DIR", numba.core.config.CACHE_DIR)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    pkg = _tree(tmp_path)
    assert _jitcache.use_source_keyed_cache(pkg) is None
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine")

    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    folder = _jitcache.cache_dir(pkg)
    stale, recent = folder.parent / "0123456789abcdef", folder.parent / "fedcba9876543210"
    for d in (stale, recent):
        d.mkdir(parents=True)
    os.utime(stale, (0, 0))
    assert _jitcache.use_source_keyed_cache(pkg) == folder
    assert os.environ["NUMBA_CACHE_DIR"] == str(folder) == numba.core.config.CACHE_DIR
    assert folder.is_dir() and recent.is_dir() and not stale.exists()
