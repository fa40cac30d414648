"""Arms and plants.

An :class:`Arm` is a Pinocchio model of a URDF with one end frame: ``fk(q) -> r`` and
``jacobian(q) -> dg/dq`` (position rows, world frame).  A :class:`Plant` is the paper's
unknown system: it only answers ``observe(q) -> r`` (optionally with seeded noise) and counts
the observations.  :func:`perturbed_arm` makes a "true" arm from a nominal one (its URDF with
seeded joint-origin and joint-zero errors).
"""

from .arm import Arm
from .catalog import CATALOG, PAPER_URDF, load_arm, paper_closed_form
from .errors import (
    ConfigurationError, FrameNotFound, JointNotFound, ModelError, UnknownArm, UrdfError,
)
from .perturbed import Perturbation, PerturbationError, PerturbedArm, perturbed_arm
from .plant import Plant, PlantError

__all__ = [
    "Arm", "Plant", "load_arm", "paper_closed_form", "CATALOG", "PAPER_URDF",
    "ModelError", "UrdfError", "FrameNotFound", "JointNotFound", "UnknownArm",
    "ConfigurationError", "PlantError", "perturbed_arm", "PerturbedArm", "Perturbation",
    "PerturbationError",
]
