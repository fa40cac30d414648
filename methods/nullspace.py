"""``nullspace``: the paper's pseudo-inverse Newton step with a null-space projected gradient.

Liegeois (1977) gradient projection on the paper's step (eq. 12-13):

    dq = h G^+ f + k (I - G^+ G) d(q),   G^+ = G^T (G G^T + lambda I)^-1,

f the task error, d(q) the secondary objective's descent direction
(:func:`methods.redundant.direction`), then the whole step scaled down to |dq_i| <= dq_max.
With limits enforced the null-space term is shortened so that it pushes no joint into a limit
(:func:`methods.redundant.fit_secondary`).
lambda = 0 is the paper's minimum-norm step (a singular G G^T: status ``singular``); without a
secondary objective this is ``newton-const`` with a step bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import nonnegative, positive, spd_step
from .problem import Problem
from .redundant import FADE, RedundancyMethod, check_common, fit_secondary, null_project
from .registry import register
from .system import System


def bounded(dq: np.ndarray, dq_max: float) -> np.ndarray:
    """dq scaled by min(1, dq_max / max_i |dq_i|) (its direction kept)."""
    big = float(np.max(np.abs(dq))) if dq.size else 0.0
    return dq * (dq_max / big) if big > dq_max else dq


@register("nullspace", description="pseudo-inverse Newton h G^+ f plus null-space projected secondary "
          "gradient (Liegeois)", systems=("known", "unknown"))
@dataclass
class Nullspace(RedundancyMethod):
    """dq = h G^+ f + k (I - G^+ G) d(q), |dq_i| <= dq_max (module docstring).

    h : the paper's step coefficient, unitless, 0 < h <= 1.
    gain : k, unitless (> 0), the fraction of the secondary direction asked for per step.
    damping : lambda [m^2/rad^2] in G^+ (>= 0; 0 is the paper's pseudo-inverse).
    dq_max : bound on every |dq_i| of a step [rad].
    step_tol, secondary_iter : the secondary phase's stop rule (:mod:`methods.redundant`).
    fade : the secondary term's fade-in over the task error (0: none until the task is met).
    """

    h: float = 1.0
    gain: float = 0.5
    damping: float = 0.0
    dq_max: float = 0.5
    step_tol: float = 1e-4
    secondary_iter: int = 200
    fade: float = FADE

    def __post_init__(self) -> None:
        positive("h", self.h, at_most=1.0)
        nonnegative("damping", self.damping)
        positive("dq_max", self.dq_max)
        check_common(self.gain, self.step_tol, self.secondary_iter, self.fade)

    def step(self, state, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
             f: np.ndarray, d: np.ndarray | None) -> np.ndarray:
        dq = self.h * spd_step(G, f, self.damping)
        if d is not None:
            dq = fit_secondary(problem, system, q, dq, self.gain * null_project(G, d, self.damping))
        return bounded(dq, self.dq_max)
