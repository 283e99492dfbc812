"""Atomic file writing: a temporary file in the same folder, flushed to disk, then renamed over the target.

A reader therefore sees the old file or the new one, never half of one, and an interrupted write leaves the
target untouched. :func:`write_text_once` publishes with a hard link instead, so that of several writers of
the same file (a task run again after its worker died) the first wins and the file never changes after. A
writer killed outright (SIGKILL) leaves its temporary file behind: :func:`remove_temporaries` clears a folder of
them once no writer is left.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

__all__ = [
    "atomic_path",
    "remove_temporaries",
    "write_atomic",
    "write_bytes_atomic",
    "write_text_atomic",
    "write_text_once",
]


#: How the temporary files are named: ``.<target name>.<random>.tmp<suffix>``, beside the target.
_TEMPORARY = ".*.tmp*"


def _temporary(target: Path, suffix: str = "") -> Path:
    """A new empty temporary file beside ``target`` (its folder created if need be)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=f".tmp{suffix}")
    os.close(fd)
    return Path(tmp)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``, on error removed.

    ``suffix`` is kept on the temporary name for writers that insist on an extension (``np.savez``, PNG).
    """
    target = Path(path)
    tmp = _temporary(target, suffix)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_atomic(path: str | os.PathLike[str], writer: Callable[[IO[bytes]], None]) -> None:
    """Call ``writer(file)`` on a temporary binary file, then rename it to ``path``."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        writer(f)


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""

    def writer(f: IO[bytes]) -> None:
        f.write(data)

    write_atomic(path, writer)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_text_once(path: str | os.PathLike[str], text: str) -> bool:
    """Write UTF-8 ``text`` to ``path`` atomically unless ``path`` exists; returns whether this call wrote it.

    The file is published with a hard link, which fails if the target exists, so that of two writers racing
    for one file exactly one succeeds and the file never changes after it appeared. On a file system without
    hard links it falls back to a rename after checking that the target is missing (then two racing writers
    both succeed, the second replacing the first: only the same content should be written twice).
    """
    target = Path(path)
    tmp = _temporary(target)
    try:
        with open(tmp, "wb") as f:
            f.write(text.encode("utf-8"))
            f.flush()
            os.fsync(f.fileno())
        try:
            os.link(tmp, target)
        except FileExistsError:
            return False
        except OSError:  # no hard links here (some network and FUSE file systems)
            if target.exists():
                return False
            os.replace(tmp, target)
        return True
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def remove_temporaries(folder: str | os.PathLike[str]) -> int:
    """Remove the temporary files that writers killed mid-write left under ``folder``; returns how many.

    Only safe once no writer is at work there (the temporary file of a write under way would go too).
    """
    removed = 0
    for tmp in Path(folder).rglob(_TEMPORARY):
        if tmp.is_file():
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
                removed += 1
    return removed
