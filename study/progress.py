"""A one-line progress report on stderr for the stages of ``python -m study run``.

``[calibration] 120/1004 solves, 3.1 s, ETA 23 s`` is rewritten in place (at most 5 times a
second) on a terminal; when stderr is not a terminal (a log file, a test) the start and the end
of each stage are written, one line each, and in between one count line every
:data:`LOG_EVERY_S` seconds, so logs stay short.  The ETA assumes the remaining units take as
long as the done ones did on average: (elapsed / done) * (total - done).
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

#: seconds between two count lines in a log (stderr not a terminal)
LOG_EVERY_S = 10.0


class Progress:
    """Counts ``total`` units of work of one stage; :meth:`step` after each, :meth:`close`
    at the end.  ``enabled=False`` writes nothing."""

    def __init__(self, stage: str, total: int, unit: str = "solves", enabled: bool = True,
                 stream: TextIO | None = None, live: bool | None = None):
        """``live``: rewrite one line in place (default: when the stream is a terminal);
        False writes lines, as into a log (a second process sharing the terminal)."""
        self.stage, self.total, self.unit, self.enabled = stage, max(int(total), 1), unit, enabled
        self.stream = stream if stream is not None else sys.stderr
        tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.live = enabled and tty and live is not False
        self.n, self.t0, self.last = 0, time.perf_counter(), 0.0
        if enabled and not self.live:
            self.stream.write(f"[{stage}] {self.total} {unit} ...\n")
            self.stream.flush()

    def line(self, now: float) -> str:
        """``[stage] n/total unit, elapsed s, ETA s`` (no ETA before the first unit)."""
        secs = now - self.t0
        text = f"[{self.stage}] {self.n}/{self.total} {self.unit}, {secs:.1f} s"
        if 0 < self.n < self.total:
            text += f", ETA {secs / self.n * (self.total - self.n):.0f} s"
        return text

    def step(self, k: int = 1) -> None:
        self.n += k
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.live and (now - self.last > 0.2 or self.n >= self.total):
            self.last = now
            self.stream.write("\r" + self.line(now) + "\033[K")
            self.stream.flush()
        elif not self.live and now - max(self.last, self.t0) >= LOG_EVERY_S and self.n < self.total:
            self.last = now
            self.stream.write(self.line(now) + "\n")
            self.stream.flush()

    def close(self) -> None:
        if not self.enabled:
            return
        secs = time.perf_counter() - self.t0
        end = "\n" if self.live else ""
        self.stream.write(f"{end}[{self.stage}] done: {self.n} {self.unit} in {secs:.1f} s\n")
        self.stream.flush()


class NoProgress(Progress):
    """A progress that writes nothing (the default of library calls)."""

    def __init__(self) -> None:
        super().__init__("", 1, enabled=False)
