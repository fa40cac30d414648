"""A "true" arm beside its nominal model: the same URDF with seeded geometric errors.

:func:`perturbed_arm` edits the URDF's XML and loads the result through Pinocchio, so the
true arm is a real :class:`Arm` (nothing is changed in the kinematics code).  What is drawn,
from one ``numpy.random.default_rng(seed)`` stream, for every joint on the chain from the
root link to the end frame, in order from the root:

- a displacement of its origin, ``<origin xyz>`` += length_sigma * z, z ~ N(0, I_3)
  (metres, in the parent link's frame; fixed and mimic joints included);
- for a revolute or continuous joint that carries a coordinate (not a mimic joint), a joint
  zero offset delta = offset_sigma * z, z ~ N(0, 1) [rad]: the origin rotation becomes
  R_origin Rot(axis, delta), so the true joint turns by q + delta when the nominal model says
  q (a prismatic joint: its origin moves by delta * axis, delta = length_sigma * z [m]);
- a mimic joint follows its primary's true angle: q_mimic = m (q + delta) + offset, written
  as its origin rotation R_origin Rot(axis_mimic, m delta) (the paper arm's mimic joints,
  which undo and redo link 1's elevation, stay exact).

Both draws are made for every joint whatever the sigmas (a zero sigma adds exactly zero, and
then the joint's origin is left as written), so the same seed gives the same draws for any
sigma, scaled.
"""

from __future__ import annotations

import math
import numbers
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from . import fixed_order
from .arm import Arm, _load_urdf
from .catalog import _lock, load_arm
from .errors import UrdfError


class PerturbationError(UrdfError):
    """A perturbation cannot be made or gives a URDF that is not a valid model."""


@dataclass
class Perturbation:
    """What was drawn: per joint, the origin displacement [m] and the zero offset [rad]."""

    seed: object
    length_sigma: float
    offset_sigma: float
    origin_shift: dict[str, np.ndarray] = field(default_factory=dict)
    zero_offset: dict[str, float] = field(default_factory=dict)
    urdf: str = ""     # the edited URDF text

    def offsets(self, joint_names: list[str]) -> np.ndarray:
        """Zero offsets in the arm's joint order (0 for joints without one)."""
        return np.array([self.zero_offset.get(j, 0.0) for j in joint_names])


@dataclass
class PerturbedArm(Arm):
    """An :class:`Arm` loaded from a perturbed URDF; ``perturbation`` says what was drawn."""

    perturbation: Perturbation | None = None


def _floats(text: str | None, default: tuple[float, ...], what: str) -> np.ndarray:
    if text is None:
        return np.array(default, float)
    try:
        v = np.array([float(x) for x in text.split()], float)
    except ValueError as exc:
        raise PerturbationError(f"{what}: cannot read numbers from {text!r}") from exc
    if v.shape != (3,):
        raise PerturbationError(f"{what}: expected 3 numbers, got {text!r}")
    return v


def _fmt(v: np.ndarray) -> str:
    return " ".join(repr(float(x)) for x in v)


def _chain(root: ET.Element, end_frame: str, source: str) -> list[ET.Element]:
    """The joints from the root link to ``end_frame`` (a link or a joint name), root first."""
    joints = root.findall("joint")
    by_child = {}
    for j in joints:
        child = j.find("child")
        if child is not None:
            by_child[child.get("link")] = j
    links = {link.get("name") for link in root.findall("link")}
    names = {j.get("name"): j for j in joints}
    if end_frame in links:
        link = end_frame
    elif end_frame in names:
        link = names[end_frame].find("child").get("link")
    else:
        raise PerturbationError(f"{source}: end frame {end_frame!r} is neither a link nor a joint "
                                "of the URDF; cannot find the chain to perturb")
    chain = []
    while link in by_child:
        j = by_child[link]
        chain.append(j)
        if len(chain) > len(joints):
            raise PerturbationError(f"{source}: the joints form a loop above {end_frame!r}")
        link = j.find("parent").get("link")
    return chain[::-1]


def _sigma(name: str, value: object) -> float:
    ok = (isinstance(value, numbers.Real) and not isinstance(value, bool)
          and math.isfinite(value) and value >= 0)
    if not ok:
        raise PerturbationError(f"perturbed_arm: {name} must be a finite number >= 0, got {value!r}")
    return float(value)


