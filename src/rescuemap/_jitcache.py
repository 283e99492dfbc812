"""The package's compiled kernels (:func:`kernel`) and numba's on-disk cache for them, keyed by every source.

numba (``cache=True``) keys a compiled function by its own source file only: a kernel that calls a kernel of
another module (the map's insertion loop calls the sensor model, the store and the fusion rule) keeps running
the old callee, compiled in, after that other module changed. So every kernel of the package is cached with a
*source stamp* that is a digest of all the package's source files (name, size, modification time): a changed
source makes every cached kernel stale, and numba recompiles and overwrites it.

The cache lives under the user's cache folder (``$XDG_CACHE_HOME`` or ``~/.cache``, then
``rescuemap/numba/<copy>``, one per installed copy of the package), or under ``NUMBA_CACHE_DIR`` when the user set
it. Nothing is written, and no setting of numba or the process is changed, until a kernel is first compiled:
importing the package has no side effects. With no writable cache folder the kernels still compile, uncached.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import inspect
import itertools
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar, overload

import numba as nb
from numba.core import caching as _caching
from numba.core import config as _config

__all__ = ["cache_root", "digest_sources", "kernel", "source_digest"]

_PACKAGE = Path(__file__).resolve().parent
# numba's caching classes are internal and only partly typed: used untyped here, behind the tests of this module.
caching: Any = _caching
config: Any = _config


@functools.cache
def source_digest() -> str:
    """The stamp every cached kernel of the package carries: :func:`digest_sources` of the package, once per
    process (a source edited while the process runs is not what it runs)."""
    return digest_sources(_PACKAGE)


def digest_sources(root: Path) -> str:
    """A digest of every ``.py`` file under ``root``: relative name, size and modification time."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        st = path.stat()
        h.update(f"{path.relative_to(root)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def cache_root(root: Path = _PACKAGE) -> Path:
    """The folder that holds the cached kernels of the package copy at ``root`` (not created here)."""
    base = Path(config.CACHE_DIR) if config.CACHE_DIR else None
    if base is None:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rescuemap" / "numba"
    return base / hashlib.sha256(str(root).encode()).hexdigest()[:12]


class _PackageLocator(caching._CacheLocator):  # type: ignore[misc]
    """numba's cache locator for a function of this package: :func:`cache_root`, stamped by
    :func:`source_digest`."""

    def __init__(self, py_func: Callable[..., Any], py_file: str) -> None:
        self._lineno = py_func.__code__.co_firstlineno
        rel = Path(py_file).resolve().relative_to(_PACKAGE).with_suffix("")
        self._path = str(cache_root() / rel)

    def get_cache_path(self) -> str:
        return self._path

    def get_source_stamp(self) -> str:
        return source_digest()

    def get_disambiguator(self) -> str:
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func: Callable[..., Any], py_file: str) -> _PackageLocator | None:
        if not Path(py_file).resolve().is_relative_to(_PACKAGE):
            return None
        return cls(py_func, py_file)


class _PackageCacheImpl(caching.CompileResultCacheImpl):  # type: ignore[misc]
    _locator_classes = [_PackageLocator, *caching.CompileResultCacheImpl._locator_classes]  # noqa: RUF012


class _LockedCacheFile(caching.IndexDataCacheFile):  # type: ignore[misc]
    """numba's index and data files of one kernel, safe for processes that compile it at once (two test workers
    on a cold cache, the workers of a sweep). numba's own ``save`` reads the index, writes it with the new
    entry, then the data: two processes compiling two signatures pick the same free data file, and the index can
    end up naming the other signature's code; a process reading between the index and the data loads a stale
    compile that the file held before. Here a save holds an exclusive lock on the kernel's index for its
    read-modify-write, and the data is in place before the index names it. Loads need no lock: both files are
    replaced whole, and a data file the index names is never rewritten with another signature's code."""

    def save(self, key: Any, data: Any) -> None:
        with _locked(f"{self._index_path}.lock"):
            overloads = self._load_index()
            name = overloads.get(key)
            if name is None:
                taken = set(overloads.values())
                name = next(n for n in map(self._data_name, itertools.count(1)) if n not in taken)
            self._save_data(name, data)
            if overloads.get(key) != name:
                self._save_index({**overloads, key: name})


@contextlib.contextmanager
def _locked(path: str) -> Iterator[None]:
    """An exclusive ``flock`` on ``path`` (created if need be) for the block; released when the file closes,
    also by a process that dies holding it."""
    with open(path, "ab") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        yield


class _PackageCache(caching.FunctionCache):  # type: ignore[misc]
    _impl_class = _PackageCacheImpl

    def __init__(self, py_func: Callable[..., Any]) -> None:
        super().__init__(py_func)
        self._cache_file = _LockedCacheFile(
            cache_path=self._cache_path,
            filename_base=self._impl.filename_base,
            source_stamp=self._impl.locator.get_source_stamp(),
        )

    def save_overload(self, sig: Any, data: Any) -> None:
        try:
            super().save_overload(sig, data)
        except OSError:  # no writable cache folder: the kernel runs all the same, compiled again next time
            self.disable()


_F = TypeVar("_F", bound=Callable[..., Any])


@overload
def kernel(fn: _F, **options: Any) -> _F: ...
@overload
def kernel(fn: None = None, **options: Any) -> Callable[[_F], _F]: ...
def kernel(fn: Callable[..., Any] | None = None, **options: Any) -> Any:
    """``numba.njit(**options)`` with the package's source-keyed disk cache (``nogil`` is on unless given).

    Used as ``@kernel`` or ``@kernel(inline="always")``. The cache is attached when the module is imported but
    touches the disk only when the kernel is first compiled. Typed as the function it compiles, so that its
    callers are checked as if it were plain Python.
    """
    if fn is None:
        return functools.partial(kernel, **options)
    options.setdefault("nogil", True)
    options.pop("cache", None)
    dispatcher = nb.njit(**options)(fn)
    if inspect.getsourcefile(fn):
        dispatcher._cache = _PackageCache(dispatcher.py_func)
    return dispatcher
