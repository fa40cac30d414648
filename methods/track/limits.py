"""Joint limits of a tracker: checking them, the per-tick box of the step, counting violations.

A tick moves q_{k+1} = q_k + s_k.  With V = v_max dt and A = a_max dt^2 (per joint) the step
must satisfy

    |s_k| <= V,   |s_k - s_{k-1}| <= A,   lower <= q_k + s_k <= upper,

(the arm starts at rest, s_{-1} = 0) and, so that the acceleration bound can always stop the
joint before its position limit, the braking bound s_k + s_k^2 / (2 A) <= d (d the distance to
the limit ahead): if the box of tick k was kept, s_k - A satisfies tick k+1's braking bound
(s^2 / (2A) - A / 2 <= d - s), so every later box is non-empty.  Continuous joints have no
position bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models import Arm

from .errors import InvalidLimits, InvalidTimeStep

#: relative and absolute slack of the violation counts (rounding of q + s)
REL_SLACK, ABS_SLACK = 1e-9, 1e-12


def check_dt(dt: object, duration: float) -> float:
    """dt [s] as a float; :class:`InvalidTimeStep` unless finite, > 0 and <= the path's length."""
    ok = isinstance(dt, (int, float, np.floating, np.integer)) and not isinstance(dt, bool)
    if not ok or not (math.isfinite(float(dt)) and float(dt) > 0):
        raise InvalidTimeStep(f"dt must be a finite number > 0 [s], got {dt!r}")
    if float(dt) > duration:
        raise InvalidTimeStep(f"dt = {float(dt):g} s is longer than the path ({duration:g} s)")
    return float(dt)


def check_limit(name: str, value: object, arm: Arm, default: np.ndarray | None) -> np.ndarray:
    """A per-joint limit (scalar or length-n, finite > 0; inf: no limit) in the arm's joint
    order; None gives ``default`` (inf where it has none)."""
    n = arm.dof
    if value is None:
        return np.full(n, np.inf) if default is None else np.asarray(default, float).copy()
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidLimits(f"{name} must be a number or {n} numbers, got {value!r}") from None
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,):
        raise InvalidLimits(f"{name} has {v.size} entries; arm {arm.name!r} has {n} joints "
                            f"({', '.join(arm.joint_names)})")
    bad = ~(v > 0) | np.isnan(v)
    if bad.any():
        i = int(np.argmax(bad))
        raise InvalidLimits(f"{name} of joint {arm.joint_names[i]!r} is {v[i]!r}; limits must be > 0 "
                            "(inf for none)")
    return v


def model_velocity_limits(arm: Arm) -> np.ndarray:
    """The URDF's velocity limits in the arm's joint order (inf where 0 or missing)."""
    v = np.asarray(arm.model.velocityLimit, float)[arm._to_user].copy()
    v[~(v > 0) | ~np.isfinite(v)] = np.inf
    return v


@dataclass(frozen=True)
class Limits:
    """The limits of one run: v_max [rad/s], a_max [rad/s^2], lower/upper (+-inf for
    continuous joints), dt [s]; ``rows`` packs (V, A, lower, upper) for the compiled tick."""

    v_max: np.ndarray
    a_max: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    dt: float

    @classmethod
    def of(cls, arm: Arm, dt: float, v_max: object, a_max: object) -> "Limits":
        v = check_limit("v_max", v_max, arm, model_velocity_limits(arm))
        a = check_limit("a_max", a_max, arm, None)
        cont = np.asarray(arm.continuous, bool)
        lower = np.where(cont, -np.inf, arm.lower)
        upper = np.where(cont, np.inf, arm.upper)
        return cls(v, a, lower, upper, dt)

    @property
    def rows(self) -> np.ndarray:
        return np.ascontiguousarray(np.stack([self.v_max * self.dt, self.a_max * self.dt ** 2,
                                              self.lower, self.upper]))


def brake(d: np.ndarray, A: np.ndarray) -> np.ndarray:
    """The largest step from which a joint stops within d: A (sqrt(1 + 2 d / A) - 1)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        out = A * (np.sqrt(1.0 + 2.0 * np.maximum(d, 0.0) / A) - 1.0)
    return np.where(np.isfinite(A), out, np.inf)


def raw_box(q: np.ndarray, s_prev: np.ndarray, lim: Limits) -> tuple[np.ndarray, np.ndarray]:
    """The bounds of :func:`step_box` before an empty box is replaced by its middle point."""
    V, A = lim.v_max * lim.dt, lim.a_max * lim.dt ** 2
    dn, up = lim.lower - q, lim.upper - q
    hi = np.minimum.reduce([V, up, s_prev + A, brake(up, A)])
    lo = np.maximum.reduce([-V, dn, s_prev - A, -brake(-dn, A)])
    return lo, hi


def step_box(q: np.ndarray, s_prev: np.ndarray, lim: Limits) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) bounds of the step s at q after the step s_prev (see the module docstring;
    the compiled :func:`methods.track._jit.box` computes the same)."""
    lo, hi = raw_box(q, s_prev, lim)
    empty = lo > hi
    if empty.any():
        mid = 0.5 * (lo + hi)
        lo, hi = np.where(empty, mid, lo), np.where(empty, mid, hi)
    return lo, hi


def violations(q: np.ndarray, lim: Limits) -> dict[str, int]:
    """Counts of (tick, joint) pairs beyond the limits in the trajectory q (k x n, q[0] the
    start at rest): position, velocity |q_k - q_{k-1}| / dt, acceleration of the steps."""
    s = np.diff(q, axis=0)
    s_prev = np.vstack([np.zeros((1, q.shape[1])), s[:-1]])
    V, A = lim.v_max * lim.dt, lim.a_max * lim.dt ** 2
    slack = lambda b: b * (1 + REL_SLACK) + ABS_SLACK  # noqa: E731
    pos_slack = 1e-9
    return {
        "position": int(np.sum((q < lim.lower - pos_slack) | (q > lim.upper + pos_slack))),
        "velocity": int(np.sum(np.abs(s) > slack(V))),
        "acceleration": int(np.sum(np.abs(s - s_prev) > slack(A))),
    }
