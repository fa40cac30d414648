"""Secondary objectives for a redundant arm: what to do with the joints the task leaves free.

A :class:`Secondary` is a scalar phi(q) to *minimise* while the task (position or pose) is
kept; it is given on the problem (``Problem(..., secondary=Secondary(...))``) and read by the
redundancy formulations (:mod:`methods.nullspace`, :mod:`methods.task_priority`,
:mod:`methods.qp_posture`, :mod:`methods.hqp`, :mod:`methods.sns`, :mod:`methods.nlp_secondary`).

Objectives (``kind``):

- ``posture``: phi(q) = 1/2 sum_i w_i (q_i - q_ref_i)^2, the weighted distance to a reference
  posture (pink's posture task); grad phi = w * (q - q_ref), Hessian diag(w).
- ``limits``: Liegeois's (1977) joint-limit measure
  phi(q) = H(q) = 1/n' sum_i ((q_i - a_i) / (u_i - l_i))^2,  a_i = (l_i + u_i) / 2,
  over the n' joints with finite limits (a continuous joint has none and is left out);
  grad_i = 2 (q_i - a_i) / (n' (u_i - l_i)^2).
- ``manipulability``: Yoshikawa's m(q) = sqrt(det(J J^T)) of the task Jacobian J (3 x n for
  the position task, 6 x n for the pose task), to be maximised: phi = -m.  With
  A = J J^T and J^+ = J^T A^-1, d m / d q_k = m tr(J^+ dJ/dq_k) (from d det A = det A
  tr(A^-1 dA)); dJ/dq_k by central differences of the Jacobian, (J(q + d e_k) - J(q - d e_k)) /
  2d with d = ``GRADIENT_STEP``: on the known system of the analytic (Pinocchio) Jacobian, on
  the unknown system of the finite-difference one.  Each of those 2n Jacobians is asked of the
  system and counted there (Jacobian updates; on the unknown system their observations too).

posture and limits need no model: their gradients are exact in q on every system.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import linalg
from .errors import InvalidProblem

OBJECTIVES = ("posture", "limits", "manipulability")
#: the central-difference step [rad] of dJ/dq_k in the manipulability gradient
GRADIENT_STEP = 1e-5
#: the manipulability gradient's step on a system whose Jacobian is itself a finite difference
UNKNOWN_GRADIENT_STEP = 1e-3

Jacobian = Callable[[np.ndarray], np.ndarray]


def _vector(name: str, value: object) -> np.ndarray:
    if isinstance(value, (str, bytes)):
        raise InvalidProblem(f"secondary {name} must be a vector of real numbers, got {value!r}")
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise InvalidProblem(f"secondary {name} must be a vector of real numbers: {exc}") from exc
    if a.dtype.kind not in "iuf" or a.ndim != 1:
        raise InvalidProblem(f"secondary {name} must be a vector of real numbers, got {value!r}")
    a = np.array(a, float)
    if not np.all(np.isfinite(a)):
        raise InvalidProblem(f"secondary {name} has non-finite entries: {a.tolist()}")
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Secondary:
    """A secondary objective phi(q) to minimise (see the module docstring).

    kind : "posture", "limits" or "manipulability".
    q_ref : the reference posture [rad] (posture only; required there), shape (n,).
    weights : per-joint weights w_i >= 0 of the posture distance (unitless; default all 1),
        not all zero, shape (n,).
    """

    kind: str
    q_ref: np.ndarray | None = None
    weights: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.kind, str) or self.kind not in OBJECTIVES:
            raise InvalidProblem(f"secondary objective {self.kind!r} is not one of {list(OBJECTIVES)}")
        if self.kind == "posture" and self.q_ref is None:
            raise InvalidProblem("secondary objective 'posture' needs q_ref, the reference posture")
        if self.kind != "posture" and (self.q_ref is not None or self.weights is not None):
            raise InvalidProblem(f"q_ref and weights belong to the posture objective, not {self.kind!r}")
        if self.q_ref is not None:
            object.__setattr__(self, "q_ref", _vector("q_ref", self.q_ref))
        if self.weights is not None:
            w = _vector("weights", self.weights)
            if (w < 0).any() or not (w > 0).any():
                raise InvalidProblem(f"secondary weights must be >= 0 and not all zero, got {w.tolist()}")
            if self.q_ref is not None and w.shape != self.q_ref.shape:
                raise InvalidProblem(f"secondary weights have {w.size} entries, q_ref has {self.q_ref.size}")
            object.__setattr__(self, "weights", w)

    # ------------------------------------------------------------------ validation
    def check(self, lower: np.ndarray, upper: np.ndarray, continuous: np.ndarray | None = None) -> None:
        """Raise :class:`InvalidProblem` unless the objective fits an arm with these limits:
        q_ref (and weights) of length n, q_ref within the limits (a continuous joint has none)."""
        if self.q_ref is None:
            return
        n = lower.size
        if self.q_ref.size != n:
            raise InvalidProblem(f"secondary q_ref has {self.q_ref.size} entries, the arm has {n} joints")
        free = np.zeros(n, bool) if continuous is None else np.asarray(continuous, bool)
        out = ~free & ((self.q_ref < lower - 1e-12) | (self.q_ref > upper + 1e-12))
        if out.any():
            j = int(np.flatnonzero(out)[0])
            raise InvalidProblem(
                f"secondary q_ref is outside the joint limits at joint index(es) "
                f"{np.flatnonzero(out).tolist()}: q_ref[{j}] = {self.q_ref[j]:.6g} not in "
                f"[{lower[j]:.6g}, {upper[j]:.6g}]")

    def w(self, n: int) -> np.ndarray:
        """The posture weights (all 1 when not given)."""
        return np.ones(n) if self.weights is None else self.weights

    # ------------------------------------------------------------------ value and gradient
    def value(self, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              jac: Jacobian | None = None) -> float:
        """phi(q) (``jac(q)``: the task Jacobian, needed by manipulability only)."""
        if self.kind == "posture":
            d = q - self.q_ref
            return 0.5 * linalg.dot(self.w(q.size) * d, d)
        if self.kind == "limits":
            return limit_measure(q, lower, upper)
        return -manipulability(jac(q))

    def gradient(self, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 jac: Jacobian | None = None, step: float = GRADIENT_STEP) -> np.ndarray:
        """grad phi(q), shape (n,) (see the module docstring for each objective)."""
        if self.kind == "posture":
            return self.w(q.size) * (q - self.q_ref)
        if self.kind == "limits":
            mask, mid, span = _limit_parts(lower, upper)
            g = np.zeros(q.size)
            k = max(int(mask.sum()), 1)
            g[mask] = 2.0 * (q[mask] - mid[mask]) / (k * span[mask] ** 2)
            return g
        return -manipulability_gradient(q, jac, step)

    def hessian_diag(self, n: int) -> np.ndarray | None:
        """The diagonal of phi's Hessian where it is constant (posture: w), else None."""
        return self.w(n) if self.kind == "posture" else None


