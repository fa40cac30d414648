"""Arms and plants.

An :class:`Arm` is a Pinocchio model of a URDF with one end frame: ``fk(q) -> r`` and
``jacobian(q) -> dg/dq`` (position rows, world frame).  A :class:`Plant` is the paper's
unknown system: it only answers ``observe(q) -> r`` and counts the observations.
"""

from .arm import Arm
from .catalog import CATALOG, PAPER_URDF, load_arm, paper_closed_form
from .errors import (
    ConfigurationError, FrameNotFound, JointNotFound, ModelError, UnknownArm, UrdfError,
)
from .plant import Plant

__all__ = [
    "Arm", "Plant", "load_arm", "paper_closed_form", "CATALOG", "PAPER_URDF",
    "ModelError", "UrdfError", "FrameNotFound", "JointNotFound", "UnknownArm",
    "ConfigurationError",
]
