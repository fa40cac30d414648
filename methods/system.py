"""What a method sees of the arm: counted observations of g(q) and counted Jacobians.

A method is written once against :class:`System` and runs on the known system (analytic
Jacobian from Pinocchio) or on the unknown one (a :class:`models.Plant`, Jacobian estimated
from observations by the paper's eq. 14-18).  Counting follows DESIGN.md: every g(q)
evaluation is an observation, every Jacobian computed or estimated is a Jacobian update
(its probe observations are counted as observations too).

Sign convention: the paper's J = df/dq with f = r_d - g(q), so J = -dg/dq.  Everything here
returns G = dg/dq and methods step with +G^+ f, which is the paper's -J^+ f (eq. 13).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields

import numpy as np

from models import Arm, Plant

from .errors import InvalidParameter, UnsupportedTask


@dataclass
class Counts:
    """The counts of DESIGN.md, kept by the system (observations, Jacobians) and the method."""

    joint_updates: int = 0
    jacobian_updates: int = 0
    observations: int = 0
    secant_updates: int = 0
    solver_calls: int = 0
    solver_iterations: int = 0

    def copy(self) -> "Counts":
        return Counts(**vars(self))

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class System:
    """Base: ``observe(q)`` and ``jacobian(q, r)``, both counted in ``counts``."""

    kind = "base"

    def __init__(self, name: str, dof: int, lower: np.ndarray, upper: np.ndarray):
        self.name, self.dof = name, dof
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.counts = Counts()
        #: what the last :meth:`jacobian` call did: "jacobian" (computed / estimated) or
        #: "secant" (a held estimate corrected, see BroydenSystem)
        self.last_jacobian = "jacobian"

    def reset_counts(self) -> None:
        self.counts = Counts()

    def _forward(self, q: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def observe(self, q: np.ndarray) -> np.ndarray:
        """End point g(q) [m]; counts one observation."""
        self.counts.observations += 1
        return self._forward(q)

    def jacobian(self, q: np.ndarray, r: np.ndarray | None = None) -> np.ndarray:
        """dg/dq at q (3 x n); ``r = g(q)`` if already observed (saves a probe). Counted."""
        self.counts.jacobian_updates += 1
        return self._jacobian(q, r)

    def _jacobian(self, q: np.ndarray, r: np.ndarray | None) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def observe_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-frame position [m] and rotation matrix at q (pose task); counts one observation."""
        self.counts.observations += 1
        return self._forward_pose(q)

    def pose_jacobian(self, q: np.ndarray) -> np.ndarray:
        """6 x n Jacobian (linear; angular rows), world-aligned, for the pose task. Counted."""
        self.counts.jacobian_updates += 1
        return self._pose_jacobian(q)

    def _forward_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise UnsupportedTask(f"the {self.kind} system observes the end position only, not a pose")

    def _pose_jacobian(self, q: np.ndarray) -> np.ndarray:
        raise UnsupportedTask(f"the {self.kind} system observes the end position only, not a pose")

    def secant_update(self, G: np.ndarray, dq: np.ndarray, dr: np.ndarray) -> np.ndarray:
        """Broyden's rank-one correction G + (dr - G dq) dq^T / (dq^T dq); no observation."""
        self.counts.secant_updates += 1
        denom = float(dq @ dq)
        if denom <= 0.0:
            return G
        return G + np.outer(dr - G @ dq, dq) / denom


class KnownSystem(System):
    """The known system: g and dg/dq from the Pinocchio model of the arm."""

    kind = "known"

    def __init__(self, arm: Arm):
        super().__init__(arm.name, arm.dof, arm.lower, arm.upper)
        self.arm = arm

    # q comes from the method's own arithmetic: no validation (a non-finite q gives a
    # non-finite r, which the method reports as divergence)
    def _forward(self, q: np.ndarray) -> np.ndarray:
        return self.arm.fk(q, check=False)

    def _jacobian(self, q: np.ndarray, r: np.ndarray | None) -> np.ndarray:
        return self.arm.jacobian(q, check=False)

    def _forward_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T = self.arm.placement(q)
        return T.translation.copy(), T.rotation.copy()

    def _pose_jacobian(self, q: np.ndarray) -> np.ndarray:
        return self.arm.frame_jacobian(q)


class UnknownSystem(System):
    """The unknown system: only observations; Jacobian by the paper's eq. 14-18.

    Column i of dg/dq is (g(q + d e_i) - g(q)) / d (eq. 17 without its sign, see module
    docstring), one extra observation per joint (eq. 15-16); ``probe`` is d [rad].
    ``scheme="central"`` uses (g(q + d e_i) - g(q - d e_i)) / 2d, two observations per joint.
    """

    kind = "unknown"

    def __init__(self, plant: Plant, probe: float = 1e-6, scheme: str = "forward"):
        super().__init__(plant.name, plant.dof, plant.lower, plant.upper)
        if not (isinstance(probe, numbers.Real) and not isinstance(probe, bool)
                and math.isfinite(probe) and probe != 0.0):
            raise InvalidParameter(f"probe displacement must be a non-zero number, got {probe!r}")
        if scheme not in ("forward", "central"):
            raise InvalidParameter(f"scheme must be 'forward' or 'central', got {scheme!r}")
        self.plant, self.probe, self.scheme = plant, float(probe), scheme

    def _forward(self, q: np.ndarray) -> np.ndarray:
        return self.plant.observe(q)

    def _jacobian(self, q: np.ndarray, r: np.ndarray | None) -> np.ndarray:
        d = self.probe
        G = np.empty((3, self.dof))
        if self.scheme == "forward" and r is None:
            r = self.observe(q)
        for i in range(self.dof):
            dq = np.zeros(self.dof)
            dq[i] = d
            if self.scheme == "forward":
                G[:, i] = (self.observe(q + dq) - r) / d
            else:
                G[:, i] = (self.observe(q + dq) - self.observe(q - dq)) / (2 * d)
        return G


def make_system(arm: Arm, kind: str = "known", **params: float | str | None) -> System:
    """A fresh system of ``kind`` on ``arm``: ``known`` (:class:`KnownSystem`), ``unknown``
    (:class:`UnknownSystem` on a new Plant) or ``broyden`` (:class:`methods.broyden.
    BroydenSystem` on a new Plant); ``params`` go to its constructor."""
    from .broyden import BroydenSystem

    kinds: dict[str, tuple[type, tuple[str, ...]]] = {
        "known": (KnownSystem, ()),
        "unknown": (UnknownSystem, ("probe", "scheme")),
        "broyden": (BroydenSystem, ("probe", "scheme", "refresh")),
    }
    if kind not in kinds:
        raise InvalidParameter(f"system kind {kind!r} is not one of {list(kinds)}")
    cls, valid = kinds[kind]
    bad = sorted(set(params) - set(valid))
    if bad:
        raise InvalidParameter(
            f"{kind}-system parameter(s) {bad}; valid parameters are: {list(valid) or 'none'}"
        )
    return cls(arm, **params) if kind == "known" else cls(Plant(arm), **params)
