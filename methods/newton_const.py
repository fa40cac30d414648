"""``newton-const``: the paper's pseudo-inverse Newton iteration with a constant h."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import JacobianEveryStep, pinv_step, positive
from .problem import Problem
from .registry import register
from .system import System


@register("newton-const", description="pseudo-inverse Newton, constant h (paper eq. 12-13)")
@dataclass
class NewtonConst(JacobianEveryStep):
    """Pseudo-inverse Newton with a constant step coefficient (paper eq. 13).

    Theta^{k+1} = Theta^k - h J^+(Theta^k) f(Theta^k), J^+ = J^T (J J^T)^-1 (eq. 12),
    f = r_d - g(Theta) (eq. 5).  A Jacobian is computed (known system) or estimated
    (unknown system, eq. 14-18) at every iterate, so joint updates = Jacobian updates,
    as in the paper's Table 1.

    h : step coefficient, unitless, 0 < h <= 1 (the paper's "dumping coefficient").

    Pose task: see :class:`methods.base.JacobianEveryStep`.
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
