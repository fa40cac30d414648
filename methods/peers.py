"""Peer baselines, registered beside the methods and marked external.

``pink``
    pink's differential-IK loop [pink]: at each iterate one QP (solver ``daqp`` through
    qpsolvers) for the velocity v minimising ||J v dt + gain e||^2 + damping ||v dt||^2,
    e the end-frame error (position rows only for the position task: ``orientation_cost=0``),
    subject to pink's :class:`ConfigurationLimit` (q + v dt stays within the joint limits);
    then q <- q (+) v dt.  Iterates until the problem's stop rule or ``max_iter``.
``rtb-lm``
    The Robotics Toolbox for Python's C++ Levenberg-Marquardt solver ``ik_LM`` [rtb]
    (Chan's damping W_n = k E I), on an ERobot parsed by the toolbox's own URDF reader
    from the same URDF file the arm was loaded from.  ``slimit`` searches of ``ilimit``
    iterations (default: the problem's ``max_iter``); the study runs its own seeded restarts,
    so the default is one search (the toolbox's internal restarts are not seeded by us).

Both need the arm's model, not a black box: they run on the known system only.

Counting (DESIGN.md convention), what each peer exposes:

- pink: the loop is ours, so every count is measured: joint updates = QP steps taken;
  Jacobian updates = frame Jacobians evaluated (one per QP); observations = forward
  kinematics evaluated (the start, plus one after each update); solver calls = QPs solved.
  The trace holds every iterate.
- rtb-lm: the C++ solver returns only ``iterations`` (total over searches), ``searches``
  and the residual.  joint updates = ``iterations``; Jacobian updates = ``iterations``
  (its LM step evaluates one Jacobian per iteration); observations = ``iterations +
  searches`` (one forward kinematics per iteration plus the final check of each search),
  derived from the algorithm, not measured.  solver calls = 1, solver iterations =
  ``iterations``.  The trace holds only the start and the returned q.

Joint order: both peers are mapped to :attr:`models.Arm.joint_names` by joint name.  The
paper's arm has mimic joints: pink runs on the same Pinocchio model (mimic supported);
the Robotics Toolbox's URDF reader treats mimic joints as independent, so ``rtb-lm`` raises
:class:`UnsupportedArm` for it (and for any arm whose chain has joints the arm locked).

References: [pink] S. Caron et al., Pink: Python inverse kinematics based on Pinocchio,
https://github.com/stephane-caron/pink.  [rtb] P. Corke and J. Haviland, Not your
grandmother's toolbox - the Robotics Toolbox reinvented for Python, ICRA 2021.
"""

from __future__ import annotations

import importlib
import importlib.util
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pinocchio as pin

from models import Arm

from .base import Method, positive
from .errors import InvalidParameter, InvalidProblem, MethodError, MethodUnavailable, UnsupportedTask
from .problem import Problem
from .registry import register, register_unavailable
from .result import IKResult, Status
from .system import Counts, KnownSystem, System

PINK_INSTALL = "pip install 'pin-pink>=3.1' 'daqp>=0.5' 'qpsolvers>=4.0'  (or pip install -e '.[peers]')"
RTB_INSTALL = "pip install 'roboticstoolbox-python>=1.1'  (or pip install -e '.[peers]')"


class UnsupportedArm(MethodError):
    """A peer cannot represent this arm (e.g. mimic joints); the message says why."""


def _missing(modules: tuple[str, ...]) -> list[str]:
    return [m for m in modules if importlib.util.find_spec(m) is None]


def _import(module: str, method: str, install: str) -> Any:
    """Import a peer package at first use (they are slow to import); a broken install raises."""
    try:
        return importlib.import_module(module)
    except Exception as exc:  # an installed but broken package: say so, never hide it
        raise MethodUnavailable(
            f"method {method!r}: importing {module} failed ({type(exc).__name__}: {exc}); "
            f"reinstall with: {install}"
        ) from exc


def rotation_error(R_target: np.ndarray, R: np.ndarray) -> float:
    """Angle [rad] of R_target R^T (the norm of the SO(3) log)."""
    return float(np.linalg.norm(pin.log3(R_target @ R.T)))


