"""``dls``: damped least squares with a fixed damping (Wampler 1986)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import JacobianEveryStep, positive, spd_step
from .problem import Problem
from .registry import register
from .system import System


def damped_step(G: np.ndarray, f: np.ndarray, lam2: float) -> np.ndarray:
    """G^T (G G^T + lam2 I)^-1 f, the damped least-squares step (m x m solve, by
    :func:`methods.base.spd_step`: the same bits on every CPU).

    Equal to (G^T G + lam2 I)^-1 G^T f; it minimises ||G dq - f||^2 + lam2 ||dq||^2.
    """
    return spd_step(G, f, lam2)


@register("dls", description="damped least squares, fixed damping lambda (Wampler)")
@dataclass
class Dls(JacobianEveryStep):
    """Damped least squares with a fixed damping lambda (Wampler 1986).

    q_{k+1} = q_k + alpha G^T (G G^T + lambda^2 I)^-1 f(q_k),  G = dg/dq(q_k) = -J,
    f = r_d - g(q_k) (eq. 5): the minimiser of ||G dq - f||^2 + lambda^2 ||dq||^2, scaled by
    alpha.  lambda -> 0 gives the paper's eq. 13 with h = alpha.  A Jacobian is computed at
    every iterate (joint updates = Jacobian updates).

    damping : lambda [m/rad] (G G^T has units m^2/rad^2), > 0.  Not the paper's h.
    alpha : step size, unitless, 0 < alpha <= 1 (1: the full damped step).
    """

    damping: float = 0.5
    alpha: float = 1.0

    def __post_init__(self) -> None:
        positive("damping", self.damping)
        positive("alpha", self.alpha, at_most=1.0)

    @property
    def step_coefficient(self) -> float:  # type: ignore[override]
        return self.alpha

    def step(self, state, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
             f: np.ndarray) -> np.ndarray:
        return self.alpha * damped_step(G, f, self.damping ** 2)
