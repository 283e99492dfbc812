"""A Ctrl-C is never lost: one whose KeyboardInterrupt lands in a finalizer (swallowed as "Exception ignored") is
raised again at the loop's next check (``rescuemap live`` missed one that way and scanned on)."""

from __future__ import annotations

import gc
import os
import signal
import time

import pytest

from rescuemap.cli._common import CtrlC


class _SignalledWhileCollected:
    def __del__(self) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler runs here, inside the finalizer: its KeyboardInterrupt is swallowed


def _interrupt() -> None:
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(1.0)  # the handler runs here


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the swallowed one, on purpose
def test_a_ctrl_c_swallowed_by_a_finalizer_is_raised_at_the_next_check() -> None:
    ctrl_c = CtrlC()
    before = signal.getsignal(signal.SIGINT)
    with ctrl_c.watch():
        obj = _SignalledWhileCollected()
        del obj  # the interrupt is printed as ignored, not raised
        gc.collect()
        assert ctrl_c.requested
        with pytest.raises(KeyboardInterrupt):
            ctrl_c.check()
    assert signal.getsignal(signal.SIGINT) is before  # the handler put back


def test_ctrl_c_raises_at_once_and_check_passes_without_one() -> None:
    ctrl_c = CtrlC()
    with ctrl_c.watch():
        ctrl_c.check()
        with pytest.raises(KeyboardInterrupt):
            _interrupt()
    assert ctrl_c.requested