# ---------------------------------------------------------------------- the measures
def _limit_parts(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(finite-limit mask, mid-range, range) of the joints."""
    mask = np.isfinite(lower) & np.isfinite(upper) & (upper > lower)
    mid = np.where(mask, 0.5 * (lower + upper), 0.0)
    span = np.where(mask, upper - lower, 1.0)
    return mask, mid, span


def limit_measure(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Liegeois's H(q) = 1/n' sum_i ((q_i - a_i) / (u_i - l_i))^2 over the finite-limit joints."""
    mask, mid, span = _limit_parts(lower, upper)
    if not mask.any():
        return 0.0
    x = (q[mask] - mid[mask]) / span[mask]
    return linalg.dot(x, x) / int(mask.sum())


def limit_margin(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """The smallest normalised distance to a joint limit, min_i min(q_i - l_i, u_i - q_i) /
    (u_i - l_i), over the finite-limit joints (0 at a limit, 0.5 at mid-range; nan: none)."""
    mask, _, span = _limit_parts(lower, upper)
    if not mask.any():
        return math.nan
    d = np.minimum(q[mask] - lower[mask], upper[mask] - q[mask]) / span[mask]
    return float(d.min())


def posture_distance(q: np.ndarray, q_ref: np.ndarray, weights: np.ndarray | None = None) -> float:
    """sqrt(sum_i w_i (q_i - q_ref_i)^2) [rad] (w = 1 when not given)."""
    d = np.asarray(q, float) - np.asarray(q_ref, float)
    w = np.ones(d.size) if weights is None else np.asarray(weights, float)
    return math.sqrt(linalg.dot(w * d, d))


def manipulability(J: np.ndarray) -> float:
    """Yoshikawa's m = sqrt(det(J J^T)) (0 at a singular J)."""
    A = linalg.gram(J)
    return math.sqrt(max(float(np.linalg.det(A)), 0.0))


def manipulability_gradient(q: np.ndarray, jac: Jacobian, step: float = GRADIENT_STEP) -> np.ndarray:
    """d m / d q_k = m tr(J^+ dJ/dq_k), dJ/dq_k = (J(q + d e_k) - J(q - d e_k)) / 2d.

    J^+ = J^T (J J^T)^-1; at a singular J (m = 0) the gradient is taken of det(J J^T) instead
    (m tr(J^+ dJ) is then 0/0): d det / d q_k = 2 tr(adj(A) J dJ^T), which points away from
    the singularity too."""
    J = jac(q)
    A = linalg.gram(J)
    det = float(np.linalg.det(A))
    n = q.size
    g = np.zeros(n)
    if det > 1e-300:
        m = math.sqrt(det)
        Jp = np.linalg.solve(A, J).T                      # n x m: J^T A^-1 (A symmetric)
        for k in range(n):
            e = np.zeros(n)
            e[k] = step
            dJ = (jac(q + e) - jac(q - e)) / (2.0 * step)
            g[k] = m * float(np.sum(Jp.T * dJ))           # tr(J^+ dJ) = sum (J^+)^T * dJ
        return g
    for k in range(n):   # singular: the gradient of det(J J^T), by central differences
        e = np.zeros(n)
        e[k] = step
        g[k] = (float(np.linalg.det(linalg.gram(jac(q + e)))) -
                float(np.linalg.det(linalg.gram(jac(q - e))))) / (2.0 * step)
    return g
