"""``nlp-casadi``: the whole IK as one NLP, solved by IPOPT through ``casadi.nlpsol``."""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .base import Method, Progress, boolean, nonnegative, positive
from .errors import InvalidParameter, MethodError, MethodUnavailable
from .problem import Problem
from .registry import register
from .result import Recorder, Status
from .symbolic_fk import symbolic_fk
from .system import System
from .lazy import lazy

ca = lazy("casadi")   # imported at the first use, not on import methods

HESSIANS = ("exact", "limited-memory")


class UnsupportedSystem(MethodError):
    """The method needs the arm's model (symbolic g(q)); the system does not expose one."""


_ITERATES: list = []


def _Iterates(n: int) -> Any:
    """IPOPT's intermediate callback for n variables (:class:`_IteratesClass`, a subclass of
    ``casadi.Callback``, defined at the first use so that importing this module does not
    import CasADi)."""
    if not _ITERATES:
        _ITERATES.append(_iterates_class())
    return _ITERATES[0](n)


def _iterates_class() -> type:
    class _IteratesClass(ca.Callback):
        """IPOPT's intermediate callback: records every accepted iterate, applies the stop rule.

        Returning 1 asks IPOPT to stop (status "User_Requested_Stop").  The solver is built once
        and cached (see :func:`_build`); ``visit`` is set by each solve to its own closure.
        """

        def __init__(self, n: int):
            ca.Callback.__init__(self)
            self.n = n
            self.visit: Callable[[np.ndarray], bool] | None = None
            self.construct("iterates", {})

        def get_n_in(self):
            return ca.nlpsol_n_out()

        def get_n_out(self):
            return 1

        def get_name_in(self, i):
            return ca.nlpsol_out(i)

        def get_name_out(self, i):
            return "ret"

        def get_sparsity_in(self, i):
            name = ca.nlpsol_out(i)
            if name in ("x", "lam_x"):
                return ca.Sparsity.dense(self.n, 1)
            if name == "f":
                return ca.Sparsity.dense(1, 1)
            return ca.Sparsity(0, 0)

        def eval(self, arg):
            visit = self.visit
            return [1 if visit is not None and visit(np.asarray(arg[0], float).ravel()) else 0]

    return _IteratesClass


@dataclass
class _Built:
    """One arm's NLP, built once: ``solver`` takes x0, p = [q0; r_d], lbx, ubx."""

    model: Any              # the Pinocchio model it was built from (kept: identity check)
    fk: ca.Function         # symbolic g(q), also used to evaluate g at the iterates
    callback: Any           # _IteratesClass
    solver: ca.Function


#: Built solvers by (model identity, end frame, joint order, weight, IPOPT options); bounded.
#: An entry holds its model, so the model's id cannot be reused by another arm while cached.
_CACHE: OrderedDict[tuple, _Built] = OrderedDict()
CACHE_SIZE = 32


def _build(arm: Any, weight: float, ipopt: dict[str, Any]) -> _Built:
    """IPOPT on min ||r_d - g(q)||^2 + weight ||q - q0||^2 with q0 and r_d as parameters."""
    fk = symbolic_fk(arm)
    n = arm.dof
    x = ca.SX.sym("q", n)
    p = ca.SX.sym("p", n + 3)  # [q0; r_d]
    q0, target = p[:n], p[n:]
    res = target - fk(x)
    J = ca.dot(res, res) + weight * ca.dot(x - q0, x - q0)
    callback = _Iterates(n)
    opts = {"ipopt": dict(ipopt), "print_time": False, "iteration_callback": callback,
            "error_on_fail": False}
    solver = ca.nlpsol(f"ik_{arm.name}", "ipopt", {"x": x, "p": p, "f": J}, opts)
    return _Built(arm.model, fk, callback, solver)


def cached_solver(arm: Any, weight: float, ipopt: dict[str, Any]) -> _Built:
    """The built NLP for this arm (model object, end frame, joint order) and options."""
    key = (id(arm.model), arm.source, arm.end_frame, tuple(arm.joint_names), float(weight),
           tuple(sorted(ipopt.items())))
    built = _CACHE.get(key)
    if built is None or built.model is not arm.model:
        built = _CACHE[key] = _build(arm, weight, ipopt)
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    _CACHE.move_to_end(key)
    return built


