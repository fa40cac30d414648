"""Compiled kernels: the whole solve in one numba call, generated from an arm's Pinocchio model.

:mod:`.chain` reads the arm's chain (joint placements, types, axes, mimic multipliers and
offsets, the end frame's placement) into flat arrays; :mod:`._jit` holds the compiled forward
kinematics, frame Jacobian, SO(3) log, step and whole solve (iterations, clipping, seeded
restarts, stop test, no-progress restart), one code for every arm; :mod:`.methods` registers
``kernel-lm`` and ``kernel-newton`` on it; :mod:`.cache` chooses where numba caches the machine
code and says on stderr when it compiles; :mod:`.specialize` compiles the forward kinematics of
one chain (its constants in the code, the same numbers) for the batch loop of
:func:`methods.solve_many`.

Technology: numba (``njit(cache=True)``).  Measured side by side with raw ``ik_LM`` on the same
targets, a whole-solve numba kernel took 0.10-0.16x ik_LM's median time in prototypes written
before it (outside the project), CasADi-generated C called once per solve 0.18-0.21x, a tight
Python loop 0.70-0.88x; this kernel's bare call measures 0.12-0.19x on a loaded 2-core machine
(``python -m study bench``, row ``/bare``).  numba is the fastest, needs no C compiler at run
time, compiles once and caches the machine code next to the sources (``__pycache__``; where
that cannot be written, a user cache directory, then a temporary one: :mod:`.cache`), so
later processes load it (0.4-0.8 s under load 8-9, imports aside) instead of compiling.  The
first use compiles one entry point, :func:`._jit.run` (forward kinematics and error inlined
at one call site each, the solve written out in it): 10.7-15.5 s against 50.5 s before (two
entry points, the solve inlined twice) on the 2-core machine at load average 2.3-2.7, and 31
s against 131 s at load 9, numba's cache disabled (a fresh ``NUMBA_CACHE_DIR``).  A line on
stderr says when it compiles and one when it is done.

Threads and Ctrl-C.  A compiled solve writes only its own output buffer (the target is packed
into it and the seed is an argument), so any number of threads may solve at once, on one arm
or several, and each result is that of the same call made serially (tested: 4 threads, every
input form of :func:`methods.solve`, bit for bit).  The compiled call holds the GIL (the
calls are microseconds: threads give no parallel speed-up).  Every solve runs in slices of
at most ``SLICE_MAX`` evaluations, returning to Python between them, which handles a pending
signal there: Ctrl-C raises KeyboardInterrupt within a slice (milliseconds), whatever
``restarts`` (capped at ``MAX_RESTARTS`` = 10^9, ``max_iter`` at 10^9, the no-progress window
at 10^4: a named error beyond them).

What made the call fast (each measured on ur5 position targets, a few us per call): the
helpers inlined into the solve (``inline="always"``: no reference counting of ~30 array
arguments per iteration; -1.3 us per call, -0.14 us per iteration); no allocation and few
reshapes inside the call (the work arrays are cut from the call's one output buffer; a numba
reshape costs ~20 ns, as much as an allocation); joint cos/sin computed before the chain
product, and the products with the zero entries of exp(th [a]x) skipped for axes along a
coordinate axis and for identity placements (FK 194 -> 102 ns on 6 joints, the same numbers);
numpy's error model (no division checks); later, on panda at one thread (CPU time, an
evaluation in the solve 516 -> 419 ns position, 878 -> 634 ns pose): sine and cosine by
fdlibm's polynomials instead of the library (8 vs 15 ns a pair, the same bits on every CPU),
placement rotations that are signed permutations taken as column choices (FK 191 -> 167 ns),
the 6-row step written out in scalars (228 -> 160 ns), Jacobian columns written instead of
cleared and summed, no integer division per iterate; one entry point with one explicit signature and six
arguments (:func:`._jit.run`; dispatch costs ~0.06 us per argument).  On the fast path of
:func:`methods.solve`, where the caches are usually cold (the call follows other work), two
more: the compiled entry point called without numba's dispatcher, the argument types checked
in Python instead (-1.2 to -1.6 us after a pink solve), and the output buffer taken from a
pool of two that nothing else holds instead of ``np.empty`` (-3.5 to -4 us after a pink solve;
a caller that keeps every result gets, from a third buffer, a copy of the part its result
reads, about 1 KB instead of a new 4.5-5 KB buffer per call), and the target read straight into
that buffer's own target vector (a list, a 4 x 4 matrix, an SE3: no ``np.array`` or
``np.concatenate`` per call).

Where numba cannot be imported (or ``IKREFORM_NO_NUMBA=1`` is set, which CI uses to test that
path), the kernel methods are registered as unavailable with the reason, and
:func:`methods.solve` falls back to the Python method of the same rule with a warning.
"""

from __future__ import annotations

import os

NO_NUMBA_ENV = "IKREFORM_NO_NUMBA"
NUMBA_INSTALL = "pip install 'numba>=0.58'"


def _why_unavailable() -> str:
    if os.environ.get(NO_NUMBA_ENV, "") not in ("", "0"):
        return f"numba disabled by the environment variable {NO_NUMBA_ENV}={os.environ[NO_NUMBA_ENV]}"
    try:
        import numba  # noqa: F401
    except ImportError as exc:
        return f"numba is not installed ({exc}); install with: {NUMBA_INSTALL}"
    except Exception as exc:  # an installed but broken numba: say so, never hide it
        return f"importing numba failed ({type(exc).__name__}: {exc}); reinstall with: {NUMBA_INSTALL}"
    return ""


#: why the compiled kernel cannot run here ("" when it can)
UNAVAILABLE = _why_unavailable()
AVAILABLE = not UNAVAILABLE

from .methods import KERNEL_METHODS, register_methods  # noqa: E402

register_methods(UNAVAILABLE)

__all__ = ["AVAILABLE", "UNAVAILABLE", "KERNEL_METHODS", "NO_NUMBA_ENV"]
