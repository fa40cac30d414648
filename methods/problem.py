"""The IK problem and the stop rule (the paper's "evaluation function", STEP 4).

The stop rule tests f = r_d - g(q) (paper eq. 5) in a chosen norm against ``tol``.  The
paper does not state its threshold or norm; see ``stop_test`` for the counting convention
that reproduces its Table 1.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from .errors import InvalidProblem

NORMS = {"2": 2, "inf": np.inf, "1": 1}
STOP_TESTS = ("before_step", "after_step")


@dataclass(frozen=True)
class Problem:
    """Reach ``target`` from ``q0``; immutable once validated (``dataclasses.replace`` for a
    variant).

    Parameters
    ----------
    q0 : start configuration [rad], shape (n,)
    target : target end point r_d [m], shape (3,)
    tol : stop threshold on ||f|| [m]
    norm : "2", "inf" or "1"
    stop_test : "before_step" stops as soon as ||f(q_k)|| < tol, before any further step.
        "after_step" tests ||f(q_k)|| after the step q_k -> q_{k+1} computed from it has been
        taken, as a loop ``f = r_d - g(q); step; if ||f|| < tol: break`` does; it counts one
        step more.  The paper's Table 1 (823 / 823) is reproduced by "after_step" with the
        2-norm and tol = 0.04 m; "before_step" gives 822.
    max_iter : cap on joint updates; a method stops with status ``max_iter`` there.
    enforce_limits : methods that support joint limits keep q within them.
    target_rotation : target orientation R_d of the end frame (3 x 3, world frame) for the
        ``pose`` task; None for the position task.
    rot_tol : stop threshold [rad] on the orientation error ||log(R_d R(q)^T)|| (pose task).
    """

    q0: np.ndarray
    target: np.ndarray
    tol: float = 1e-4
    norm: str = "2"
    stop_test: str = "before_step"
    max_iter: int = 5000
    enforce_limits: bool = False
    target_rotation: np.ndarray | None = None
    rot_tol: float = 1e-3

    def __post_init__(self) -> None:
        def fix(name: str, value: object) -> None:   # normalise a field of the frozen object
            object.__setattr__(self, name, value)

        if self.target_rotation is not None:
            R = np.array(self.target_rotation, dtype=float)
            if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.allclose(
                    R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
                raise InvalidProblem(f"target_rotation must be a 3 x 3 rotation matrix, got {R}")
            R.flags.writeable = False
            fix("target_rotation", R)
        for name in ("q0", "target"):
            v = np.array(getattr(self, name), dtype=float)
            if v.ndim != 1:
                raise InvalidProblem(f"{name} must be a vector, got shape {v.shape}")
            if not np.all(np.isfinite(v)):
                raise InvalidProblem(f"{name} has non-finite entries: {v}")
            v.flags.writeable = False
            fix(name, v)
        if self.norm not in NORMS:
            raise InvalidProblem(f"norm {self.norm!r} is not one of {sorted(NORMS)}")
        if self.stop_test not in STOP_TESTS:
            raise InvalidProblem(f"stop_test {self.stop_test!r} is not one of {STOP_TESTS}")
        for name in ("tol", "rot_tol"):
            v = getattr(self, name)
            if not (isinstance(v, numbers.Real) and math.isfinite(v) and v > 0):
                raise InvalidProblem(f"{name} must be a positive number, got {v!r}")
        if not (isinstance(self.max_iter, numbers.Integral) and self.max_iter >= 1):
            raise InvalidProblem(f"max_iter must be an integer >= 1, got {self.max_iter!r}")

    def error_norm(self, f: np.ndarray) -> float:
        """||f|| in the problem's norm."""
        if self.norm == "2":
            return math.sqrt(float(f @ f))
        return float(np.linalg.norm(f, NORMS[self.norm]))

    def check_start(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """With limits enforced, a start outside them is an error naming the joints."""
        if self.q0.shape != lower.shape:
            raise InvalidProblem(f"q0 has {self.q0.size} entries, the arm has {lower.size} joints")
        if self.enforce_limits:
            outside = (self.q0 < lower - 1e-12) | (self.q0 > upper + 1e-12)
            if outside.any():
                bad = np.flatnonzero(outside)
                j = int(bad[0])
                raise InvalidProblem(
                    f"start q0 is outside the joint limits at joint index(es) {bad.tolist()}: "
                    f"q0[{j}] = {self.q0[j]:.6g} not in [{lower[j]:.6g}, {upper[j]:.6g}]"
                )
