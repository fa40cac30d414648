"""The paper's unknown system (its Fig. 2): joint angles in, end point out, nothing else."""

from __future__ import annotations

import numpy as np

from .arm import Arm


class Plant:
    """A black box around an :class:`Arm` that only answers ``observe(q) -> r``.

    It exposes no Jacobian and no model; every call of :meth:`observe` is counted in
    ``observations``.  Joint limits and ``dof`` are public, as they would be on a real
    controller.
    """

    def __init__(self, arm: Arm):
        self._arm = arm
        self.dof = arm.dof
        self.lower = arm.lower.copy()
        self.upper = arm.upper.copy()
        self.name = arm.name
        self.observations = 0

    def observe(self, q: np.ndarray) -> np.ndarray:
        """End-point position r = g(q) [m] as measured; counts one observation."""
        r = self._arm.fk(q)
        self.observations += 1
        return r

    def __repr__(self) -> str:
        return f"Plant({self.name!r}, dof={self.dof}, observations={self.observations})"
