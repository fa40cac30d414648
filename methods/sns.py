"""``sns``: saturation in the null space (Flacco, De Luca & Khatib 2012): hard joint limits
kept by saturating joints one at a time and re-solving the task with the rest.

Per iterate, the box B = [lo, hi] of the step (joint limits on q + dq, |dq_i| <= dq_max;
:func:`methods.qp_osqp.step_bounds`) and the task velocity x = h f.  Starting from W = I (all
joints free), dq_N = k d(q) (the secondary velocity), s* = 0:

    repeat
        dq = dq_N + (G W)^# (x - G dq_N)                     (G W: saturated columns zeroed)
        if dq in B: done
        a = (G W)^# x,  b = dq - a;  per free joint i the largest s with lo_i <= s a_i + b_i <= hi_i;
        s = min_i of those (the task scale that fits), j = its joint (the most critical)
        if s > s*: remember (s*, W, dq_N)
        saturate j: W_jj = 0, dq_N_j = the bound of B it violates
        if fewer free joints than task rows: back to (s*, W, dq_N), dq = dq_N + (G W)^# (s* x - G dq_N); done

(Flacco et al.'s Algorithm 1, velocity level; when even the best scale is s* = 0 -- more joints
at their bounds than the task leaves free -- the step is the unsaturated task step
(G^# x, the loop then clips q to the limits, as ``lm`` does); (G W)^# = (G W)^T (G W W G^T + mu I)^-1 with a
small mu).  The step keeps the limits by construction (no clipping needed); when the task
cannot be met within B it is scaled down (s < 1) rather than distorted.  When the secondary
velocity forces s < 1, the step without it (dq_N = 0) is taken instead if its s is larger: the
secondary objective never slows the task.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import linalg
from .base import positive, spd_step
from .problem import Problem
from .qp_posture import box
from .redundant import FADE, RedundancyMethod, check_common
from .registry import register
from .system import System

#: a step component this far outside its bound [rad] counts as inside (rounding)
BOUND_SLACK = 1e-12


def _solve_w(G: np.ndarray, free: np.ndarray, v: np.ndarray, mu: float) -> np.ndarray:
    """(G W)^# v: the damped pseudo-inverse of G with its saturated columns zeroed."""
    GW = G * free[None, :]
    return spd_step(GW, v, mu)


def sns_step(G: np.ndarray, x: np.ndarray, dq_n: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             mu: float) -> tuple[np.ndarray, float]:
    """(dq, task scale s) of the SNS iteration in the module docstring."""
    n, m = G.shape[1], G.shape[0]
    free = np.ones(n)
    dq_n = np.clip(np.array(dq_n, float), lo, hi)
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    for _ in range(n + 1):
        a = _solve_w(G, free, x, mu)
        b = dq_n - _solve_w(G, free, linalg.matvec(G, dq_n), mu)
        dq = a + b
        if np.all(dq >= lo - BOUND_SLACK) and np.all(dq <= hi + BOUND_SLACK):
            return dq, 1.0
        # the largest task scale s in [0, 1] that keeps each free joint in its bound
        s_i = np.full(n, np.inf)
        for i in range(n):
            if free[i] == 0.0 or abs(a[i]) < 1e-15:
                if free[i] and not (lo[i] - BOUND_SLACK <= b[i] <= hi[i] + BOUND_SLACK):
                    s_i[i] = 0.0
                continue
            s_lo, s_hi = (lo[i] - b[i]) / a[i], (hi[i] - b[i]) / a[i]
            s_i[i] = max(s_lo, s_hi)
        j = int(np.argmin(s_i))
        s = float(min(max(s_i[j], 0.0), 1.0))
        if best is None or s > best[0]:
            best = (s, free.copy(), dq_n.copy())
        free[j] = 0.0
        dq_n[j] = hi[j] if dq[j] > hi[j] else lo[j]
        if free.sum() < m:
            break
    s, free, dq_n = best
    if s <= 0.0:   # no joint set keeps any task motion feasible: the unsaturated task step
        return _solve_w(G, np.ones(n), x, mu), 0.0
    dq = dq_n + _solve_w(G, free, s * x - linalg.matvec(G, dq_n), mu)
    return np.clip(dq, lo, hi), s


@register("sns", description="saturation in the null space (Flacco, De Luca & Khatib): hard limits by "
          "saturating joints, task scaled", systems=("known", "unknown"))
@dataclass
class Sns(RedundancyMethod):
    """The SNS step of the module docstring.

    h : task step coefficient, unitless, 0 < h <= 1.
    gain : k, unitless (> 0).
    mu : damping of (G W)^# [m^2/rad^2] (> 0).
    dq_max : bound on every |dq_i| [rad].
    step_tol, secondary_iter : the secondary phase's stop rule (:mod:`methods.redundant`).
    fade : the secondary term's fade-in over the task error (0: none until the task is met).
    """

    h: float = 1.0
    gain: float = 0.5
    mu: float = 1e-5
    dq_max: float = 0.5
    step_tol: float = 1e-4
    secondary_iter: int = 200
    fade: float = FADE

    def __post_init__(self) -> None:
        positive("h", self.h, at_most=1.0)
        positive("mu", self.mu)
        positive("dq_max", self.dq_max)
        check_common(self.gain, self.step_tol, self.secondary_iter, self.fade)

    def step(self, state, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
             f: np.ndarray, d: np.ndarray | None) -> np.ndarray:
        lo, hi = box(problem, system, q, self.dq_max)
        dq_n = np.zeros(q.size) if d is None else self.gain * d
        dq, s = sns_step(G, self.h * f, dq_n, lo, hi, self.mu)
        if s < 1.0 and d is not None:   # the secondary must not cost task progress
            dq0, s0 = sns_step(G, self.h * f, np.zeros(q.size), lo, hi, self.mu)
            if s0 > s:
                dq = dq0
        return dq
