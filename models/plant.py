"""The paper's unknown system (its Fig. 2): joint angles in, end point out, nothing else.

A real plant's sensor is noisy: with ``noise = sigma > 0`` every observation carries
seeded Gaussian noise,

    r_obs = g(q) + e,              e ~ N(0, sigma^2 I_3)            [m]
    R_obs = exp(w) R(q),           w ~ N(0, rot_noise^2 I_3)        [rad per axis, world frame]

drawn from one ``numpy.random.default_rng(seed)`` stream in the order of the calls, so a
run is reproducible from its seed.  ``noise = 0`` draws nothing: the observation is the
arm's forward kinematics exactly, bit for bit.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
import pinocchio as pin

from . import fixed_order
from .arm import Arm
from .errors import ModelError


class PlantError(ModelError):
    """A plant parameter (noise, seed) is invalid; the message names it."""


def _noise_level(name: str, value: object) -> float:
    ok = (isinstance(value, numbers.Real) and not isinstance(value, bool)
          and math.isfinite(value) and value >= 0)
    if not ok:
        raise PlantError(f"plant {name} must be a finite number >= 0 (a standard deviation), "
                         f"got {value!r}")
    return float(value)


class Plant:
    """A black box around an :class:`Arm` that only answers ``observe(q) -> r`` (and
    ``observe_pose(q) -> (p, R)``).

    It exposes no Jacobian and no model; every call of :meth:`observe` or
    :meth:`observe_pose` is counted in ``observations``.  Joint names, limits and ``dof`` are
    public, as they would be on a real controller.

    noise : standard deviation sigma of the position noise [m], >= 0 (0: exact plant).
    seed : seed of the noise stream (any value ``numpy.random.default_rng`` accepts).
    rot_noise : standard deviation of the orientation noise [rad per axis]; None: the same
        number as ``noise`` (sigma in metres for position and in radians for orientation).
    """

    def __init__(self, arm: Arm, noise: float = 0.0, seed: int | None = 0,
                 rot_noise: float | None = None):
        self._arm = arm
        self.dof = arm.dof
        self.lower = arm.lower.copy()
        self.upper = arm.upper.copy()
        self.continuous = np.array(getattr(arm, "continuous", np.zeros(arm.dof, bool)), bool)  # public
        self.name = arm.name
        self.joint_names = list(arm.joint_names)
        self.noise = _noise_level("noise", noise)
        self.rot_noise = self.noise if rot_noise is None else _noise_level("rot_noise", rot_noise)
        try:
            self._rng = np.random.default_rng(seed)
        except (TypeError, ValueError) as exc:
            raise PlantError(f"plant seed must be an integer or None, got {seed!r}") from exc
        self.seed = seed
        self.observations = 0

    def observe(self, q: np.ndarray) -> np.ndarray:
        """End-point position r = g(q) + e [m] as measured; counts one observation."""
        r = self._arm.fk(q)
        self.observations += 1
        if self.noise > 0.0:
            r += self._rng.normal(0.0, self.noise, 3)
        return r

    def observe_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-frame position [m] and rotation matrix as measured; counts one observation."""
        T = self._arm.placement(q)
        self.observations += 1
        p, R = T.translation.copy(), T.rotation.copy()
        if self.noise > 0.0:
            p += self._rng.normal(0.0, self.noise, 3)
        if self.rot_noise > 0.0:
            R = fixed_order.matmul(pin.exp3(self._rng.normal(0.0, self.rot_noise, 3)), R)
        return p, R

    def __repr__(self) -> str:
        return (f"Plant({self.name!r}, dof={self.dof}, noise={self.noise}, "
                f"observations={self.observations})")
