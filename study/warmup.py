"""Compile the numba kernel ahead of the stage that needs it, in another process.

``python -m study run`` times the real-arm sweeps, whose first row is the compiled
``kernel-lm`` (:data:`methods.solve.DEFAULT_METHOD`).  On a fresh checkout its first call
compiles the kernel (tens of seconds on 2 cores) and caches the machine code beside the
sources.  :func:`start` launches ``python -m study.warmup`` at the beginning of the run, so the
compile overlaps the paper, calibration and suite stages on the other core; :meth:`Warmup.wait`
before the sweeps waits for it (the sweeps then load the cache).  Nothing is timed inside the
compile: the sweeps' clocks start after it.  Where numba is missing the kernel methods are
unavailable, and there is nothing to compile.
"""

from __future__ import annotations

import subprocess
import sys
import time


class Warmup:
    """A running (or finished) compile process; ``wait`` returns its wall time [s]."""

    def __init__(self, proc: subprocess.Popen | None, t0: float):
        self.proc, self.t0, self.secs = proc, t0, 0.0

    def wait(self, timeout: float = 900.0) -> float:
        """Wait for the compile to end (at most ``timeout`` s; then it is ended and the stage
        compiles, or loads, on its own).  Returns the seconds since it started."""
        if self.proc is None:
            return 0.0
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.secs, self.proc = time.perf_counter() - self.t0, None
        return self.secs


def needed(specs: list[str]) -> bool:
    """Whether any of the method specs is an available compiled kernel method."""
    import methods

    names = {s.partition(":")[0].strip() for s in specs}
    return any(n.startswith("kernel-") and n in methods.available() for n in names)


def start(specs: list[str]) -> Warmup:
    """Start compiling in a child process when ``specs`` name a kernel method."""
    t0 = time.perf_counter()
    if not needed(specs):
        return Warmup(None, t0)
    proc = subprocess.Popen([sys.executable, "-m", "study.warmup"], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL)
    return Warmup(proc, t0)


def compile_kernel() -> None:
    """One solve through each compiled entry point: :func:`methods.solve`'s fast path and the
    registered method's call (each compiles, or loads from the cache, once per process)."""
    import methods
    import models
    from methods.solve import DEFAULT_METHOD

    from .sweep import MethodSpec

    arm = models.load_arm("panda")
    q = 0.5 * (arm.lower + arm.upper)
    target = arm.fk(q + 0.1)
    methods.solve(arm, target, q0=q)
    problem = methods.Problem(q, target, tol=1e-4, max_iter=30, enforce_limits=True)
    MethodSpec.parse(DEFAULT_METHOD).make().solve(problem, methods.make_system(arm, "known"))


def main() -> int:
    t = time.perf_counter()
    compile_kernel()
    print(f"[kernel compile] ready in {time.perf_counter() - t:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
