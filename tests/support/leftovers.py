"""Kill tests of the long commands (issue 16): start a command in a session of its own, wait until it is at
work, signal its main process, and find what it left behind within a few seconds: processes (its children, Dask
workers, anything that inherited its environment, even in another session) and temporary files (the hidden
temporaries of rescuemap.atomic in the folders it writes, anything at all in the temporary folder it was given).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import psutil

from rescuemap.atomic import _ANY_TEMPORARY

#: The environment variable that marks every process of one kill test (inherited by whatever it starts).
MARK = "RESCUEMAP_KILL_TEST"
#: How long the processes and files of a killed command may take to go (the issue's bound).
WITHIN_S = 10.0
_MAIN = "import sys; from rescuemap.cli import main; sys.exit(main(sys.argv[1:]))"


def session(sid: int) -> list[psutil.Process]:
    """The live processes of session ``sid`` (zombies are dead: only their exit status is left to reap)."""
    return [p for p in _live() if _getsid(p.pid) == sid]


def dask_workers(sid: int) -> list[psutil.Process]:
    """The Dask worker processes of session ``sid`` (started by multiprocessing's spawn)."""
    out = []
    for p in session(sid):
        with contextlib.suppress(psutil.Error):
            if any("spawn_main" in part for part in p.cmdline()):
                out.append(p)
    return out


def _live() -> Iterator[psutil.Process]:
    for p in psutil.process_iter():
        with contextlib.suppress(psutil.Error):
            if p.status() != psutil.STATUS_ZOMBIE:
                yield p


def _getsid(pid: int) -> int | None:
    try:
        return os.getsid(pid)
    except OSError:
        return None


def open_under(pid: int, folder: Path, min_bytes: int = 0) -> bool:
    """Whether process ``pid`` holds open a file under ``folder`` (named or not) of at least ``min_bytes``."""
    with contextlib.suppress(OSError):
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            with contextlib.suppress(OSError):
                if os.readlink(fd).startswith(f"{folder}{os.sep}") and fd.stat().st_size >= min_bytes:
                    return True
    return False


@dataclass
class Command:
    """A rescuemap command running in a session of its own (its pid is the session's id), marked by
    :data:`MARK`, with ``tmpdir`` as its temporary folder and ``watched`` the folders whose temporaries count."""

    proc: subprocess.Popen[bytes]
    mark: str
    tmpdir: Path
    watched: list[Path]
    #: The processes of the command seen at work (the main one excluded), recorded by :meth:`wait_until`.
    seen: list[psutil.Process] = field(default_factory=list)
    #: Whether :meth:`wait_until` stopped the main process (SIGSTOP) where it was seen at work.
    frozen: bool = False

    def processes(self) -> list[psutil.Process]:
        """Every live process of the command: its session, and any process elsewhere carrying its mark."""
        out = {p.pid: p for p in session(self.proc.pid)}
        for p in _live():
            if p.pid not in out:
                with contextlib.suppress(psutil.Error):
                    if p.environ().get(MARK) == self.mark:
                        out[p.pid] = p
        return list(out.values())

    def temporaries(self) -> list[Path]:
        """The hidden temporaries of rescuemap.atomic under the watched folders, and whatever is in ``tmpdir``."""
        found = list(self.tmpdir.rglob("*"))
        for folder in self.watched:
            found += [p for p in folder.rglob("*") if p.is_file() and _ANY_TEMPORARY.fullmatch(p.name)]
        return found

    def wait_until(self, at_work: Callable[[], bool], timeout_s: float = 180.0, freeze: bool = False) -> None:
        """Wait until ``at_work()`` holds, while the command runs; fails if it ends first or takes too long.
        ``freeze``: stop the main process right there (SIGSTOP; :meth:`kill` lets it go on with its signal), for a
        moment of work shorter than the look for its processes takes on a loaded machine (a save that ended
        before the kill landed, seen with two test workers busy)."""
        deadline = time.monotonic() + timeout_s
        while not at_work():
            code = self.proc.poll()
            assert code is None, f"the command ended ({code}) before it could be killed"
            assert time.monotonic() < deadline, f"the command was not at work within {timeout_s} s"
            time.sleep(0.02)
        if freeze:
            os.kill(self.proc.pid, signal.SIGSTOP)
            self.frozen = True
            assert at_work(), "the command went past the moment of work before it could be stopped"
        self.seen = [p for p in self.processes() if p.pid != self.proc.pid]

    def kill(self, sig: signal.Signals) -> tuple[list[str], list[Path]]:
        """Send ``sig`` to the main process only, then give the rest up to :data:`WITHIN_S` seconds to go;
        returns what is left then: the command lines of the processes, and the temporary files."""
        os.kill(self.proc.pid, sig)
        if self.frozen:  # a stopped process dies of SIGKILL at once, and handles SIGTERM once it goes on
            os.kill(self.proc.pid, signal.SIGCONT)
        self.proc.wait(timeout=WITHIN_S)
        deadline = time.monotonic() + WITHIN_S
        while (self.processes() or self.temporaries()) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = []
        for p in self.processes():
            with contextlib.suppress(psutil.Error):
                left.append(" ".join(p.cmdline()))
        return left, self.temporaries()

    def stop(self) -> None:
        """Kill whatever is left of the command (so that a failed test leaves nothing to the next)."""
        for p in [*self.processes(), *self.seen]:
            with contextlib.suppress(psutil.Error):
                p.kill()
        with contextlib.suppress(ProcessLookupError):
            self.proc.kill()
        self.proc.wait()


@contextlib.contextmanager
def command(args: Sequence[str], tmp_path: Path, watched: Sequence[Path] = ()) -> Iterator[Command]:
    """Start ``rescuemap ARGS`` in a new session, its temporary folder ``tmp_path/tmp`` (``TMPDIR``), its output
    quiet; the command is killed, whatever is left of it, when the block ends."""
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    mark = uuid.uuid4().hex
    env = os.environ | {MARK: mark, "TMPDIR": str(tmpdir), "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-c", _MAIN, *args], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    cmd = Command(proc, mark, tmpdir, [Path(w) for w in watched])
    try:
        yield cmd
    finally:
        cmd.stop()


def assert_nothing_left(cmd: Command, sig: signal.Signals) -> None:
    """Kill ``cmd``'s main process with ``sig`` and check that no process and no temporary file of it is left
    within :data:`WITHIN_S` seconds."""
    procs, files = cmd.kill(sig)
    assert not procs, f"left running {WITHIN_S:g} s after {sig.name}: {procs}"
    assert not files, f"left {WITHIN_S:g} s after {sig.name}: {files}"
