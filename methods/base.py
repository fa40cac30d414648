"""The method base class and the numerical pieces the Newton-type methods share."""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import time
from collections import deque
from typing import Any

import numpy as np
import pinocchio as pin

from models import ConfigurationError

from . import linalg
from .errors import InvalidParameter, InvalidProblem, UnsupportedTask
from .problem import Problem
from .result import IKResult, Recorder, Status
from .system import InvalidObservation, System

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


def _checked(x: np.ndarray, info: int, lo: float, hi: float, total: float) -> np.ndarray:
    """x, unless the Cholesky factorisation behind it failed (``info``), its pivots ``lo`` ..
    ``hi`` show a numerically singular matrix, or ``total`` (sum of the pivots' extremes and
    of x) is not finite: then :class:`SingularJacobian`."""
    if info != 0:
        raise SingularJacobian(f"J J^T is singular (Cholesky fails at pivot {info})")
    if not math.isfinite(lo + hi + total):
        raise SingularJacobian("J J^T or the error has non-finite entries")
    if lo * lo <= SINGULAR_RCOND * hi * hi:
        raise SingularJacobian(
            f"J J^T is numerically singular (Cholesky pivots {lo:.3g} .. {hi:.3g})"
        )
    return x


def solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x = A^-1 b for a symmetric positive definite A (m x m), by Cholesky A = L L^T
    (:func:`methods.linalg.cholesky_solve`: a fixed order of operations, the same bits on
    every CPU; only the lower triangle of A is read).

    Raises :class:`SingularJacobian` when A is not numerically positive definite: the
    factorisation fails, the squared ratio of the smallest to the largest diagonal entry of
    the factor (an estimate of the reciprocal condition number) is below
    ``SINGULAR_RCOND``, or the solution is not finite.
    """
    x, info, lo, hi = linalg.cholesky_solve(A, b)
    return _checked(x, info, lo, hi, sum(x.tolist()))


def spd_step(G: np.ndarray, f: np.ndarray, lam: float = 0.0) -> np.ndarray:
    """G^T (G G^T + lam I)^-1 f (lam >= 0), the solve as in :func:`solve_spd` (and its
    :class:`SingularJacobian`), computed in one compiled call."""
    return _checked(*linalg.spd_step(G, f, lam))


def pinv_step(G: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The minimum-norm step G^+ f with G^+ = G^T (G G^T)^-1 (paper eq. 12).

    With G = dg/dq = -J this is the paper's -J^+ f of eq. 13.  Raises
    :class:`SingularJacobian` when G G^T is numerically singular (see :func:`solve_spd`).
    """
    return _checked(*linalg.spd_step(G, f, 0.0))


TWO_PI = 2.0 * math.pi


def continuous_mask(system: Any, n: int) -> np.ndarray | None:
    """The system's ``continuous`` flags (True at a joint without a wall at +-pi, see
    :attr:`models.Arm.continuous`), or None when it has none (the helpers below then do the
    plain thing: they run at every joint update, and most arms have no continuous joint)."""
    if not getattr(system, "any_continuous", True):   # a System knows (computed once)
        return None
    c = getattr(system, "continuous", None)
    if c is None:
        return None
    c = np.asarray(c, bool)
    return c if c.any() else None


def wrap_angles(q: np.ndarray, continuous: np.ndarray | None) -> np.ndarray:
    """q with every continuous angle outside [-pi, pi] moved by a multiple of 2 pi into
    [-pi, pi):  q_i - 2 pi floor((q_i + pi) / (2 pi));  the other entries (and a continuous
    angle already in [-pi, pi], so that a zero step keeps q) unchanged.  A new array.
    ``continuous`` None: no continuous joint."""
    q = np.array(q, float)
    if continuous is None:
        return q
    out = continuous & (np.abs(q) > math.pi)
    if out.any():
        q[out] -= TWO_PI * np.floor((q[out] + math.pi) / TWO_PI)
    return q