@register("nlp-casadi", description="whole IK as one NLP, IPOPT via casadi.nlpsol (symbolic FK)",
          systems=("known",))
@dataclass
class NlpCasadi(Method):
    """The IK as one nonlinear program, solved by IPOPT through ``casadi.nlpsol``.

        min_q  ||r_d - g(q)||^2 + weight ||q - q0||^2
        s.t.   lower <= q <= upper   (if problem.enforce_limits)

    g(q) is the CasADi expression of the arm's forward kinematics generated from its
    Pinocchio model (:mod:`methods.symbolic_fk`); its derivatives are CasADi's algorithmic
    differentiation.  Needs the model: known system only (another system raises
    :class:`UnsupportedSystem`).

    Counting: every accepted IPOPT iterate that changes q is one joint update (recorded
    through IPOPT's intermediate callback; the trace's end points are g at those iterates,
    points IPOPT has already evaluated).  Jacobian updates = IPOPT's gradient evaluations
    (``n_call_nlp_grad_f``): one at the start and one at each accepted iterate, each
    marked renewed in the trace (IPOPT's gradient-based NLP scaling, which would evaluate
    one more gradient at q0, is switched off; the objective is already in m^2).  The exact
    Hessian, evaluated at the same points, carries second derivatives of g that are not
    counted apart.  Observations = the start's plus
    IPOPT's objective evaluations (``n_call_nlp_f``, trial points of the line search
    included).  solver calls = 1, solver iterations = IPOPT's ``iter_count``.  A start that
    already meets the stop rule calls no solver (:meth:`Method.solve`): 0 Jacobian updates, 0
    solver calls, nothing marked renewed.  An exception raised by CasADi/IPOPT (bad numbers)
    becomes status ``solver_failed`` with its message.

    The NLP (symbolic g and the ``nlpsol`` Function) is built once per arm model object, end
    frame, joint order, weight and IPOPT options, and cached (:func:`cached_solver`); q0 and
    r_d are its parameters ``p``, so one Function serves every solve on that arm.

    weight : regularisation toward the start [m^2/rad^2], >= 0.
    hessian : "exact" (Newton, CasADi's exact Hessian of the Lagrangian) or
        "limited-memory" (IPOPT's L-BFGS).
    follow_stop_rule : stop IPOPT (user-requested stop) when the problem's stop rule holds at
        an iterate (:meth:`Problem.met`: "before_step": ||f(q_k)|| < tol; "after_step": also
        ||f(q_(k-1))|| < tol), or when the problem's no-progress test or time limit ends the run;
        False lets IPOPT converge to its own ``ipopt_tol``.
    ipopt_tol : IPOPT's convergence tolerance ``tol`` (on the scaled KKT error), > 0.

    Status: converged when the stop rule holds; IPOPT's own convergence with
    ||f|| >= tol is ``infeasible`` (a local minimum of ||f||^2 that is not the target: the
    target is out of reach from here); IPOPT's iteration cap (problem.max_iter) is
    ``max_iter``; any other IPOPT status is ``solver_failed`` with IPOPT's return status.
    """

    weight: float = 0.0
    hessian: str = "exact"
    follow_stop_rule: bool = True
    ipopt_tol: float = 1e-10

    def __post_init__(self) -> None:
        nonnegative("weight", self.weight)
        boolean("follow_stop_rule", self.follow_stop_rule)
        if self.hessian not in HESSIANS:
            raise InvalidParameter(f"parameter hessian={self.hessian!r} is not one of {list(HESSIANS)}")
        positive("ipopt_tol", self.ipopt_tol)
        if not ca.has_nlpsol("ipopt"):
            raise MethodUnavailable(
                f"CasADi nlpsol plugin 'ipopt' is not available (casadi {ca.__version__})")

    def _built(self, arm: Any, max_iter: int) -> _Built:
        return cached_solver(arm, self.weight, {
            "print_level": 0, "tol": self.ipopt_tol, "max_iter": max_iter,
            "hessian_approximation": self.hessian, "sb": "yes",
            # gradient-based scaling would evaluate one more gradient at q0
            "nlp_scaling_method": "none",
            # IPOPT relaxes bounds by 1e-8 by default: iterates would leave the joint limits
            "bound_relax_factor": 0.0})

    def _solve(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        arm = getattr(system, "arm", None)
        if arm is None:
            raise UnsupportedSystem(
                f"nlp-casadi needs the arm's model for its symbolic g(q); system kind "
                f"{system.kind!r} exposes only observations (use the known system)"
            )
        q0 = rec.q[0]
        e0 = problem.error_norm(problem.target - rec.r[0])
        watch = Progress(problem, e0, rec.t0)
        rec.mark_renewed()  # IPOPT's first gradient is at q0
        built = self._built(arm, min(int(problem.max_iter), 2**31 - 1))  # IPOPT's int
        fk = built.fk
        n = arm.dof
        errors = [e0]
        state: dict[str, Any] = {"stopped": False, "end": None}

        def visit(qk: np.ndarray) -> bool:
            if np.array_equal(qk, rec.q[-1]):
                return False
            rk = np.asarray(fk(qk), float).ravel()
            rec.step(qk, rk)
            rec.mark_renewed()
            e = problem.error_norm(problem.target - rk)
            errors.append(e)
            state["stopped"] = self.follow_stop_rule and problem.met(e, errors[-2])
            if not state["stopped"]:
                state["end"] = watch.update(e)
            return (state["stopped"] or state["end"] is not None
                    or rec.joint_updates >= problem.max_iter)

        inf = np.inf
        lbx = system.lower if problem.enforce_limits else np.full(n, -inf)
        ubx = system.upper if problem.enforce_limits else np.full(n, inf)
        built.callback.visit = visit
        try:
            out = built.solver(x0=q0, p=np.concatenate([q0, problem.target]), lbx=lbx, ubx=ubx)
            st = built.solver.stats()
        except Exception as exc:  # noqa: BLE001 - CasADi/IPOPT raise RuntimeError on bad numbers
            system.counts.solver_calls += 1
            return Status.SOLVER_FAILED, f"IPOPT raised {type(exc).__name__}: {exc}"
        finally:
            built.callback.visit = None  # the cached solver keeps no reference to this solve
        c = system.counts
        c.solver_calls += 1
        c.solver_iterations += int(st.get("iter_count", 0))
        c.observations += int(st.get("n_call_nlp_f", 0))
        c.jacobian_updates = int(st.get("n_call_nlp_grad_f", 0))
        q_final = np.asarray(out["x"], float).ravel()
        if not np.array_equal(q_final, rec.q[-1]) and np.all(np.isfinite(q_final)):
            # IPOPT's returned x is its last iterate; if not yet recorded, it is one more move
            # whose g was evaluated (no new gradient): record it without a renewal mark.
            rec.step(q_final, np.asarray(fk(q_final), float).ravel())
        renewed = int(np.sum(rec.renewed))
        note = "" if c.jacobian_updates == renewed else (
            f"; IPOPT made {c.jacobian_updates} gradient evaluations for {renewed} recorded "
            "points")
        ret = str(st.get("return_status", ""))
        e = problem.error_norm(problem.target - rec.r[-1])
        if state["stopped"] and e < problem.tol:   # the stop rule held at the returned q
            return Status.CONVERGED, note.lstrip("; ")
        if state["end"] is not None:
            return state["end"][0], state["end"][1] + note
        if ret in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            if e < problem.tol:
                return Status.CONVERGED, note.lstrip("; ")
            return Status.INFEASIBLE, (
                f"IPOPT: {ret} at a local minimum of ||f||^2 with error {e:.4g} m >= tol "
                f"{problem.tol:g} m: target not reached{note}"
            )
        if ret == "Maximum_Iterations_Exceeded" or rec.joint_updates >= problem.max_iter:
            return Status.MAX_ITER, (f"IPOPT: {ret or 'iteration cap'} after {problem.max_iter} "
                                     f"iterations{note}")
        return Status.SOLVER_FAILED, f"IPOPT: {ret or 'unknown return status'}{note}"
