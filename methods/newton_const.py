"""``newton-const``: the paper's pseudo-inverse Newton iteration with a constant h."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .base import STALLED_MESSAGE, JacobianEveryStep, pinv_step, positive
from .problem import Problem
from .registry import register
from .result import Recorder, Status
from .system import System


@register("newton-const", description="pseudo-inverse Newton, constant h (paper eq. 12-13)",
          tasks=("position", "pose"))
@dataclass
class NewtonConst(JacobianEveryStep):
    """Pseudo-inverse Newton with a constant step coefficient (paper eq. 13).

    Theta^{k+1} = Theta^k - h J^+(Theta^k) f(Theta^k), J^+ = J^T (J J^T)^-1 (eq. 12),
    f = r_d - g(Theta) (eq. 5).  A Jacobian is computed (known system) or estimated
    (unknown system, eq. 14-18) at every iterate, so joint updates = Jacobian updates,
    as in the paper's Table 1.

    h : step coefficient, unitless, 0 < h <= 1 (the paper's "dumping coefficient").

    Pose task (known system only): f = [p_d - p(Theta); log(R_d R(Theta)^T)] (SO(3) log,
    world frame) and the 6 x n world-aligned frame Jacobian in place of eq. 5 and eq. 8;
    stops when ||p_d - p|| < tol and ||log(R_d R^T)|| < rot_tol.  It observes the pose once
    more at the start (the base observed the position only).
    """

    h: float = 0.005

    def __post_init__(self) -> None:
        positive("h", self.h, at_most=1.0)

    @property
    def step_coefficient(self) -> float:  # type: ignore[override]
        return self.h

    def step(self, state, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
             f: np.ndarray) -> np.ndarray:
        """h G^+ f (eq. 13 with G = -J)."""
        return self.h * pinv_step(G, f)

    def _solve(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        if problem.target_rotation is not None:
            return self._solve_pose(problem, system, rec)
        return super()._solve(problem, system, rec)

    def _solve_pose(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        q = rec.q[-1]
        p, R = system.observe_pose(q)
        e0 = problem.error_norm(problem.target - p)
        for k in range(problem.max_iter):
            f = np.concatenate([problem.target - p, pin.log3(problem.target_rotation @ R.T)])
            e, w = problem.error_norm(f[:3]), float(np.linalg.norm(f[3:]))
            if e < problem.tol and w < problem.rot_tol:
                return Status.CONVERGED, ""
            if self.diverged(problem, e, e0):
                return Status.DIVERGED, f"error {e:.3g} exceeds the divergence bound"
            G = system.pose_jacobian(q)
            rec.mark_renewed()
            q_new = self.clip(problem, system, q + self.h * pinv_step(G, f))
            if not rec.moved(q, q_new):
                return Status.STALLED, STALLED_MESSAGE.format(k=k + 1, e=e)
            q = q_new
            p, R = system.observe_pose(q)
            rec.step(q, p, self.h)
        f_rot = pin.log3(problem.target_rotation @ R.T)
        if problem.error_norm(problem.target - p) < problem.tol and np.linalg.norm(f_rot) < problem.rot_tol:
            return Status.CONVERGED, ""
        return Status.MAX_ITER, f"no convergence in {problem.max_iter} joint updates"