def joint_step(q_from: np.ndarray, q_to: np.ndarray, continuous: np.ndarray | None) -> np.ndarray:
    """The joint motion from ``q_from`` to ``q_to``: q_to - q_from, with a continuous joint's
    entry replaced by its representative in [-pi, pi) (d - 2 pi floor((d + pi) / (2 pi))): the
    step actually taken when a wrapped angle crossed +-pi (steps are shorter than pi).
    ``continuous`` None: no continuous joint."""
    d = np.asarray(q_to, float) - np.asarray(q_from, float)
    if continuous is not None and continuous.any():
        d = d.copy()
        d[continuous] -= TWO_PI * np.floor((d[continuous] + math.pi) / TWO_PI)
    return d


def apply_limits(q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 continuous: np.ndarray | None) -> np.ndarray:
    """The joint limits applied to q: min(max(q_i, lower_i), upper_i) for a bounded joint (a
    revolute joint with finite limits is stopped there, whatever their range, e.g. ur5's
    +-2 pi), :func:`wrap_angles` for a continuous one (pi + e is -pi + e: no wall).
    ``continuous`` None: no continuous joint."""
    clipped = np.minimum(np.maximum(q, lower), upper)
    if continuous is None or not continuous.any():
        return clipped
    return wrap_angles(np.where(continuous, q, clipped), continuous)


