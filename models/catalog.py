"""Arms by name: the paper's arm (shipped URDF) and real arms from example-robot-data.

Nothing is downloaded: the real arms' URDFs are the files the ``example-robot-data``
package installs under its cmeel prefix.
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .arm import Arm, _load_urdf
from .errors import FrameNotFound, JointNotFound, ModelError, UnknownArm

URDF_DIR = Path(__file__).resolve().parent / "urdf"
PAPER_URDF = URDF_DIR / "paper_arm.urdf"


@dataclass(frozen=True)
class CatalogEntry:
    """Where an arm's URDF is, which frame is the end point, which joints are locked."""

    urdf: str  # relative to example-robot-data's robots/ folder, or absolute
    end_frame: str
    locked_joints: tuple[str, ...] = ()
    joint_order: tuple[str, ...] | None = None
    description: str = ""


CATALOG: dict[str, CatalogEntry] = {
    "paper": CatalogEntry(
        str(PAPER_URDF), "tip", (), ("el1", "az1", "el2", "az2"),
        "the paper's two-link arm, 4 joints (theta1..theta4), L1 = L2 = 3.0",
    ),
    "panda": CatalogEntry(
        "panda_description/urdf/panda.urdf", "panda_hand",
        ("panda_finger_joint1", "panda_finger_joint2"), None, "Franka Emika Panda, 7 joints",
    ),
    "xarm7": CatalogEntry("xarm_description/urdf/xarm7.urdf", "link_eef", (), None,
                          "UFactory xArm7, 7 joints"),
    "ur5": CatalogEntry("ur_description/urdf/ur5_robot.urdf", "tool0", (), None,
                        "Universal Robots UR5, 6 joints"),
    "kinova": CatalogEntry("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector",
                           (), None, "Kinova Jaco2 j2s6s200, 6 joints"),
}


def example_robot_data_dir() -> Path:
    """The robots/ folder installed by the example-robot-data wheel."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise ModelError("example-robot-data is not installed: pip install example-robot-data") from exc
    return Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))


def _lock(model: pin.Model, locked: list[str], source: str) -> pin.Model:
    """``model`` with the joints ``locked`` fixed at their neutral value.  A name that is not
    a joint, is given twice, or is a mimic joint (it has no coordinate of its own: lock the
    joint it copies) raises a :class:`ModelError` naming it."""
    if isinstance(locked, str):
        raise ModelError(f"{source}: locked_joints must be a list of joint names, got the string "
                         f"{locked!r}")
    if not locked:
        return model
    names = list(model.names)[1:]
    ids = []
    seen: set[str] = set()
    for j in locked:
        if not isinstance(j, str):
            raise ModelError(f"{source}: locked joint names must be strings, got {j!r}")
        if not model.existJointName(j):
            raise JointNotFound(j, source, names)
        if j in seen:
            raise ModelError(f"{source}: joint {j!r} is listed twice in locked_joints")
        seen.add(j)
        ids.append(model.getJointId(j))
    for jid in range(1, model.njoints):   # a mimic relation is locked whole or not at all
        jm = model.joints[jid]
        if jm.nv != 0:
            continue
        primary = next((p for p in range(1, model.njoints) if model.joints[p].nv > 0
                        and model.joints[p].idx_q == jm.idx_q), None)
        if primary is None:
            continue
        mimic, main = model.names[jid], model.names[primary]
        if (mimic in seen) != (main in seen):
            raise ModelError(
                f"{source}: joint {main!r} is mimicked by joint {mimic!r}; lock both or "
                f"neither (locked_joints names only {(mimic if mimic in seen else main)!r})")
    q_ref = pin.neutral(model)
    if hasattr(pin, "buildReducedModel"):
        return pin.buildReducedModel(model, ids, q_ref)
    raise ModelError("this Pinocchio has no buildReducedModel; cannot lock joints")  # pragma: no cover


def load_arm(
    name_or_urdf_path: str | Path,
    end_frame: str | None = None,
    locked_joints: list[str] | tuple[str, ...] | None = None,
) -> Arm:
    """Load an arm by catalog name (``paper``, ``panda``, ...) or by URDF path.

    ``end_frame`` overrides the catalog's end frame (required for a bare URDF path);
    ``locked_joints`` are fixed at their neutral value (catalog default for named arms).
    Raises :class:`UnknownArm`, :class:`UrdfError`, :class:`FrameNotFound` or
    :class:`JointNotFound` with a message naming the problem.
    """
    key = str(name_or_urdf_path)
    if key in CATALOG:
        entry = CATALOG[key]
        path = Path(entry.urdf)
        if not path.is_absolute():
            path = example_robot_data_dir() / path
        frame = end_frame or entry.end_frame
        locked = list(entry.locked_joints if locked_joints is None else locked_joints)
        order = entry.joint_order
        name = key
        model = _load_urdf(path)
    else:
        path = Path(key)
        if path.suffix.lower() != ".urdf" and not path.exists():
            raise UnknownArm(key, sorted(CATALOG))
        model = _load_urdf(path)  # raises UrdfError for a missing or malformed file; parsed once
        if end_frame is None:
            frames = [f.name for f in model.frames]
            raise FrameNotFound("<none given>", str(path), frames)
        frame, locked, order, name = end_frame, list(locked_joints or []), None, path.stem
    model = _lock(model, locked, str(path))
    joints = list(order) if order else Arm.independent_joint_names(model)
    return Arm(name=name, model=model, end_frame=frame, joint_names=joints, source=str(path))


def paper_closed_form(q: np.ndarray, L1: float = 3.0, L2: float = 3.0) -> np.ndarray:
    """The paper's Section-4 forward kinematics, with the z row corrected to sin(theta1+theta3).

    x = L1 c1 c2 + L2 cos(t1+t3) cos(t2+t4), y = L1 c1 s2 + L2 cos(t1+t3) sin(t2+t4),
    z = L1 s1 + L2 sin(t1+t3).  (The paper prints sin(t1+t2) for z; only sin(t1+t3) gives
    its start point [2.59, 3.14, 4.10].)  An independent check of the URDF, not used by methods.
    """
    t1, t2, t3, t4 = np.asarray(q, dtype=float)
    e2 = t1 + t3
    a2 = t2 + t4
    return np.array([
        L1 * np.cos(t1) * np.cos(t2) + L2 * np.cos(e2) * np.cos(a2),
        L1 * np.cos(t1) * np.sin(t2) + L2 * np.cos(e2) * np.sin(a2),
        L1 * np.sin(t1) + L2 * np.sin(e2),
    ])
