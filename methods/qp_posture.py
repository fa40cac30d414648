"""``qp-posture``: a weighted QP step, the task and the secondary objective in one cost (OSQP),
like pink's posture task.

Each iterate solves

    min_dq  1/2 w ||G dq - h f||^2 + 1/2 w_s ||dq - k d(q)||^2 + 1/2 lambda ||dq||^2
    s.t.    |dq_i| <= dq_max,  lower <= q + dq <= upper (if problem.enforce_limits)

i.e. P = w G^T G + (w_s + lambda) I, c = -w h G^T f - w_s k d, on the box of
:func:`methods.qp_osqp.step_bounds`.  d(q) is the secondary direction
(:func:`methods.redundant.direction`; for posture q_ref - q, pink's posture task error).
Weighted, not lexicographic: at a fixed point (dq = 0, no bound active)
w h G^T f = -w_s k d, so the task keeps a residual f = -(w_s k / w h) (G G^T)^-1 G d of
order w_s: the run meets the task's tol only when w_s is small enough, which is the trade this
formulation makes.  Without a secondary objective d = 0 (w_s then only damps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import linalg
from .base import StepFailed, nonnegative, positive
from .problem import Problem
from .qp_osqp import InfeasibleStep, OsqpQP, check_osqp_settings, step_bounds
from .redundant import FADE, RedundancyMethod, check_common
from .registry import register
from .result import Status
from .system import System


def box(problem: Problem, system: System, q: np.ndarray, dq_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The step box (:func:`methods.qp_osqp.step_bounds`), its emptiness as ``infeasible``."""
    try:
        return step_bounds(problem, system, q, dq_max)
    except InfeasibleStep as exc:
        raise StepFailed(Status.INFEASIBLE, str(exc)) from exc


@register("qp-posture", description="weighted QP: task + w_s ||dq - k d||^2 under joint limits (OSQP), "
          "pink-like posture task", systems=("known", "unknown"))
@dataclass
class QpPosture(RedundancyMethod):
    """The weighted QP of the module docstring, solved by OSQP (set up once, warm-started).

    h : task step coefficient, unitless, 0 < h <= 1.
    weight : task weight w, unitless (> 0).
    secondary_weight : w_s, unitless (> 0); the task residual at the end is of order w_s.
    gain : k, unitless (> 0).
    damping : lambda [m^2/rad^2] (>= 0).
    dq_max : bound on every |dq_i| [rad].
    eps_abs, eps_rel, solver_max_iter : OSQP's tolerances and iteration cap.
    step_tol, secondary_iter : the secondary phase's stop rule (:mod:`methods.redundant`).
    fade : the secondary term's fade-in over the task error (0: none until the task is met).
    """

    h: float = 1.0
    weight: float = 1.0
    secondary_weight: float = 1e-5
    gain: float = 0.5
    damping: float = 1e-8
    dq_max: float = 0.5
    eps_abs: float = 1e-9
    eps_rel: float = 1e-9
    solver_max_iter: int = 4000
    step_tol: float = 1e-4
    secondary_iter: int = 200
    fade: float = FADE

    def __post_init__(self) -> None:
        positive("h", self.h, at_most=1.0)
        positive("weight", self.weight)
        positive("secondary_weight", self.secondary_weight)
        nonnegative("damping", self.damping)
        positive("dq_max", self.dq_max)
        check_osqp_settings(eps_abs=self.eps_abs, eps_rel=self.eps_rel, polish=False,
                            max_iter=self.solver_max_iter)
        check_common(self.gain, self.step_tol, self.secondary_iter, self.fade)

    def prepare(self, problem: Problem, system: System) -> OsqpQP:
        n = system.dof
        return OsqpQP(n, np.eye(n, dtype=bool), system.counts, eps_abs=self.eps_abs,
                      eps_rel=self.eps_rel, polish=False, max_iter=self.solver_max_iter)

    def step(self, qp: OsqpQP, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
             f: np.ndarray, d: np.ndarray | None) -> np.ndarray:
        lo, hi = box(problem, system, q, self.dq_max)
        P, c = self.objective(G, f, d)
        return qp.solve(P, c, np.eye(q.size), lo, hi)

    def objective(self, G: np.ndarray, f: np.ndarray, d: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(P, c) of the step's QP, min 1/2 dq' P dq + c' dq (see the module docstring)."""
        P = self.weight * linalg.gram_t(G) + (self.secondary_weight + self.damping) * np.eye(G.shape[1])
        c = -self.weight * self.h * linalg.rmatvec(G, f)
        if d is not None:
            c = c - self.secondary_weight * self.gain * d
        return P, c