class PeerMethod(Method):
    """Common frame of the peers: validation, the known system's arm, the result."""

    def _check(self, problem: Problem, system: System, task: str) -> Arm:
        if task not in self.tasks:
            raise UnsupportedTask(
                f"method {self.name!r} supports task(s) {list(self.tasks)}, not {task!r}"
            )
        if not isinstance(system, KnownSystem):
            raise InvalidProblem(
                f"method {self.name!r} is an external peer that needs the arm's model; "
                f"it runs on the known system only, not on {system.kind!r}"
            )
        if problem.target.shape != (3,):
            raise InvalidProblem(f"target must have 3 entries, got shape {problem.target.shape}")
        R = getattr(problem, "target_rotation", None)
        if task == "pose" and R is None:
            raise InvalidProblem("task 'pose' needs problem.target_rotation (3 x 3)")
        problem.check_start(system.lower, system.upper)
        system.reset_counts()
        return system.arm

    def _result(self, problem: Problem, system: System, status: Status, message: str,
                trace_q: list[np.ndarray], counts: Counts, wall: float) -> IKResult:
        arm = system.arm  # type: ignore[attr-defined]
        trace_q = [np.asarray(q, float) for q in trace_q]
        trace_r = [arm.fk(q) for q in trace_q]
        q, r = trace_q[-1], trace_r[-1]
        err = problem.error_norm(problem.target - r)
        if not np.isfinite(err):
            status, message = Status.DIVERGED, message or "non-finite end point"
        system.counts = counts
        n = len(trace_q)
        return IKResult(
            method=self.name, system=system.kind, status=status, q=q, r=r, error=err,
            counts=replace(counts), trace_q=np.array(trace_q), trace_r=np.array(trace_r),
            trace_h=np.full(n, np.nan), trace_renewed=np.zeros(n, bool), wall_time_s=wall,
            message=message, params=self.params(),
        )


def _converged(problem: Problem, p: np.ndarray, R: np.ndarray, pose: bool) -> bool:
    if problem.error_norm(problem.target - p) >= problem.tol:
        return False
    return not pose or rotation_error(problem.target_rotation, R) < problem.rot_tol


# --------------------------------------------------------------------------- pink
_PINK_MISSING = _missing(("pink", "qpsolvers", "daqp"))
if _PINK_MISSING:
    register_unavailable(
        "pink", f"package(s) {', '.join(_PINK_MISSING)} not installed; install with: {PINK_INSTALL}",
        external=True,
    )
else:

    @register("pink", description="pink QP differential IK (daqp), external peer",
              external=True, tasks=("position", "pose"), systems=("known",))
    @dataclass
    class PinkIK(PeerMethod):
        """pink's differential-IK loop: one QP per iterate, q <- q (+) v dt.

        dt : integration step [s]; with gain 1 the QP asks for the whole error in one
            step, so dt only scales v (the step is v dt); kept for pink's API.
        gain : task gain, unitless in (0, 1]: fraction of the error asked for per step.
        damping : Levenberg-Marquardt damping of the QP's tangent-space regularisation,
            unitless (pink's ``damping``).
        lm_damping : the FrameTask's error-dependent damping, unitless.
        solver : QP solver name for qpsolvers (``daqp``).
        """

        dt: float = 1e-2
        gain: float = 1.0
        damping: float = 1e-12
        lm_damping: float = 0.0
        solver: str = "daqp"

        def __post_init__(self) -> None:
            positive("dt", self.dt)
            positive("gain", self.gain)
            if self.gain > 1.0:
                raise InvalidParameter(f"parameter gain must be in (0, 1], got {self.gain!r}")
            if not (self.damping >= 0 and self.lm_damping >= 0):
                raise InvalidParameter("parameters damping and lm_damping must be >= 0")

        def solve(self, problem: Problem, system: System, task: str = "position") -> IKResult:
            arm = self._check(problem, system, task)
            pink = _import("pink", self.name, PINK_INSTALL)
            from pink.limits import ConfigurationLimit

            pose = task == "pose"
            t0 = time.perf_counter()
            config = pink.Configuration(arm.model, arm.model.createData(),
                                        arm.model_configuration(problem.q0))
            frame_task = pink.tasks.FrameTask(
                arm.end_frame, position_cost=1.0, orientation_cost=1.0 if pose else 0.0,
                lm_damping=self.lm_damping, gain=self.gain,
            )
            R_target = problem.target_rotation if pose else np.eye(3)
            frame_task.set_target(pin.SE3(np.asarray(R_target, float), problem.target))
            limits = [ConfigurationLimit(arm.model)]
            counts = Counts(observations=1)
            trace = [problem.q0.copy()]
            status, message = Status.MAX_ITER, f"no convergence in {problem.max_iter} joint updates"
            for _ in range(problem.max_iter):
                T = config.get_transform_frame_to_world(arm.end_frame)
                if _converged(problem, T.translation, T.rotation, pose):
                    status, message = Status.CONVERGED, ""
                    break
                try:
                    v = pink.solve_ik(config, [frame_task], self.dt, solver=self.solver,
                                      damping=self.damping, limits=limits)
                except pink.exceptions.PinkError as exc:
                    status, message = Status.SOLVER_FAILED, f"{type(exc).__name__}: {exc}"
                    break
                counts.jacobian_updates += 1
                counts.solver_calls += 1
                config.integrate_inplace(v, self.dt)
                counts.observations += 1
                counts.joint_updates += 1
                trace.append(arm.user_configuration(config.q))
            else:
                T = config.get_transform_frame_to_world(arm.end_frame)
                if _converged(problem, T.translation, T.rotation, pose):
                    status, message = Status.CONVERGED, ""
            wall = time.perf_counter() - t0
            return self._result(problem, system, status, message, trace, counts, wall)


