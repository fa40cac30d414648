"""The compiled tracker's Python side: the chain arrays, the call without numba's dispatcher.

:func:`tracker` returns, per arm (cached by arm identity), a :class:`CompiledTick` whose
``call(q, s_prev, tgt, lim, par, given, out)`` runs :func:`methods.track._jit.tick` through
its compiled entry point (the wrapper that unboxes the arguments), not numba's dispatcher:
the dispatcher's type resolution would add about a microsecond per tick.  The entry point
checks no types, so every array passed is made here or by :func:`methods.track.track.track`
with exactly the signature's types (float64 C-contiguous, ``ji`` int64).
"""

from __future__ import annotations

import os
import threading
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np

from models import Arm

from ..kernel.chain import build_chain
from ..linalg import NO_NUMBA_ENV

#: why the compiled tracker cannot run here ("" when it can)
UNAVAILABLE = ""
if os.environ.get(NO_NUMBA_ENV, "") not in ("", "0"):
    UNAVAILABLE = f"numba disabled by the environment variable {NO_NUMBA_ENV}"
else:
    try:
        import numba  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - a missing or broken numba: say which
        UNAVAILABLE = f"numba cannot be imported ({type(exc).__name__}: {exc})"

_LOCK = threading.Lock()
_JIT: Any = None
#: (id(arm), thread) -> its CompiledTick (an Arm is not hashable; the entry goes with the arm)
_CACHE: "dict[tuple[int, int], CompiledTick]" = {}


def _signature() -> Any:
    from numba import float64, int64, void

    v, m, mi = float64[::1], float64[:, ::1], int64[:, ::1]
    return void(v, v, v, m, v, v, v, m, m, mi, v)


def jit() -> Any:
    """:mod:`methods.track._jit`, compiled once for its one signature (or loaded from the cache)."""
    global _JIT
    with _LOCK:
        if _JIT is None:
            from . import _jit

            _jit.tick.compile(_signature())
            _JIT = _jit
    return _JIT


@dataclass
class CompiledTick:
    """The compiled tick bound to one arm's chain."""

    jf: np.ndarray
    ji: np.ndarray
    endT: np.ndarray
    entry: Any

    W: np.ndarray

    def call(self, q: np.ndarray, s_prev: np.ndarray, tgt: np.ndarray, lim: np.ndarray,
             par: np.ndarray, given: np.ndarray, out: np.ndarray) -> None:
        """One tick; the scratch W is this object's (one run at a time per arm and thread:
        :func:`tracker` gives each thread its own)."""
        self.entry(q, s_prev, tgt, lim, par, given, out, self.W, self.jf, self.ji, self.endT)


def tracker(arm: Arm) -> CompiledTick:
    """The :class:`CompiledTick` of ``arm`` (built once per arm)."""
    if UNAVAILABLE:
        from ..errors import MethodUnavailable
        raise MethodUnavailable(f"the compiled tracker is unavailable: {UNAVAILABLE}")
    key = (id(arm), threading.get_ident())
    t = _CACHE.get(key)
    if t is None:
        mod = jit()
        jf, ji, endT = build_chain(arm).arrays()
        disp = mod.tick
        try:
            entry = disp.overloads[disp.signatures[0]].entry_point
        except (AttributeError, IndexError, KeyError):   # NUMBA_DISABLE_JIT: the function itself
            entry = disp
        W = np.zeros(mod.scratch_shape(arm.dof, ji.shape[0]))
        t = _CACHE[key] = CompiledTick(jf, ji, endT, entry, W)
        weakref.finalize(arm, _CACHE.pop, key, None)
    return t
