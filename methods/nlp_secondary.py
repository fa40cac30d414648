"""``nlp-secondary``: the secondary objective minimised subject to the task, one NLP, IPOPT
through ``casadi.nlpsol``.

    min_q  phi(q)   s.t.   g(q) = r_d,   lower <= q <= upper (if problem.enforce_limits)

phi is the problem's secondary objective as a CasADi expression (:mod:`methods.secondary`:
posture 1/2 sum w_i (q_i - q_ref_i)^2, Liegeois's H(q), -sqrt(det(J J^T) + EPS_DET) with J the
algorithmic derivative of the symbolic g); without a secondary objective phi = 1/2 ||q - q0||^2
(the closest solution to the start).  g(q) is :func:`methods.symbolic_fk.symbolic_fk`; every
derivative is CasADi's algorithmic differentiation, so the known system only, position task only.
The task is a hard constraint, not a cost: IPOPT returns a point with g(q) = r_d to its
tolerance or reports failure -- the lexicographic order of the task and the objective is exact.
Two stages, task first as in :mod:`methods.redundant`: IPOPT on phi = 1/2 ||q - q0||^2 (the
solution closest to the start, which is the whole method without a secondary objective), then,
from that solution, IPOPT on the secondary phi; if the second run does not end within tol, q
returns to the first's solution (one recorded joint update), so no success is lost to the
secondary objective.

Counting (as ``nlp-casadi``, summed over the stages): every accepted IPOPT iterate that changes
q is one joint update; Jacobian updates = IPOPT's constraint-Jacobian evaluations
(``n_call_nlp_jac_g``, the Jacobian of g); observations = the start's plus IPOPT's constraint
evaluations (``n_call_nlp_g``); solver calls = the IPOPT runs (1 or 2), solver iterations =
IPOPT's ``iter_count``.  Status: converged when the returned q meets tol; IPOPT's own
convergence elsewhere is ``infeasible``; its iteration cap ``max_iter``; anything else
``solver_failed`` with IPOPT's return status.  The problem's no-progress test and time limit
stop stage 1 (on the task error at the accepted iterates, IPOPT told to stop), the time limit
stage 2.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from .base import Method, Progress, positive
from .errors import MethodUnavailable
from .nlp_casadi import UnsupportedSystem, _Iterates
from .problem import Problem
from .registry import register
from .result import Recorder, Status
from .secondary import _limit_parts
from .symbolic_fk import symbolic_fk
from .system import System
from .lazy import lazy

ca = lazy("casadi")   # imported at the first use, not on import methods

#: added under the square root of the manipulability: sqrt stays differentiable at det = 0
EPS_DET = 1e-12
_CACHE: OrderedDict[tuple, tuple] = OrderedDict()
CACHE_SIZE = 16


def _build(arm: Any, kind: str, ipopt: dict[str, Any]) -> tuple:
    """(fk, callback, solver) of the NLP with parameters p = [q_ref; w; r_d]."""
    fk = symbolic_fk(arm)
    n = arm.dof
    x = ca.SX.sym("q", n)
    p = ca.SX.sym("p", 2 * n + 3)
    q_ref, w, target = p[:n], p[n:2 * n], p[2 * n:]
    if kind in ("posture", "none"):
        d = x - q_ref
        phi = 0.5 * ca.dot(w * d, d)
    elif kind == "limits":
        mask, mid, span = _limit_parts(arm.lower, arm.upper)
        k = max(int(mask.sum()), 1)
        phi = sum(((x[i] - mid[i]) / span[i]) ** 2 for i in np.flatnonzero(mask)) / k
    else:
        J = ca.jacobian(fk(x), x)
        phi = -ca.sqrt(ca.det(ca.mtimes(J, J.T)) + EPS_DET)
    callback = _Iterates(n)
    opts = {"ipopt": dict(ipopt), "print_time": False, "iteration_callback": callback,
            "error_on_fail": False}
    solver = ca.nlpsol(f"sec_{arm.name}_{kind}", "ipopt",
                       {"x": x, "p": p, "f": phi, "g": fk(x) - target}, opts)
    return fk, callback, solver


@register("nlp-secondary", description="secondary objective s.t. g(q) = r_d as one NLP (IPOPT via CasADi)",
          tasks=("position",), systems=("known",))
@dataclass
class NlpSecondary(Method):
    """The NLP of the module docstring.

    ipopt_tol : IPOPT's convergence tolerance ``tol`` (> 0).
    """

    ipopt_tol: float = 1e-9

    def __post_init__(self) -> None:
        positive("ipopt_tol", self.ipopt_tol)
        if not ca.has_nlpsol("ipopt"):
            raise MethodUnavailable(
                f"CasADi nlpsol plugin 'ipopt' is not available (casadi {ca.__version__})")

    def _solver(self, arm: Any, kind: str, max_iter: int) -> tuple:
        opts = {"print_level": 0, "tol": self.ipopt_tol, "max_iter": max_iter, "sb": "yes",
                # gradient-based scaling would evaluate one more Jacobian at q0
                "nlp_scaling_method": "none", "bound_relax_factor": 0.0}
        key = (id(arm.model), arm.source, arm.end_frame, tuple(arm.joint_names), kind,
               tuple(sorted(opts.items())))
        hit = _CACHE.get(key)
        if hit is None or hit[0] is not arm.model:
            hit = _CACHE[key] = (arm.model, _build(arm, kind, opts))
            while len(_CACHE) > CACHE_SIZE:
                _CACHE.popitem(last=False)
        _CACHE.move_to_end(key)
        return hit[1]

    def _solve(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        arm = getattr(system, "arm", None)
        if arm is None:
            raise UnsupportedSystem(f"nlp-secondary needs the arm's model for its symbolic g(q); "
                                    f"system kind {system.kind!r} exposes only observations")
        rec.mark_renewed()
        n = arm.dof
        watch = Progress(problem, problem.error_norm(problem.target - rec.r[0]), rec.t0)
        status, message = self._stage(problem, system, rec, arm, "none", rec.q[0], np.ones(n), watch)
        sec = problem.secondary
        if sec is None or status is not Status.CONVERGED:
            return status, message
        ok = (rec.q[-1], rec.r[-1])
        q_ref = rec.q[0] if sec.q_ref is None else sec.q_ref
        status, message = self._stage(problem, system, rec, arm, sec.kind, q_ref, sec.w(n), None)
        if status is Status.CONVERGED:
            return status, message
        rec.step(ok[0], ok[1])   # back to stage 1's solution, which met the task
        return Status.CONVERGED, (f"the secondary NLP ended with {status} ({message}); returned to the "
                                  f"task's solution")

    def _stage(self, problem: Problem, system: System, rec: Recorder, arm: Any, kind: str,
               q_ref: np.ndarray, w: np.ndarray, watch: Progress | None) -> tuple[Status, str]:
        """One IPOPT run of objective ``kind`` from the last recorded q; ``watch``: the problem's
        no-progress test and time limit on the task error (stage 1), None: the time limit only."""
        deadline = None if problem.time_limit is None else rec.t0 + problem.time_limit
        end: list = []
        n = arm.dof
        fk, callback, solver = self._solver(arm, kind, min(int(problem.max_iter), 2**31 - 1))
        q_start = rec.q[-1]

        def visit(qk: np.ndarray) -> bool:
            if not np.array_equal(qk, rec.q[-1]):
                rk = np.asarray(fk(qk), float).ravel()
                rec.step(qk, rk)
                rec.mark_renewed()
                if watch is not None:
                    stop = watch.update(problem.error_norm(problem.target - rk))
                    if stop is not None:
                        end.append(stop)
                elif deadline is not None and time.perf_counter() >= deadline:
                    end.append((Status.TIME_LIMIT, f"time limit {problem.time_limit:g} s reached"))
            return bool(end) or rec.joint_updates >= problem.max_iter

        lbx = system.lower if problem.enforce_limits else np.full(n, -np.inf)
        ubx = system.upper if problem.enforce_limits else np.full(n, np.inf)
        callback.visit = visit
        try:
            out = solver(x0=q_start, p=np.concatenate([q_ref, w, problem.target]), lbx=lbx, ubx=ubx,
                         lbg=np.zeros(3), ubg=np.zeros(3))
            st = solver.stats()
        except Exception as exc:  # noqa: BLE001 - CasADi/IPOPT raise RuntimeError on bad numbers
            system.counts.solver_calls += 1
            return Status.SOLVER_FAILED, f"IPOPT raised {type(exc).__name__}: {exc}"
        finally:
            callback.visit = None
        c = system.counts
        c.solver_calls += 1
        c.solver_iterations += int(st.get("iter_count", 0))
        c.observations += int(st.get("n_call_nlp_g", 0))
        c.jacobian_updates += int(st.get("n_call_nlp_jac_g", 0))
        q_final = np.asarray(out["x"], float).ravel()
        if np.all(np.isfinite(q_final)) and not np.array_equal(q_final, rec.q[-1]):
            rec.step(q_final, np.asarray(fk(q_final), float).ravel())
        if problem.enforce_limits:   # IPOPT's bounds hold to rounding; clip that rounding
            q_last = self.clip(problem, system, rec.q[-1])
            if not np.array_equal(q_last, rec.q[-1]):
                rec.q[-1], rec.r[-1] = q_last, np.asarray(fk(q_last), float).ravel()
        ret = str(st.get("return_status", ""))
        e = problem.error_norm(problem.target - rec.r[-1])
        if end and not (e < problem.tol and end[0][0] is Status.NO_PROGRESS):
            return end[0]
        if e < problem.tol:
            return Status.CONVERGED, "" if ret == "Solve_Succeeded" else f"IPOPT: {ret}"
        if ret in ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Infeasible_Problem_Detected"):
            return Status.INFEASIBLE, f"IPOPT: {ret} with task error {e:.4g} m >= tol {problem.tol:g} m"
        if ret == "Maximum_Iterations_Exceeded" or rec.joint_updates >= problem.max_iter:
            return Status.MAX_ITER, f"IPOPT: {ret or 'iteration cap'} after {problem.max_iter} iterations"
        return Status.SOLVER_FAILED, f"IPOPT: {ret or 'unknown return status'}"
