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
  The trace holds every iterate, marked renewed where a QP evaluated the Jacobian.
- rtb-lm: the C++ solver returns only ``iterations`` (total over searches), ``searches``
  and the residual.  Its loop (``_IK_loop`` in the toolbox's ``ik.cpp``) starts the first
  search's counter at 1 and every later one at 0, and adds each search's final counter to
  ``iterations``: a search's counter ends at its number of steps, plus 1 in the first search.
  So joint updates = ``iterations - 1`` (tested against a step-by-step replay of its rule);
  the first search makes at most ``ilimit`` steps and each later one ``ilimit + 1``, so with
  ``slimit > 1`` the solver is given ``ilimit - 1`` (then every search makes at most the
  problem's ``max_iter``, the first one fewer).  Jacobian updates = joint updates (one
  Jacobian per LM step); observations = joint updates + 1 when the last search ended on its
  stop test (forward kinematics before each step, and the one that met the test), derived
  from the algorithm, not measured.  solver calls = 1, solver iterations = joint updates.
  The trace holds only the start and the returned q (the start's forward kinematics,
  evaluated for the trace by :meth:`Method.solve`, is not an ik_LM evaluation and is not
  counted).

Both run under :meth:`methods.base.Method.solve`, so their input is validated exactly as every
method's (task, target, target rotation, start within the limits) and their trace and result
are built the same way.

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
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from models import Arm

from . import linalg
from .base import (
    STALLED_MESSAGE, Method, Progress, boolean, integer, nonnegative, pose_progress_error, positive,
)
from .errors import InvalidParameter, InvalidProblem, MethodError, MethodUnavailable
from .problem import Problem
from .registry import register, register_unavailable
from .result import IKResult, Recorder, Status
from .system import KnownSystem, System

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
    return linalg.norm(pin.log3(linalg.matmul(R_target, R.T)))


class PeerMethod(Method):
    """Common frame of the peers: they run under :meth:`Method.solve` (its validation,
    counting, timing and trace); a peer implements :meth:`_run` on the known system's arm.

    The task reaches :meth:`_run` as ``pose``: :meth:`Method.solve` requires a target rotation
    for the pose task and drops it for the position task.
    """

    def _solve(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        if not isinstance(system, KnownSystem):
            raise InvalidProblem(
                f"method {self.name!r} is an external peer that needs the arm's model; "
                f"it runs on the known system only, not on {system.kind!r}"
            )
        return self._run(problem, system, system.arm, rec, problem.target_rotation is not None)

    def _run(self, problem: Problem, system: KnownSystem, arm: Arm, rec: Recorder,
             pose: bool) -> tuple[Status, str]:  # pragma: no cover - abstract
        raise NotImplementedError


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
            nonnegative("damping", self.damping)
            nonnegative("lm_damping", self.lm_damping)
            if not isinstance(self.solver, str):
                raise InvalidParameter(f"parameter solver must be a string, got {self.solver!r}")

        def _run(self, problem: Problem, system: KnownSystem, arm: Arm, rec: Recorder,
                 pose: bool) -> tuple[Status, str]:
            pink = _import("pink", self.name, PINK_INSTALL)
            from pink.limits import ConfigurationLimit

            config = pink.Configuration(arm.model, arm.model.createData(),
                                        arm.model_configuration(problem.q0))
            frame_task = pink.tasks.FrameTask(
                arm.end_frame, position_cost=1.0, orientation_cost=1.0 if pose else 0.0,
                lm_damping=self.lm_damping, gain=self.gain,
            )
            R_target = problem.target_rotation if pose else np.eye(3)
            frame_task.set_target(pin.SE3(np.asarray(R_target, float), problem.target))
            limits = [ConfigurationLimit(arm.model)]
            counts = system.counts  # the start's observation is counted by Method.solve
            watch = None
            for _ in range(problem.max_iter):
                T = config.get_transform_frame_to_world(arm.end_frame)
                if _converged(problem, T.translation, T.rotation, pose):
                    return Status.CONVERGED, ""
                e = problem.error_norm(problem.target - T.translation)
                if not np.isfinite(e):
                    return Status.DIVERGED, f"non-finite end point {T.translation}"
                if pose:
                    e = pose_progress_error(problem, e, rotation_error(problem.target_rotation,
                                                                       T.rotation))
                if watch is None:
                    watch = Progress(problem, e, rec.t0)
                else:
                    end = watch.update(e)
                    if end is not None:
                        return end
                try:
                    v = pink.solve_ik(config, [frame_task], self.dt, solver=self.solver,
                                      damping=self.damping, limits=limits)
                except Exception as exc:  # noqa: BLE001 - pink, qpsolvers, daqp on bad numbers
                    counts.solver_calls += 1
                    return Status.SOLVER_FAILED, f"pink.solve_ik raised {type(exc).__name__}: {exc}"
                counts.jacobian_updates += 1  # the QP's frame Jacobian, at the current q
                counts.solver_calls += 1
                rec.mark_renewed()
                if v is None or not np.all(np.isfinite(v)):
                    return Status.SOLVER_FAILED, f"pink.solve_ik returned no finite velocity ({v})"
                q_before = rec.q[-1]
                config.integrate_inplace(v, self.dt)  # pink's forward kinematics at the new q
                counts.observations += 1
                q_new = arm.user_configuration(config.q)
                if not rec.moved(q_before, q_new):
                    return Status.STALLED, STALLED_MESSAGE.format(k=rec.joint_updates + 1, e=e)
                rec.step(q_new, config.get_transform_frame_to_world(arm.end_frame).translation)
            T = config.get_transform_frame_to_world(arm.end_frame)
            if _converged(problem, T.translation, T.rotation, pose):
                return Status.CONVERGED, ""
            return Status.MAX_ITER, f"no convergence in {problem.max_iter} joint updates"


# --------------------------------------------------------------------------- rtb-lm
_RTB_MISSING = _missing(("roboticstoolbox",))
#: ik_LM's C++ loop cannot be stopped by the problem's no-progress test or time limit, so its
#: iterations per search are capped here (1e5 iterations take about 0.4 s on panda)
RTB_MAX_ILIMIT = 100_000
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
            default is 30 with ``slimit=100``), at most ``RTB_MAX_ILIMIT``: the C++ loop
            cannot be stopped by the problem's no-progress test or ``time_limit``.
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
            if self.ilimit is not None:
                integer("ilimit", self.ilimit, at_least=1)
            integer("slimit", self.slimit, at_least=1)
            boolean("joint_limits", self.joint_limits)
            positive("k", self.k)
            if self.method not in ("chan", "wampler", "sugihara"):
                raise InvalidParameter(
                    f"parameter method={self.method!r} is not one of chan, wampler, sugihara")

        def check_arm(self, arm: Arm) -> None:
            """Raise :class:`UnsupportedArm` if the toolbox cannot represent ``arm``."""
            _rtb_chain(arm, self.name)

        def solve(self, problem: Problem, system: System, task: str | None = None) -> IKResult:
            res = super().solve(problem, system, task)
            # every ik_LM iteration moves q, but the trace (start, returned q) holds only the
            # last of them: joint updates are the iterations, not the trace's single step
            res.counts.joint_updates = system.counts.joint_updates = res.counts.solver_iterations
            return res

        def _run(self, problem: Problem, system: KnownSystem, arm: Arm, rec: Recorder,
                 pose: bool) -> tuple[Status, str]:
            ets, perm, continuous = _rtb_chain(arm, self.name)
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
            ilimit = min(ilimit, RTB_MAX_ILIMIT)  # its C++ loop has no no-progress test
            slimit = int(self.slimit)
            # later searches make ilimit + 1 steps (see the module docstring): one fewer asked
            asked = ilimit - 1 if slimit > 1 else ilimit
            try:
                sol = ets.ik_LM(
                    Tep, q0=problem.q0[perm], ilimit=asked, slimit=slimit,
                    tol=0.5 * problem.tol ** 2, mask=mask, joint_limits=self.joint_limits,
                    k=self.k, method=self.method,
                )
            except Exception as exc:  # noqa: BLE001 - the toolbox on bad numbers
                system.counts.solver_calls = 1
                return Status.SOLVER_FAILED, f"ik_LM raised {type(exc).__name__}: {exc}"
            q = np.empty(arm.dof)
            q[perm] = sol.q
            if continuous.size:
                q[continuous] = (q[continuous] + np.pi) % (2 * np.pi) - np.pi
            it, searches = int(sol.iterations), int(sol.searches)
            steps = max(it - 1, 0)   # its counter: see the module docstring
            # the last search ended on its stop test (one more forward kinematics than steps)?
            tested = bool(sol.success) or (slimit == 1 and steps < asked)
            c = system.counts
            c.jacobian_updates, c.observations = steps, steps + tested  # derived, see module doc
            c.solver_calls, c.solver_iterations = 1, steps
            if not np.all(np.isfinite(q)):
                return Status.DIVERGED, f"ik_LM returned a non-finite q {q}"
            if steps == 0 or not rec.moved(rec.q[-1], q):  # no move: nothing to record
                return (Status.CONVERGED, "") if sol.success else (
                    Status.STALLED, f"ik_LM returned the start after {steps} iterations")
            rec.step(q, arm.fk(q, check=False))  # for the trace: not an ik_LM evaluation
            if sol.success:
                return Status.CONVERGED, ""
            return Status.MAX_ITER, (f"ik_LM: no solution in {min(searches, slimit)} search(es) of "
                                     f"<= {ilimit} iterations (residual {sol.residual:.3g})")