def perturb_urdf(text: str, end_frame: str, length_sigma: float, offset_sigma: float,
                 seed: object = 0, source: str = "URDF") -> Perturbation:
    """The edited URDF text and the draws (see the module docstring)."""
    length_sigma = _sigma("length_sigma", length_sigma)
    offset_sigma = _sigma("offset_sigma", offset_sigma)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise PerturbationError(f"{source}: not valid XML: {exc}") from exc
    rng = np.random.default_rng(seed)
    out = Perturbation(seed, length_sigma, offset_sigma)
    chain = _chain(root, end_frame, source)
    for j in chain:
        name, jtype = j.get("name"), j.get("type")
        z_xyz, z_zero = rng.standard_normal(3), float(rng.standard_normal())
        origin = j.find("origin")
        if origin is None:
            origin = ET.SubElement(j, "origin")
        what = f"{source}: joint {name!r} origin"
        xyz = _floats(origin.get("xyz"), (0.0, 0.0, 0.0), what)
        R = pin.rpy.rpyToMatrix(_floats(origin.get("rpy"), (0.0, 0.0, 0.0), what))
        axis = _floats(j.find("axis").get("xyz") if j.find("axis") is not None else None,
                       (1.0, 0.0, 0.0), f"{source}: joint {name!r} axis")
        if jtype != "fixed":
            if not fixed_order.norm(axis) > 0:
                raise PerturbationError(f"{source}: joint {name!r} has a zero axis")
            axis = axis / fixed_order.norm(axis)
        with np.errstate(over="ignore", invalid="ignore"):   # caught below as non-finite
            shift = length_sigma * z_xyz
        mimic = j.find("mimic")
        delta = 0.0
        rot = 0.0
        if jtype in ("revolute", "continuous") and mimic is None:
            delta = rot = offset_sigma * z_zero
        elif jtype == "prismatic" and mimic is None:
            delta = length_sigma * z_zero
            shift = shift + delta * fixed_order.matvec(R, axis)
        elif mimic is not None and mimic.get("joint") in out.zero_offset and jtype != "prismatic":
            rot = float(mimic.get("multiplier", "1")) * out.zero_offset[mimic.get("joint")]
        if jtype != "fixed" and mimic is None:
            out.zero_offset[name] = delta
        out.origin_shift[name] = shift
        with np.errstate(over="ignore", invalid="ignore"):
            new_xyz = xyz + shift
        if not np.isfinite(new_xyz).all() or not math.isfinite(rot):
            raise PerturbationError(f"{what}: the perturbation gives non-finite values")
        if (shift != 0).any():
            origin.set("xyz", _fmt(new_xyz))
        if rot != 0.0:
            origin.set("rpy", _fmt(pin.rpy.matrixToRpy(fixed_order.matmul(R, pin.exp3(rot * axis)))))
    out.urdf = ET.tostring(root, encoding="unicode")
    return out


def perturbed_arm(name_or_arm: str | Path | Arm, length_sigma: float = 0.0,
                  offset_sigma: float = 0.0, seed: object = 0) -> PerturbedArm:
    """The "true" arm: the nominal arm's URDF with seeded origin displacements (std
    ``length_sigma`` [m] per axis) and joint zero offsets (std ``offset_sigma`` [rad]).

    ``name_or_arm`` is a catalog name, a URDF path (with the catalog's defaults) or an
    :class:`Arm` loaded from a URDF file.  The true arm has the nominal arm's name (suffixed
    ``~true``), end frame, locked joints and joint order.  Raises :class:`PerturbationError`
    (a :class:`UrdfError`) for a bad sigma, an arm without a URDF file, or an edited URDF
    that Pinocchio cannot load or that no longer has the nominal arm's joints.
    """
    nominal = name_or_arm if isinstance(name_or_arm, Arm) else load_arm(name_or_arm)
    path = Path(nominal.source)
    if not path.is_file():
        raise PerturbationError(f"arm {nominal.name!r} has no URDF file to perturb "
                                f"(source {nominal.source!r})")
    draws = perturb_urdf(path.read_text(), nominal.end_frame, length_sigma, offset_sigma, seed,
                         str(path))
    full = _load_urdf(path)
    locked = [j for j in list(full.names)[1:] if j not in list(nominal.model.names)]
    try:
        model = pin.buildModelFromXML(draws.urdf, mimic=True)
    except Exception as exc:  # Pinocchio raises ValueError/RuntimeError on a bad file
        raise PerturbationError(f"perturbed {path}: Pinocchio cannot load it: {exc}") from exc
    if Arm.independent_joint_names(model) != Arm.independent_joint_names(full):
        raise PerturbationError(f"perturbed {path}: its joints differ from the nominal URDF's")
    model = _lock(model, locked, f"perturbed {path}")
    arm = PerturbedArm(name=f"{nominal.name}~true", model=model, end_frame=nominal.end_frame,
                       joint_names=list(nominal.joint_names),
                       source=f"{path} (perturbed: length_sigma={draws.length_sigma} m, "
                              f"offset_sigma={draws.offset_sigma} rad, seed={seed})",
                       perturbation=draws)
    q = 0.5 * (np.clip(arm.lower, -np.pi, np.pi) + np.clip(arm.upper, -np.pi, np.pi))
    if not np.isfinite(arm.fk(q)).all():
        raise PerturbationError(f"perturbed {path}: forward kinematics is not finite")
    return arm
