"""Compiled kernels: the whole solve in one numba call, generated from an arm's Pinocchio model.

:mod:`.chain` reads the arm's chain (joint placements, types, axes, mimic multipliers and
offsets, the end frame's placement) into flat arrays; :mod:`._jit` holds the compiled forward
kinematics, frame Jacobian, SO(3) log, step and whole solve (iterations, clipping, seeded
restarts, stop test, no-progress restart), one code for every arm; :mod:`.methods` registers
``kernel-lm`` and ``kernel-newton`` on it.

Technology: numba (``njit(cache=True)``).  Measured side by side with raw ``ik_LM`` on the same
targets, a whole-solve numba kernel took 0.10-0.16x ik_LM's median time in prototypes written
before it (outside the project), CasADi-generated C called once per solve 0.18-0.21x, a tight
Python loop 0.70-0.88x; this kernel's bare call measures 0.12-0.19x on a loaded 2-core machine
(``python -m study bench``, row ``/bare``).  numba is the fastest, needs no C compiler at run
time, compiles once and caches the machine code next to the sources (``__pycache__``), so
later processes load it (0.2-0.5 s) instead of compiling (about 30 s on a fresh checkout, 2
cores: the helpers are inlined into two entry points, :func:`._jit.solve` and :func:`._jit.run`).

What made the call fast (each measured on ur5 position targets, a few us per call): the
helpers inlined into the solve (``inline="always"``: no reference counting of ~30 array
arguments per iteration; -1.3 us per call, -0.14 us per iteration); no allocation and few
reshapes inside the call (the work arrays are cut from the call's one output buffer; a numba
reshape costs ~20 ns, as much as an allocation); joint cos/sin computed before the chain
product, and the products with the zero entries of exp(th [a]x) skipped for axes along a
coordinate axis and for identity placements (FK 194 -> 102 ns on 6 joints, the same numbers);
numpy's error model (no division checks); one entry point with one explicit signature and six
arguments (:func:`._jit.run`; dispatch costs ~0.06 us per argument).  On the fast path of
:func:`methods.solve`, where the caches are usually cold (the call follows other work), two
more: the compiled entry point called without numba's dispatcher, the argument types checked
in Python instead (-1.2 to -1.6 us after a pink solve), and the output buffer taken from a
pool of two that nothing else holds instead of ``np.empty`` (-3.5 to -4 us after a pink solve;
a caller that keeps every result still gets a new buffer per call).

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
