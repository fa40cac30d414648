"""The kinematic chain of an :class:`models.Arm` as flat arrays, read from its Pinocchio model.

Nothing here is written for a particular arm.  For the joints j on the path from the world to
the end frame's parent joint (``model.supports``), in order:

- ``place_R[j], place_p[j]``: ``model.jointPlacements[j]``, the joint's placement in its
  parent joint's frame (rotation, translation [m]);
- ``jtype[j]``: 0 revolute (revolute about any axis, continuous included), 1 prismatic;
- ``axis[j]``: the unit motion axis in the joint's own frame, read from the joint's motion
  subspace S (Pinocchio's ``data.joints[j].S``): angular part for a revolute joint, linear part
  for a prismatic one;
- ``qidx[j], mult[j], offset[j]``: the joint's coordinate is
  theta_j = mult_j q_user[qidx_j] + offset_j  [rad or m].  An independent joint has mult 1,
  offset 0 and its own user index (``Arm.joint_names`` order, through ``Arm._to_model``); a
  Pinocchio 4 ``JointModelMimic`` has the mimicked joint's index and its ``scaling`` and
  ``offset`` (its S carries the scaling, so the axis is S / scaling);
- ``end_R, end_p``: the end frame's placement in its parent joint (``model.frames[id].placement``).

The forward kinematics these arrays describe is Pinocchio's:
oMi_j = oMi_parent(j) * jointPlacements_j * M_j(theta_j), M_j = (exp(theta_j [axis_j]x), 0) for a
revolute joint and (I, theta_j axis_j) for a prismatic one, and oMf = oMi_last * end placement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from models import Arm, ModelError

REVOLUTE, PRISMATIC = 0, 1


@dataclass(frozen=True)
class Chain:
    """Flat arrays of one arm's chain (see the module docstring); ``dof`` user coordinates."""

    name: str
    dof: int
    place_R: np.ndarray   # (k, 3, 3)
    place_p: np.ndarray   # (k, 3) [m]
    jtype: np.ndarray     # (k,) int64
    axis: np.ndarray      # (k, 3) unit
    qidx: np.ndarray      # (k,) int64, user coordinate index
    mult: np.ndarray      # (k,)
    offset: np.ndarray    # (k,) [rad or m]
    end_R: np.ndarray     # (3, 3)
    end_p: np.ndarray     # (3,) [m]

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The chain packed as the compiled functions take it: ``jf`` (k x 17: placement rotation
        row-major, placement translation, axis, mult, offset), ``ji`` (k x 7: type, user index,
        1 where the placement's rotation is the identity, its kind -- 0 general, 1 the
        identity, 2 a signed permutation -- and, for kind 2, the row s_c of the nonzero entry
        of each column c)
        and ``endT`` (12: end rotation row-major, end translation).

        A placement rotation within PERMUTATION_SNAP of a signed permutation (URDF rpy in
        multiples of pi / 2, which Pinocchio gives with entries such as cos(pi / 2) = 6e-17)
        is packed as that permutation exactly: T = R B is then a choice of R's columns and
        signs (:func:`methods.kernel._jit.forward`)."""
        k = self.jtype.shape[0]
        place = self.place_R.copy()
        kind = np.zeros(k, np.int64)
        rows = np.zeros((k, 3), np.int64)
        for j in range(k):
            B = signed_permutation(place[j])
            if B is not None:
                place[j] = B
                kind[j] = 1 if np.array_equal(B, np.eye(3)) else 2
                rows[j] = np.argmax(np.abs(B), axis=0)
        jf = np.hstack([place.reshape(k, 9), self.place_p, self.axis, self.mult[:, None],
                        self.offset[:, None]])
        ji = np.column_stack([self.jtype, self.qidx, kind == 1, kind, rows]).astype(np.int64)
        endT = np.concatenate([self.end_R.reshape(9), self.end_p])
        return np.ascontiguousarray(jf), np.ascontiguousarray(ji), np.ascontiguousarray(endT)


#: how far (max entry) a placement rotation may be from a signed permutation to be packed as one
PERMUTATION_SNAP = 1e-15


def signed_permutation(R: np.ndarray) -> np.ndarray | None:
    """The signed permutation matrix within PERMUTATION_SNAP of R (entry-wise), or None."""
    B = np.round(R)
    if not (np.abs(R - B).max() <= PERMUTATION_SNAP and np.all(np.abs(B).sum(axis=0) == 1)
            and np.all(np.abs(B).sum(axis=1) == 1) and np.linalg.det(B) > 0):
        return None
    return B


def _motion_subspace(model: pin.Model, j: int) -> np.ndarray:
    """S of joint j (6-vector: linear; angular) at a neutral configuration."""
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    return np.asarray(data.joints[j].S, float).reshape(6, -1)[:, 0].copy()


def build_chain(arm: Arm) -> Chain:
    """The :class:`Chain` of ``arm``'s end frame; raises :class:`models.ModelError` for a joint
    the kernel cannot represent (naming the arm and the joint)."""
    model = arm.model
    frame = model.frames[arm.frame_id]
    path = [j for j in model.supports[frame.parentJoint] if j > 0]
    rows: dict[str, list] = {k: [] for k in ("R", "p", "t", "a", "i", "m", "o")}
    for j in path:
        jm = model.joints[j]
        jname = f"{arm.source or arm.name}: joint {model.names[j]!r} ({jm.shortname()})"
        if jm.nv > 1:   # pragma: no cover - Arm refuses these already
            raise ModelError(f"{jname} has {jm.nv} degrees of freedom; the kernel needs 1-DoF joints")
        S = _motion_subspace(model, j)
        mult, offset = 1.0, 0.0
        if jm.shortname() == "JointModelMimic":
            mimic = jm.extract()
            mult, offset = float(mimic.scaling), float(mimic.offset)
            if mult == 0.0:
                raise ModelError(f"{jname} mimics with multiplier 0; lock it instead")
            S = S / mult
        lin, ang = S[:3], S[3:]
        if np.linalg.norm(lin) < 1e-12 and abs(np.linalg.norm(ang) - 1.0) < 1e-12:
            kind, axis = REVOLUTE, ang
        elif np.linalg.norm(ang) < 1e-12 and abs(np.linalg.norm(lin) - 1.0) < 1e-12:
            kind, axis = PRISMATIC, lin
        else:
            raise ModelError(f"{jname} has motion subspace {S.round(6).tolist()}: neither a "
                             "revolute nor a prismatic joint; the kernel cannot represent it")
        placement = model.jointPlacements[j]
        rows["R"].append(placement.rotation)
        rows["p"].append(placement.translation)
        rows["t"].append(kind)
        rows["a"].append(axis)
        rows["i"].append(int(arm._to_model[jm.idx_v]))
        rows["m"].append(mult)
        rows["o"].append(offset)
    k = len(path)
    return Chain(
        name=arm.name, dof=arm.dof,
        place_R=np.ascontiguousarray(np.reshape(rows["R"], (k, 3, 3)), float),
        place_p=np.ascontiguousarray(np.reshape(rows["p"], (k, 3)), float),
        jtype=np.asarray(rows["t"], np.int64).reshape(k),
        axis=np.ascontiguousarray(np.reshape(rows["a"], (k, 3)), float),
        qidx=np.asarray(rows["i"], np.int64).reshape(k),
        mult=np.asarray(rows["m"], float).reshape(k),
        offset=np.asarray(rows["o"], float).reshape(k),
        end_R=np.ascontiguousarray(frame.placement.rotation, float),
        end_p=np.ascontiguousarray(frame.placement.translation, float),
    )
