"""``qp-osqp``: the paper's step as a QP with joint limits and a step bound, solved by OSQP.

Also the pieces the other QP methods share: the tracking QP's data (:func:`tracking_qp`),
the box on the step (:func:`step_bounds`) and :class:`OsqpQP`, an OSQP problem with fixed
dense sparsity that is set up once and then updated in place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import linalg
from .base import (JacobianEveryStep, StepFailed, boolean, continuous_mask, integer, nonnegative, positive,
                   real, step_limits)
from .errors import InvalidParameter
from .problem import Problem
from .registry import register
from .result import Status
from .lazy import lazy
from .system import Counts, System

osqp = lazy("osqp")   # imported at the first QP (with scipy.sparse): not on import methods
sp = lazy("scipy.sparse")
#: OSQP's statuses read as a solved step / an infeasible one
_OK = ("OSQP_SOLVED", "OSQP_SOLVED_INACCURATE")
_INFEASIBLE = ("OSQP_PRIMAL_INFEASIBLE", "OSQP_PRIMAL_INFEASIBLE_INACCURATE")


def tracking_qp(G: np.ndarray, f: np.ndarray, h: float, weight: float,
                damping: float) -> tuple[np.ndarray, np.ndarray]:
    """(P, c) of  min_dq  1/2 w ||G dq - h f||^2 + 1/2 lambda ||dq||^2  =  1/2 dq'P dq + c'dq.

    P = w G'G + lambda I, c = -w h G'f (the constant 1/2 w h^2 ||f||^2 is dropped).
    Unconstrained minimiser: dq = (w G'G + lambda I)^-1 w G' h f.
    """
    n = G.shape[1]
    P = weight * linalg.gram_t(G) + damping * np.eye(n)
    return P, -weight * h * linalg.rmatvec(G, f)


def step_bounds(problem: Problem, system: System, q: np.ndarray,
                dq_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Box l <= dq <= u: |dq_i| <= dq_max and, when the problem enforces them, the joint
    limits on q + dq (:func:`methods.base.step_limits`: none at a continuous joint, whose
    new angle :meth:`Method.clip` wraps).  Raises :class:`InfeasibleStep` when the box is
    empty (l_i > u_i)."""
    n = q.size
    lo, hi = np.full(n, -dq_max), np.full(n, dq_max)
    if problem.enforce_limits:
        lo_q, hi_q = step_limits(q, system.lower, system.upper, continuous_mask(system, n))
        lo = np.maximum(lo, lo_q)
        hi = np.minimum(hi, hi_q)
    bad = np.flatnonzero(lo > hi)
    if bad.size:
        j = int(bad[0])
        raise InfeasibleStep(
            f"step bounds are empty at joint index(es) {bad.tolist()}: "
            f"q[{j}] = {q[j]:.6g} outside [{system.lower[j]:.6g}, {system.upper[j]:.6g}]"
        )
    return lo, hi


class InfeasibleStep(Exception):
    """A step's constraints admit no solution; becomes status ``infeasible``."""




def _dense_csc(mask: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
    """A CSC matrix holding an explicit (possibly zero) entry at every True of ``mask``.

    Returns the matrix and the (row, col) index arrays of its entries in CSC order, so that
    ``M[rows, cols]`` of a dense M gives the values to pass to OSQP's ``update``.
    """
    cols, rows = np.nonzero(mask.T)  # column-major order = CSC order
    indptr = np.concatenate([[0], np.cumsum(mask.sum(axis=0))])
    M = sp.csc_matrix((np.ones(rows.size), rows, indptr), shape=mask.shape)
    return M, rows, cols


def check_osqp_settings(*, eps_abs: float, eps_rel: float, polish: bool, max_iter: int) -> None:
    """:class:`InvalidParameter` unless the OSQP settings have the types OSQP needs (checked
    before OSQP sees them: its binding fails late with a ``TypeError``)."""
    positive("eps_abs", eps_abs)
    positive("eps_rel", eps_rel)
    boolean("polish", polish)
    integer("solver_max_iter", max_iter, at_least=1)


class OsqpQP:
    """min 1/2 x'Px + c'x  s.t.  l <= A x <= u, with OSQP, dense patterns fixed once.

    The first :meth:`solve` calls ``OSQP.setup``; later calls only ``OSQP.update`` the
    values of P (upper triangle), c, A, l, u in place and solve warm-started from the
    previous solution.  Every solve is counted in ``counts.solver_calls`` and OSQP's
    iterations in ``counts.solver_iterations``.
    """

    def __init__(self, n: int, A_mask: np.ndarray, counts: Counts, *, eps_abs: float = 1e-6,
                 eps_rel: float = 1e-6, polish: bool = True, max_iter: int = 4000):
        check_osqp_settings(eps_abs=eps_abs, eps_rel=eps_rel, polish=polish, max_iter=max_iter)
        self.n = n
        self.counts = counts
        self._P, self._pr, self._pc = _dense_csc(np.triu(np.ones((n, n), bool)))
        self._A, self._ar, self._ac = _dense_csc(np.asarray(A_mask, bool))
        self.settings = dict(eps_abs=eps_abs, eps_rel=eps_rel, polishing=polish,
                             max_iter=int(max_iter), verbose=False, warm_starting=True)
        self.solver: osqp.OSQP | None = None
        self.last_info = None

    def solve(self, P: np.ndarray, c: np.ndarray, A: np.ndarray, l: np.ndarray,
              u: np.ndarray) -> np.ndarray:
        """The minimiser x; raises :class:`StepFailed` unless OSQP reports solved
        ("solved" or "solved inaccurate"); primal infeasibility becomes ``infeasible``, an
        OSQP exception ``solver_failed`` (with its message), non-finite data ``diverged``."""
        l = np.maximum(np.asarray(l, float), -osqp.constant("OSQP_INFTY"))
        u = np.minimum(np.asarray(u, float), osqp.constant("OSQP_INFTY"))
        bad = np.flatnonzero(l > u)
        if bad.size:  # OSQP's update only prints on l > u and keeps the old bounds
            raise StepFailed(Status.INFEASIBLE,
                                f"constraint bounds l > u at row(s) {bad.tolist()}")
        Px, Ax = P[self._pr, self._pc], A[self._ar, self._ac]
        if not (np.isfinite(Px).all() and np.isfinite(Ax).all() and np.isfinite(c).all()):
            raise StepFailed(Status.DIVERGED, "non-finite QP data (the Jacobian or the error "
                                              "has non-finite entries); OSQP not called")
        try:
            if self.solver is None:
                solver = osqp.OSQP()
                Pm, Am = self._P.copy(), self._A.copy()
                Pm.data, Am.data = Px.copy(), Ax.copy()
                solver.setup(Pm, c, Am, l, u, **self.settings)
                self.solver = solver
            else:
                self.solver.update(q=c, l=l, u=u, Px=Px, Ax=Ax)
            res = self.solver.solve(raise_error=False)
        except Exception as exc:  # noqa: BLE001 - OSQP's own errors (OSQPException, ValueError)
            raise StepFailed(Status.SOLVER_FAILED,
                             f"OSQP raised {type(exc).__name__}: {exc}") from exc
        info = self.last_info = res.info
        self.counts.solver_calls += 1
        self.counts.solver_iterations += int(info.iter)
        status = osqp.SolverStatus(info.status_val)
        if status.name in _OK and res.x is not None and np.all(np.isfinite(res.x)):
            return np.asarray(res.x, float)
        kind = Status.INFEASIBLE if status.name in _INFEASIBLE else Status.SOLVER_FAILED
        raise StepFailed(kind, f"OSQP: {info.status} after {info.iter} iterations")


@dataclass
class TrackingQP(JacobianEveryStep):
    """Shared loop of ``qp-osqp`` and ``qp-casadi``; not registered itself.

    Each iterate k renews G = dg/dq at q_k and solves

        min_dq  1/2 w ||G dq - h f||^2 + 1/2 lambda ||dq||^2,   f = r_d - g(q_k)
        s.t.    |dq_i| <= dq_max,  lower <= q_k + dq <= upper (if problem.enforce_limits)

    then q_{k+1} = q_k + dq.  Without active bounds dq = (w G'G + lambda I)^-1 w G' h f, the
    damped form of the paper's step h J^+ f (eq. 13); lambda -> 0 gives eq. 13 itself.

    h : step coefficient, unitless, 0 < h <= 1 (the paper's h; scales the target step).
    weight : task weight w, unitless (> 0).
    damping : regularisation lambda on ||dq||^2 [m^2/rad^2] (>= 0; > 0 keeps P definite for
        a redundant arm).
    dq_max : per-step bound on every |dq_i| [rad] (a trust region; inf for none).
    eps_abs, eps_rel : OSQP's absolute / relative tolerances.
    polish : OSQP's solution polishing (active-set refinement; OSQP 1.1 prints a notice to
        stdout whenever it finds no active set, whatever ``verbose`` says, so off by default).
    solver_max_iter : cap on the solver's own iterations per step.
    """

    h: float = 0.1
    weight: float = 1.0
    damping: float = 1e-3
    dq_max: float = 0.1
    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    polish: bool = False
    solver_max_iter: int = 4000

    def __post_init__(self) -> None:
        positive("weight", self.weight)
        positive("h", self.h, at_most=1.0)
        check_osqp_settings(eps_abs=self.eps_abs, eps_rel=self.eps_rel, polish=self.polish,
                            max_iter=self.solver_max_iter)
        if not (real(self.dq_max) and self.dq_max > 0):  # inf: no bound
            raise InvalidParameter(f"parameter dq_max must be > 0 (inf for none), got {self.dq_max!r}")
        nonnegative("damping", self.damping)

    def make_qp(self, n: int, counts: Counts):
        """A solver object with ``solve(P, c, l, u) -> dq`` for box constraints l <= dq <= u."""
        raise NotImplementedError  # pragma: no cover

    @property
    def step_coefficient(self) -> float:  # type: ignore[override]
        return self.h

    def prepare(self, problem: Problem, system: System):
        return self.make_qp(system.dof, system.counts)

    def step(self, qp, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
             f: np.ndarray) -> np.ndarray:
        try:
            l, u = step_bounds(problem, system, q, self.dq_max)
        except InfeasibleStep as exc:
            raise StepFailed(Status.INFEASIBLE, str(exc)) from exc
        P, c = tracking_qp(G, f, self.h, self.weight, self.damping)
        return qp.solve(P, c, l, u)


class _OsqpBox:
    """Box-constrained QP l <= dq <= u on :class:`OsqpQP` (A = I, set up once)."""

    def __init__(self, n: int, counts: Counts, **settings):
        self.qp = OsqpQP(n, np.eye(n, dtype=bool), counts, **settings)
        self.eye = np.eye(n)

    def solve(self, P: np.ndarray, c: np.ndarray, l: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.qp.solve(P, c, self.eye, l, u)


@register("qp-osqp", description="QP step: track h f under joint limits and |dq| bound (OSQP)")
@dataclass
class QpOsqp(TrackingQP):
    """The paper's step h J^+ f (eq. 13) as a QP with joint limits and a step bound (OSQP).

    Each iterate k renews G = dg/dq at q_k (so joint updates = Jacobian updates, as in the
    paper's Table 1) and solves

        min_dq  1/2 w ||G dq - h f||^2 + 1/2 lambda ||dq||^2,   f = r_d - g(q_k)
        s.t.    |dq_i| <= dq_max,  lower <= q_k + dq <= upper (if problem.enforce_limits)

    then q_{k+1} = q_k + dq.  With no active bound dq = (w G'G + lambda I)^-1 w G' h f.
    Parameters (h, weight, damping, dq_max, eps_abs, eps_rel, polish, solver_max_iter) as in
    :class:`TrackingQP`.

    OSQP's own API: the problem (P dense upper triangle, A = I) is set up at the first step
    and only updated in place (Px, q, l, u) afterwards, warm-started.  "solved" and "solved
    inaccurate" are accepted; primal infeasibility returns status ``infeasible``, any other
    OSQP status ``solver_failed``, each with OSQP's status text; an exception raised by OSQP
    becomes ``solver_failed`` with its message, non-finite QP data (a NaN observation)
    ``diverged`` without calling OSQP.  The OSQP settings are type-checked at construction
    (``polish`` must be a bool, ``solver_max_iter`` an int).
    """

    def make_qp(self, n: int, counts: Counts) -> _OsqpBox:
        return _OsqpBox(n, counts, eps_abs=self.eps_abs, eps_rel=self.eps_rel,
                        polish=self.polish, max_iter=self.solver_max_iter)
