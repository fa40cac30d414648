"""``task-priority``: singularity-robust task priority (Nakamura, Hanafusa & Yoshikawa 1987;
Chiaverini 1997) with the Levenberg-Marquardt damping of ``lm`` on the primary task.

Primary task: the damped least-squares step G^#_lambda f, G^#_lambda = G^T (G G^T +
lambda I)^-1 with lambda = w E + w_n, E = 1/2 ||f||^2 (``lm``'s Sugihara rule).  Secondary
task: the joint-space velocity k d(q) (:func:`methods.redundant.direction`), projected into the
null space of the primary with N = I - G^#_mu G, mu = w_n (never singular):

- ``variant="chiaverini"`` (singularity-robust, Chiaverini 1997): the secondary term is not
  compensated for the primary step: dq = G^#_lambda f + N k d;
- ``variant="nakamura"`` (Nakamura et al. 1987, secondary Jacobian I): the secondary
  velocity is corrected for what the primary step already does,
  dq = G^#_lambda f + N (k d - G^#_lambda f).

then scaled down to |dq_i| <= dq_max; with limits enforced the null-space term is shortened so
that it pushes no joint into a limit (:func:`methods.redundant.fit_secondary`).  Without a
secondary objective this is ``lm`` with a step bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import linalg
from .base import choice, positive, spd_step
from .nullspace import bounded
from .problem import Problem
from .redundant import FADE, RedundancyMethod, check_common, fit_secondary, null_project
from .registry import register
from .system import System

VARIANTS = ("chiaverini", "nakamura")


@register("task-priority", description="singularity-robust task priority (Chiaverini / Nakamura), "
          "lm damping on the task", systems=("known", "unknown"))
@dataclass
class TaskPriority(RedundancyMethod):
    """dq = G^#_lambda f + N k d (chiaverini) or + N (k d - G^#_lambda f) (nakamura).

    variant : "chiaverini" or "nakamura" (module docstring).
    w : weight of E in lambda [1/rad^2], > 0 (``lm``'s w).
    w_n : constant damping [m^2/rad^2], > 0 (``lm``'s w_n; also mu of the projector).
    gain : k, unitless (> 0).
    dq_max : bound on every |dq_i| of a step [rad].
    step_tol, secondary_iter : the secondary phase's stop rule (:mod:`methods.redundant`).
    fade : the secondary term's fade-in over the task error (0: none until the task is met).
    """

    variant: str = "chiaverini"
    w: float = 1.0
    w_n: float = 1e-5
    gain: float = 0.5
    dq_max: float = 0.5
    step_tol: float = 1e-4
    secondary_iter: int = 200
    fade: float = FADE

    def __post_init__(self) -> None:
        choice("variant", self.variant, VARIANTS)
        positive("w", self.w)
        positive("w_n", self.w_n)
        positive("dq_max", self.dq_max)
        check_common(self.gain, self.step_tol, self.secondary_iter, self.fade)

    def step(self, state, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
             f: np.ndarray, d: np.ndarray | None) -> np.ndarray:
        lam = self.w * 0.5 * linalg.dot(f, f) + self.w_n
        primary = spd_step(G, f, lam)
        if d is None:
            return bounded(primary, self.dq_max)
        v = self.gain * d
        if self.variant == "nakamura":
            v = v - primary
        return bounded(fit_secondary(problem, system, q, primary, null_project(G, v, self.w_n)),
                       self.dq_max)
