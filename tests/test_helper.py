"""The helper process of ``python -m study run``: a task gives the same value in either
process, one the helper has not started is taken back and run here, and serial mode runs
everything here."""

from __future__ import annotations

import os
import time

from study.helper import SERIAL_ENV, Helper


def pid_and_square(x: int, pause: float = 0.0, here: bool = True) -> tuple[int, int, bool]:
    time.sleep(pause)
    return os.getpid(), x * x, here


def test_tasks_run_in_the_helper_or_are_taken_back():
    with Helper() as h:
        slow = h.submit(pid_and_square, 3, pause=1.5)
        queued = h.submit(pid_and_square, 4)
        time.sleep(0.5)   # the helper is busy with the first task
        (pid, sq, here), secs, where = queued.result()   # not started there: taken back
        assert (pid, sq, here, where) == (os.getpid(), 16, True, "main")
        (pid, sq, here), secs, where = slow.result()
        assert pid != os.getpid() and (sq, here, where) == (9, False, "helper") and secs >= 1.5
        assert slow.result()[2] == "helper"   # asked twice: the same answer, not a rerun


def test_serial_mode_runs_here(monkeypatch):
    monkeypatch.setenv(SERIAL_ENV, "1")
    with Helper() as h:
        (pid, sq, here), _, where = h.submit(pid_and_square, 5).result()
    assert (pid, sq, here, where) == (os.getpid(), 25, True, "main") and h.pool is None
    with Helper(enabled=False) as h:
        assert h.submit(pid_and_square, 2).result()[2] == "main"
