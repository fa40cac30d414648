"""``newton-adaptive``: the paper's controllable step coefficient h (Section 3.2, STEP 1-4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import linalg
from .base import STALLED_MESSAGE, Method, Progress, SingularJacobian, pinv_step, positive
from .path import line_distances
from .errors import InvalidParameter
from .problem import Problem
from .registry import register
from .result import Recorder, Status
from .system import System

H_GROWTHS = ("add", "mul")
H_RESETS = ("h_min", "previous", "half")
ON_LEAVE = ("keep", "reject")
ORBIT_TESTS = ("line", "local", "predicted")


@register("newton-adaptive", description="pseudo-inverse Newton, controllable h (STEP 1-4)")
@dataclass
class NewtonAdaptive(Method):
    """Pseudo-inverse Newton (eq. 13) with the controllable h of Section 3.2.

    STEP 1: compute J at the start; h = h_min.
    STEP 2: keep J and enlarge h after every step whose end point stays on the target
            orbit: h <- h + h_increment (``h_growth="add"``) or h <- h * h_factor
            (``"mul"``), capped at h_max.
    STEP 3: when the end point leaves the target orbit (``orbit_test`` beyond
            ``orbit_tol``), renew J at the new q and return h to its former value
            (``h_reset``).
    STEP 4: repeat until the stop rule of the problem holds (:meth:`Problem.met`), or the
            problem's no-progress test or time limit ends the run (:class:`methods.base.
            Progress`, checked after every joint update).

    Parameters the paper leaves open (defaults calibrated against Table 2, see reports/):

    h_min : smallest h, unitless (paper: 0.001).
    h_growth : "add" or "mul" - how STEP 2 enlarges h.
    h_increment : additive growth per kept step, unitless (None: h_min).
    h_factor : multiplicative growth per kept step (> 1), for ``"mul"``.
    h_max : cap on h, unitless (1 is a full Newton step).
    h_reset : the "former value" of STEP 3: "h_min" (restart), "previous" (h before its
        last enlargement) or "half".
    orbit_test : what "leaves the target orbit" means:
        "line" - distance [m] of g(q) from the straight line through the start point and
        the target; "local" - distance from the line through the point where J was last
        renewed and the target; "predicted" - distance of g(q) from the end point the held
        J predicted for that step (r + h f).
    orbit_tol : threshold [m] for ``orbit_test``.
    on_leave : what happens to the step that left the orbit: "keep" (the arm has moved;
        J is renewed where it stands) or "reject" (the step is only a trial: q stays, J is
        renewed at q and the step is retried with the reset h).  A rejected trial costs an
        observation but no joint update; on the unknown system this presumes the plant can be
        observed at a trial configuration without moving (a simulator, not a real arm).
        A trial that leaves the orbit right after a renewal is kept (a fresh J cannot do better).
    """

    h_min: float = 0.001
    h_growth: str = "add"
    h_increment: float | None = 0.00095
    h_factor: float = 1.1
    h_max: float = 1.0
    h_reset: str = "h_min"
    orbit_test: str = "line"
    orbit_tol: float = 0.0108
    on_leave: str = "keep"

    def __post_init__(self) -> None:
        for name in ("h_min", "h_max", "orbit_tol"):
            positive(name, getattr(self, name))
        if self.h_increment is not None:
            positive("h_increment", self.h_increment)
        if not self.h_factor > 1.0:
            raise InvalidParameter(f"parameter h_factor must be > 1, got {self.h_factor!r}")
        for name, valid in (("h_growth", H_GROWTHS), ("h_reset", H_RESETS),
                            ("orbit_test", ORBIT_TESTS), ("on_leave", ON_LEAVE)):
            if getattr(self, name) not in valid:
                raise InvalidParameter(
                    f"parameter {name}={getattr(self, name)!r} is not one of {list(valid)}"
                )
        if self.h_max < self.h_min:
            raise InvalidParameter(f"h_max={self.h_max} is below h_min={self.h_min}")

    # STEP 2
    def enlarged(self, h: float) -> float:
        inc = self.h_min if self.h_increment is None else self.h_increment
        h = h + inc if self.h_growth == "add" else h * self.h_factor
        return min(h, self.h_max)

    # STEP 3
    def former(self, h: float, h_before: float) -> float:
        if self.h_reset == "h_min":
            return self.h_min
        if self.h_reset == "previous":
            return h_before
        return max(self.h_min, 0.5 * h)

    def left_orbit(self, r_new: np.ndarray, r: np.ndarray, f: np.ndarray, h: float,
                   r_start: np.ndarray, anchor: np.ndarray, target: np.ndarray) -> bool:
        if self.orbit_test == "line":
            d = float(line_distances(r_new, r_start, target)[0])
        elif self.orbit_test == "local":
            d = float(line_distances(r_new, anchor, target)[0])
        else:
            d = linalg.norm(r_new - (r + h * f))
        return d > self.orbit_tol

    def _solve(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        q, r = rec.q[-1], rec.r[-1]
        r_start = anchor = r
        e0 = problem.error_norm(problem.target - r)
        watch = Progress(problem, e0, rec.t0)
        G = system.jacobian(q, r)                     # STEP 1
        rec.mark_renewed(system.last_jacobian)
        h = h_before = self.h_min
        trials, fresh = 0, True    # fresh: G was computed at the current q
        e_before, watched = None, 0   # error at the previous iterate; updates checked
        after_step = problem.stop_test == "after_step"
        while rec.joint_updates < problem.max_iter and trials < 2 * problem.max_iter:
            trials += 1
            f = problem.target - r
            e = problem.error_norm(f)
            if problem.met(e, e_before):
                return Status.CONVERGED, ""
            if self.diverged(problem, e, e0):
                return Status.DIVERGED, f"error {e:.3g} exceeds the divergence bound"
            if rec.joint_updates > watched:
                watched = rec.joint_updates
                end = watch.update(e)
                if end is not None:
                    return end
            try:
                q_new = self.clip(problem, system, q + h * pinv_step(G, f))
            except SingularJacobian:
                if e < problem.tol:   # "after_step": no step from here, but q meets tol
                    return Status.CONVERGED, ""
                raise
            if not rec.moved(q, q_new):
                if e < problem.tol:
                    return Status.CONVERGED, ""
                return Status.STALLED, STALLED_MESSAGE.format(k=rec.joint_updates + 1, e=e)
            r_new = system.observe(q_new)
            # "after_step": the step from a point within tol ends the run if it lands within tol
            done = (after_step and e < problem.tol
                    and problem.error_norm(problem.target - r_new) < problem.tol)
            left = not done and self.left_orbit(r_new, r, f, h, r_start, anchor, problem.target)
            if left and self.on_leave == "reject" and not fresh:
                G = system.jacobian(q, r)             # STEP 3 at the current q; retry
                rec.mark_renewed(system.last_jacobian)
                h, anchor, fresh = self.former(h, h_before), r, True
                continue
            q, r, fresh, e_before = q_new, r_new, False, e
            rec.step(q, r, h)
            if done:
                return Status.CONVERGED, ""
            if left:
                G = system.jacobian(q, r)             # STEP 3
                rec.mark_renewed(system.last_jacobian)
                h, anchor, fresh = self.former(h, h_before), r, True
            else:                                     # STEP 2
                h_before, h = h, self.enlarged(h)
        if problem.met(problem.error_norm(problem.target - r), e_before):
            return Status.CONVERGED, ""
        return Status.MAX_ITER, f"no convergence in {problem.max_iter} joint updates"
