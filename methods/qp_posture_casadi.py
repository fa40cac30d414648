"""``qp-posture-casadi``: the weighted QP step of ``qp-posture``, formulated in CasADi.

The same problem as :mod:`methods.qp_posture` at every iterate,

    min_dq  1/2 w ||G dq - h f||^2 + 1/2 w_s ||dq - k d(q)||^2 + 1/2 lambda ||dq||^2
    s.t.    |dq_i| <= dq_max,  lower <= q + dq <= upper (if problem.enforce_limits),

i.e. P = w G^T G + (w_s + lambda) I, c = -w h G^T f - w_s k d on the step box, solved by
``casadi.conic`` (:class:`methods.qp_casadi.CasadiBoxQP`, the conic Function built once per
solve; plugin ``qpoases``, active set, or ``osqp``).  Weighted, not lexicographic: the task
keeps a residual of order w_s (see :mod:`methods.qp_posture`), the trade this formulation makes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import Problem
from .qp_casadi import CasadiBoxQP, check_plugin
from .qp_posture import QpPosture, box
from .registry import register
from .system import System


@register("qp-posture-casadi", description="weighted QP: task + w_s ||dq - k d||^2 under joint limits "
          "(CasADi conic: qpoases / osqp plugin)", systems=("known", "unknown"))
@dataclass
class QpPostureCasadi(QpPosture):
    """``qp-posture``'s QP (its parameters and units) solved by ``casadi.conic``.

    plugin : "qpoases" (active set) or "osqp" (ADMM; eps_abs, eps_rel passed to it).  An
        unknown name raises InvalidParameter, a plugin this CasADi cannot load
        MethodUnavailable, both naming it; a step the plugin does not solve ends the run
        ``solver_failed`` with the plugin's status.
    """

    plugin: str = "qpoases"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_plugin(self.plugin)

    def prepare(self, problem: Problem, system: System) -> CasadiBoxQP:
        return CasadiBoxQP(system.dof, system.counts, self.plugin, eps_abs=self.eps_abs,
                           eps_rel=self.eps_rel, polish=False, max_iter=self.solver_max_iter)

    def step(self, qp: CasadiBoxQP, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
             f: np.ndarray, d: np.ndarray | None) -> np.ndarray:
        lo, hi = box(problem, system, q, self.dq_max)
        return qp.solve(*self.objective(G, f, d), lo, hi)
