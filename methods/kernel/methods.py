"""``kernel-lm`` and ``kernel-newton``: the every-step-Jacobian rules of :mod:`methods.lm` and
:mod:`methods.newton_const`, run whole inside one compiled call (:func:`._jit.solve`).

Rule (same as the Python methods, same floating-point step to 1e-12, tested):
q_{k+1} = clip(q_k + alpha G^T (G G^T + lambda_k I)^-1 f_k), G = dg/dq (3 x n, position task)
or the 6 x n world-aligned frame Jacobian with f = [p_d - p; log(R_d R^T)] (pose task);
lambda_k = w E_k + w_n (Sugihara), w E_k (Chan-Lawrence), 0 (Newton, alpha = h),
E_k = f_k' f_k / 2.

Restarts: ``restarts`` more attempts from seeded starts (:mod:`.starts`) after a failed one
(``restarts = 0``, the default of the registered methods, is one attempt like every method;
:func:`methods.solve` passes its own).  An attempt fails on the iteration cap, a singular
step, divergence, a step the limits cut to zero (stalled), or no progress: the smallest error
over the last ``stall_window`` joint updates is not below ``stall_ratio`` times the smallest
before them (5 and 10^-0.5: ||f||^2 falling less than 10x over 5 updates; the problem's
``progress_window`` / ``progress_ratio`` replace them when it sets them).

Counts (DESIGN.md convention, over all attempts): joint updates = changes of q; Jacobian
updates = Jacobians computed; observations = forward kinematics evaluated (each attempt's
start and one per joint update); ``restarts`` = attempts - 1 (also in ``message``).
Reduced trace: the iterates of the last attempt only (the one whose q is returned), with
``trace_renewed`` where that attempt computed a Jacobian; with one attempt (the registered
default) that is the whole run, so counts equal the trace.

The problem's ``time_limit`` is not checked inside the compiled loop: its work is bounded by
(restarts + 1) x max_iter joint updates.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from models import Arm

from ..base import Method, positive
from ..errors import InvalidParameter, InvalidProblem, UnsupportedTask
from ..lm import VARIANTS, W_N_DEFAULT
from ..problem import Problem
from ..registry import register, register_unavailable
from ..result import IKResult, Status
from ..system import Counts, KnownSystem, System
from .chain import Chain, build_chain
from .starts import draw_box

#: status codes of the compiled solve, in order
STATUSES = (Status.CONVERGED, Status.MAX_ITER, Status.SINGULAR, Status.DIVERGED, Status.STALLED,
            Status.NO_PROGRESS)
STATUS_MESSAGES = ("", "no convergence in {max_iter} joint updates", "G G^T + lambda I is "
                   "numerically singular", "error exceeds the divergence bound", "the step leaves "
                   "q unchanged (cut to zero by the joint limits)", "no progress: the error fell "
                   "less than 1/ratio over the last window of joint updates")
SUGIHARA, CHAN, NEWTON = 0, 1, 2
NORM_CODES = {"2": 0, "inf": 1, "1": 2}
STALL_WINDOW, STALL_RATIO = 5, 10 ** -0.5
#: kernel method -> the Python method of the same rule (what methods.solve falls back to)
KERNEL_METHODS = {"kernel-lm": "lm", "kernel-newton": "newton-const"}
_HAS_RESTARTS_COUNT = "restarts" in {f.name for f in dataclasses.fields(Counts)}


def _c(x: Any) -> np.ndarray:
    """x as a writeable C-contiguous float array: the one layout the kernel is compiled for
    (numba compiles again for a read-only or Fortran-ordered array)."""
    return np.require(x, dtype=float, requirements=["C", "W"])


class KernelRun(NamedTuple):
    """What one compiled solve returns (see :func:`methods.kernel._jit.solve`)."""

    status: Status
    q: np.ndarray
    attempts: int
    joint_updates: int
    jacobian_updates: int
    observations: int
    trace_q: np.ndarray
    trace_p: np.ndarray
    trace_jac: np.ndarray


class ArmKernel:
    """The compiled solve bound to one arm's :class:`Chain` (build with :func:`kernel_for`)."""

    def __init__(self, arm: Arm):
        from . import _jit  # compiled (or loaded from numba's cache) at first call

        self._jit = _jit
        self.arm = arm
        self.chain: Chain = build_chain(arm)
        self.arrays = self.chain.arrays()
        self.lower, self.upper = np.array(arm.lower, float), np.array(arm.upper, float)
        self.draw_lo, self.draw_hi = draw_box(self.lower, self.upper)
        self._eye = np.eye(3)

    def run(self, q0: np.ndarray, target: np.ndarray, rotation: np.ndarray | None, *, tol: float,
            rot_tol: float, max_iter: int, restarts: int, seed: int, limits: bool, rule: int,
            w: float, w_n: float, alpha: float, stall_window: int = STALL_WINDOW,
            stall_ratio: float = STALL_RATIO, lower: np.ndarray | None = None,
            upper: np.ndarray | None = None, norm: int = 0, after_step: bool = False) -> KernelRun:
        """One compiled solve (inputs already validated by the caller)."""
        n = self.chain.dof
        lo = self.lower if lower is None else lower
        hi = self.upper if upper is None else upper
        dlo, dhi = (self.draw_lo, self.draw_hi) if lower is None else draw_box(lo, hi)
        q_out = np.empty(n)
        counts = np.zeros(5, np.int64)
        trace_q = np.empty((max_iter + 1, n))
        trace_p = np.empty((max_iter + 1, 3))
        trace_jac = np.empty(max_iter + 1, np.int64)
        pose = rotation is not None
        R = _c(rotation) if pose else self._eye  # one compiled layout
        code = self._jit.solve(
            _c(q0), lo, hi, dlo, dhi, _c(target),
            R, pose, norm,
            after_step, float(tol), float(rot_tol) if pose else math.inf, int(max_iter),
            int(restarts), int(seed), bool(limits), rule, float(w), float(w_n), float(alpha),
            int(stall_window), float(stall_ratio), q_out, counts, trace_q, trace_p, trace_jac,
            *self.arrays,
        )
        L = int(counts[4])
        return KernelRun(STATUSES[code], q_out, int(counts[0]), int(counts[1]), int(counts[2]),
                         int(counts[3]), trace_q[:L], trace_p[:L], trace_jac[:L])

    def fk_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position [m], rotation, 6 x n world-aligned frame Jacobian) at user q."""
        G, R, p = np.empty((6, self.chain.dof)), np.empty((3, 3)), np.empty(3)
        self._jit.fk_and_jacobian(_c(q), G, R, p, *self.arrays)
        return p, R, G

    def one_step(self, q: np.ndarray, target: np.ndarray, rotation: np.ndarray | None, rule: int,
                 w: float, w_n: float, alpha: float) -> np.ndarray | None:
        """The unclipped step the solve takes from q (None: singular)."""
        dq = np.empty(self.chain.dof)
        pose = rotation is not None
        ok = self._jit.one_step(_c(q), _c(target),
                                _c(rotation) if pose else self._eye, pose, rule, float(w), float(w_n),
                                float(alpha), dq, *self.arrays)
        return dq if ok else None


_KERNELS: dict[int, tuple[Arm, ArmKernel]] = {}


def kernel_for(arm: Arm) -> ArmKernel:
    """The :class:`ArmKernel` of ``arm``, built once per Arm object (cached)."""
    hit = _KERNELS.get(id(arm))
    if hit is None or hit[0] is not arm:
        hit = (arm, ArmKernel(arm))
        _KERNELS[id(arm)] = hit
    return hit[1]


def make_counts(run: KernelRun) -> Counts:
    counts = Counts(joint_updates=run.joint_updates, jacobian_updates=run.jacobian_updates,
                    observations=run.observations)
    if _HAS_RESTARTS_COUNT:
        counts.restarts = run.attempts - 1  # type: ignore[attr-defined]
    return counts


class KernelMethod(Method):
    """Common frame of the kernel methods: validation as :meth:`Method.solve`, then one
    compiled call.  A subclass gives its rule as (code, w, w_n, alpha)."""

    tasks = ("position", "pose")
    restarts: int = 0
    seed: int = 0
    stall_window: int = STALL_WINDOW
    stall_ratio: float = STALL_RATIO

    def rule(self) -> tuple[int, float, float, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _check_common(self) -> None:
        for name in ("restarts", "seed", "stall_window"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 0):
                raise InvalidParameter(f"parameter {name} must be an integer >= 0, got {v!r}")
        positive("stall_ratio", self.stall_ratio, at_most=1.0)

    def solve(self, problem: Problem, system: System, task: str | None = None) -> IKResult:
        if task is None:
            task = "pose" if problem.target_rotation is not None else "position"
        if task not in self.tasks:
            raise UnsupportedTask(f"method {self.name!r} supports task(s) {list(self.tasks)}, not {task!r}")
        if not isinstance(system, KnownSystem):
            raise InvalidProblem(f"method {self.name!r} is compiled from the arm's model; it runs on "
                                 f"the known system only, not on {getattr(system, 'kind', system)!r}")
        if problem.target.shape != (3,):
            raise InvalidProblem(f"target must have 3 entries, got shape {problem.target.shape}")
        if task == "pose" and problem.target_rotation is None:
            raise InvalidProblem("task 'pose' needs problem.target_rotation (3 x 3)")
        problem.check_start(system.lower, system.upper)
        rotation = problem.target_rotation if task == "pose" else None
        window = getattr(problem, "progress_window", None)
        ratio = getattr(problem, "progress_ratio", None)
        kernel = kernel_for(system.arm)
        code, w, w_n, alpha = self.rule()
        t0 = time.perf_counter()
        run = kernel.run(
            problem.q0, problem.target, rotation,
            tol=problem.tol, rot_tol=problem.rot_tol, max_iter=problem.max_iter,
            restarts=self.restarts, seed=self.seed, limits=problem.enforce_limits, rule=code, w=w,
            w_n=w_n, alpha=alpha,
            stall_window=self.stall_window if window is None else int(window),
            stall_ratio=self.stall_ratio if ratio is None else float(ratio),
            lower=_c(system.lower),
            upper=_c(system.upper),
            norm=NORM_CODES[problem.norm], after_step=problem.stop_test == "after_step",
        )
        wall = time.perf_counter() - t0
        return result_of(self.name, run, problem.target, problem.error_norm, problem.max_iter,
                         alpha, wall, self.params())


def result_of(name: str, run: KernelRun, target: np.ndarray, error_norm: Any, max_iter: int,
              h: float, wall: float, params: dict[str, Any]) -> IKResult:
    """The :class:`IKResult` of a compiled run (reduced trace: the last attempt)."""
    r = run.trace_p[-1].copy()
    L = len(run.trace_q)
    trace_h = np.full(L, h)
    trace_h[0] = np.nan
    message = STATUS_MESSAGES[STATUSES.index(run.status)].format(max_iter=max_iter)
    if run.attempts > 1:
        message = f"{run.attempts} attempts ({run.attempts - 1} restarts); last: {message or 'converged'}"
    return IKResult(
        method=name, system="known", status=run.status, q=run.q.copy(), r=r,
        error=error_norm(np.asarray(target) - r), counts=make_counts(run),
        trace_q=run.trace_q.copy(), trace_r=run.trace_p.copy(), trace_h=trace_h,
        trace_renewed=run.trace_jac.astype(bool), wall_time_s=wall, message=message, params=params,
    )


@dataclass
class KernelLm(KernelMethod):
    """Levenberg-Marquardt (the rule of ``lm``, Sugihara / Chan-Lawrence), compiled whole.

    variant : "sugihara" (lambda = w E + w_n) or "chan-lawrence" (lambda = w E).
    w : weight of E in lambda [1/rad^2]; w_n : constant damping [m^2/rad^2] (Sugihara);
    alpha : step size in (0, 1].  restarts, seed : seeded restarts inside the call;
    stall_window, stall_ratio : the no-progress test (window 0: off).
    """

    variant: str = "sugihara"
    w: float = 1.0
    w_n: float = W_N_DEFAULT
    alpha: float = 1.0
    restarts: int = 0
    seed: int = 0
    stall_window: int = STALL_WINDOW
    stall_ratio: float = STALL_RATIO

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise InvalidParameter(f"parameter variant={self.variant!r} is not one of {list(VARIANTS)}")
        positive("w", self.w)
        positive("w_n", self.w_n)
        positive("alpha", self.alpha, at_most=1.0)
        self._check_common()

    def rule(self) -> tuple[int, float, float, float]:
        return (SUGIHARA if self.variant == "sugihara" else CHAN), self.w, self.w_n, self.alpha


@dataclass
class KernelNewton(KernelMethod):
    """Pseudo-inverse Newton with constant h (the rule of ``newton-const``), compiled whole;
    default h = 1, the full Newton step.  Other parameters as ``kernel-lm``."""

    h: float = 1.0
    restarts: int = 0
    seed: int = 0
    stall_window: int = STALL_WINDOW
    stall_ratio: float = STALL_RATIO

    def __post_init__(self) -> None:
        positive("h", self.h, at_most=1.0)
        self._check_common()

    def rule(self) -> tuple[int, float, float, float]:
        return NEWTON, 0.0, 0.0, self.h


def register_methods(unavailable_reason: str) -> None:
    """Register the kernel methods, or record them as unavailable with the reason."""
    if unavailable_reason:
        for name in KERNEL_METHODS:
            register_unavailable(name, unavailable_reason)
        return
    register("kernel-lm", description="Levenberg-Marquardt (Sugihara / Chan-Lawrence), whole solve "
             "compiled (numba)", tasks=("position", "pose"), systems=("known",))(KernelLm)
    register("kernel-newton", description="pseudo-inverse Newton, constant h (default 1), whole "
             "solve compiled (numba)", tasks=("position", "pose"), systems=("known",))(KernelNewton)
