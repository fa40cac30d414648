"""The method base class and the numerical pieces the Newton-type methods share."""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import time
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from models import ConfigurationError

from .errors import InvalidParameter, InvalidProblem, UnsupportedTask
from .problem import Problem
from .result import IKResult, Recorder, Status
from .system import System

#: J J^T whose reciprocal condition number falls below this is treated as singular.
SINGULAR_RCOND = 1e-12
#: An error this many times the start error (or non-finite) is divergence.
DIVERGENCE_FACTOR = 1e3
STALLED_MESSAGE = ("step {k} leaves q unchanged (zero step, or cut to zero by the joint "
                   "limits) at error {e:.3g}")


class SingularJacobian(Exception):
    """Raised inside a method when J J^T cannot be inverted; becomes status ``singular``."""


class StepFailed(Exception):
    """Raised by a step rule that cannot produce a step; the run ends with ``status``."""

    def __init__(self, status: Status, message: str):
        self.status = status
        super().__init__(message)


def solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x = A^-1 b for a symmetric positive definite A (m x m), by Cholesky (LAPACK dposv).

    Raises :class:`SingularJacobian` when A is not numerically positive definite: the
    factorisation fails, the squared ratio of the smallest to the largest diagonal entry of
    the factor (an estimate of the reciprocal condition number) is below
    ``SINGULAR_RCOND``, or the solution is not finite.
    """
    c, x, info = lapack.dposv(A, b)
    if info != 0:
        raise SingularJacobian(f"J J^T is singular (Cholesky fails at pivot {info})")
    d = c.diagonal().tolist()   # positive after a successful factorisation; m is 3 or 6
    lo, hi = min(d), max(d)
    if not math.isfinite(sum(d) + sum(x.tolist())):   # plain floats: cheaper than numpy here
        raise SingularJacobian("J J^T or the error has non-finite entries")
    if lo * lo <= SINGULAR_RCOND * hi * hi:
        raise SingularJacobian(
            f"J J^T is numerically singular (Cholesky pivots {lo:.3g} .. {hi:.3g})"
        )
    return x


def pinv_step(G: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The minimum-norm step G^+ f with G^+ = G^T (G G^T)^-1 (paper eq. 12).

    With G = dg/dq = -J this is the paper's -J^+ f of eq. 13.  Raises
    :class:`SingularJacobian` when G G^T is numerically singular (see :func:`solve_spd`).
    """
    return G.T @ solve_spd(G @ G.T, f)


def positive(name: str, value: float, at_most: float | None = None) -> None:
    """Raise :class:`InvalidParameter` unless ``value`` is a finite number > 0 (and
    <= ``at_most`` when given)."""
    ok = (isinstance(value, numbers.Real) and not isinstance(value, bool)
          and math.isfinite(value) and value > 0)
    if not ok:
        raise InvalidParameter(f"parameter {name} must be a positive number, got {value!r}")
    if at_most is not None and value > at_most:
        raise InvalidParameter(f"parameter {name} must be at most {at_most}, got {value!r}")


@functools.lru_cache(maxsize=None)
def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


