"""Methods by name: ``available()``, ``get(name, **params)``, ``register(name)``.

Wherever a method name is taken (:func:`get`, :func:`entry`, :func:`parameters`, the study's
TOML method lists, :func:`methods.solve`) a spec ``name:param=value:param=value`` is taken
too (:func:`parse_spec`: each value read as JSON -- ``true``, ``0.1``, ``"x"`` -- else as the
bare string).

A method is a dataclass whose fields are its parameters, with a ``solve(problem, system)``
method (see :class:`methods.base.Method`).  An optional method whose dependency is missing
is registered as unavailable with the reason, and asking for it raises that reason.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import numbers
import types
import typing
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


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """(name, params) of ``name`` or ``name:param=value:...``; a part without ``=`` or a
    parameter given twice raises :class:`InvalidParameter`."""
    if not isinstance(spec, str):
        raise InvalidParameter(f"a method is named by a string (name or name:param=value...), "
                               f"got {spec!r}")
    name, *parts = spec.split(":")
    params: dict[str, Any] = {}
    for part in parts:
        key, sep, value = part.partition("=")
        key = key.strip()
        if not sep or not key:
            raise InvalidParameter(f"method {spec!r}: expected name:param=value, got {part!r}")
        if key in params:
            raise InvalidParameter(f"method {spec!r}: parameter {key} is given twice")
        try:
            params[key] = json.loads(value)
        except json.JSONDecodeError:
            params[key] = value.strip()
    return name.strip(), params


def _name(spec: str) -> str:
    """The method name of a spec (its parameters are checked where the method is made)."""
    return spec.partition(":")[0].strip() if isinstance(spec, str) else spec


def entry(name: str) -> Entry:
    """The registry entry of a method name (or spec)."""
    name = _name(name)
    if name not in _REGISTRY:
        raise UnknownMethod(name, sorted(_REGISTRY))
    e = _REGISTRY[name]
    if e.cls is None:
        raise MethodUnavailable(f"method {name!r} is unavailable: {e.unavailable}")
    return e


def parameters(name: str) -> dict[str, Any]:
    """The parameters of method ``name`` (or spec) and their defaults."""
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


@functools.lru_cache(maxsize=None)
def parameter_types(name: str) -> dict[str, tuple[type, ...]]:
    """Each parameter's accepted kinds from the dataclass annotations: a tuple of ``float``,
    ``int``, ``bool``, ``str``, ``type(None)``; a parameter with another annotation is
    absent (not checked here; the method's own ``__post_init__`` checks it)."""
    cls = entry(name).cls
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # noqa: BLE001 - an annotation that cannot be resolved: no type check
        return {}
    out = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        hint = hints.get(f.name)
        args = typing.get_args(hint) if isinstance(hint, types.UnionType) or \
            typing.get_origin(hint) is typing.Union else (hint,)
        if args and all(a in (float, int, bool, str, type(None)) for a in args):
            out[f.name] = tuple(args)
    return out


def type_matches(value: Any, kinds: tuple[type, ...]) -> bool:
    """``value`` is of one of ``kinds``: a bool is not a number, an int is a float, a float
    (even 3.0) is not an int, a string is not a bool."""
    for kind in kinds:
        if kind is type(None) and value is None:
            return True
        if kind is bool and isinstance(value, bool):
            return True
        if isinstance(value, bool):
            continue
        if kind is int and isinstance(value, numbers.Integral):
            return True
        if kind is float and isinstance(value, numbers.Real):
            return True
        if kind is str and isinstance(value, str):
            return True
    return False


def _kind_names(kinds: tuple[type, ...]) -> str:
    names = {float: "a number", int: "an integer", bool: "true or false", str: "a string",
             type(None): "None"}
    return " or ".join(names[k] for k in kinds)


def get(name: str, **params: Any) -> Any:
    """An instance of method ``name`` with ``params``; ``name`` may be a spec
    ``name:param=value...`` (its parameters and ``params`` together; one given both ways
    raises :class:`InvalidParameter`).  Unknown names raise :class:`UnknownMethod`, unknown
    parameters :class:`UnknownParameter`, a value of the wrong type (checked against the
    dataclass annotation: bools are not numbers, strings are not bools)
    :class:`InvalidParameter`."""
    if isinstance(name, str) and ":" in name:
        name, own = parse_spec(name)
        twice = sorted(set(own) & set(params))
        if twice:
            raise InvalidParameter(f"method {name!r}: parameter(s) {twice} given twice, in the spec and "
                                   f"as keywords; give each once")
        params = {**own, **params}
    e = entry(name)
    valid = list(parameters(name))
    bad = [p for p in params if p not in valid]
    if bad:
        raise UnknownParameter(name, bad, valid)
    kinds = parameter_types(name)
    for p, value in params.items():
        if p in kinds and not type_matches(value, kinds[p]):
            raise InvalidParameter(
                f"method {name!r}: parameter {p} must be {_kind_names(kinds[p])}, got {value!r} "
                f"({type(value).__name__})")
    try:
        return e.cls(**params)  # type: ignore[misc]
    except (TypeError, ValueError) as exc:
        raise InvalidParameter(f"method {name!r}: {exc}") from exc
