"""The loop the redundancy formulations share: keep the task, then spend the free joints.

Every formulation (:mod:`methods.nullspace`, :mod:`methods.task_priority`,
:mod:`methods.qp_posture`, :mod:`methods.hqp`, :mod:`methods.sns`) is a
:class:`RedundancyMethod`: at every iterate it renews the task Jacobian G (3 x n position,
6 x n pose, counted as every Jacobian is), evaluates the secondary objective's descent
direction d(q) (:func:`direction`) and asks its own :meth:`RedundancyMethod.step` for dq.

Stop rule (the problem's ``secondary`` None: the plain task loop of
:class:`methods.base.JacobianEveryStep`, the same stop rule):

- until the task is first met (position: :meth:`Problem.met`; pose: also rot_tol) the
  problem's no-progress test and time limit apply as everywhere;
- once it is met the run is in its *secondary phase*: it ends ``converged`` when a step from a
  point that meets the task is shorter than ``step_tol`` (inf-norm [rad], the secondary
  objective is stationary on the task's solution set), or after ``secondary_iter`` further
  joint updates, or at ``max_iter``; the time limit still applies;
- the returned q always meets the task when the run is ``converged``: if the run ends at an
  iterate that does not (a secondary step took it out of tol and the cap came first), q moves
  back to the last iterate that did (one more joint update, recorded).

Descent direction d(q) (unitless gain ``gain`` k scales it in every formulation; until the task
is first met it is faded in, scaled by min(1, fade / u) with u the task error over its tol;
fade = 0 leaves it out until then):

- posture, limits: the Newton direction of phi, -H^-1 grad phi (constant diagonal H):
  posture q_ref - q; limits a - q (to mid-range);
- manipulability: grad log m = grad m / m [1/rad] (scale-free; phi = -m).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np
import pinocchio as pin

from . import linalg
from .base import (Method, Progress, SingularJacobian, StepFailed, continuous_mask, integer,
                   nonnegative, pose_progress_error, positive, spd_step, step_limits)
from .problem import Problem
from .result import Recorder, Status
from .secondary import GRADIENT_STEP, UNKNOWN_GRADIENT_STEP, Secondary, _limit_parts, manipulability
from .system import System

#: until the task is first met, d is scaled by min(1, fade / u), u the task error in units of
#: its tolerance (max(e / tol, w / rot_tol) on the pose task): with fade > 0 the secondary
#: objective is faded in as the task converges.  A method's ``fade`` parameter, default FADE = 0:
#: no secondary term until the task is met, so the task phase is the method's plain loop step for
#: step and no success can be lost to the secondary term (on the tuning split, 10 scenarios of
#: xarm7 and kinova, posture: fade = 10 lost 1 of 10 successes on each arm for both task-priority
#: and hqp; median posture distance 3.56 vs 3.98 rad on kinova, 2.46 vs 2.28 on xarm7)
FADE = 0.0
#: the largest |d_i| [rad] of the manipulability direction
DIRECTION_MAX = 0.2


def task_jacobian(system: System, pose: bool) -> Callable[[np.ndarray], np.ndarray]:
    """q -> the task Jacobian, asked of ``system`` (counted): 3 x n dg/dq or 6 x n."""
    if pose:
        return system.pose_jacobian
    return lambda q: system.jacobian(q, None)


def gradient_step(system: System) -> float:
    """The central-difference step of the manipulability gradient on ``system``."""
    return GRADIENT_STEP if system.kind == "known" else UNKNOWN_GRADIENT_STEP


def direction(sec: Secondary, q: np.ndarray, system: System, pose: bool,
              G: np.ndarray | None = None) -> np.ndarray:
    """The secondary descent direction d(q) (module docstring); manipulability's scaled to
    |d_i| <= DIRECTION_MAX (near a singularity grad log m is unbounded), the Newton directions
    left whole (only their projection is stepped, and every formulation bounds its step).
    ``G``: the task Jacobian at q if already computed (manipulability)."""
    lower, upper = system.lower, system.upper
    if sec.kind == "posture":
        d = sec.q_ref - q
    elif sec.kind == "limits":
        mask, mid, _ = _limit_parts(lower, upper)
        d = np.where(mask, mid - q, 0.0)
    else:
        jac = task_jacobian(system, pose)
        m = manipulability(G if G is not None else jac(q))
        g = -sec.gradient(q, lower, upper, jac, gradient_step(system))   # grad m
        d = g / m if m > 1e-12 else g / max(linalg.norm(g), 1e-300)
        big = float(np.max(np.abs(d))) if d.size else 0.0
        if big > DIRECTION_MAX:
            d = d * (DIRECTION_MAX / big)
    return d


def null_project(G: np.ndarray, v: np.ndarray, lam: float = 0.0) -> np.ndarray:
    """(I - G^# G) v with G^# = G^T (G G^T + lam I)^-1 (lam = 0: the exact projector onto the
    null space of G)."""
    return v - spd_step(G, linalg.matvec(G, v), lam)


def fit_secondary(problem: Problem, system: System, q: np.ndarray, primary: np.ndarray,
                  null: np.ndarray) -> np.ndarray:
    """primary + alpha null with the largest alpha in [0, 1] that keeps q + primary + alpha null
    within the joint limits at every joint where q + primary is within them (limits enforced;
    else alpha = 1): the secondary motion never pushes a joint into a limit, where clipping
    would distort the task step."""
    if not problem.enforce_limits:
        return primary + null
    lo, hi = step_limits(q, system.lower, system.upper, continuous_mask(system, q.size))
    alpha = 1.0
    inside = (primary >= lo) & (primary <= hi)
    for i in np.flatnonzero(inside & (null != 0.0)).tolist():
        room = (hi[i] - primary[i]) if null[i] > 0 else (lo[i] - primary[i])
        alpha = min(alpha, room / null[i])
    return primary + max(alpha, 0.0) * null


def check_common(gain: float, step_tol: float, secondary_iter: int, fade: float = FADE) -> None:
    """:class:`InvalidParameter` unless gain > 0, step_tol > 0, secondary_iter >= 0, fade >= 0."""
    nonnegative("fade", fade)
    positive("gain", gain)
    positive("step_tol", step_tol)
    integer("secondary_iter", secondary_iter, at_least=0)


class RedundancyMethod(Method):
    """Base of the redundancy formulations (see the module docstring); not registered itself.

    A subclass has the dataclass fields ``gain`` (k, unitless), ``step_tol`` [rad] and
    ``secondary_iter``, and implements :meth:`step`.
    """

    tasks = ("position", "pose")
    gain: float = 0.5
    step_tol: float = 1e-4
    secondary_iter: int = 200

    def prepare(self, problem: Problem, system: System) -> Any:
        """Per-solve state handed to every :meth:`step` (default: none)."""
        return None

    def step(self, state: Any, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
             f: np.ndarray, d: np.ndarray | None) -> np.ndarray:  # pragma: no cover - abstract
        """dq from q: G the task Jacobian, f the task error, d the secondary direction (None
        without a secondary objective)."""
        raise NotImplementedError

    @property
    def step_coefficient(self) -> float:
        return float(getattr(self, "h", math.nan))

    def _solve(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        pose = problem.target_rotation is not None
        sec = problem.secondary
        jac = task_jacobian(system, pose)
        q = rec.q[-1]
        state = self.prepare(problem, system)
        if pose:
            p, R = system.observe_pose(q)
        else:
            p, R = rec.r[-1], None
        e0 = problem.error_norm(problem.target - p)
        watch: Progress | None = None
        deadline = None if problem.time_limit is None else rec.t0 + problem.time_limit
        e_before = None
        first_met = None        # the joint update at which the task was first met
        last_ok: tuple[np.ndarray, np.ndarray] | None = None
        status, message = Status.MAX_ITER, f"no convergence in {problem.max_iter} joint updates"
        for k in range(problem.max_iter):
            f = problem.target - p
            e = problem.error_norm(f)
            if pose:
                rot = pin.log3(linalg.matmul(problem.target_rotation, R.T))
                f = np.concatenate([f, rot])
                w = linalg.norm(rot)
                met = e < problem.tol and w < problem.rot_tol
            else:
                met = problem.met(e, e_before)
            if met:
                last_ok = (q, p)
                if sec is None:
                    return Status.CONVERGED, ""
                if first_met is None:
                    first_met = k
            if first_met is not None and k - first_met >= self.secondary_iter:
                status, message = Status.CONVERGED, (
                    f"secondary phase capped at {self.secondary_iter} joint updates")
                break
            if self.diverged(problem, e, e0):
                status, message = Status.DIVERGED, f"error {e:.3g} exceeds the divergence bound"
                break
            if first_met is None:
                u = pose_progress_error(problem, e, w) if pose else e
                if watch is None:
                    watch = Progress(problem, u, rec.t0)
                elif k:
                    end = watch.update(u)
                    if end is not None:
                        status, message = end
                        break
            elif deadline is not None and time.perf_counter() >= deadline:
                status, message = Status.TIME_LIMIT, (
                    f"time limit {problem.time_limit:g} s reached in the secondary phase")
                break
            try:
                G = jac(q)
                rec.mark_renewed(system.last_jacobian)
                d = None if sec is None else direction(sec, q, system, pose, G)
                if d is not None and first_met is None:   # faded in as the task error falls
                    fade = getattr(self, "fade", FADE)
                    u = pose_progress_error(problem, e, w) if pose else e / problem.tol
                    d = d * min(1.0, fade / u) if fade > 0 else None
                dq = self.step(state, problem, system, q, G, f, d)
            except (StepFailed, SingularJacobian) as exc:
                if met:
                    status, message = Status.CONVERGED, f"the step from a point within tol failed: {exc}"
                elif isinstance(exc, StepFailed):
                    status, message = exc.status, f"step {k + 1}: {exc}"
                else:
                    status, message = Status.SINGULAR, str(exc)
                break
            q_new = self.clip(problem, system, q + dq)
            if met and float(np.max(np.abs(q_new - q))) < self.step_tol:
                status, message = Status.CONVERGED, ""
                break
            if not rec.moved(q, q_new):
                status, message = Status.STALLED, f"step {k + 1} leaves q unchanged at error {e:.3g}"
                break
            q = q_new
            if pose:
                p, R = system.observe_pose(q)
            else:
                p = system.observe(q)
            rec.step(q, p, self.step_coefficient)
            e_before = e
        else:
            f = problem.target - p
            e = problem.error_norm(f)
            ok = problem.met(e, e_before) if not pose else (
                e < problem.tol and linalg.norm(pin.log3(linalg.matmul(problem.target_rotation, R.T)))
                < problem.rot_tol)
            if ok:
                return Status.CONVERGED, ""
            if first_met is not None:
                status, message = Status.CONVERGED, f"max_iter {problem.max_iter} in the secondary phase"
        if last_ok is not None and status is not Status.CONVERGED:   # the task was met before
            message = f"task met, then the secondary phase ended with {status}: {message}"
            status = Status.CONVERGED
        if status is Status.CONVERGED and last_ok is not None and last_ok[0] is not q:
            rec.step(last_ok[0], last_ok[1], math.nan)   # back to the last q that met the task
            message = (message + "; " if message else "") + "returned to the last iterate that met the task"
        return status, message
