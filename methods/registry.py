"""Methods by name: ``available()``, ``get(name, **params)``, ``register(name)``.

A method is a dataclass whose fields are its parameters, with a ``solve(problem, system)``
method (see :class:`methods.base.Method`).  An optional method whose dependency is missing
is registered as unavailable with the reason, and asking for it raises that reason.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

from .errors import InvalidParameter, MethodUnavailable, UnknownMethod, UnknownParameter


@dataclass(frozen=True)
class Entry:
    name: str
    cls: type | None
    description: str = ""
    external: bool = False
    tasks: tuple[str, ...] = ("position",)
    systems: tuple[str, ...] = ("known", "unknown", "broyden")
    unavailable: str = ""


_REGISTRY: dict[str, Entry] = {}


def register(
    name: str, *, description: str = "", external: bool = False,
    tasks: tuple[str, ...] | None = None,
    systems: tuple[str, ...] = ("known", "unknown", "broyden"),
) -> Callable[[type], type]:
    """Class decorator: register a method dataclass under ``name``."""

    def deco(cls: type) -> type:
        if name in _REGISTRY:
            raise ValueError(f"a method named {name!r} is already registered "
                             f"({_REGISTRY[name].description}); pick another name")
        if not dataclasses.is_dataclass(cls):
            raise TypeError(f"method {name!r}: {cls.__name__} must be a dataclass")
        cls.name = name  # type: ignore[attr-defined]
        kinds = tuple(tasks or getattr(cls, "tasks", ("position",)))  # default: the class's
        cls.tasks = kinds  # type: ignore[attr-defined]
        doc = description or (cls.__doc__ or "").strip().splitlines()[0]
        _REGISTRY[name] = Entry(name, cls, doc, external, kinds, systems)
        return cls

    return deco


def register_unavailable(name: str, reason: str, *, external: bool = False) -> None:
    """Record that ``name`` exists but cannot run here, and why (e.g. a missing package)."""
    _REGISTRY[name] = Entry(name, None, reason, external, unavailable=reason)


def available(include_external: bool = True) -> list[str]:
    """Names of the methods that can run in this environment, sorted."""
    return sorted(
        n for n, e in _REGISTRY.items()
        if e.cls is not None and (include_external or not e.external)
    )


def unavailable() -> dict[str, str]:
    """Registered-but-unavailable methods and the reason for each."""
    return {n: e.unavailable for n, e in _REGISTRY.items() if e.cls is None}


def entry(name: str) -> Entry:
    if name not in _REGISTRY:
        raise UnknownMethod(name, sorted(_REGISTRY))
    e = _REGISTRY[name]
    if e.cls is None:
        raise MethodUnavailable(f"method {name!r} is unavailable: {e.unavailable}")
    return e


def parameters(name: str) -> dict[str, Any]:
    """The parameters of method ``name`` and their defaults."""
    cls = entry(name).cls
    out = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            out[f.name] = f.default_factory()  # type: ignore[misc]
        else:
            out[f.name] = None
    return out


def get(name: str, **params: Any) -> Any:
    """An instance of method ``name`` with ``params``; unknown names and parameters raise."""
    e = entry(name)
    valid = list(parameters(name))
    bad = [p for p in params if p not in valid]
    if bad:
        raise UnknownParameter(name, bad, valid)
    try:
        return e.cls(**params)  # type: ignore[misc]
    except (TypeError, ValueError) as exc:
        raise InvalidParameter(f"method {name!r}: {exc}") from exc
