"""``hqp``: a hierarchical (lexicographic) QP step (Kanoun, Lamiraux & Wieber 2011; Escande,
Mansard & Wieber 2014), two levels, each solved by OSQP.

Level 1, the task optimum on the step box B (joint limits, |dq_i| <= dq_max):

    dq_1 = argmin_{dq in B}  1/2 ||G dq - h f||^2 + 1/2 lambda ||dq||^2

Level 2, the secondary objective subject to keeping level 1's task motion:

    dq = argmin_{dq in B}  1/2 ||dq - k d(q)||^2   s.t.  |G dq - G dq_1| <= delta

(delta = min(``slack``, SLACK_FRACTION ||G dq_1||_inf) [m]: the equality up to OSQP's accuracy,
and never more than a small fraction of level 1's task motion, so that level 2 cannot stall the
task near its tolerance).  When OSQP does not solve level 2 the
step is level 1's optimum (the secondary objective waits a step).  Level 1 is taken in closed form,
G^T (G G^T + lambda I)^-1 h f (the same minimiser), when that lies in B; OSQP otherwise.
d(q) is the secondary direction
(:func:`methods.redundant.direction`).  The task is never traded: level 2 can only move in
what level 1 leaves free.  Without a secondary objective d = 0 (level 2 then picks the
smallest step with level 1's task motion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import linalg
from .base import StepFailed, nonnegative, positive, spd_step
from .problem import Problem
from .qp_osqp import OsqpQP, check_osqp_settings
from .qp_posture import box
from .redundant import FADE, RedundancyMethod, check_common
from .registry import register
from .system import System


#: level 2 may give up at most this fraction of level 1's task motion (see the module docstring)
SLACK_FRACTION = 0.01


@register("hqp", description="hierarchical QP: task optimum, then the secondary objective keeping it "
          "(two OSQP levels)", systems=("known", "unknown"))
@dataclass
class Hqp(RedundancyMethod):
    """The two-level QP of the module docstring.

    h : task step coefficient, unitless, 0 < h <= 1.
    gain : k, unitless (> 0).
    damping : lambda of level 1 [m^2/rad^2] (>= 0; > 0 keeps it strictly convex).
    slack : delta [m] of level 2's task rows (> 0).
    dq_max : bound on every |dq_i| [rad].
    eps_abs, eps_rel, solver_max_iter : OSQP's tolerances and iteration cap (both levels).
    step_tol, secondary_iter : the secondary phase's stop rule (:mod:`methods.redundant`).
    fade : the secondary term's fade-in over the task error (0: none until the task is met).
    """

    h: float = 1.0
    gain: float = 0.5
    damping: float = 1e-5
    slack: float = 1e-5
    dq_max: float = 0.5
    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    solver_max_iter: int = 20000
    step_tol: float = 1e-4
    secondary_iter: int = 200
    fade: float = FADE

    def __post_init__(self) -> None:
        positive("h", self.h, at_most=1.0)
        nonnegative("damping", self.damping)
        positive("slack", self.slack)
        positive("dq_max", self.dq_max)
        check_osqp_settings(eps_abs=self.eps_abs, eps_rel=self.eps_rel, polish=False,
                            max_iter=self.solver_max_iter)
        check_common(self.gain, self.step_tol, self.secondary_iter, self.fade)

    def prepare(self, problem: Problem, system: System) -> dict[int, OsqpQP]:
        return {}

    def _qp(self, cache: dict, key: int, n: int, rows: int, system: System) -> OsqpQP:
        if key not in cache:
            cache[key] = OsqpQP(n, np.ones((rows, n), bool), system.counts, eps_abs=self.eps_abs,
                                eps_rel=self.eps_rel, polish=False, max_iter=self.solver_max_iter)
        return cache[key]

    def step(self, cache: dict, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
             f: np.ndarray, d: np.ndarray | None) -> np.ndarray:
        n, m = q.size, G.shape[0]
        lo, hi = box(problem, system, q, self.dq_max)
        eye = np.eye(n)
        P1 = linalg.gram_t(G) + self.damping * eye
        c1 = -self.h * linalg.rmatvec(G, f)
        dq1 = spd_step(G, self.h * f, self.damping)   # level 1 without bounds, in closed form
        if not (np.all(dq1 >= lo) and np.all(dq1 <= hi)):
            dq1 = self._qp(cache, 1, n, n, system).solve(P1, c1, eye, lo, hi)
        if d is None:
            return dq1
        t = linalg.matvec(G, dq1)
        delta = min(self.slack, SLACK_FRACTION * float(np.max(np.abs(t)))) + 1e-12
        A = np.vstack([G, eye])
        lo2 = np.concatenate([t - delta, lo])
        hi2 = np.concatenate([t + delta, hi])
        try:
            return self._qp(cache, 2, n, m + n, system).solve(eye.copy(), -self.gain * d, A, lo2, hi2)
        except StepFailed:   # level 2 unsolved (OSQP on the thin slab): keep level 1's optimum
            return dq1
