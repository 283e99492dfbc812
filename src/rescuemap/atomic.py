"""Atomic file writing, and the one policy for command outputs.

A file is written to a temporary file in the same folder, flushed to disk, then renamed over the target (and
the folder flushed too). A reader therefore sees the old file or the new one, never half of one, and an
interrupted write leaves the target untouched. The temporary file is private (0600, set on it whatever the
umask), and so is the file it becomes: replacing a 0644 file leaves a 0600 one.

**Nothing left by a kill.** On Linux the temporary file has no name while it is written (``O_TMPFILE``): a
process killed mid-write (SIGKILL included) leaves nothing, since the kernel frees a file without a name when
its last descriptor closes. It is given a hidden name ``.<name>.XXXXXXXX.tmp`` only for the instant before the
rename (a hard link from ``/proc/self/fd``, as ``linkat(2)`` documents). Where the OS refuses an unnamed file (a
file system without it: ``EOPNOTSUPP``; an older kernel: ``EISDIR``, ``EINVAL``; no ``/proc``), and for a writer
that insists on an extension (``suffix``: ``np.savez`` appends ``.npz`` to a name without one), the temporary
file is made by ``mkstemp`` under that hidden name from the start. While it is written it holds an exclusive
``flock``; a hidden temporary left by a writer that was killed holds none, and the next save of that file
removes it (a save still under way elsewhere keeps its lock and its file), as does :func:`remove_temporaries`
for a whole folder. :func:`write_text_once` publishes with a hard link instead of a rename, so that of several
writers of one file (a task run again after its worker died) the first wins and the file never changes after it
appeared.

An OS error while writing (a full disk, a folder that refuses) is raised as an ``OSError`` naming the target,
not the temporary name. :func:`check_output` is what a command calls before its work: an existing output is
refused unless it is to be replaced, a folder where a file is wanted (or the reverse) is refused, and the folder
that will hold the output must accept a new file.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import secrets
import string
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from rescuemap.errors import ConfigError

__all__ = ["abandon_temporaries", "atomic_path", "check_output", "remove_stale_temporaries", "remove_temporaries",
           "write_atomic", "write_bytes_atomic", "write_text_atomic", "write_text_once"]  # fmt: skip

# The named temporary files this process is writing now, so that a process that must end at once (a worker
# whose main process is gone exits without unwinding its threads) can remove them first: see abandon_temporaries.
_in_progress: set[str] = set()
_in_progress_lock = threading.Lock()

#: Where the kernel names an open descriptor of this process: the one name an unnamed file has.
_FD_PATH = "/proc/self/fd/{}"
#: What an ``O_TMPFILE`` open fails with where the file system or the kernel has no unnamed files (open(2)).
_NO_UNNAMED = frozenset({errno.EOPNOTSUPP, errno.EISDIR, errno.EINVAL})
#: The characters of mkstemp's random part, which the hidden names of unnamed files use too.
_NAME_CHARS = string.ascii_lowercase + string.digits + "_"


def abandon_temporaries() -> int:
    """Remove the named temporary files of every save this process has under way (their targets are left as
    they were); returns how many. For a process about to end without unwinding (``os._exit``): nothing it was
    writing is left behind (an unnamed temporary file needs nothing: it ends with the process)."""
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


def _open_unnamed(folder: Path) -> int | None:
    """A new private file without a name in ``folder``, open for writing; None where the OS has none (then a
    named temporary file must do). Other OS errors (no permission, a full disk) are raised."""
    flag = getattr(os, "O_TMPFILE", None)
    if flag is None:
        return None
    try:
        fd = os.open(folder, flag | os.O_WRONLY | os.O_CLOEXEC, 0o600)
    except OSError as err:
        if err.errno in _NO_UNNAMED:
            return None
        raise
    if not os.path.exists(_FD_PATH.format(fd)):  # without /proc it could never be given a name
        os.close(fd)
        return None
    return fd


def _open_temporary(folder: Path, prefix: str, suffix: str, *, named: bool) -> tuple[int, str | None]:
    """A new private (0600) temporary file in ``folder``: ``(descriptor, None)`` for an unnamed one (unless
    ``named`` asks for a name), else ``(descriptor, its mkstemp name)``."""
    fd = None if named else _open_unnamed(folder)
    name = None
    if fd is None:
        fd, name = tempfile.mkstemp(dir=folder, prefix=prefix, suffix=suffix)
    try:
        os.fchmod(fd, 0o600)  # umask removes bits from the mode asked; this makes 0600 whatever it is
    except BaseException:
        os.close(fd)
        if name is not None:
            os.unlink(name)
        raise
    return fd, name


def _link_unnamed(fd: int, dest: Path) -> None:
    """Give the unnamed file ``fd`` the name ``dest`` (:class:`FileExistsError` if it is taken)."""
    folder = os.open(dest.parent, os.O_RDONLY | os.O_DIRECTORY)
    try:  # given a folder descriptor, os.link calls linkat(AT_SYMLINK_FOLLOW): the file, not the /proc link
        os.link(_FD_PATH.format(fd), dest.name, dst_dir_fd=folder)
    finally:
        os.close(folder)


def _link_hidden(fd: int, target: Path, suffix: str) -> str:
    """Give the unnamed file ``fd`` a hidden name beside ``target``, registered as under way; returns it."""
    for _ in range(100):
        hidden = target.parent / f".{target.name}.{''.join(secrets.choice(_NAME_CHARS) for _ in range(8))}.tmp{suffix}"
        with _in_progress_lock:
            _in_progress.add(str(hidden))
        try:
            _link_unnamed(fd, hidden)
            return str(hidden)
        except FileExistsError:
            with _in_progress_lock:
                _in_progress.discard(str(hidden))
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(target.parent))


def _sync_folder(folder: Path) -> None:
    """Flush ``folder``'s entries to disk, so that a rename survives a power cut."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    except OSError as err:
        if err.errno != errno.EINVAL:  # a file system that cannot flush a folder: nothing more to do
            raise
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``, on error removed.

    The path names an unnamed file where the OS has them (``/proc/self/fd/N``: open it, write it, do not
    rename or remove it), so that a kill leaves nothing. ``suffix`` is kept on the temporary name for writers
    that insist on an extension (``np.savez``): such a temporary has a name (hidden) from the start, as it has
    where the OS has no unnamed files. An ``OSError`` raised while the file is made, written or renamed names
    ``path``.
    """
    with _published(Path(path), suffix, once=False) as tmp:
        yield tmp


@contextlib.contextmanager
def _published(target: Path, suffix: str, *, once: bool) -> Iterator[Path]:
    """A locked private temporary file beside ``target``, published when the block ends normally: renamed over
    ``target``, or with ``once`` hard-linked to it (:class:`FileExistsError` if ``target`` exists); in every
    other case removed, or (unnamed) dropped with its descriptor."""
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(target)
        fd, name = _open_temporary(target.parent, f".{target.name}.", f".tmp{suffix}", named=bool(suffix))
    except OSError as err:
        raise OSError(err.errno, f"cannot write {target}: {err.strerror}") from err
    registered = [] if name is None else [name]  # the names this save gave its file, for abandon_temporaries
    with _in_progress_lock:
        _in_progress.update(registered)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            yield Path(name or _FD_PATH.format(fd))
            os.fsync(fd)  # the file's data, whichever descriptor wrote it
            if once and name is None:
                _link_unnamed(fd, target)
            elif once and name is not None:
                os.link(name, target)
            else:
                if name is None:
                    name = _link_hidden(fd, target, suffix)
                    registered.append(name)
                os.replace(name, target)
                name = None  # it is the target now
            _sync_folder(target.parent)
        except FileExistsError:
            raise
        except OSError as err:  # said of the target: the temporary name means nothing to the user
            raise OSError(err.errno, f"cannot write {target}: {err.strerror or err}") from err
    finally:
        try:
            if name is not None:  # not published, or published (once) by another link: its name goes
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(name)
        finally:
            with _in_progress_lock:
                _in_progress.difference_update(registered)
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
        fd, probe = _open_temporary(parent, ".rescuemap-probe.", ".tmp", named=False)
        os.close(fd)
        if probe is not None:
            os.unlink(probe)
    except OSError as err:
        raise ConfigError(f"{option} {target}: cannot write in {parent} ({err.strerror})") from err
    return target