class Method:
    """Base of every method: validation, counting and timing around ``_solve``.

    A subclass is a registered dataclass; it implements ``_solve(problem, system, rec)``
    that moves q, records every joint update in ``rec`` and returns ``(status, message)``.
    """

    name = "method"
    tasks: tuple[str, ...] = ("position",)

    def params(self) -> dict[str, Any]:
        """The method's parameters by name (a shallow dict of its dataclass fields)."""
        return {name: getattr(self, name) for name in _field_names(type(self))}

    def solve(self, problem: Problem, system: System, task: str = "position") -> IKResult:
        if task not in self.tasks:
            raise UnsupportedTask(
                f"method {self.name!r} supports task(s) {list(self.tasks)}, not {task!r}"
            )
        if problem.target.shape != (3,):
            raise InvalidProblem(f"target must have 3 entries, got shape {problem.target.shape}")
        if task == "pose" and problem.target_rotation is None:
            raise InvalidProblem("task 'pose' needs problem.target_rotation (3 x 3)")
        if task == "position" and problem.target_rotation is not None:
            problem = dataclasses.replace(problem, target_rotation=None)  # position: ignore R_d
        problem.check_start(system.lower, system.upper)
        system.check_problem(problem, task)  # e.g. a tolerance below a noisy plant's floor
        system.reset_counts()
        t0 = time.perf_counter()
        r0 = system.observe(problem.q0)
        rec = Recorder(problem.q0, r0)
        try:
            status, message = self._solve(problem, system, rec)
        except SingularJacobian as exc:
            status, message = Status.SINGULAR, str(exc)
        except ConfigurationError as exc:  # a plant refusing a non-finite q the method made
            status, message = Status.DIVERGED, str(exc)
        wall = time.perf_counter() - t0
        system.counts.joint_updates = rec.joint_updates
        q, r = rec.q[-1], rec.r[-1]
        err = problem.error_norm(problem.target - r)
        if not np.isfinite(err):
            status, message = Status.DIVERGED, message or "non-finite end point"
        return IKResult(
            method=self.name, system=system.kind, status=status, q=q, r=r, error=err,
            counts=system.counts.copy(), trace_q=np.array(rec.q),
            trace_r=np.array(rec.r), trace_h=np.array(rec.h),
            trace_renewed=np.array(rec.renewed), trace_secant=np.array(rec.secant),
            wall_time_s=wall, message=message,
            params=self.params(),
        )

    def _solve(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        raise NotImplementedError  # pragma: no cover

    # helpers -------------------------------------------------------------
    @staticmethod
    def diverged(problem: Problem, e: float, e0: float) -> bool:
        return not math.isfinite(e) or e > DIVERGENCE_FACTOR * max(e0, problem.tol)

    @staticmethod
    def clip(problem: Problem, system: System, q: np.ndarray) -> np.ndarray:
        """q clipped to the joint limits when the problem enforces them."""
        if not problem.enforce_limits:
            return q
        return np.minimum(np.maximum(q, system.lower), system.upper)


class JacobianEveryStep(Method):
    """Base of the methods that renew the Jacobian at every iterate (joint updates =
    Jacobian updates, as in the paper's Table 1) and differ only in the step rule:

        f_k = r_d - g(q_k);  stop test;  G_k = dg/dq(q_k);  q_{k+1} = q_k + step(G_k, f_k)

    A subclass implements :meth:`step` (and :meth:`prepare` for per-solve state such as a QP
    set up once); ``step_coefficient`` is what the trace records as h.

    Pose task (known system only): the same loop with f = [p_d - p(q); log(R_d R(q)^T)]
    (SO(3) log, world frame) and the 6 x n world-aligned frame Jacobian in place of eq. 5
    and eq. 8; it stops when ||p_d - p|| < tol and ||log(R_d R^T)|| < rot_tol (tested before
    each step).  It observes the pose once more at the start (the base observed the position).
    """

    tasks = ("position", "pose")

    step_coefficient: float = float("nan")

    def prepare(self, problem: Problem, system: System) -> Any:
        """Per-solve state handed to every :meth:`step` call (default: none)."""
        return None

    def step(self, state: Any, problem: Problem, system: System, q: np.ndarray,
             G: np.ndarray, f: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _next_q(self, state: Any, problem: Problem, system: System, rec: Recorder,
                q: np.ndarray, G: np.ndarray, f: np.ndarray, k: int, e: float) -> np.ndarray:
        """q_{k+1} = clip(q_k + step(G, f)); raises :class:`StepFailed` (message naming the
        step) when the step rule fails or leaves q unchanged (status ``stalled``)."""
        try:
            dq = self.step(state, problem, system, q, G, f)
        except StepFailed as exc:
            raise StepFailed(exc.status, f"step {k + 1}: {exc}") from exc
        q_new = self.clip(problem, system, q + dq)
        if not rec.moved(q, q_new):
            raise StepFailed(Status.STALLED, STALLED_MESSAGE.format(k=k + 1, e=e))
        return q_new

    def _solve(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        if problem.target_rotation is not None:
            return self._solve_pose(problem, system, rec)
        q, r = rec.q[-1], rec.r[-1]
        e0 = problem.error_norm(problem.target - r)
        state = self.prepare(problem, system)
        test_before = problem.stop_test == "before_step"
        for k in range(problem.max_iter):
            f = problem.target - r
            e = problem.error_norm(f)
            if test_before and e < problem.tol:
                return Status.CONVERGED, ""
            if self.diverged(problem, e, e0):
                return Status.DIVERGED, f"error {e:.3g} exceeds the divergence bound"
            G = system.jacobian(q, r)
            rec.mark_renewed(system.last_jacobian)
            try:
                q = self._next_q(state, problem, system, rec, q, G, f, k, e)
            except StepFailed as exc:
                return exc.status, str(exc)
            r = system.observe(q)
            rec.step(q, r, self.step_coefficient)
            if not test_before and e < problem.tol:
                return Status.CONVERGED, ""
        if test_before and problem.error_norm(problem.target - r) < problem.tol:
            return Status.CONVERGED, ""
        return Status.MAX_ITER, f"no convergence in {problem.max_iter} joint updates"

    def _solve_pose(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        q = rec.q[-1]
        state = self.prepare(problem, system)
        p, R = system.observe_pose(q)
        e0 = problem.error_norm(problem.target - p)
        for k in range(problem.max_iter):
            f = np.concatenate([problem.target - p, pin.log3(problem.target_rotation @ R.T)])
            e, w = problem.error_norm(f[:3]), math.sqrt(float(f[3:] @ f[3:]))
            if e < problem.tol and w < problem.rot_tol:
                return Status.CONVERGED, ""
            if self.diverged(problem, e, e0):
                return Status.DIVERGED, f"error {e:.3g} exceeds the divergence bound"
            G = system.pose_jacobian(q)
            rec.mark_renewed()
            try:
                q = self._next_q(state, problem, system, rec, q, G, f, k, e)
            except StepFailed as exc:
                return exc.status, str(exc)
            p, R = system.observe_pose(q)
            rec.step(q, p, self.step_coefficient)
        w = float(np.linalg.norm(pin.log3(problem.target_rotation @ R.T)))
        if problem.error_norm(problem.target - p) < problem.tol and w < problem.rot_tol:
            return Status.CONVERGED, ""
        return Status.MAX_ITER, f"no convergence in {problem.max_iter} joint updates"
