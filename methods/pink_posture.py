"""``pink-posture``: pink's frame task plus its posture task, one pink QP per iterate, in the
redundancy loop (:mod:`methods.redundant`), the peer of the weighted formulations.

Each iterate asks ``pink.solve_ik`` (daqp) for the displacement of

    min_dq  1/2 c_f^2 ||J dq - e_f||^2 + 1/2 c_p^2 ||dq - k (q_ref - q)||^2 + 1/2 mu ||dq||^2

under pink's ``ConfigurationLimit`` (the joint limits), with pink's FrameTask (gain 1, position
cost c_f = 1, orientation cost 1 on the pose task, 0 on the position task) and PostureTask
(cost c_p, gain k).  At matched weight with ``qp-posture`` (w = 1, secondary_weight w_s, h = 1,
the same gain k): c_p = sqrt(w_s) (pink's costs enter squared).  The stop rule is the
redundancy loop's, the same as every formulation's.  The posture objective only (pink has no
joint-limit-margin or manipulability task); known system only (pink needs the model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from .base import StepFailed, continuous_mask, joint_step, nonnegative, positive
from .errors import InvalidProblem, UnsupportedTask
from .peers import _missing
from .problem import Problem
from .redundant import FADE, RedundancyMethod, check_common
from .registry import register, register_unavailable
from .result import Status
from .system import KnownSystem, System

_MISSING = _missing(("pink", "qpsolvers", "daqp"))
#: qp-posture's default secondary weight, matched: c_p = sqrt(w_s)
MATCHED_COST = math.sqrt(1e-5)

if _MISSING:
    register_unavailable("pink-posture", f"package(s) {', '.join(_MISSING)} not installed",
                         external=True)
else:

    @register("pink-posture", description="pink frame task + posture task (daqp), external peer of "
              "the weighted formulations", external=True, systems=("known",))
    @dataclass
    class PinkPosture(RedundancyMethod):
        """pink's posture task in the redundancy loop (module docstring).

        posture_cost : c_p [cost/rad] (> 0); sqrt of ``qp-posture``'s secondary_weight to match.
        gain : k, the posture task's gain, unitless (> 0).
        damping : pink's tangent-space regularisation mu (>= 0).
        step_tol, secondary_iter : the secondary phase's stop rule (:mod:`methods.redundant`).
        fade : the secondary term's fade-in over the task error (0: none until the task is met).
        """

        posture_cost: float = MATCHED_COST
        gain: float = 0.5
        damping: float = 1e-8
        step_tol: float = 1e-4
        secondary_iter: int = 200
        fade: float = FADE

        def __post_init__(self) -> None:
            positive("posture_cost", self.posture_cost)
            nonnegative("damping", self.damping)
            check_common(self.gain, self.step_tol, self.secondary_iter, self.fade)

        def prepare(self, problem: Problem, system: System) -> Any:
            if not isinstance(system, KnownSystem):
                raise InvalidProblem(f"method {self.name!r} needs the arm's model; it runs on the known "
                                     f"system only, not on {system.kind!r}")
            sec = problem.secondary
            if sec is not None and sec.kind != "posture":
                raise UnsupportedTask(f"method {self.name!r} has pink's posture task only, not the "
                                      f"{sec.kind!r} objective")
            import pink
            from pink.limits import ConfigurationLimit

            arm = system.arm
            config = pink.Configuration(arm.model, arm.model.createData(),
                                        arm.model_configuration(problem.q0))
            pose = problem.target_rotation is not None
            frame = pink.tasks.FrameTask(arm.end_frame, position_cost=1.0,
                                         orientation_cost=1.0 if pose else 0.0, gain=1.0)
            R = problem.target_rotation if pose else np.eye(3)
            frame.set_target(pin.SE3(np.asarray(R, float), np.asarray(problem.target, float)))
            tasks = [frame]
            if sec is not None:
                posture = pink.tasks.PostureTask(cost=self.posture_cost, gain=self.gain)
                posture.set_target(arm.model_configuration(sec.q_ref, check=False))
                tasks.append(posture)
            return pink, arm, config, tasks, [ConfigurationLimit(arm.model)]

        def step(self, state, problem: Problem, system: System, q: np.ndarray, G: np.ndarray,
                 f: np.ndarray, d: np.ndarray | None) -> np.ndarray:
            pink, arm, config, tasks, limits = state
            config.update(arm.model_configuration(q, check=False))
            system.counts.solver_calls += 1
            try:
                v = pink.solve_ik(config, tasks, 1.0, solver="daqp", damping=self.damping,
                                  limits=limits)
            except Exception as exc:  # noqa: BLE001 - pink, qpsolvers, daqp on bad numbers
                raise StepFailed(Status.SOLVER_FAILED, f"pink.solve_ik raised {type(exc).__name__}: "
                                                       f"{exc}") from exc
            if v is None or not np.all(np.isfinite(v)):
                raise StepFailed(Status.SOLVER_FAILED, f"pink.solve_ik returned no finite velocity ({v})")
            q_new = arm.user_configuration(pin.integrate(arm.model, config.q, v))
            return joint_step(q, q_new, continuous_mask(system, q.size))