def step_limits(q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                continuous: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The box lower - q <= dq <= upper - q that the joint limits put on a step from q, with
    (-inf, inf) at a continuous joint (it may step past +-pi; :func:`apply_limits` wraps).
    ``continuous`` None: no continuous joint."""
    lo, hi = lower - q, upper - q
    if continuous is not None and continuous.any():
        lo, hi = np.where(continuous, -np.inf, lo), np.where(continuous, np.inf, hi)
    return lo, hi


class Progress:
    """The problem's run bounds, checked after every joint update: the no-progress test and
    the wall-clock ``time_limit`` (one rule for every loop; see :class:`Problem`).

    With e_k the error after joint update k (e_0 at the start) and b_k = min(e_0 .. e_k), the
    run has made no progress at update k >= K = ``problem.progress_window`` when

        b_k >= rho * b_(k-K),   rho = ``problem.progress_ratio``,

    i.e. the smallest error over the last K updates is not below rho times the smallest error
    before them.  A ring of the last K + 1 prefix minima makes this O(1) per update (about
    0.1 us; the time limit reads the clock every 8th update).
    ``update(e)`` returns ``(status, message)`` when the run must end, else None.
    """

    __slots__ = ("ratio", "best", "ring", "deadline", "time_limit", "updates")

    def __init__(self, problem: Problem, e0: float, t0: float | None = None):
        window = problem.progress_window
        self.ratio = problem.progress_ratio
        self.best = e0
        self.ring: deque[float] | None = None if window is None else deque([e0], maxlen=window + 1)
        self.time_limit = problem.time_limit
        start = time.perf_counter() if t0 is None else t0
        self.deadline = None if problem.time_limit is None else start + problem.time_limit
        self.updates = 0

    def update(self, e: float) -> tuple[Status, str] | None:
        """Record the error after one more joint update; the status to end with, or None."""
        self.updates += 1
        if e < self.best:
            self.best = e
        ring = self.ring
        if ring is not None:
            ring.append(self.best)
            if len(ring) == ring.maxlen and self.best >= self.ratio * ring[0]:
                k = ring.maxlen - 1
                return Status.NO_PROGRESS, (
                    f"no progress: after {self.updates} joint updates the smallest error of the "
                    f"last {k}, {self.best:.6g}, is not below {self.ratio:g} times the smallest "
                    f"before them, {ring[0]:.6g}")
        # the clock is read at update 1, 9, 17, ...: cheap, and late by at most 7 updates
        if (self.deadline is not None and self.updates & 7 == 1
                and time.perf_counter() >= self.deadline):
            return Status.TIME_LIMIT, (f"time limit {self.time_limit:g} s reached after "
                                       f"{self.updates} joint updates (error {e:.6g})")
        return None


def check_own_progress(window: Any, ratio: Any) -> None:
    """Raise :class:`InvalidParameter` unless a method's own no-progress test is valid:
    ``progress_window`` an integer >= 1, 0 < ``progress_ratio`` <= 1."""
    positive("progress_ratio", ratio, at_most=1.0)
    if not (isinstance(window, int) and not isinstance(window, bool) and window >= 1):
        raise InvalidParameter(f"parameter progress_window must be an integer >= 1, got {window!r}")


def own_progress(problem: Problem, window: int, ratio: float, e0: float,
                 t0: float | None = None) -> Progress:
    """:class:`Progress` with a method's own no-progress test (``window``, ``ratio``) in place
    of the problem's, and the problem's time limit."""
    own = dataclasses.replace(problem, progress_window=window, progress_ratio=ratio)
    return Progress(own, e0, t0)


def pose_progress_error(problem: Problem, e: float, w: float) -> float:
    """The unitless error the pose loops hand to :class:`Progress`: max(e / tol, w / rot_tol)."""
    return max(e / problem.tol, w / problem.rot_tol)


def positive(name: str, value: float, at_most: float | None = None) -> None:
    """Raise :class:`InvalidParameter` unless ``value`` is a finite number > 0 (and
    <= ``at_most`` when given)."""
    ok = real(value) and math.isfinite(value) and value > 0
    if not ok:
        raise InvalidParameter(f"parameter {name} must be a positive number, got {value!r}")
    if at_most is not None and value > at_most:
        raise InvalidParameter(f"parameter {name} must be at most {at_most}, got {value!r}")


def real(value: object) -> bool:
    """True for a real number (int, float, numpy scalar; inf allowed) that is not a bool."""
    return (isinstance(value, (numbers.Real, np.floating, np.integer))
            and not isinstance(value, (bool, np.bool_)) and not math.isnan(value))


def nonnegative(name: str, value: float) -> None:
    """Raise :class:`InvalidParameter` unless ``value`` is a finite number >= 0."""
    if not (real(value) and math.isfinite(value) and value >= 0):
        raise InvalidParameter(f"parameter {name} must be a number >= 0, got {value!r}")


def integer(name: str, value: int, at_least: int | None = None) -> None:
    """Raise :class:`InvalidParameter` unless ``value`` is an int (not a bool, not 2.7),
    >= ``at_least`` when given."""
    ok = isinstance(value, (numbers.Integral, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not ok or (at_least is not None and value < at_least):
        bound = f" >= {at_least}" if at_least is not None else ""
        raise InvalidParameter(f"parameter {name} must be an integer{bound}, got {value!r}")


def boolean(name: str, value: bool) -> None:
    """Raise :class:`InvalidParameter` unless ``value`` is True or False (a string such as
    "no" is not a bool)."""
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidParameter(f"parameter {name} must be true or false, got {value!r}")


def choice(name: str, value: str, valid: tuple[str, ...]) -> None:
    """Raise :class:`InvalidParameter` unless ``value`` is one of the strings ``valid``."""
    if not (isinstance(value, str) and value in valid):
        raise InvalidParameter(f"parameter {name}={value!r} is not one of {list(valid)}")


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

    def solve(self, problem: Problem, system: System, task: str | None = None) -> IKResult:
        """Solve ``problem`` on ``system``.

        ``task`` None means "pose" when ``problem.target_rotation`` is given, else "position";
        an explicit "position" with a target rotation is an :class:`InvalidProblem` (the
        rotation is never silently ignored).  A start that already meets the stop rule
        (position task) is ``converged`` with 0 joint updates, without calling the method.
        """
        if task is None:
            task = "pose" if problem.target_rotation is not None else "position"
        if task not in self.tasks:
            raise UnsupportedTask(
                f"method {self.name!r} supports task(s) {list(self.tasks)}, not {task!r}"
            )
        if problem.target.shape != (3,):
            raise InvalidProblem(f"target must have 3 entries, got shape {problem.target.shape}")
        if task == "pose" and problem.target_rotation is None:
            raise InvalidProblem("task 'pose' needs problem.target_rotation (3 x 3)")
        if task == "position" and problem.target_rotation is not None:
            raise InvalidProblem(
                "task 'position' was asked for a problem with a target_rotation: the rotation "
                "would be ignored; ask for task 'pose' (or task=None), or drop target_rotation"
            )
        problem.check_start(system.lower, system.upper)
        system.check_problem(problem, task)  # e.g. a tolerance below a noisy plant's floor
        system.reset_counts()
        t0 = time.perf_counter()
        r0 = np.asarray(system.observe(problem.q0))
        if r0.shape != (3,):
            raise InvalidProblem(
                f"system {system.name!r} ({system.kind}) observed an end point of shape "
                f"{r0.shape} at q0; expected (3,)")
        rec = Recorder(problem.q0, r0, t0)
        e0 = problem.error_norm(problem.target - r0)
        if task == "position" and e0 < problem.tol and problem.secondary is None:
            status, message = Status.CONVERGED, ""  # no step needed: 0 joint updates
        else:
            try:
                status, message = self._solve(problem, system, rec)
            except SingularJacobian as exc:
                status, message = Status.SINGULAR, str(exc)
            except ConfigurationError as exc:  # a plant refusing a non-finite q the method made
                status, message = Status.DIVERGED, str(exc)
            except InvalidObservation as exc:  # a plant's bad reading during the run
                status, message = Status.DIVERGED, str(exc)
        wall = time.perf_counter() - t0
        system.counts.joint_updates = rec.joint_updates
        q, r = rec.q[-1], rec.r[-1]
        err = problem.error_norm(problem.target - r)
        if not np.isfinite(err):
            status, message = Status.DIVERGED, message or "non-finite end point"
        elif status is Status.CONVERGED:
            status, message = self._honest(problem, system, q, err, status, message)
        return IKResult(
            method=self.name, system=system.kind, status=status, q=q, r=r, error=err,
            counts=system.counts.copy(), trace_q=np.array(rec.q),
            trace_r=np.array(rec.r), trace_h=np.array(rec.h),
            trace_renewed=np.array(rec.renewed), trace_secant=np.array(rec.secant),
            wall_time_s=wall, message=message,
            params=self.params(),
        )

    @staticmethod
    def _honest(problem: Problem, system: System, q: np.ndarray, err: float, status: Status,
                message: str) -> tuple[Status, str]:
        """A last check that a ``converged`` result's q meets tol (and rot_tol): a loop that
        claims convergence at a q that does not is reported as ``solver_failed``."""
        if err >= problem.tol:
            return Status.SOLVER_FAILED, (
                f"the method reported convergence but the returned q has error {err:.6g} "
                f">= tol {problem.tol:g}" + (f" ({message})" if message else ""))
        if problem.target_rotation is not None:
            forward_pose = getattr(system, "_forward_pose", None)
            try:
                _, R = forward_pose(q)  # uncounted: a check, not the method's observation
            except Exception:  # noqa: BLE001 - a system without a pose: nothing to check
                return status, message
            w = linalg.norm(pin.log3(linalg.matmul(problem.target_rotation, R.T)))
            if w >= problem.rot_tol:
                return Status.SOLVER_FAILED, (
                    f"the method reported convergence but the returned q has rotation error "
                    f"{w:.6g} rad >= rot_tol {problem.rot_tol:g}")
        return status, message

    def _solve(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        raise NotImplementedError  # pragma: no cover

    # helpers -------------------------------------------------------------
    @staticmethod
    def diverged(problem: Problem, e: float, e0: float) -> bool:
        return not math.isfinite(e) or e > DIVERGENCE_FACTOR * max(e0, problem.tol)

    @staticmethod
    def clip(problem: Problem, system: System, q: np.ndarray) -> np.ndarray:
        """q within the joint limits when the problem enforces them (:func:`apply_limits`:
        bounded joints clipped, continuous joints wrapped into [-pi, pi))."""
        if not problem.enforce_limits:
            return q
        return apply_limits(q, system.lower, system.upper, continuous_mask(system, q.size))


class JacobianEveryStep(Method):
    """Base of the methods that renew the Jacobian at every iterate (joint updates =
    Jacobian updates, as in the paper's Table 1) and differ only in the step rule:

        f_k = r_d - g(q_k);  stop test;  G_k = dg/dq(q_k);  q_{k+1} = q_k + step(G_k, f_k)

    The stop test is :meth:`Problem.met` on ||f(q_k)|| (and, for "after_step", the error at
    q_(k-1)), so a converged result's q meets tol.  After every joint update the problem's
    no-progress test and time limit (:class:`Progress`) may end the run (``no_progress``,
    ``time_limit``).  Under "after_step" a step that cannot be taken from a point already
    within tol (singular, stalled) ends the run ``converged`` at that point.

    A subclass implements :meth:`step` (and :meth:`prepare` for per-solve state such as a QP
    set up once); ``step_coefficient`` is what the trace records as h.

    Pose task (every system that observes the orientation: known, unknown, Broyden, nominal):
    the same loop with f = [p_d - p(q); log(R_d R(q)^T)] (SO(3) log, world frame) and the
    6 x n world-aligned frame Jacobian (or its estimate) in place of eq. 5 and eq. 8; it stops
    when ||p_d - p|| < tol and ||log(R_d R^T)|| < rot_tol (tested before each step); its
    no-progress test runs on max(||p_d - p|| / tol, ||log(R_d R^T)|| / rot_tol).  It observes
    the pose once more at the start (the base observed the position).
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
        watch = Progress(problem, e0, rec.t0)
        state = self.prepare(problem, system)
        e_before = None   # the error at the previous iterate (None at the start)
        for k in range(problem.max_iter):
            f = problem.target - r
            e = problem.error_norm(f)
            if problem.met(e, e_before):
                return Status.CONVERGED, ""
            if self.diverged(problem, e, e0):
                return Status.DIVERGED, f"error {e:.3g} exceeds the divergence bound"
            if k:
                end = watch.update(e)
                if end is not None:
                    return end
            try:
                G = system.jacobian(q, r)
                rec.mark_renewed(system.last_jacobian)
                q = self._next_q(state, problem, system, rec, q, G, f, k, e)
            except (StepFailed, SingularJacobian) as exc:
                if e < problem.tol:  # "after_step": no step from here, but q meets tol
                    return Status.CONVERGED, f"the step from a point within tol failed: {exc}"
                if isinstance(exc, StepFailed):
                    return exc.status, str(exc)
                raise
            r = system.observe(q)
            rec.step(q, r, self.step_coefficient)
            e_before = e
        if problem.met(problem.error_norm(problem.target - r), e_before):
            return Status.CONVERGED, ""
        return Status.MAX_ITER, f"no convergence in {problem.max_iter} joint updates"

    def _solve_pose(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        q = rec.q[-1]
        state = self.prepare(problem, system)
        p, R = system.observe_pose(q)
        e0 = problem.error_norm(problem.target - p)
        watch = None
        for k in range(problem.max_iter):
            f = np.concatenate([problem.target - p,
                                pin.log3(linalg.matmul(problem.target_rotation, R.T))])
            e, w = problem.error_norm(f[:3]), linalg.norm(f[3:])
            if e < problem.tol and w < problem.rot_tol:
                return Status.CONVERGED, ""
            if self.diverged(problem, e, e0):
                return Status.DIVERGED, f"error {e:.3g} exceeds the divergence bound"
            if watch is None:
                watch = Progress(problem, pose_progress_error(problem, e, w), rec.t0)
            else:
                end = watch.update(pose_progress_error(problem, e, w))
                if end is not None:
                    return end
            G = system.pose_jacobian(q)
            rec.mark_renewed(system.last_jacobian)   # "secant" on the Broyden system
            try:
                q = self._next_q(state, problem, system, rec, q, G, f, k, e)
            except StepFailed as exc:
                return exc.status, str(exc)
            p, R = system.observe_pose(q)
            rec.step(q, p, self.step_coefficient)
        w = linalg.norm(pin.log3(linalg.matmul(problem.target_rotation, R.T)))
        if problem.error_norm(problem.target - p) < problem.tol and w < problem.rot_tol:
            return Status.CONVERGED, ""
        return Status.MAX_ITER, f"no convergence in {problem.max_iter} joint updates"
