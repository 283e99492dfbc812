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


import signal  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Iterator  # noqa: E402

import pytest  # noqa: E402

# The tests that press Ctrl-C need it to reach their subprocesses. A suite started in the background of a
# script (`make test &`, nohup) inherits SIGINT ignored, and an ignored signal stays ignored across exec, in
# every subprocess: their runs could not be interrupted. Python's own handler again (the OS's default in
# every child).
signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The modules that hold slow tests run first, each module's tests kept together and in order. `make test`
    hands the modules out to its workers one at a time in this order (pytest-xdist's loadfile): a long module
    handed out last would keep one worker busy while the other has nothing left to do."""
    slow = {_module(item) for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: _module(item) not in slow)


def _module(item: pytest.Item) -> str:
    return item.nodeid.partition("::")[0]


@pytest.fixture(autouse=True)
def _sigint_left_as_it_was(request: pytest.FixtureRequest) -> Iterator[None]:
    """A test that leaves Ctrl-C ignored in this process would pass that on to every later subprocess (an
    ignored signal stays ignored across exec), and their Ctrl-C tests would see runs that cannot be
    interrupted: put it back, and say which test did it."""
    before = signal.getsignal(signal.SIGINT), _os_ignores_sigint()
    yield
    after = signal.getsignal(signal.SIGINT), _os_ignores_sigint()
    if after != before:
        signal.signal(signal.SIGINT, before[0])  # also resets what the OS was told
        warnings.warn(
            f"{request.node.nodeid} left SIGINT's handler changed (python's handler, ignored by the "
            f"OS: {before!r} -> {after!r}); put back",
            stacklevel=1,
        )


def _os_ignores_sigint() -> bool:
    """Whether the process ignores SIGINT at the OS level (a library's sigaction that Python does not see)."""
    try:
        with open("/proc/self/status") as f:
            mask = next((int(line.split()[1], 16) for line in f if line.startswith("SigIgn:")), 0)
    except OSError:
        return False
    return bool(mask & (1 << (signal.SIGINT - 1)))
