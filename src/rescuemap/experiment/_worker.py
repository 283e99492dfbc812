"""What every worker of the engine does when it joins (:class:`WorkerSetup`, a Dask worker plugin).

Kept apart from :mod:`rescuemap.experiment.engine` because a worker plugin must subclass Dask's
``WorkerPlugin``, and importing ``distributed`` configures its logging: the engine imports this module only when
it starts, so that importing the experiment stays free of side effects.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from typing import Any

from distributed import WorkerPlugin

__all__ = ["PARENT_POLL_S", "WorkerSetup"]

#: How often a worker of a local cluster checks that the main process is still there, seconds.
PARENT_POLL_S = 0.5


class WorkerSetup(WorkerPlugin):
    """Match numba's threads to the worker's; on a worker of our own local cluster (``parent_pid`` is its
    parent), leave Ctrl-C to the main process and exit as soon as the main process is gone.

    Dask registers the plugin on every worker of the cluster, those that join later included (a worker that
    replaces one that died), and runs :meth:`setup` in each.
    """

    idempotent = True
    name = "rescuemap-worker-setup"

    def __init__(self, parent_pid: int | None) -> None:
        self.parent_pid = parent_pid

    def setup(self, worker: Any) -> None:
        import numba

        most: Any = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
        threads = max(1, min(int(worker.state.nthreads), int(most)))
        numba.set_num_threads(threads)
        if self.parent_pid is None or os.getppid() != self.parent_pid:
            return  # a worker of somebody else's cluster: its own signals and lifetime
        if threading.current_thread() is threading.main_thread():
            # Ctrl-C reaches the whole process group: the main process stops the cluster, the workers wait.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        threading.Thread(target=_exit_with, args=(self.parent_pid,), name="rescuemap-parent-watch", daemon=True).start()


def _exit_with(parent_pid: int) -> None:
    """Exit this process as soon as its parent is no longer ``parent_pid`` (the parent died: SIGKILL, SIGTERM);
    a worker left behind would hold a core and its memory until the machine restarts."""
    from rescuemap.atomic import abandon_temporaries

    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    abandon_temporaries()  # a task's save under way leaves no temporary file: the record is simply not there
    os._exit(1)
