"""Online Jacobian estimates for a closed loop on a plant: finite differences, then per tick
Broyden's secant update or a Kalman filter, refreshed by finite differences.

Both start from the finite-difference estimate of the system (:meth:`System.renew_jacobian`:
one Jacobian update and its probe observations, counted) and refresh it every ``refresh``
ticks.  Between refreshes each tick k corrects G from the observed motion dr = r_k - r_{k-1}
(pose: dr = [p_k - p_{k-1}; log(R_k R_{k-1}^T)]) of the step dq = q_k - q_{k-1}; no
observation beyond the tick's own, counted in ``counts.secant_updates``:

- ``broyden``: G <- G + (dr - G dq) dq^T / (dq^T dq);
- ``kalman``: the rows of G share the regressor dq, so one covariance P (n x n) serves
  every row (recursive least squares with process noise):
      S = dq^T P dq + 2 sigma^2,  K = P dq / S,  G <- G + (dr - G dq) K^T,
      P <- P - K dq^T P + (kappa ||dq||)^2 I,
  sigma the plant's noise (the difference of two readings has variance 2 sigma^2), kappa
  [m/rad^2] the rate at which G changes as q moves.  A step small against the noise moves G
  little, where Broyden's update would divide the noise by ||dq||.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .. import linalg
from ..base import joint_step
from ..system import System

ESTIMATORS = ("broyden", "kalman")


class OnlineJacobian:
    """The estimate for one run on ``system`` (rows 3, or 6 for a pose)."""

    def __init__(self, system: System, kind: str, refresh: int | None, pose: bool,
                 p0: float = 1e-2, kappa: float = 1.0):
        self.system, self.kind, self.refresh, self.pose = system, kind, refresh, pose
        self.sigma = float(getattr(system, "noise", 0.0))
        self.p0, self.kappa = p0, kappa
        self.G: np.ndarray | None = None
        self.ticks = 0
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None
        self.P = None

    def _fd(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        s = self.system
        if self.pose:
            s.counts.jacobian_updates += 1
            return s._pose_jacobian(q)
        return s.renew_jacobian(q, r)

    def __call__(self, q: np.ndarray, r: np.ndarray, R: np.ndarray | None) -> np.ndarray:
        """The estimate at q from the tick's observation (r, R)."""
        fd = self.G is None or (self.refresh is not None and self.ticks % self.refresh == 0)
        self.ticks += 1
        if fd:
            self.G = np.array(self._fd(q, r), float)
            n = self.G.shape[1]
            self.P = self.p0 * np.eye(n)
        else:
            qp, rp, Rp = self._last
            dq = joint_step(qp, q, self.system.continuous if self.system.any_continuous else None)
            dr = r - rp
            if self.pose:
                dr = np.concatenate([dr, pin.log3(linalg.matmul(R, Rp.T))])
            self.system.counts.secant_updates += 1
            nu = dr - linalg.matvec(self.G, dq)
            if self.kind == "broyden":
                d = linalg.dot(dq, dq)
                if d > 0.0:
                    self.G = self.G + np.outer(nu, dq) / d
            else:
                Pd = linalg.matvec(self.P, dq)
                S = linalg.dot(dq, Pd) + 2.0 * self.sigma ** 2 + 1e-30
                K = Pd / S
                self.G = self.G + np.outer(nu, K)
                self.P = self.P - np.outer(K, Pd) + (self.kappa ** 2 * linalg.dot(dq, dq)) * np.eye(dq.size)
        self._last = (np.array(q, float), np.array(r, float), None if R is None else np.array(R, float))
        return self.G
