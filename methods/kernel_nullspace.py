"""``kernel-nullspace``: the compiled kernel's LM step plus a null-space projected secondary term.

The whole solve is one compiled call (:func:`methods.kernel._jit_nullspace.solve`), on the
kernel's own forward kinematics and Jacobian.  Step (every iterate, from the start: the term is
active along the whole path, not only after the task is met):

    dq = alpha G^T (G G^T + lambda I)^-1 f  +  s k (I - G^+ G) d(q),   lambda = w E + w_n,

G the task Jacobian (3 x n position, 6 x n pose), f the task error, G^+ = G^T (G G^T)^-1 (the
exact projector: the secondary term does not change G dq, so it does not disturb the task to
first order), k = ``gain``, s in [0, 1] the largest fraction that pushes no joint into a
limit where the task step does not (limits enforced), then the whole step scaled to
|dq_i| <= ``dq_max``, clipped (a joint of range >= 2 pi wrapped) as the kernel does.
The secondary descent direction d(q) = -grad phi scaled by the inverse of the largest
diagonal entry of phi's Hessian (so k <= 1 never overshoots on any joint):

- posture: d = -W (q - q_ref) / max_i w_i;
- limits (Liegeois): d_i = -(2 (q_i - a_i) / (n' (u_i - l_i)^2)) / max_j 2 / (n' (u_j - l_j)^2);
- manipulability: d = grad log m = (tr(J^+ dJ/dq_k))_k, dJ/dq_k by central differences of the
  kernel's Jacobian (step ``fd_step``; 2 n more forward kinematics and Jacobians per update,
  counted as observations and Jacobian updates), scaled to |d_i| <= ``direction_max``.

Stop rule of an attempt: once the task is met (||f_p|| < tol, and ||f_w|| < rot_tol on the
pose task) the loop goes on (the *secondary phase*, the LM step keeping the task) until the
applied secondary step is shorter than ``step_tol`` (inf-norm [rad]: phi is stationary on the
task's solution set), the step is singular, ``secondary_iter`` updates have passed, or
``max_iter``; the attempt's answer is its iterate with the smallest phi among those that meet
the task (one more joint update goes back to it when it is not the last).  Before the task is
met the kernel's no-progress test (``stall_window``, ``stall_ratio``; ``pose_stall_window`` on
the pose task), divergence and the cap end a failed attempt.  Without a secondary objective
the attempt ends at the first iterate within tol: the rule of ``kernel-lm`` (before-step
stop, plain clipping).

Restarts and the choice among IK branches: attempt 0 starts from q0; with ``own_start``,
attempt 1 from the objective's own minimiser (q_ref for posture, mid-range for limits; within
the limits); attempt k from start k of the seeded stream (:mod:`methods.kernel.starts`).
Attempts run until ``branches`` of them met the task or ``restarts`` more have run; the
returned q is the one with the smallest phi over all the converged attempts (a global choice
among the branches a local descent cannot leave), its trace that attempt's iterates.
Registered defaults: one attempt (``restarts = 0``, ``branches = 1``), as every registered
method; :func:`methods.solve` passes its ``restarts`` and ``BRANCHES``.

Counts over all attempts (joint updates, Jacobian updates, observations; ``restarts`` =
attempts - 1); the trace is the chosen attempt's (so with more than one attempt the counts
exceed the trace).  Time limit: the compiled call takes an update budget; with
``problem.time_limit`` the solve runs with budgets 1, 8, 64, ... (each a fresh, deterministic
call: the numbers of a call that finishes are those of one call) until one finishes or the
clock passes the limit (status ``time_limit``, or ``converged`` with the best attempt so far
when one had met the task).  Without one, one call, bounded by (restarts + 1) x max_iter
updates (restarts capped at ``MAX_RESTARTS`` = 10^4: Ctrl-C is handled after the call, not
inside it as in the kernel's sliced solve).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import kernel
from .base import integer, nonnegative, positive
from .errors import InvalidParameter, InvalidProblem
from .lm import W_N_DEFAULT
from .problem import Problem
from .redundant import DIRECTION_MAX, RedundancyMethod
from .registry import register, register_unavailable
from .result import IKResult, Status
from .secondary import GRADIENT_STEP
from .system import Counts, System

NAME = "kernel-nullspace"
OBJECTIVE_CODES = {None: 0, "posture": 1, "limits": 2, "manipulability": 3}
#: converged attempts compared by :func:`methods.solve` (and the section's config): the best
#: phi among them is returned
BRANCHES = 8
#: the most rows a trace keeps (as the kernel's)
TRACE_ROWS = 10_000
STATUS_MESSAGES = {1: "no convergence in {max_iter} joint updates",
                   2: "G G^T + lambda I is numerically singular",
                   3: "error exceeds the divergence bound",
                   4: "the step leaves q unchanged (cut to zero by the joint limits)",
                   5: "no progress: the error fell less than 1/ratio over the last window of joint updates"}
STATUSES = {0: Status.CONVERGED, 1: Status.MAX_ITER, 2: Status.SINGULAR, 3: Status.DIVERGED,
            4: Status.STALLED, 5: Status.NO_PROGRESS}
PAUSED, BAD_START = 9, 6
SLICE_GROWTH = 8
#: the most attempts after the first: the solve is one compiled call (Ctrl-C is handled only
#: after it; a time limit re-runs it with growing budgets), so its length is capped
MAX_RESTARTS = 10_000
#: the secondary phase ends when the applied secondary step is shorter than this [rad]: 1e-4
#: (the Python formulations') left posture distances ~1e-4 rad above the local optimum
STEP_TOL = 1e-6


def _compiled() -> Any:
    """:mod:`methods.kernel._jit_nullspace`, compiled at its first import (or loaded from numba's
    cache): a line on stderr when it compiles and one when it is done."""
    import sys

    mod = sys.modules.get("methods.kernel._jit_nullspace")
    if mod is not None:
        return mod
    from numba.core import event

    from .kernel.cache import _LOCK, _listener, load
    load()   # the kernel itself first (its own lines)
    with _LOCK, event.install_listener("numba:compile", _listener("_jit_nullspace", "solve",
                                                                  "numba null-space kernel", 60)):
        from .kernel import _jit_nullspace
    return _jit_nullspace


@dataclass
class KernelNullspace(RedundancyMethod):
    """The compiled kernel with a null-space term (module docstring).

    w [1/rad^2], w_n [m^2/rad^2], alpha (0, 1]: the LM task step (``kernel-lm``'s rule; default
    w = 0.1 as :func:`methods.solve`'s default method).  gain : k in (0, 1], the fraction of the
    secondary direction per step.  dq_max : bound on every |dq_i| [rad].  step_tol [rad],
    secondary_iter : the secondary phase's stop rule.  restarts : attempts after the first;
    branches : converged attempts to compare (>= 1); seed : the restart stream; own_start :
    attempt 1 from the objective's minimiser.  stall_window, pose_stall_window, stall_ratio :
    the no-progress test before the task is met (window 0: the problem's).  fd_step [rad] :
    the central-difference step of dJ/dq (manipulability); direction_max [rad] : the largest
    |d_i| of the manipulability direction.
    """

    w: float = 0.1
    w_n: float = W_N_DEFAULT
    alpha: float = 1.0
    gain: float = 0.5
    dq_max: float = 0.5
    step_tol: float = STEP_TOL
    secondary_iter: int = 200
    restarts: int = 0
    branches: int = 1
    seed: int = 0
    own_start: bool = True
    #: 8, not the kernel's 5: the secondary term slows the task phase, and on the suite's tuning
    #: split (50 scenarios per arm and task) a window of 5 ended every attempt of one ur5 posture
    #: scenario no_progress (49 of 50, a success lost against the same method without the
    #: term); 8, 10 and gain 0.25 each kept all 50 and every goal check, 8 is the least change
    stall_window: int = 8
    pose_stall_window: int = 10
    stall_ratio: float = 10 ** -0.5
    fd_step: float = GRADIENT_STEP
    direction_max: float = DIRECTION_MAX

    def __post_init__(self) -> None:
        nonnegative("w", self.w)
        if not (isinstance(self.w_n, (int, float)) and math.isfinite(self.w_n) and self.w_n >= 0):
            raise InvalidParameter(f"parameter w_n must be a finite number >= 0, got {self.w_n!r}")
        positive("alpha", self.alpha, at_most=1.0)
        positive("gain", self.gain, at_most=1.0)
        positive("dq_max", self.dq_max)
        positive("step_tol", self.step_tol)
        positive("stall_ratio", self.stall_ratio, at_most=1.0)
        positive("fd_step", self.fd_step)
        positive("direction_max", self.direction_max)
        integer("secondary_iter", self.secondary_iter, at_least=0)
        integer("branches", self.branches, at_least=1)
        for name in ("restarts", "seed", "stall_window", "pose_stall_window"):
            integer(name, getattr(self, name), at_least=0)
        if self.restarts > MAX_RESTARTS:
            raise InvalidParameter(f"parameter restarts must be an integer in [0, {MAX_RESTARTS:_}] (one "
                                   f"compiled call, not interruptible inside), got {self.restarts!r}")
        if self.seed > 2 ** 63 - 1:
            raise InvalidParameter(f"parameter seed must be an integer in [0, 2**63 - 1], got {self.seed!r}")
        if not isinstance(self.own_start, (bool, np.bool_)):
            raise InvalidParameter(f"parameter own_start must be true or false, got {self.own_start!r}")

    @property
    def step_coefficient(self) -> float:
        return float(self.alpha)

    def step(self, state, problem, system, q, G, f, d):  # pragma: no cover - compiled instead
        raise NotImplementedError("kernel-nullspace runs whole in its compiled call")

    def solve(self, problem: Problem, system: System, task: str | None = None) -> IKResult:
        task = kernel.methods.check_call(self, problem, system, task)
        if task == "position" and problem.target_rotation is not None:
            raise InvalidProblem("task 'position' was asked for a problem with a target_rotation: the "
                                 "rotation would be ignored; ask for task 'pose' (or task=None)")
        problem.check_start(system.lower, system.upper)
        pose = task == "pose"
        sec = problem.secondary
        n = system.arm.dof
        own = self.pose_stall_window if pose else self.stall_window
        window, ratio = (own, self.stall_ratio) if own > 0 else (
            problem.progress_window or 0, problem.progress_ratio)
        kernel.methods.check_budget(restarts=self.restarts, max_iter=problem.max_iter,
                                    stall_window=int(window))
        k = kernel.methods.kernel_for(system.arm)
        jf, ji, endT = k.arrays
        lower, upper = np.array(system.lower, float), np.array(system.upper, float)
        draw_lo, draw_hi = kernel.starts.draw_box(lower, upper)
        S = np.ascontiguousarray(np.concatenate([lower, upper, draw_lo, draw_hi,
                                                 kernel.methods.periodic_joints(k.chain, lower, upper)]))
        tgt = np.zeros(12)
        tgt[:3] = problem.target
        tgt[3:] = (problem.target_rotation if pose else np.eye(3)).reshape(9)
        qref = np.zeros(n) if sec is None or sec.q_ref is None else np.array(sec.q_ref, float)
        wts = np.ones(n) if sec is None or sec.kind != "posture" else np.array(sec.w(n), float)
        fpar = np.array([problem.tol, problem.rot_tol if pose else math.inf, self.w, self.w_n,
                         self.alpha, self.gain, self.dq_max, self.step_tol, self.fd_step, ratio,
                         self.direction_max], float)
        ipar = np.array([pose, OBJECTIVE_CODES[None if sec is None else sec.kind], problem.max_iter,
                         self.restarts, self.branches, self.secondary_iter, problem.enforce_limits,
                         self.seed, int(window), bool(self.own_start), 0,
                         kernel.methods.NORM_CODES[problem.norm]], np.int64)
        rows = min(problem.max_iter + 2, TRACE_ROWS)
        out = np.empty(n + _compiled().OUT)
        trace = np.empty((rows, n + 5))
        work = np.empty((rows, n + 5))
        q0 = np.array(problem.q0, float)   # writeable, C-contiguous: the compiled signature
        run = _compiled().solve
        args = (q0, tgt, qref, wts, S, jf, ji, endT, fpar)
        t0 = time.perf_counter()
        if problem.time_limit is None:
            code = run(*args, ipar, out, trace, work)
        else:
            deadline, budget = t0 + problem.time_limit, 1
            while True:
                ipar[10] = budget
                code = run(*args, ipar, out, trace, work)
                if code != PAUSED or time.perf_counter() >= deadline:
                    break
                budget *= SLICE_GROWTH
        wall = time.perf_counter() - t0
        if code == BAD_START:   # pragma: no cover - check_start refused it already
            raise InvalidProblem(f"q0 {problem.q0.tolist()} is not a valid start for arm {system.arm.name!r}")
        return self._result(code, out, trace, n, wall, problem)

    def _result(self, code: int, out: np.ndarray, trace: np.ndarray, n: int, wall: float,
                problem: Problem) -> IKResult:
        attempts, updates, jacs, obs, L, e, ew, loop, phi, conv, chosen = out[n:n + 11].tolist()
        attempts, L = int(attempts), int(L)
        tr = trace[:L].copy()
        loop = int(loop)
        if code == PAUSED and loop != 0:
            status = Status.TIME_LIMIT
            message = (f"time limit {problem.time_limit:g} s reached after {int(updates)} joint updates "
                       f"(error {e:.6g})")
        else:
            status = STATUSES[loop]
            message = "" if loop == 0 else STATUS_MESSAGES[loop].format(max_iter=problem.max_iter)
            if code == PAUSED:
                message = (f"time limit {problem.time_limit:g} s reached: the best of {int(conv)} "
                           "converged attempts")
        if attempts > 1:
            message = (f"{attempts} attempts ({attempts - 1} restarts), {int(conv)} met the task, "
                       f"attempt {int(chosen)} chosen; last: {message or 'converged'}")
        counts = Counts(int(updates), int(jacs), int(obs), restarts=attempts - 1)
        return IKResult(
            method=self.name, system="known", status=status, q=tr[-1, :n].copy(), r=tr[-1, n:n + 3].copy(),
            error=e, counts=counts, trace_q=tr[:, :n], trace_r=tr[:, n:n + 3], trace_h=tr[:, n + 4],
            trace_renewed=tr[:, n + 3] > 0, wall_time_s=wall, message=message, params=self.params())


def for_kernel(m: Any, restarts: int, seed: int, branches: int = BRANCHES) -> KernelNullspace:
    """The ``kernel-nullspace`` of a kernel method's rule (what :func:`methods.solve` routes a
    kernel method with a secondary objective to): kernel-lm's w, w_n, alpha (kernel-newton: the
    LM step with w = 0, w_n = 0, alpha = h), ``restarts`` and ``seed`` of the call."""
    if isinstance(m, KernelNullspace):
        return m if m.restarts == restarts and m.seed == seed else KernelNullspace(
            **{**m.params(), "restarts": restarts, "seed": seed})
    code, w, w_n, alpha = m.rule()
    if code == kernel.methods.NEWTON:
        w, w_n = 0.0, 0.0
    return KernelNullspace(w=w, w_n=w_n, alpha=alpha, restarts=restarts, seed=seed, branches=branches)


def register_method() -> None:
    if kernel.UNAVAILABLE:
        register_unavailable(NAME, kernel.UNAVAILABLE)
        return
    register(NAME, description="the compiled kernel's LM step plus a null-space projected secondary "
             "gradient along the whole path, best of several converged attempts (numba)",
             tasks=("position", "pose"), systems=("known",))(KernelNullspace)


register_method()
