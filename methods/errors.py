"""Exceptions raised by methods and the registry; each names what was wrong."""

from __future__ import annotations


class MethodError(Exception):
    """Base class of errors raised by :mod:`methods`."""


class UnknownMethod(MethodError):
    def __init__(self, name: str, names: list[str]):
        self.name, self.names = name, names
        super().__init__(f"unknown method {name!r}; registered methods are: {', '.join(names)}")


class UnknownParameter(MethodError):
    def __init__(self, method: str, params: list[str], valid: list[str]):
        self.method, self.params, self.valid = method, params, valid
        super().__init__(
            f"method {method!r} has no parameter(s) {', '.join(map(repr, params))}; "
            f"valid parameters are: {', '.join(valid) or '(none)'}"
        )


class InvalidParameter(MethodError):
    """A parameter has a value outside its valid range (the message names it)."""


class InvalidProblem(MethodError):
    """The problem itself is ill-posed: NaN target, wrong shape, start outside limits."""


class UnsupportedTask(MethodError):
    """The method cannot solve the requested task kind (e.g. ``pose``)."""


class MethodUnavailable(MethodError):
    """An optional method whose dependency is missing; the message says why and how to install."""


class OutOfReach(InvalidProblem):
    """The target is farther from the arm's base than the arm reaches (a target in mm, not m?)."""
