"""An arm: a Pinocchio model of a URDF and one end frame, for position (and pose) kinematics.

The forward kinematics g(q) (paper eq. 3) and its Jacobian dg/dq come from Pinocchio; nothing
here is hand-written for a particular arm.  The paper's J (eq. 8) is df/dq with
f = r_d - g(q) (eq. 5), i.e. J = -dg/dq; :meth:`Arm.jacobian` returns dg/dq.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .errors import ConfigurationError, FrameNotFound, JointNotFound, ModelError, UrdfError


def _load_urdf(path: Path) -> pin.Model:
    if not path.is_file():
        raise UrdfError(f"URDF file not found: {path}")
    try:
        return pin.buildModelFromUrdf(str(path), mimic=True)
    except Exception as exc:  # Pinocchio raises ValueError/RuntimeError on a bad file
        raise UrdfError(f"cannot parse URDF {path}: {exc}") from exc


@dataclass
class Arm:
    """A kinematic chain from its base to ``end_frame``, with user-ordered joint angles.

    ``q`` is a vector of ``dof`` joint angles [rad] (or positions [m] for prismatic
    joints), in the order of ``joint_names``.  That order may differ from Pinocchio's
    internal order (the paper's arm keeps the paper's (theta1, theta2, theta3, theta4)).
    """

    name: str
    model: pin.Model
    end_frame: str
    joint_names: list[str]
    source: str = ""
    frame_id: int = field(init=False)
    _to_model: np.ndarray = field(init=False, repr=False)
    _to_user: np.ndarray = field(init=False, repr=False)
    _angles_only: bool = field(init=False, repr=False)
    _reordered: bool = field(init=False, repr=False)
    #: the chain's reach [m] about ``reach_center`` (see :meth:`_reach`)
    reach: float = field(init=False, repr=False, compare=False)
    reach_center: np.ndarray = field(init=False, repr=False, compare=False)
    #: True at the user coordinates of URDF *continuous* joints (Pinocchio's (cos, sin) pair,
    #: nq = 2): an angle without a physical limit, exposed in [-pi, pi] with lower/upper =
    #: -pi/+pi, where pi + e is the configuration -pi + e (no wall at +-pi)
    continuous: np.ndarray = field(init=False, repr=False, compare=False)

    @property
    def data(self) -> pin.Data:
        """Pinocchio's work data for the calling thread (the kinematics below write into it,
        so threads sharing one Arm each get their own: the results of a serial run)."""
        datas = self.__dict__.setdefault("_datas", {})
        me = threading.get_ident()
        d = datas.get(me)
        if d is None:
            d = datas[me] = self.model.createData()
        return d

    def __post_init__(self) -> None:
        frames = [f.name for f in self.model.frames]
        if not self.model.existFrame(self.end_frame):
            raise FrameNotFound(self.end_frame, self.source or self.name, frames)
        self.frame_id = self.model.getFrameId(self.end_frame)
        for j in range(1, self.model.njoints):
            if self.model.joints[j].nv > 1:
                raise ModelError(
                    f"{self.source or self.name}: joint {self.model.names[j]!r} "
                    f"({self.model.joints[j].shortname()}) has {self.model.joints[j].nv} degrees "
                    "of freedom; only 1-DoF joints (revolute, continuous, prismatic) are "
                    "supported: lock it or replace it"
                )
        model_joints = self.independent_joint_names(self.model)
        if not model_joints:
            raise ModelError(
                f"{self.source or self.name}: the arm has no movable joint (0 degrees of freedom: "
                "only fixed joints, or every joint locked); IK needs at least one")
        for j in self.joint_names:
            if j not in model_joints:
                raise JointNotFound(j, self.source or self.name, model_joints)
        if sorted(self.joint_names) != sorted(model_joints):
            raise ModelError(
                f"{self.name}: joint order {self.joint_names} must name each of the "
                f"independent joints {model_joints} exactly once"
            )
        # q_model[i] = q_user[_to_model[i]]
        self._to_model = np.array([self.joint_names.index(j) for j in model_joints])
        self._to_user = np.argsort(self._to_model)
        self._reordered = bool(np.any(self._to_model != np.arange(self._to_model.size)))
        self._angles_only = self.model.nq == self.model.nv
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        if self._angles_only:
            self.lower = np.asarray(lo, float)[self._to_user].copy()
            self.upper = np.asarray(hi, float)[self._to_user].copy()
            self.continuous = np.zeros(self.dof, bool)
        else:  # continuous joints (cos, sin) in q: expose angles in [-pi, pi]
            lower, upper, continuous = [], [], []
            for j in range(1, self.model.njoints):
                jm = self.model.joints[j]
                if jm.nv == 0:
                    continue
                continuous.append(jm.nq != jm.nv)   # nq = 2, nv = 1: a continuous joint
                if jm.nq == jm.nv:
                    lower.append(lo[jm.idx_q])
                    upper.append(hi[jm.idx_q])
                else:
                    lower.append(-np.pi)
                    upper.append(np.pi)
            self.lower = np.array(lower)[self._to_user]
            self.upper = np.array(upper)[self._to_user]
            self.continuous = np.array(continuous, bool)[self._to_user]
        self._check_limits()
        self._check_axes()
        self.reach_center, self.reach = self._reach()

    def _check_axes(self) -> None:
        """Refuse a joint whose axis is zero (``<axis xyz="0 0 0"/>``): its motion subspace is
        zero, so it moves nothing and every Jacobian column of it is zero."""
        data = self.model.createData()
        pin.forwardKinematics(self.model, data, pin.neutral(self.model))
        for j in range(1, self.model.njoints):
            if not np.abs(np.asarray(data.joints[j].S)).max() > 0:
                raise ModelError(f"{self.source or self.name}: joint {self.model.names[j]!r} has a "
                                 "zero axis (axis xyz=\"0 0 0\"): it moves nothing; give it a unit axis")

    def _reach(self) -> tuple[np.ndarray, float]:
        """(c, rho): every configuration puts the end frame within rho [m] of c.

        c is the origin of the first joint of the chain to the end frame (fixed in the world:
        its parent is the universe), rho = sum over the later joints j of ||t_j|| (the
        translation of joint j's placement in its parent) + ||t_f|| (the end frame's in its
        joint) + sum over the chain's joints of max(|lower|, |upper|) ||S_lin|| (the linear part
        of the joint's motion subspace: 0 for a revolute joint).  Rotations keep lengths, so
        by the triangle inequality ||g(q) - c|| <= rho: a bound, reached when the arm can
        stretch straight.  Non-finite for a prismatic joint without finite limits."""
        frame = self.model.frames[self.frame_id]
        chain = [j for j in self.model.supports[frame.parentJoint] if j > 0]
        data = self.model.createData()
        pin.forwardKinematics(self.model, data, pin.neutral(self.model))
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        if not chain:
            return np.array(frame.placement.translation, float), 0.0
        center = np.array(self.model.jointPlacements[chain[0]].translation, float)
        rho = float(np.linalg.norm(frame.placement.translation))
        for k, j in enumerate(chain):
            if k:
                rho += float(np.linalg.norm(self.model.jointPlacements[j].translation))
            lin = float(np.linalg.norm(np.asarray(data.joints[j].S)[:3]))
            if lin > 0:
                i = self.model.joints[j].idx_q
                rho += max(abs(float(lo[i])), abs(float(hi[i]))) * lin
        return center, rho

    def _check_limits(self) -> None:
        """Refuse non-finite or inverted joint limits, naming the joint (a URDF without a
        <limit> on a revolute joint gives Pinocchio's +-inf...: refused too, so that limits
        are always usable)."""
        for i, j in enumerate(self.joint_names):
            lo, hi = float(self.lower[i]), float(self.upper[i])
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise ModelError(f"{self.source or self.name}: joint {j!r} has non-finite limits "
                                 f"[{lo}, {hi}]")
            if lo > hi:
                raise ModelError(f"{self.source or self.name}: joint {j!r} has inverted limits: "
                                 f"lower {lo:g} > upper {hi:g}")

    # ------------------------------------------------------------------ structure
    @staticmethod
    def independent_joint_names(model: pin.Model) -> list[str]:
        """Names of the joints that carry a coordinate (mimic joints excluded), in model order."""
        return [model.names[j] for j in range(1, model.njoints) if model.joints[j].nv > 0]

    @property
    def dof(self) -> int:
        """Number of independent joint coordinates n."""
        return self.model.nv

    def frames(self) -> list[str]:
        return [f.name for f in self.model.frames]

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration drawn uniformly within the joint limits."""
        return rng.uniform(self.lower, self.upper)

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    # ------------------------------------------------------------------ kinematics
    def model_configuration(self, q: np.ndarray, check: bool = True) -> np.ndarray:
        """Pinocchio's configuration vector for user joint coordinates ``q`` (validated
        unless ``check=False``, for callers that produced q themselves)."""
        if check:
            q = self.check_configuration(q)
        v = q[self._to_model] if self._reordered else q
        if self._angles_only:
            return v
        return pin.integrate(self.model, pin.neutral(self.model), v)

    def user_configuration(self, q_model: np.ndarray) -> np.ndarray:
        """User joint coordinates for Pinocchio's configuration vector (inverse of
        :meth:`model_configuration`; continuous joints come back as angles in [-pi, pi])."""
        q_model = np.asarray(q_model, dtype=float)
        v = q_model if self._angles_only else pin.difference(
            self.model, pin.neutral(self.model), q_model)
        return np.asarray(v, float)[self._to_user].copy()

    def check_configuration(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.dof,):
            raise ConfigurationError(
                f"{self.name}: configuration has shape {q.shape}, expected ({self.dof},)"
            )
        if not np.isfinite(q).all():
            raise ConfigurationError(f"{self.name}: configuration has non-finite entries: {q}")
        return q

    def placement(self, q: np.ndarray) -> pin.SE3:
        """World placement of the end frame at ``q``."""
        pin.framesForwardKinematics(self.model, self.data, self.model_configuration(q))
        return self.data.oMf[self.frame_id].copy()  # a copy: data.oMf is overwritten by the next call

    def skeleton(self, q: np.ndarray) -> np.ndarray:
        """Points to draw the arm: base, every joint origin on the chain to the end frame,
        the end frame (k x 3, world frame), consecutive coincident points merged."""
        pin.framesForwardKinematics(self.model, self.data, self.model_configuration(q))
        parent = self.model.frames[self.frame_id].parentJoint
        chain = list(self.model.supports[parent])[1:]
        pts = [np.zeros(3)] + [self.data.oMi[j].translation.copy() for j in chain]
        pts.append(self.data.oMf[self.frame_id].translation.copy())
        out = [pts[0]]
        for p in pts[1:]:
            if np.linalg.norm(p - out[-1]) > 1e-9:
                out.append(p)
        return np.array(out)

    def fk(self, q: np.ndarray, check: bool = True) -> np.ndarray:
        """End-point position r = g(q) in the world frame (paper eq. 3), shape (3,)."""
        pin.forwardKinematics(self.model, self.data, self.model_configuration(q, check))
        return pin.updateFramePlacement(self.model, self.data, self.frame_id).translation.copy()

    def frame_jacobian(self, q: np.ndarray, check: bool = True) -> np.ndarray:
        """6 x n Jacobian of the end frame, rows (linear; angular), LOCAL_WORLD_ALIGNED."""
        J = pin.computeFrameJacobian(
            self.model, self.data, self.model_configuration(q, check), self.frame_id,
            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
        ).reshape(6, -1)  # a one-joint arm comes back 1-D
        return J[:, self._to_user] if self._reordered else J

    def jacobian(self, q: np.ndarray, check: bool = True) -> np.ndarray:
        """Position Jacobian dg/dq, shape (3, n), world frame (= -J of paper eq. 8)."""
        return self.frame_jacobian(q, check)[:3]  # a view of a fresh array
