"""Compile the numba kernel before the stage that times it.

``python -m study run`` times the real-arm sweeps, whose first row is the compiled
``kernel-lm`` (:data:`methods.solve.DEFAULT_METHOD`).  On a fresh checkout its first call
compiles the kernel (tens of seconds on 2 cores) and caches the machine code beside the
sources.  The run queues :func:`compile_task` first in its helper process
(:mod:`study.helper`), so the compile overlaps the paper and comparison stages; the sweeps
then load the cache.  Nothing is timed inside the compile: the sweeps' clocks start after it.
Where numba is missing the kernel methods are unavailable, and there is nothing to compile.
"""

from __future__ import annotations

import sys
import time


def needed(specs: list[str]) -> bool:
    """Whether any of the method specs is an available compiled kernel method."""
    import methods

    names = {s.partition(":")[0].strip() for s in specs}
    return any(n.startswith("kernel-") and n in methods.available() for n in names)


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


def compile_task(progress: bool = False, here: bool = True) -> None:
    """:func:`compile_kernel` as a task of :mod:`study.helper` (one line on stderr when done)."""
    t = time.perf_counter()
    compile_kernel()
    if progress:
        print(f"[kernel compile] ready in {time.perf_counter() - t:.1f} s"
              + ("" if here else " (helper process)"), file=sys.stderr, flush=True)


def main() -> int:
    compile_task(progress=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
