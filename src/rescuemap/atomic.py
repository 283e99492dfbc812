"""Atomic file writing, and the one policy for command outputs.

A file is written to a temporary file in the same folder, flushed to disk, then renamed over the target. A reader
therefore sees the old file or the new one, never half of one, and an interrupted write leaves the target
untouched. The temporary file comes from ``mkstemp``: it, and so the file it becomes, is private (0600) whatever
the umask, and replacing a 0644 file leaves a 0600 one. While it is written it holds an exclusive ``flock``;
a hidden ``.<name>.XXXXXXXX.tmp`` left by a writer that was killed holds none, and the next save of that file
removes it (a save still under way elsewhere keeps its lock and its file), as does
:func:`remove_temporaries` for a whole folder. :func:`write_text_once` publishes with a hard link instead of a
rename, so that of several writers of one file (a task run again after its worker died) the first wins and the
file never changes after it appeared.

An OS error while writing (a full disk, a folder that refuses) is raised as an ``OSError`` naming the target,
not the temporary name. :func:`check_output` is what a command calls before its work: an existing output is
refused unless it is to be replaced, a folder where a file is wanted (or the reverse) is refused, and the folder
that will hold the output must accept a new file.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from rescuemap.errors import ConfigError

__all__ = ["abandon_temporaries", "atomic_path", "check_output", "remove_stale_temporaries", "remove_temporaries",
           "write_atomic", "write_bytes_atomic", "write_text_atomic", "write_text_once"]  # fmt: skip

# The temporary files this process is writing now, so that a process that must end at once (a worker whose
# main process is gone exits without unwinding its threads) can remove them first: see abandon_temporaries.
_in_progress: set[str] = set()
_in_progress_lock = threading.Lock()


def abandon_temporaries() -> int:
    """Remove the temporary files of every save this process has under way (their targets are left as they
    were); returns how many. For a process about to end without unwinding (``os._exit``): nothing it was
    writing is left behind."""
    with _in_progress_lock:
        paths = list(_in_progress)
        _in_progress.clear()
    removed = 0
    for path in paths:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
            removed += 1
    return removed


def _stale_pattern(target: Path) -> re.Pattern[str]:
    # mkstemp's random part is 8 characters of [a-z0-9_]; anchoring on it keeps "a" from matching ".a.b.x.tmp".
    return re.compile(rf"\.{re.escape(target.name)}\.[a-z0-9_]{{8}}\.tmp.*")


def _remove_unlocked(path: str) -> bool:
    """Remove the temporary file ``path`` unless a live writer holds its lock; returns whether it went."""
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # fails while a live writer holds it
            os.unlink(path)
            return True
        finally:
            os.close(fd)
    return False


def remove_stale_temporaries(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files of earlier saves of ``path`` whose writer is gone (no lock held on them);
    returns those removed."""
    target = Path(path)
    pattern = _stale_pattern(target)
    try:
        entries = list(os.scandir(target.parent))
    except OSError:
        return []
    return [
        Path(e.path)
        for e in entries
        if e.is_file(follow_symlinks=False) and pattern.fullmatch(e.name) and _remove_unlocked(e.path)
    ]


#: Any temporary file of :func:`atomic_path`: ``.<target name>.<8 random characters>.tmp<suffix>``.
_ANY_TEMPORARY = re.compile(r"\..+\.[a-z0-9_]{8}\.tmp.*")


def remove_temporaries(folder: str | os.PathLike[str]) -> int:
    """Remove, anywhere under ``folder``, the temporary files whose writer is gone (killed mid-write: a worker
    of a stopped engine); returns how many. Safe while others write there: a live writer's file is locked."""
    removed = 0
    for dirpath, _, names in os.walk(folder):
        for name in names:
            if _ANY_TEMPORARY.fullmatch(name) and _remove_unlocked(os.path.join(dirpath, name)):
                removed += 1
    return removed


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``, on error removed.

    ``suffix`` is kept on the temporary name for writers that insist on an extension (``np.savez``, PNG).
    An ``OSError`` raised while the file is made, written or renamed names ``path``.
    """
    with _published(Path(path), suffix, once=False) as tmp:
        yield tmp


@contextlib.contextmanager
def _published(target: Path, suffix: str, *, once: bool) -> Iterator[Path]:
    """A locked private temporary file beside ``target``, published when the block ends normally: renamed over
    ``target``, or with ``once`` hard-linked to it (:class:`FileExistsError` if ``target`` exists); removed
    in every case but the rename."""
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(target)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=f".tmp{suffix}")
    except OSError as err:
        raise OSError(err.errno, f"cannot write {target}: {err.strerror}") from err
    with _in_progress_lock:
        _in_progress.add(tmp)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            yield Path(tmp)
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
            if once:
                os.link(tmp, target)
                os.unlink(tmp)
            else:
                os.replace(tmp, target)
        except FileExistsError:
            raise
        except OSError as err:  # said of the target: the temporary name means nothing to the user
            raise OSError(err.errno, f"cannot write {target}: {err.strerror or err}") from err
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    finally:
        with _in_progress_lock:
            _in_progress.discard(tmp)
        os.close(fd)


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

    The file is published with a hard link, which fails if the target exists, so that of two writers racing for
    one file exactly one succeeds and the file never changes after it appeared (a file system without hard links
    raises the ``OSError`` naming ``path``).
    """
    target = Path(path)
    if target.exists():
        return False
    try:
        with _published(target, "", once=True) as tmp:
            tmp.write_bytes(text.encode("utf-8"))
    except FileExistsError:
        return False
    return True


def check_output(path: str | os.PathLike[str], *, force: bool, folder: bool = False, option: str = "--out") -> Path:
    """Check, before any work, that ``path`` can be written as a file (or, with ``folder``, a folder such as a
    ROS 2 bag); returns it.

    Raises:
        ConfigError: ``path`` exists and ``force`` is false; it is a folder where a file is wanted or a file
            where a folder is, or a device, socket or pipe; a parent of it is a file; or the folder that would
            hold it refuses a new file (read-only, no permission), the message naming ``option``, the path and
            the reason.
    """
    target = Path(path)
    if target.is_dir() and not folder:
        raise ConfigError(f"{option} {target} is a folder; give the name of a file")
    if target.exists() and folder and not target.is_dir():
        raise ConfigError(f"{option} {target} is a file; give the name of a folder")
    if target.exists() and not folder and not target.is_file():
        # A device, a socket or a pipe: renaming over it would replace it (/dev/full, as root), not write to it.
        raise ConfigError(f"{option} {target} is not a regular file")
    if target.exists() and not force:
        raise ConfigError(f"{option} {target} exists already (give --force to replace it)")
    parent = target.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{option} {target}: {parent} is a file, not a folder")
    try:  # the surest test of a folder's permissions (and of a read-only file system) is to try it
        fd, probe = tempfile.mkstemp(dir=parent, prefix=".rescuemap-probe.", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ConfigError(f"{option} {target}: cannot write in {parent} ({err.strerror})") from err
    return target
