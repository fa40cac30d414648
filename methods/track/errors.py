"""Errors of the tracker; each names what was wrong (the path, a limit, dt, the method)."""

from __future__ import annotations

from ..errors import InvalidParameter, InvalidProblem


class InvalidPath(InvalidProblem):
    """A path is ill-formed: times not strictly increasing, shapes, non-finite entries,
    matrices that are not rotations (the message names the array and the sample)."""


class InvalidLimits(InvalidParameter):
    """A velocity or acceleration limit has the wrong length, a non-positive or non-finite
    entry (the message names the limit and the joint)."""


class InvalidTimeStep(InvalidParameter):
    """dt is not a finite number > 0, or is longer than the path."""


class UnknownFormulation(InvalidParameter):
    """No per-tick formulation of that name (the message lists the registered ones)."""


__all__ = ["InvalidPath", "InvalidLimits", "InvalidTimeStep", "UnknownFormulation"]
