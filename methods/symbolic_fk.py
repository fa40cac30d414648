"""A CasADi expression of an arm's forward kinematics, generated from its Pinocchio model.

The PyPI wheel of Pinocchio has no ``pinocchio.casadi``, so the end point g(q) is rebuilt
symbolically from the model itself: for every joint i (in model order)

    oMi = oM_parent(i) * jointPlacements[i] * M_i(q_i),

with M_i the joint's own motion (a rotation about, or a translation along, its axis), and the
end point is the translation of oMi(frame) * frames[end].placement.  Joint types are handled by
their Pinocchio short name:

=================================================  =========================================
JointModelRX / RY / RZ                             revolute about a unit axis, angle q_i
JointModelRevoluteUnaligned                        revolute about ``axis``
JointModelRUBX / RUBY / RUBZ,                      continuous (unbounded) revolute: Pinocchio
JointModelRevoluteUnboundedUnaligned               stores (cos, sin); the user coordinate is
                                                   the angle (see ``Arm.model_configuration``)
JointModelPX / PY / PZ, JointModelPrismaticUnaligned  translation q_i along the axis
JointModelMimic                                    value = scaling * q_primary + offset; its own
                                                   axis is read from the joint's motion subspace
                                                   S = scaling * axis (Pinocchio 4 exposes
                                                   ``scaling``, ``offset`` and the primary's
                                                   ``idx_v``, not the wrapped joint model)
=================================================  =========================================

The user's coordinate order (``Arm.joint_names``) may differ from the model order: model
coordinate v[i] is q_user[Arm._to_model[i]], exactly as :meth:`models.Arm.model_configuration`
maps it.  Any other joint type raises :class:`SymbolicModelError` naming the joint and type.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from models import Arm

from .errors import MethodError
from .lazy import lazy

ca = lazy("casadi")   # imported at the first use, not on import methods

REVOLUTE_AXES = {
    "JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0), "JointModelRUBX": (1.0, 0.0, 0.0),
    "JointModelRUBY": (0.0, 1.0, 0.0), "JointModelRUBZ": (0.0, 0.0, 1.0),
}
PRISMATIC_AXES = {
    "JointModelPX": (1.0, 0.0, 0.0), "JointModelPY": (0.0, 1.0, 0.0),
    "JointModelPZ": (0.0, 0.0, 1.0),
}
REVOLUTE_UNALIGNED = ("JointModelRevoluteUnaligned", "JointModelRevoluteUnboundedUnaligned")
PRISMATIC_UNALIGNED = ("JointModelPrismaticUnaligned",)


class SymbolicModelError(MethodError):
    """The Pinocchio model has a joint type the symbolic forward kinematics does not handle."""


def rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rodrigues' rotation matrix for a unit ``axis`` and a symbolic ``angle`` [rad]."""
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    K = ca.SX(np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]]))
    return ca.SX.eye(3) + ca.sin(angle) * K + (1.0 - ca.cos(angle)) * (K @ K)


def joint_motion(model: pin.Model, j: int, v: ca.SX) -> tuple[str, np.ndarray, ca.SX]:
    """(kind, axis, value) of joint ``j``: kind is "R" (revolute), "P" (prismatic) or "F" (fixed).

    ``v`` is the symbolic vector of model-order independent coordinates.
    """
    jm = model.joints[j]
    name, short = model.names[j], jm.shortname()
    if short in REVOLUTE_AXES:
        return "R", np.array(REVOLUTE_AXES[short]), v[jm.idx_v]
    if short in PRISMATIC_AXES:
        return "P", np.array(PRISMATIC_AXES[short]), v[jm.idx_v]
    if short in REVOLUTE_UNALIGNED:
        return "R", np.array(jm.extract().axis, float), v[jm.idx_v]
    if short in PRISMATIC_UNALIGNED:
        return "P", np.array(jm.extract().axis, float), v[jm.idx_v]
    if short == "JointModelMimic":
        mimic = jm.extract()
        scaling, offset = float(mimic.scaling), float(mimic.offset)
        jd = jm.createData()
        jm.calc(jd, pin.neutral(model))
        S = np.asarray(jd.S, float).reshape(6)
        if scaling == 0.0:
            raise SymbolicModelError(
                f"mimic joint {name!r} has scaling 0: its axis cannot be read from its motion "
                "subspace"
            )
        lin, ang = S[:3] / scaling, S[3:] / scaling
        value = scaling * v[jm.idx_v] + offset
        if np.linalg.norm(ang) > 1e-12 and np.linalg.norm(lin) < 1e-12:
            return "R", ang, value
        if np.linalg.norm(lin) > 1e-12 and np.linalg.norm(ang) < 1e-12:
            return "P", lin, value
        raise SymbolicModelError(
            f"mimic joint {name!r} has motion subspace {S.tolist()}: neither a pure rotation "
            "nor a pure translation"
        )
    raise SymbolicModelError(
        f"joint {name!r} has type {short}, which the symbolic forward kinematics does not "
        "handle (revolute, continuous, prismatic and mimic joints only)"
    )


def _se3(M: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(M.rotation, float), np.asarray(M.translation, float)


def symbolic_fk(arm: Arm) -> ca.Function:
    """CasADi Function ``g(q) -> r``: the end point [m] for user-order joint coordinates q.

    Built once from ``arm.model``; agrees with :meth:`Arm.fk` to rounding (tests: 1e-10).
    """
    model = arm.model
    q = ca.SX.sym("q", arm.dof)
    v = ca.vertcat(*[q[int(i)] for i in arm._to_model]) if arm.dof else q
    R: list = [ca.SX.eye(3)] + [None] * (model.njoints - 1)
    p: list = [ca.SX.zeros(3)] + [None] * (model.njoints - 1)
    for j in range(1, model.njoints):
        Rj, pj = _se3(model.jointPlacements[j])
        par = model.parents[j]
        Rp, pp = R[par] @ Rj, p[par] + R[par] @ pj
        kind, axis, value = joint_motion(model, j, v)
        if kind == "R":
            R[j], p[j] = Rp @ rotation(axis, value), pp
        else:
            a = axis / np.linalg.norm(axis)
            R[j], p[j] = Rp, pp + Rp @ (value * ca.SX(a))
    frame = model.frames[arm.frame_id]
    Rf, pf = _se3(frame.placement)
    r = p[frame.parentJoint] + R[frame.parentJoint] @ pf
    return ca.Function(f"fk_{arm.name}", [q], [r], ["q"], ["r"])


def symbolic_jacobian(arm: Arm, fk: ca.Function | None = None) -> ca.Function:
    """CasADi Function ``G(q) -> dg/dq`` (3 x n), by algorithmic differentiation of :func:`symbolic_fk`."""
    fk = fk or symbolic_fk(arm)
    q = ca.SX.sym("q", arm.dof)
    return ca.Function(f"jac_{arm.name}", [q], [ca.jacobian(fk(q), q)], ["q"], ["G"])
