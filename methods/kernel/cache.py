"""Where the compiled kernel's machine code is cached, and the two lines said when it compiles.

The cache directory of :mod:`._jit` follows :mod:`methods.numba_cache` (shared with
:mod:`methods.linalg`): beside the sources, else the user's cache directory, else a private
temporary one, a pre-built cache copied along; uncached where none is writable, never a crash;
``NUMBA_CACHE_DIR`` set by the user wins.

The first use of the kernel compiles :func:`._jit.run` (or loads it from the cache); when it
compiles, one line on stderr says so and one when it is done, with the time taken.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path
from types import ModuleType
from typing import Any

from ..numba_cache import in_tree, prepare as prepare_source, writable

KERNEL_DIR = Path(__file__).resolve().parent
SOURCE = KERNEL_DIR / "_jit.py"
IN_TREE = in_tree(SOURCE)
#: whether :mod:`._jit` caches its machine code (set by :func:`load` before importing it)
CACHE = True
#: the directory it is cached in (None: not cached, or numba's own choice)
DIRECTORY: Path | None = None
_LOCK = threading.RLock()
_JIT: ModuleType | None = None
_PREPARED = False
#: :func:`._jit.run_many` and its serial twin, once compiled or loaded (at the first batch)
_MANY: dict[str, Any] = {}

__all__ = ["CACHE", "DIRECTORY", "IN_TREE", "SOURCE", "load", "load_many", "prepare", "writable"]


def _say(text: str) -> None:
    try:
        print(f"ikreform: {text}", file=sys.stderr, flush=True)
    except (OSError, ValueError):   # a closed stderr: say nothing
        pass


def _listener(module: str = "_jit", name: str = "run", what: str = "numba kernel",
              seconds: int = 15) -> Any:
    """A numba event listener that says when ``module.name`` (default :func:`._jit.run`)
    compiles and when it is done."""
    from numba.core import event

    class Say(event.Listener):
        t0 = 0.0

        @staticmethod
        def _ours(ev: Any) -> bool:
            d = (ev.data or {}).get("dispatcher")
            f = getattr(d, "py_func", None)
            return getattr(f, "__module__", "") == __package__ + "." + module and f.__name__ == name

        def on_start(self, ev: Any) -> None:
            if self._ours(ev):
                self.t0 = time.perf_counter()
                where = f"cached in {DIRECTORY}" if CACHE and DIRECTORY else (
                    "cached by numba" if CACHE else "no writable cache directory: not cached")
                _say(f"compiling the {what} (once; about {seconds} s; {where}) ...")

        def on_end(self, ev: Any) -> None:
            if self._ours(ev):
                _say(f"{what} compiled in {time.perf_counter() - self.t0:.1f} s")

    return Say()


def prepare() -> bool:
    """Choose the cache directory of :mod:`._jit` (:func:`methods.numba_cache.prepare`), once;
    returns whether it caches (:mod:`._jit` calls this before its decorators)."""
    global CACHE, DIRECTORY, _PREPARED
    with _LOCK:
        if not _PREPARED:
            CACHE, DIRECTORY = prepare_source(SOURCE)
            _PREPARED = True
        return CACHE


def load() -> ModuleType:
    """:mod:`._jit`, imported once (compiled, or loaded from the cache) with the cache
    directory chosen and the compile lines said (see the module docstring).  Thread-safe."""
    global _JIT
    if _JIT is not None:
        return _JIT
    with _LOCK:
        if _JIT is None:
            from numba.core import event

            prepare()
            with event.install_listener("numba:compile", _listener()):
                from . import _jit
            _JIT = _jit
    return _JIT


def load_many(serial: bool = False) -> Any:
    """:func:`._jit.run_many` (the compiled loop over many targets; ``serial``: its twin
    :func:`._jit.run_many_serial`, no parallel region), compiled at its first call or loaded
    from the cache: a line on stderr when it compiles and one when it is done.  Returns a
    function with the arguments of ``run_many``.  Thread-safe."""
    name = "run_many_serial" if serial else "run_many"
    hit = _MANY.get(name)
    if hit is not None:
        return hit
    jit = load()
    from numba.core import event

    f = getattr(jit, name)
    listener = _listener("_jit", name, "numba batch loop", 10)

    def first(*args: Any) -> int:
        with _LOCK:
            if name not in _MANY:
                with event.install_listener("numba:compile", listener):
                    code = f(*args)
                _MANY[name] = f
                return code
        return f(*args)

    return first
