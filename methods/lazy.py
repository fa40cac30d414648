"""Heavy optional-at-first-use imports (OSQP, SciPy's sparse matrices, CasADi), deferred to
their first use, so that ``import methods`` and the fast path of :func:`methods.solve` do not
pay for solvers they never call (``import osqp`` alone, which brings ``scipy.sparse`` and
``jinja2``, took about 0.2 s of a later process's ~1.1 s to its first solved target)."""

from __future__ import annotations

import importlib
import threading
from types import ModuleType
from typing import Any

_LOCK = threading.Lock()


class LazyModule:
    """Stands for the module ``name``: imported at the first attribute read (thread-safe: the
    import system locks per module), then every read is a plain ``getattr`` on it, and every
    write (or deletion) an attribute write on the module."""

    __slots__ = ("_name", "_module")

    def __init__(self, name: str):
        self._name = name
        self._module: ModuleType | None = None

    def _load(self) -> ModuleType:
        module = self._module
        if module is None:
            with _LOCK:
                if self._module is None:
                    self._module = importlib.import_module(self._name)
                module = self._module
        return module

    def __getattr__(self, attr: str) -> Any:
        return getattr(self._load(), attr)

    def __setattr__(self, attr: str, value: Any) -> None:
        if attr in LazyModule.__slots__:
            object.__setattr__(self, attr, value)
        else:   # on the module itself, as with the module in hand (e.g. a test's monkeypatch)
            setattr(self._load(), attr, value)

    def __delattr__(self, attr: str) -> None:
        delattr(self._load(), attr)

    def __repr__(self) -> str:
        state = "imported" if self._module is not None else "not imported yet"
        return f"<lazy module {self._name!r} ({state})>"


def lazy(name: str) -> Any:
    """A :class:`LazyModule` for ``name`` (typed Any: it reads as the module)."""
    return LazyModule(name)
