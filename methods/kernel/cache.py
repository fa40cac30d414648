"""Where the compiled kernel's machine code is cached, and the two lines said when it compiles.

numba caches a compiled function beside its source (``__pycache__``) when that directory is
writable, else in the user's cache directory, and raises ``RuntimeError: cannot cache
function ...: no locator available`` where neither is (a read-only install with a read-only
home); it also ignores a pre-built cache in a read-only ``__pycache__`` and compiles again.
For :mod:`._jit` (only that file: other numba code keeps numba's own rules) :func:`load`
chooses the first writable directory of

1. ``methods/kernel/__pycache__`` (beside the sources),
2. ``$XDG_CACHE_HOME/ikreform/numba/<dir>`` (default ``~/.cache``),
3. ``<tempdir>/ikreform-numba-<uid>/<dir>`` (made private, refused if another user owns it),

copies a pre-built cache from 1 into 2 or 3 (the index is keyed by the hash of the source, so
the copy loads without compiling), and compiles without a cache when none is writable: never a
crash.  ``NUMBA_CACHE_DIR`` set by the user wins over all three.

The first use of the kernel compiles :func:`._jit.run` (or loads it from the cache); when it
compiles, one line on stderr says so and one when it is done, with the time taken.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import sys
import tempfile
import threading
import time
from pathlib import Path
from types import ModuleType
from typing import Any

KERNEL_DIR = Path(__file__).resolve().parent
SOURCE = KERNEL_DIR / "_jit.py"
IN_TREE = KERNEL_DIR / "__pycache__"
#: whether :mod:`._jit` caches its machine code (set by :func:`load` before importing it)
CACHE = True
#: the directory it is cached in (None: not cached, or numba's own choice)
DIRECTORY: Path | None = None
_LOCK = threading.RLock()
_JIT: ModuleType | None = None
_PREPARED = False


def writable(directory: Path) -> bool:
    """Whether ``directory`` exists or can be made, and a file can be written in it."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=directory).close()
        return True
    except OSError:
        return False


def _private(root: Path) -> bool:
    """A shared temporary root made ours: created 0700, or already ours and not writable by
    others (a cache file is unpickled: another user's directory is never used)."""
    try:
        root.mkdir(mode=0o700, exist_ok=True)
        st = root.stat()
    except OSError:
        return False
    return (st.st_uid == os.getuid() if hasattr(os, "getuid") else True) and not (
        st.st_mode & (stat.S_IWGRP | stat.S_IWOTH))


def candidates() -> list[Path]:
    """The directories tried in order (see the module docstring)."""
    sub = "kernel_" + hashlib.sha1(str(KERNEL_DIR).encode()).hexdigest()[:16]
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ikreform" / "numba" / sub
    uid = os.getuid() if hasattr(os, "getuid") else 0
    tmp = Path(tempfile.gettempdir()) / f"ikreform-numba-{uid}"
    return [IN_TREE, user, tmp / sub]


def _seed(directory: Path) -> None:
    """Copy the pre-built cache files of :mod:`._jit` beside the sources into ``directory``
    where they are missing or older there (best effort: a failed copy only means compiling)."""
    try:
        files = list(IN_TREE.glob("_jit.*.nb[ic]"))
    except OSError:
        return
    for f in files:
        dst = directory / f.name
        try:
            if not dst.exists() or dst.stat().st_mtime < f.stat().st_mtime:
                shutil.copy2(f, dst)
        except OSError:
            pass


def choose() -> Path | None:
    """The first writable directory of :func:`candidates`, seeded with the pre-built cache;
    None when there is none."""
    for i, d in enumerate(candidates()):
        if i == 2 and not _private(d.parent):
            continue
        if writable(d):
            if i > 0:
                _seed(d)
            return d
    return None


def _install_locator(directory: Path | None) -> bool:
    """Put a numba cache locator for :mod:`._jit` (and nothing else) first in numba's list;
    False where numba's internals are not the expected ones (numba's own rules then)."""
    try:
        from numba.core import caching, config
        base = (caching._SourceFileBackedLocatorMixin, caching._CacheLocator)
        impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl   # numba >= 0.59 / older
        classes = impl._locator_classes
    except (ImportError, AttributeError):
        return False

    class KernelCacheLocator(*base):  # type: ignore[misc]
        """The cache of :mod:`methods.kernel._jit` in the directory :func:`choose` chose."""

        def __init__(self, py_func: Any, py_file: str):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno

        def get_cache_path(self) -> str:
            return str(directory)

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            if config.CACHE_DIR or directory is None or not _same(py_file):
                return None
            return super().from_function(py_func, py_file)

    for i, c in enumerate(classes):   # a reload replaces the earlier one
        if c.__name__ == "KernelCacheLocator":
            del classes[i]
            break
    classes.insert(0, KernelCacheLocator)
    return True


def _same(py_file: str) -> bool:
    try:
        return Path(py_file).resolve() == SOURCE
    except OSError:
        return False


def _say(text: str) -> None:
    try:
        print(f"ikreform: {text}", file=sys.stderr, flush=True)
    except (OSError, ValueError):   # a closed stderr: say nothing
        pass


def _listener() -> Any:
    """A numba event listener that says when :func:`._jit.run` compiles and when it is done."""
    from numba.core import event

    class Say(event.Listener):
        t0 = 0.0

        @staticmethod
        def _ours(ev: Any) -> bool:
            d = (ev.data or {}).get("dispatcher")
            f = getattr(d, "py_func", None)
            return getattr(f, "__module__", "") == __package__ + "._jit" and f.__name__ == "run"

        def on_start(self, ev: Any) -> None:
            if self._ours(ev):
                self.t0 = time.perf_counter()
                where = f"cached in {DIRECTORY}" if CACHE and DIRECTORY else (
                    "cached by numba" if CACHE else "no writable cache directory: not cached")
                _say(f"compiling the numba kernel (once; about 15 s; {where}) ...")

        def on_end(self, ev: Any) -> None:
            if self._ours(ev):
                _say(f"numba kernel compiled in {time.perf_counter() - self.t0:.1f} s")

    return Say()


def prepare() -> bool:
    """Choose the cache directory and install its locator, once (idempotent, thread-safe);
    returns whether :mod:`._jit` caches (:mod:`._jit` calls this before its decorators)."""
    global CACHE, DIRECTORY, _PREPARED
    with _LOCK:
        if _PREPARED:
            return CACHE
        from numba.core import config

        if config.CACHE_DIR:
            CACHE, DIRECTORY = True, None
        else:
            DIRECTORY = choose()
            if _install_locator(DIRECTORY):
                CACHE = DIRECTORY is not None
            else:   # numba's own rules: cache only where its in-tree locator can
                CACHE, DIRECTORY = writable(IN_TREE), IN_TREE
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
