"""A second process for the stages of ``python -m study run`` that time nothing.

The machine the study is made for has 2 cores; the run's stages are serial Python.  The helper
is one worker process (``spawn``: a fresh interpreter, nothing inherited but the environment
and stderr) that takes queued tasks in order -- compile the numba kernel, the calibration
sweeps, the robustness section -- while this process runs the paper, comparison and suite
stages.  When this process needs a task's result, :meth:`Task.result` takes the task back and
runs it here if the helper has not started it yet (so a slow helper never makes the run
slower than a serial one), else waits for it.  Every number is the same whichever process
computes it (the same code, seeds and inputs).  The real-arm sweeps, which time solves, run
after every task has ended, with the helper idle.

``enabled=False`` (or ``IKREFORM_SERIAL=1`` in the environment) runs every task in this
process when its result is asked for: the serial run of before.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, Callable

SERIAL_ENV = "IKREFORM_SERIAL"


def _die_with_parent() -> None:
    """In the helper: end when the main process ends (Linux ``PR_SET_PDEATHSIG``), so a run
    killed mid-way leaves no compile or sweep running; elsewhere nothing (the helper then ends
    when it next talks to the gone parent)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _timed(fn: Callable[..., Any], args: tuple, kwargs: dict) -> tuple[Any, float]:
    t = time.perf_counter()
    value = fn(*args, **kwargs)
    return value, time.perf_counter() - t


class Task:
    """One queued call; :meth:`result` returns (value, seconds it took, "helper" or "main")."""

    def __init__(self, fn: Callable[..., Any], args: tuple, kwargs: dict,
                 helper: "Helper | None"):
        self.fn, self.args, self.kwargs, self.helper = fn, args, kwargs, helper
        self.future: Future | None = None     # set when handed to the helper process
        self._done: tuple[Any, float, str] | None = None

    def result(self) -> tuple[Any, float, str]:
        if self._done is None:
            if self.helper is None or self.helper.take_back(self):   # not started there
                value, secs = _timed(self.fn, self.args, {**self.kwargs, "here": True})
                self._done = (value, secs, "main")
            else:
                value, secs = self.future.result()   # type: ignore[union-attr]
                self._done = (value, secs, "helper")
        return self._done


class Helper:
    """The helper process (created at the first :meth:`submit`); a context manager that ends
    it at exit (tasks never started are dropped).  It is handed one task at a time (the next
    when the last has ended), so a queued task can always be taken back."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled and os.environ.get(SERIAL_ENV, "") in ("", "0")
        self.pool: ProcessPoolExecutor | None = None
        self.pending: list[Task] = []
        self.running: Task | None = None
        self.lock = threading.RLock()   # a done callback may run inside _next

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Task:
        """Queue ``fn(*args, here=..., **kwargs)`` (a module-level function: it is sent by
        name); ``here`` tells it which process runs it (e.g. to print progress as lines)."""
        if not self.enabled:
            return Task(fn, args, kwargs, None)
        task = Task(fn, args, kwargs, self)
        with self.lock:
            if self.pool is None:
                self.pool = ProcessPoolExecutor(max_workers=1,
                                                mp_context=multiprocessing.get_context("spawn"),
                                                initializer=_die_with_parent)
            self.pending.append(task)
            self._next()
        return task

    def _next(self) -> None:
        """Hand the next pending task to the helper if it is idle (called under the lock)."""
        if self.running is not None or not self.pending or self.pool is None:
            return
        task = self.running = self.pending.pop(0)
        task.future = self.pool.submit(_timed, task.fn, task.args, {**task.kwargs, "here": False})
        task.future.add_done_callback(self._ended)

    def _ended(self, _future: Future) -> None:
        with self.lock:
            self.running = None
            self._next()

    def take_back(self, task: Task) -> bool:
        """True (and the task is removed from the queue) when the helper has not got it."""
        with self.lock:
            if task in self.pending:
                self.pending.remove(task)
                return True
            return False

    def close(self) -> None:
        with self.lock:
            self.pending.clear()
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None

    def __enter__(self) -> "Helper":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
