"""The one result type every method returns: status, final q and error, trace, counts."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from .system import Counts


class Status(str, Enum):
    CONVERGED = "converged"      # stop rule met
    MAX_ITER = "max_iter"        # iteration cap reached first
    SINGULAR = "singular"        # J J^T (or the step's system) numerically singular
    DIVERGED = "diverged"        # error grew past the divergence bound or became non-finite
    INFEASIBLE = "infeasible"    # the step's constraints admit no solution
    SOLVER_FAILED = "solver_failed"  # an external QP/NLP solver reported failure
    STALLED = "stalled"          # the step no longer changes q (e.g. cut to zero by limits)
    NO_PROGRESS = "no_progress"  # the error stopped decreasing (no-progress test)
    TIME_LIMIT = "time_limit"    # the problem's wall-clock time_limit was reached
    OUT_OF_REACH = "out_of_reach"  # not solved: the target is beyond the arm's reach (solve_many)

    def __str__(self) -> str:
        return self.value


@dataclass
class IKResult:
    """What a method returns.

    ``trace_q[k]``, ``trace_r[k]`` are q_k and r_k = g(q_k) (k = 0 is the start);
    ``trace_h[k]`` is the step coefficient h used to reach q_k (nan at k = 0 and for methods
    without one); ``trace_renewed[k]`` is True when a Jacobian was computed or estimated at
    q_k (a Jacobian update), ``trace_secant[k]`` when a held one got a rank-one (Broyden)
    correction there instead (a secant update).
    ``error`` is ||r_d - g(q)|| in the problem's norm at the final q; ``rot_error`` the
    rotation error ||log(R_d R(q)^T)|| [rad] at the final q for the pose task, as
    :func:`methods.solve` checked it (None for the position task and outside ``solve``).
    """

    method: str
    system: str
    status: Status
    q: np.ndarray
    r: np.ndarray
    error: float
    counts: Counts
    trace_q: np.ndarray
    trace_r: np.ndarray
    trace_h: np.ndarray
    trace_renewed: np.ndarray
    wall_time_s: float = 0.0
    message: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    trace_secant: np.ndarray | None = None  # None: no secant updates (all False)
    rot_error: float | None = None

    def __post_init__(self) -> None:
        if self.trace_secant is None:
            self.trace_secant = np.zeros(len(self.trace_renewed), bool)

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    def row(self) -> dict[str, Any]:
        """A flat dict for a pandas row."""
        return {
            "method": self.method, "system": self.system, "status": str(self.status),
            **self.counts.as_dict(), "final_error": self.error,
            "wall_time_s": self.wall_time_s,
        }


class Recorder:
    """Builds a trace while a method runs; every :meth:`step` is one joint update.

    Methods record a step only when q has changed (DESIGN.md: a joint update is a change of q);
    :meth:`moved` tells them.
    """

    def __init__(self, q0: np.ndarray, r0: np.ndarray, t0: float | None = None):
        #: when the solve started (``time.perf_counter()``), for the problem's time_limit
        self.t0 = time.perf_counter() if t0 is None else t0
        self.q = [np.array(q0, float)]
        self.r = [np.array(r0, float)]
        self.h = [np.nan]
        self.renewed = [False]
        self.secant = [False]

    @staticmethod
    def moved(q_old: np.ndarray, q_new: np.ndarray) -> bool:
        """True unless the step left q exactly where it was."""
        return bool((q_old != q_new).any())

    def step(self, q: np.ndarray, r: np.ndarray, h: float = np.nan) -> None:
        self.q.append(np.array(q, float))
        self.r.append(np.array(r, float))
        self.h.append(float(h))
        self.renewed.append(False)
        self.secant.append(False)

    def mark_renewed(self, kind: str = "jacobian") -> None:
        """At the last recorded q a Jacobian was computed or estimated (``"jacobian"``) or a
        held one was corrected by a secant update (``"secant"``): pass the system's
        ``last_jacobian``."""
        if kind == "secant":
            self.secant[-1] = True
        else:
            self.renewed[-1] = True

    @property
    def joint_updates(self) -> int:
        return len(self.q) - 1
