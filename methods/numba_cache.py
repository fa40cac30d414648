"""Where numba caches the machine code of this package's compiled modules, never a crash.

numba caches a compiled function beside its source (``__pycache__``) when that directory is
writable, else in the user's cache directory, and raises ``RuntimeError: cannot cache
function ...: no locator available`` where neither is (a read-only install with a read-only
home); it also ignores a pre-built cache in a read-only ``__pycache__`` and compiles again.
For each source registered with :func:`prepare` (the kernel, :mod:`methods.kernel._jit`, and
the fixed-order linear algebra, :mod:`methods.linalg`; other numba code keeps numba's own
rules) the first writable directory of

1. ``<the source's folder>/__pycache__`` (beside the sources),
2. ``$XDG_CACHE_HOME/ikreform/numba/<folder>`` (default ``~/.cache``),
3. ``<tempdir>/ikreform-numba-<uid>/<folder>`` (made private, refused if another user owns it)

is chosen, a pre-built cache from 1 copied into 2 or 3 (numba's index is keyed by the hash of
the source, so the copy loads without compiling), and without any writable one the module
compiles uncached.  ``NUMBA_CACHE_DIR`` set by the user wins over all three.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import tempfile
import threading
from pathlib import Path
from typing import Any

_LOCK = threading.RLock()
#: resolved source file -> the directory its cache lives in (None: not cached)
_DIRS: dict[Path, Path | None] = {}
_INSTALLED: bool | None = None   # whether our locator is in numba's list (None: not tried)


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


def in_tree(source: Path) -> Path:
    """numba's own cache directory of ``source``: ``__pycache__`` beside it."""
    return Path(source).resolve().parent / "__pycache__"


def candidates(source: Path) -> list[Path]:
    """The directories tried in order for ``source`` (see the module docstring)."""
    folder = Path(source).resolve().parent
    sub = folder.name + "_" + hashlib.sha1(str(folder).encode()).hexdigest()[:16]
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ikreform" / "numba" / sub
    uid = os.getuid() if hasattr(os, "getuid") else 0
    tmp = Path(tempfile.gettempdir()) / f"ikreform-numba-{uid}"
    return [in_tree(source), user, tmp / sub]


def _seed(source: Path, directory: Path) -> None:
    """Copy the pre-built cache files of ``source`` beside it into ``directory`` where they
    are missing or older there (best effort: a failed copy only means compiling)."""
    try:
        files = list(in_tree(source).glob(f"{Path(source).stem}.*.nb[ic]"))
    except OSError:
        return
    for f in files:
        dst = directory / f.name
        try:
            if not dst.exists() or dst.stat().st_mtime < f.stat().st_mtime:
                shutil.copy2(f, dst)
        except OSError:
            pass


def choose(source: Path) -> Path | None:
    """The first writable directory of :func:`candidates`, seeded with the pre-built cache;
    None when there is none."""
    for i, d in enumerate(candidates(source)):
        if i == 2 and not _private(d.parent):
            continue
        if writable(d):
            if i > 0:
                _seed(source, d)
            return d
    return None


def _install_locator() -> bool:
    """Put one numba cache locator for the registered sources (and nothing else) first in
    numba's list; False where numba's internals are not the expected ones."""
    try:
        from numba.core import caching, config
        base = (caching._SourceFileBackedLocatorMixin, caching._CacheLocator)
        impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl   # numba >= 0.59 / older
        classes = impl._locator_classes
    except (ImportError, AttributeError):
        return False

    class IkreformCacheLocator(*base):  # type: ignore[misc]
        """The cache of a registered source in the directory :func:`choose` chose for it."""

        def __init__(self, py_func: Any, py_file: str, directory: Path):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._directory = directory

        def get_cache_path(self) -> str:
            return str(self._directory)

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            if config.CACHE_DIR:
                return None
            try:
                directory = _DIRS.get(Path(py_file).resolve())
            except OSError:
                return None
            if directory is None:
                return None
            return cls(py_func, py_file, directory)

    for i, c in enumerate(classes):   # a reload replaces the earlier one
        if c.__name__ == "IkreformCacheLocator":
            del classes[i]
            break
    classes.insert(0, IkreformCacheLocator)
    return True


def prepare(source: Path) -> tuple[bool, Path | None]:
    """Choose the cache directory of ``source`` and route numba's cache of it there, once per
    source (idempotent, thread-safe).  Returns (whether to cache, the directory; None where
    ``NUMBA_CACHE_DIR`` decides)."""
    global _INSTALLED
    source = Path(source).resolve()
    with _LOCK:
        from numba.core import config

        if config.CACHE_DIR:
            return True, None
        if source in _DIRS:
            d = _DIRS[source]
            return d is not None, d
        if _INSTALLED is None:
            _INSTALLED = _install_locator()
        if not _INSTALLED:   # numba's own rules: cache only where its in-tree locator can
            ok = writable(in_tree(source))
            _DIRS[source] = in_tree(source) if ok else None
            return ok, _DIRS[source]
        d = choose(source)
        _DIRS[source] = d
        return d is not None, d