# --------------------------------------------------------------------------- rtb-lm
_RTB_MISSING = _missing(("roboticstoolbox",))
_RTB_CACHE: dict[tuple, tuple] = {}


def _rtb_chain(arm: Arm, method: str) -> tuple[Any, np.ndarray, np.ndarray]:
    """The toolbox's ETS from the arm's URDF to its end frame, ``perm`` with
    q_rtb = q_user[perm], and the user indices of continuous joints (wrapped to [-pi, pi])."""
    key = (arm.source, arm.end_frame, tuple(arm.joint_names))
    if key in _RTB_CACHE:
        return _RTB_CACHE[key]
    rtb = _import("roboticstoolbox", method, RTB_INSTALL)
    urdf_robot = _import("roboticstoolbox.models.URDF.URDFRobot", method, RTB_INSTALL)
    packages = _import("xacrodoc.packages", method, RTB_INSTALL)
    from models.catalog import example_robot_data_dir

    try:  # the example-robot-data URDFs name meshes as package://example-robot-data/...
        packages.update_package_cache({"example-robot-data": str(example_robot_data_dir().parent)})
    except Exception:  # noqa: BLE001 - no package: only URDFs that need it will fail below
        pass
    if not arm.source:
        raise UnsupportedArm(f"method {method!r}: arm {arm.name!r} has no URDF source file")
    try:
        elinks, name, _ = urdf_robot.URDF_file(arm.source)
        robot = rtb.Robot(elinks, name=name)
        ets = robot.ets(end=arm.end_frame)
    except Exception as exc:  # the toolbox's own parser rejects the file or the frame
        raise UnsupportedArm(
            f"method {method!r}: the Robotics Toolbox cannot build {arm.end_frame!r} from "
            f"{arm.source}: {type(exc).__name__}: {exc}"
        ) from exc
    by_index = {link.jindex: link._joint_name for link in robot.links if link.isjoint}
    chain = [by_index[j] for j in ets.jindices]
    extra = [j for j in chain if j not in arm.joint_names]
    if extra or len(chain) != arm.dof:
        mimic = [arm.model.names[j] for j in range(1, arm.model.njoints)
                 if arm.model.joints[j].nv == 0]
        why = (f"mimic joint(s) {mimic}, which its URDF reader treats as independent"
               if mimic else f"joint(s) {extra} in the chain that the arm locks or lacks")
        raise UnsupportedArm(
            f"method {method!r}: arm {arm.name!r} has {why}; the toolbox's chain "
            f"{chain} does not match the arm's joints {arm.joint_names}"
        )
    perm = np.array([arm.joint_names.index(j) for j in chain])
    continuous = [arm.joint_names.index(arm.model.names[j]) for j in range(1, arm.model.njoints)
                  if arm.model.joints[j].nq == 2 and arm.model.joints[j].nv == 1]
    _RTB_CACHE[key] = (ets, perm, np.array(continuous, int))
    return _RTB_CACHE[key]


