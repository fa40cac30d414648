"""``lm``: Levenberg-Marquardt with error-dependent damping (Sugihara 2011; Chan-Lawrence 1988)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import linalg
from .base import JacobianEveryStep, pinv_step, positive
from .dls import damped_step
from .errors import InvalidParameter
from .problem import Problem
from .registry import register
from .system import System

VARIANTS = ("sugihara", "chan-lawrence")
#: the constant damping of the Sugihara variant [m^2/rad^2] (see :class:`Lm`)
W_N_DEFAULT = 1e-5


def check_parameters(variant: str, w: float, w_n: float, alpha: float) -> None:
    """Raise :class:`InvalidParameter` unless ``variant`` is known, ``w`` and ``w_n`` are
    positive and 0 < ``alpha`` <= 1 (``lm`` and its compiled twin ``kernel-lm``)."""
    if variant not in VARIANTS:
        raise InvalidParameter(f"parameter variant={variant!r} is not one of {list(VARIANTS)}")
    positive("w", w)
    positive("w_n", w_n)
    positive("alpha", alpha, at_most=1.0)


@register("lm", description="Levenberg-Marquardt, error-dependent damping (Sugihara / Chan-Lawrence)")
@dataclass
class Lm(JacobianEveryStep):
    """Levenberg-Marquardt with a damping that shrinks with the error.

    q_{k+1} = q_k + alpha (G^T G + lambda_k I)^-1 G^T f(q_k)
            = q_k + alpha G^T (G G^T + lambda_k I)^-1 f(q_k),   G = dg/dq(q_k),
    with E_k = 1/2 ||f(q_k)||^2 [m^2] and

    - ``variant="sugihara"`` (Sugihara 2011): lambda_k = w E_k + w_n; w_n > 0 keeps the step
      defined at singular configurations;
    - ``variant="chan-lawrence"`` (Chan & Lawrence 1988, error-damped pseudo-inverse):
      lambda_k = w E_k; at E -> 0 this is the paper's pseudo-inverse step (eq. 12-13), and a
      singular G G^T with lambda_k = 0 gives status ``singular``.

    A Jacobian is computed at every iterate (joint updates = Jacobian updates).

    variant : "sugihara" or "chan-lawrence".
    w : weight of E in lambda [1/rad^2] (lambda has the units of G G^T, m^2/rad^2), > 0.
    w_n : constant damping of the Sugihara variant [m^2/rad^2], > 0 (unused otherwise).
        Default 1e-5, chosen on a tuning split (targets and starts of seed 12345, disjoint from
        the bench's and the sweeps' seed 0).  Near the solution lambda -> w_n, and the error
        falls only linearly, by w_n / (sigma^2 + w_n) per update along a singular direction of
        G with value sigma: 1e-3, the earlier default, made convergence crawl where sigma^2 is
        not large next to it.  With 20 restarts of 30 updates, 200 targets per arm, the same
        rule compiled (``kernel-lm``, which takes the same step to 1e-12; no-progress window
        5): panda pose 187 -> 197 / 200 solved
        (w = 1) and 188 -> 197 (w = 0.1); position 200 / 200 either way on panda, xarm7, ur5
        and kinova with 2-10 % fewer updates; 1e-4 already gets most of it, 1e-6 changes
        nothing more.  This method itself, position, 300 targets per arm: mean updates per
        target 19.8 -> 19.3 (panda), 18.5 -> 18.0 (xarm7), 21.1 -> 20.1 (ur5), 22.0 -> 21.5
        (kinova), success unchanged (299-300 / 300).
    alpha : step size, unitless, 0 < alpha <= 1.  Not the paper's h; lambda is a damping.
    """

    variant: str = "sugihara"
    w: float = 1.0
    w_n: float = W_N_DEFAULT
    alpha: float = 1.0

    def __post_init__(self) -> None:
        check_parameters(self.variant, self.w, self.w_n, self.alpha)

    def damping(self, f: np.ndarray) -> float:
        """lambda_k [m^2/rad^2] for the error f [m]."""
        E = 0.5 * linalg.dot(f, f)
        return self.w * E + (self.w_n if self.variant == "sugihara" else 0.0)

    @property
    def step_coefficient(self) -> float:  # type: ignore[override]
        return self.alpha

    def step(self, state, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
             f: np.ndarray) -> np.ndarray:
        lam = self.damping(f)
        return self.alpha * (damped_step(G, f, lam) if lam > 0 else pinv_step(G, f))
