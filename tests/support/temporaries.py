"""The two ways rescuemap.atomic makes a temporary file, for tests of both: unnamed (``O_TMPFILE``, where the OS
has it) and named by ``mkstemp`` (where it refuses, forced here the ways an OS refuses)."""

from __future__ import annotations

import errno
import os
from typing import Any

import pytest

from rescuemap import atomic

#: How a test gets its temporaries: unnamed, or named because the OS refused an unnamed file (the errors of
#: open(2) for a file system without O_TMPFILE, a kernel older than 3.11) or has no /proc to name it by.
MODES = ("unnamed", "EOPNOTSUPP", "EISDIR", "EINVAL", "no /proc")

#: What a child process runs first to have named temporaries (no /proc, as far as rescuemap.atomic knows).
CHILD_WITHOUT_PROC = "import rescuemap.atomic; rescuemap.atomic._FD_PATH = '/nonexistent/fd/{}'\n"


def use_temporaries(monkeypatch: pytest.MonkeyPatch, mode: str) -> bool:
    """Make rescuemap.atomic use ``mode`` (one of :data:`MODES`) for the rest of the test; returns whether its
    temporaries are unnamed."""
    if mode == "unnamed":
        assert hasattr(os, "O_TMPFILE"), "this test needs Linux"
        return True
    if mode == "no /proc":
        monkeypatch.setattr(atomic, "_FD_PATH", "/nonexistent/fd/{}")
        return False
    code = getattr(errno, mode)
    real_open = os.open

    def refusing(path: Any, flags: int, *args: Any, **kw: Any) -> int:
        if flags & os.O_TMPFILE == os.O_TMPFILE:
            raise OSError(code, os.strerror(code), str(path))
        return real_open(path, flags, *args, **kw)

    monkeypatch.setattr(os, "open", refusing)
    return False