if _RTB_MISSING:
    register_unavailable(
        "rtb-lm", f"package roboticstoolbox not installed; install with: {RTB_INSTALL}",
        external=True,
    )
else:

    @register("rtb-lm", description="Robotics Toolbox C++ ik_LM (Chan), external peer",
              external=True, tasks=("position", "pose"), systems=("known",))
    @dataclass
    class RtbLM(PeerMethod):
        """The Robotics Toolbox's C++ ``ik_LM``: q <- q + (J^T W_e J + W_n)^-1 J^T W_e e.

        Its stop test is E = e^T W_e e / 2 <
        tol_E with e the (position; angle-axis) error: the position task masks the
        orientation rows (W_e = diag(1,1,1,0,0,0)) and uses tol_E = tol^2 / 2, i.e.
        ||e||_2 < tol; the pose task weights the rotation rows by (tol / rot_tol)^2 so
        that E < tol^2 / 2 implies both tolerances.

        slimit : searches (the toolbox restarts from random q internally, unseeded).
        ilimit : iterations per search (None: the problem's ``max_iter``; the toolbox's own
            default is 30 with ``slimit=100``).
        k : Chan's damping gain lambda, unitless (W_n = k E I).
        method : the toolbox's damping rule, "chan", "wampler" or "sugihara".
        joint_limits : reject solutions outside the toolbox's joint limits.
        """

        slimit: int = 1
        ilimit: int | None = None
        k: float = 1.0
        method: str = "chan"
        joint_limits: bool = True

        def __post_init__(self) -> None:
            if self.ilimit is not None and int(self.ilimit) < 1:
                raise InvalidParameter(f"parameter ilimit must be >= 1, got {self.ilimit!r}")
            if int(self.slimit) < 1:
                raise InvalidParameter(f"parameter slimit must be >= 1, got {self.slimit!r}")
            positive("k", self.k)
            if self.method not in ("chan", "wampler", "sugihara"):
                raise InvalidParameter(
                    f"parameter method={self.method!r} is not one of chan, wampler, sugihara")

        def check_arm(self, arm: Arm) -> None:
            """Raise :class:`UnsupportedArm` if the toolbox cannot represent ``arm``."""
            _rtb_chain(arm, self.name)

        def solve(self, problem: Problem, system: System, task: str = "position") -> IKResult:
            arm = self._check(problem, system, task)
            ets, perm, continuous = _rtb_chain(arm, self.name)
            pose = task == "pose"
            Tep = np.eye(4)
            Tep[:3, 3] = problem.target
            if pose:
                Tep[:3, :3] = problem.target_rotation
                w = (problem.tol / problem.rot_tol) ** 2
                mask = np.array([1.0, 1.0, 1.0, w, w, w])
            else:
                mask = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
            ilimit = int(problem.max_iter if self.ilimit is None else
                         min(self.ilimit, problem.max_iter))
            t0 = time.perf_counter()
            sol = ets.ik_LM(
                Tep, q0=problem.q0[perm], ilimit=ilimit, slimit=int(self.slimit),
                tol=0.5 * problem.tol ** 2, mask=mask, joint_limits=self.joint_limits,
                k=self.k, method=self.method,
            )
            q = np.empty(arm.dof)
            q[perm] = sol.q
            if continuous.size:
                q[continuous] = (q[continuous] + np.pi) % (2 * np.pi) - np.pi
            wall = time.perf_counter() - t0
            it, searches = int(sol.iterations), int(sol.searches)
            counts = Counts(joint_updates=it, jacobian_updates=it, observations=it + searches,
                            solver_calls=1, solver_iterations=it)
            if sol.success:
                status, message = Status.CONVERGED, ""
            else:
                status = Status.MAX_ITER
                message = (f"ik_LM: no solution in {searches} search(es) of {ilimit} "
                           f"iterations (residual {sol.residual:.3g})")
            return self._result(problem, system, status, message, [problem.q0, q], counts, wall)
