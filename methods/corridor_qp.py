"""``corridor-qp``: the paper's controllable h (STEP 1-4) recast as a constrained QP.

The paper enlarges its step while the end point moves straight to the target and renews
the Jacobian only when the end point leaves the straight orbit.  Here every step takes the
*largest progress along the start-target line* whose predicted end point stays inside a
corridor around that line; the Jacobian is held until the observed end point departs from
the prediction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import linalg
from .base import (STALLED_MESSAGE, Method, StepFailed, check_own_progress, continuous_mask,
                   joint_step, own_progress, positive, spd_step)
from .errors import InvalidParameter
from .problem import Problem
from .qp_osqp import InfeasibleStep, OsqpQP, step_bounds
from .registry import register
from .result import IKResult, Recorder, Status
from .system import System

PRED_TESTS = ("lateral", "full")


def plane_directions(u: np.ndarray, sides: int) -> np.ndarray:
    """``sides`` unit vectors (rows) at angles k pi / sides in the plane orthogonal to u.

    |n_k . w| <= d for all k is a regular 2*sides-gon around the line, circumscribing the
    circle of radius d; with d = delta cos(pi / (2 sides)) it is inscribed in the circle of
    radius delta.
    """
    a = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = np.cross(u, a)
    e1 /= linalg.norm(e1)
    e2 = np.cross(u, e1)
    # libm's scalar cos/sin, not numpy's: numpy picks a SIMD implementation per CPU
    t = [math.pi * k / sides for k in range(sides)]
    c, s = np.array([math.cos(x) for x in t]), np.array([math.sin(x) for x in t])
    return c[:, None] * e1 + s[:, None] * e2


@register("corridor-qp", description="largest progress along the line in a corridor (QP, OSQP)")
@dataclass
class CorridorQp(Method):
    """The paper's STEP 1-4 as optimisation: progress along the line within a corridor.

    With r_s = g(q_0), u = (r_d - r_s)/||r_d - r_s||, the held Jacobian G and the observed
    end point r_k = g(q_k), each step solves (variables dq [rad], s [m])

        max   s  - 1/2 mu ||P (r_k + G dq - r_s)||^2 - 1/2 eps ||dq||^2
        s.t.  s <= u'G dq                            (predicted progress along the line)
              s <= u'(r_d - r_k)                     (do not pass the target)
              |n_j'(r_k + G dq - r_s)| <= delta cos(pi/(2 sides)),  j = 1..sides
                                                     (predicted end point in the corridor)
              |dq_i| <= rho                          (trust region)
              lower <= q_k + dq <= upper             (if problem.enforce_limits)

    (P = I - u u', n_j the plane directions of :func:`plane_directions`: the corridor is a
    regular polygon inscribed in the circle of radius delta around the line.)  Then
    q_{k+1} = q_k + dq and r_{k+1} = g(q_{k+1}) is observed.

    STEP 1: G is computed at q_0; the trust region is rho.  STEP 2: G is held while the
    observed end point stays near the prediction, miss_k = ||P (r_{k+1} - (r_k + G dq))||
    <= pred_tol (``pred_test="lateral"``: only the part across the line, which is what
    bends the path; "full": the whole 3-vector); with ``aim`` set, the next trust region is
    rho_{k+1} = min(rho, aim * pred_tol * ||dq||_inf / miss_k), the step whose miss,
    growing in proportion to the step, would be aim * pred_tol (the paper's controllable h,
    as a trust region).  STEP 3: when miss_k > pred_tol or rho_{k+1} < rho_min, G is renewed
    at q_{k+1} and the trust region returns to rho.  STEP 4: repeat until the problem's stop
    rule.  With ``secant=True`` a held G also gets Broyden's rank-one correction from each
    observed (dq, dr) (no observation, counted in ``secant_updates``).  One OSQP problem is
    set up per solve and updated in place (warm-started) at every step.

    Defaults were calibrated on the paper's scenario to meet the goal (at most 48 joint
    and 5 Jacobian updates at a path deviation no worse than newton-adaptive's); the study's
    comparison and Pareto tables (reports/) give the numbers they produce.

    delta : corridor radius [m] around the start-target line, > 0.
    rho : largest trust region on every |dq_i| [rad], > 0.
    pred_tol : departure of the observed end point from the prediction that renews G [m].
    pred_test : "lateral" or "full", see STEP 2.
    aim : target fraction (0, 1] of pred_tol for the next step's miss; None keeps rho fixed.
    rho_min : smallest trust region [rad] before G is renewed instead (with ``aim``).
    secant : rank-one (Broyden) corrections of the held G between renewals.
    sides : number of direction pairs of the polygonal corridor (>= 2; 4 = octagon).
    mu : weight pulling the predicted end point onto the line [1/m], >= 0.
    eps : regularisation of ||dq||^2 [m/rad^2], > 0 (makes the step unique).
    eps_abs, eps_rel, polish, solver_max_iter : OSQP settings.

    An infeasible step (the end point has left the corridor farther than the trust region
    can correct) renews G once and retries.  OSQP's failures never end the run: any other
    OSQP failure (iteration cap, inaccurate, ...) sets the problem up anew (cold start, rule
    "qp-reset"); if that fails too, or the step stays infeasible with a fresh G, the step is
    the closed form of :meth:`_fallback` (rule "fallback": damped least squares toward the
    line, scaled into the trust region and the limits).  ``IKResult.step_rules[k]`` names the
    rule of joint update k+1 ("qp", "qp-reset", "fallback").  No creep: when the error has not
    fallen below ``progress_ratio`` times its best of more than ``progress_window`` joint
    updates ago, the status is ``no_progress``.
    """

    delta: float = 0.001
    rho: float = 0.045
    pred_tol: float = 0.011
    pred_test: str = "lateral"
    aim: float | None = 0.65
    rho_min: float = 0.015
    secant: bool = False
    sides: int = 4
    mu: float = 10.0
    eps: float = 1e-4
    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    polish: bool = True
    solver_max_iter: int = 10000
    progress_window: int = 100
    progress_ratio: float = 0.99

    def __post_init__(self) -> None:
        for name in ("delta", "rho", "pred_tol", "eps", "eps_abs", "eps_rel"):
            positive(name, getattr(self, name))
        if not (isinstance(self.mu, (int, float)) and np.isfinite(self.mu) and self.mu >= 0):
            raise InvalidParameter(f"parameter mu must be >= 0, got {self.mu!r}")
        if self.aim is not None and not (isinstance(self.aim, (int, float)) and 0 < self.aim <= 1):
            raise InvalidParameter(f"parameter aim must be None or in (0, 1], got {self.aim!r}")
        if not (isinstance(self.rho_min, (int, float)) and 0 <= self.rho_min <= self.rho):
            raise InvalidParameter(
                f"parameter rho_min must be in [0, rho={self.rho}], got {self.rho_min!r}"
            )
        if self.pred_test not in PRED_TESTS:
            raise InvalidParameter(
                f"parameter pred_test={self.pred_test!r} is not one of {list(PRED_TESTS)}"
            )
        if not (isinstance(self.sides, int) and self.sides >= 2):
            raise InvalidParameter(f"parameter sides must be an integer >= 2, got {self.sides!r}")
        check_own_progress(self.progress_window, self.progress_ratio)
        if not (isinstance(self.solver_max_iter, int) and self.solver_max_iter >= 1):
            raise InvalidParameter(
                f"parameter solver_max_iter must be an integer >= 1, got {self.solver_max_iter!r}"
            )

    def _solve(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        q, r = rec.q[-1], rec.r[-1]
        r_s, target = r.copy(), problem.target
        n = system.dof
        e0 = problem.error_norm(target - r)
        line = target - r_s
        L = linalg.norm(line)
        u = line / L if L > 0 else np.array([1.0, 0.0, 0.0])
        N = plane_directions(u, self.sides)
        Pu = np.eye(3) - np.outer(u, u)
        half = self.delta * math.cos(math.pi / (2 * self.sides))
        m = 2 + self.sides + n
        mask = np.zeros((m, n + 1), bool)
        mask[0, :] = True                  # u'G dq - s >= 0
        mask[1, n] = True                  # s <= u'(r_d - r)
        mask[2:2 + self.sides, :n] = True  # corridor
        mask[2 + self.sides:, :n] = np.eye(n, dtype=bool)
        qp = OsqpQP(n + 1, mask, system.counts, eps_abs=self.eps_abs, eps_rel=self.eps_rel,
                    polish=self.polish, max_iter=self.solver_max_iter)
        G = system.jacobian(q, r)          # STEP 1
        rec.mark_renewed(system.last_jacobian)
        fresh, rho = True, self.rho
        watch = own_progress(problem, self.progress_window, self.progress_ratio, e0, rec.t0)
        e_before = None
        for k in range(problem.max_iter):
            f = target - r
            e = problem.error_norm(f)
            if problem.met(e, e_before):
                return Status.CONVERGED, ""
            if self.diverged(problem, e, e0):
                return Status.DIVERGED, f"error {e:.3g} exceeds the divergence bound"
            if k and (end := watch.update(e)) is not None:
                return end
            try:
                lo, hi = step_bounds(problem, system, q, rho)
            except InfeasibleStep as exc:
                return Status.INFEASIBLE, f"step {k + 1}: {exc}"
            rule, reset = "qp", False
            while True:
                try:
                    dq = qp.solve(*self._qp(G, r, r_s, target, u, N, Pu, half, lo, hi))[:n]
                    break
                except StepFailed as exc:
                    if exc.status is Status.INFEASIBLE and not fresh:
                        G = system.jacobian(q, r)  # a stale G may be what cannot correct
                        rec.mark_renewed(system.last_jacobian)
                        fresh = True
                        continue
                    if exc.status is Status.SOLVER_FAILED and not reset:
                        qp.solver, reset, rule = None, True, "qp-reset"  # cold start: set up anew
                        continue
                    # iteration cap, inaccurate or infeasible with a fresh G: the closed form
                    dq, rule = self._fallback(G, r, r_s, target, u, lo, hi), "fallback"
                    break
            q_new = self.clip(problem, system, q + dq)
            if not rec.moved(q, q_new):
                return Status.STALLED, STALLED_MESSAGE.format(k=k + 1, e=e)
            self._rules.append(rule)
            dq, q = joint_step(q, q_new, continuous_mask(system, n)), q_new   # the step taken
            r_pred, r_prev = r + linalg.matvec(G, dq), r
            r = system.observe(q)
            rec.step(q, r)
            fresh, e_before = False, e
            if e < problem.tol and problem.met(problem.error_norm(target - r), e):
                return Status.CONVERGED, ""   # "after_step": the step from within tol landed within tol
            miss = r - r_pred
            if self.pred_test == "lateral":
                miss = linalg.matvec(Pu, miss)
            miss_n = linalg.norm(miss)
            if self.aim is not None:   # next trust region: aim its miss at aim * pred_tol
                step = float(np.max(np.abs(dq)))
                rho = self.rho if miss_n <= 0 else min(self.rho, self.aim * self.pred_tol * step / miss_n)
            if miss_n > self.pred_tol or rho < self.rho_min:  # STEP 3
                G = system.jacobian(q, r)
                rec.mark_renewed(system.last_jacobian)
                fresh, rho = True, self.rho
            elif self.secant:                                 # STEP 2, G corrected for free
                G = system.secant_update(G, dq, r - r_prev)
                rec.mark_renewed("secant")
        if problem.met(problem.error_norm(target - r), e_before):
            return Status.CONVERGED, ""
        return Status.MAX_ITER, f"no convergence in {problem.max_iter} joint updates"

    def solve(self, problem: Problem, system: System, task: str | None = None) -> IKResult:
        self._rules: list[str] = []
        res = super().solve(problem, system, task)
        res.step_rules = tuple(self._rules)  # type: ignore[attr-defined]
        return res

    def _fallback(self, G, r, r_s, target, u, lo, hi) -> np.ndarray:
        """The step that needs no iterative solver: the damped least-squares step toward the
        point of the line rho-reachable ahead, dr = (progress) u - w (w the lateral offset),
        joints clamped to the box lo..hi (trust region and limits), scaled into the box."""
        d = r - r_s
        w = d - linalg.dot(d, u) * u
        dr = max(linalg.dot(u, target - r), 0.0) * u - w
        lam = self.eps * float(np.sum(G * G)) / 3.0 + 1e-12
        lo_, hi_ = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
        dq = spd_step(G, dr, lam)
        big = float(np.max(np.abs(dq) / np.maximum(np.where(dq < 0, -lo_, hi_), 1e-300)))
        if big > 1.0:
            dq = dq / big          # the whole step scaled into the box (direction kept)
        return np.clip(dq, lo_, hi_)

    def _qp(self, G, r, r_s, target, u, N, Pu, half, lo, hi):
        """(P, c, A, l, u) of the step's QP in x = (dq, s)."""
        n = G.shape[1]
        w0 = linalg.matvec(Pu, r - r_s)                       # lateral offset now
        PG = linalg.matmul(Pu, G)
        P = np.zeros((n + 1, n + 1))
        P[:n, :n] = self.mu * linalg.gram_t(PG) + self.eps * np.eye(n)
        c = np.zeros(n + 1)
        c[:n] = self.mu * linalg.rmatvec(PG, w0)
        c[n] = -1.0
        A = np.zeros((2 + len(N) + n, n + 1))
        A[0, :n], A[0, n] = linalg.rmatvec(G, u), -1.0
        A[1, n] = 1.0
        A[2:2 + len(N), :n] = linalg.matmul(N, G)
        A[2 + len(N):, :n] = np.eye(n)
        off = linalg.matvec(N, r - r_s)
        inf = np.inf
        lower = np.concatenate([[0.0, -inf], -half - off, lo])
        upper = np.concatenate([[inf, linalg.dot(u, target - r)], half - off, hi])
        return P, c, A, lower, upper
