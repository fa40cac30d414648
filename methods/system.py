"""What a method sees of the arm: counted observations of g(q) and counted Jacobians.

A method is written once against :class:`System` and runs on any system kind.  The kind says
where the Jacobian comes from; the plant says what is observed:

- ``known``: g and dg/dq from the Pinocchio model of the arm (no plant);
- ``unknown``: a :class:`models.Plant` (possibly noisy), Jacobian by finite differences of
  observations (the paper's eq. 14-18);
- ``broyden``: the same plant, finite differences once, then secant updates
  (:mod:`methods.broyden`);
- ``nominal``: the plant is the "true" arm, the Jacobian is the analytic one of a nominal
  model (a slightly wrong URDF) at the current q.

Counting follows DESIGN.md: every g(q) evaluation is an observation (each of the
``repeats`` observations averaged into one is counted), every Jacobian computed or estimated
is a Jacobian update (its probe observations are counted as observations too).

Sign convention: the paper's J = df/dq with f = r_d - g(q), so J = -dg/dq.  Everything here
returns G = dg/dq and methods step with +G^+ f, which is the paper's -J^+ f (eq. 13).
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass, fields

import numpy as np
import pinocchio as pin

from models import Arm, Plant

from . import linalg
from .errors import InvalidParameter, InvalidProblem, UnsupportedTask

#: the stop threshold must be at least NOISE_FLOOR_K * sigma / sqrt(repeats) (2-norm or
#: inf-norm; times sqrt(3) for the 1-norm), see :meth:`PlantSystem.noise_floor`
NOISE_FLOOR_K = 2.0
#: observations are averaged when the first one is within tol + AVERAGE_BAND * sigma of the
#: target (see :meth:`PlantSystem.observe`)
AVERAGE_BAND = 2.0
_NORM_FACTOR = {"2": 1.0, "inf": 1.0, "1": math.sqrt(3.0)}


class InvalidObservation(InvalidProblem):
    """A plant returned an observation of the wrong shape or with non-finite entries.

    At the start this is a bad input (raised by ``Method.solve``); during a run it ends the
    run with status ``diverged`` and this message (nothing computed so far is lost)."""


class ToleranceBelowNoise(InvalidProblem):
    """The stop threshold is below what the plant's noise allows (the message says both)."""


@dataclass
class Counts:
    """The counts of DESIGN.md, kept by the system (observations, Jacobians) and the method."""

    joint_updates: int = 0
    jacobian_updates: int = 0
    observations: int = 0
    secant_updates: int = 0
    solver_calls: int = 0
    solver_iterations: int = 0
    restarts: int = 0  # attempts after the first inside one call (methods.solve, kernels)

    def copy(self) -> "Counts":
        return Counts(**vars(self))

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class System:
    """Base: ``observe(q)`` and ``jacobian(q, r)``, both counted in ``counts``."""

    kind = "base"

    def __init__(self, name: str, dof: int, lower: np.ndarray, upper: np.ndarray,
                 continuous: np.ndarray | None = None):
        self.name, self.dof = name, dof
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        #: True at a continuous joint (no wall at +-pi; see :attr:`models.Arm.continuous`)
        self.continuous = (np.zeros(self.lower.shape, bool) if continuous is None
                           else np.asarray(continuous, bool).copy())
        #: whether any joint is continuous (read at every joint update by the step helpers of
        #: :mod:`methods.base`, so computed once)
        self.any_continuous = bool(self.continuous.any())
        self.counts = Counts()
        #: what the last :meth:`jacobian` call did: "jacobian" (computed / estimated) or
        #: "secant" (a held estimate corrected, see BroydenSystem)
        self.last_jacobian = "jacobian"

    def reset_counts(self) -> None:
        self.counts = Counts()

    def check_problem(self, problem, task: str = "position") -> None:
        """Called by :meth:`methods.Method.solve` before a solve: refuse a problem this
        system cannot decide (default: accept every problem)."""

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

    def renew_jacobian(self, q: np.ndarray, r: np.ndarray | None = None) -> np.ndarray:
        """A fresh dg/dq at q, never a held estimate corrected: :meth:`jacobian` here (computed
        on the known system, finite differences on the unknown one); the Broyden system
        re-estimates by finite differences.  Counted as one Jacobian update."""
        return self.jacobian(q, r)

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
        denom = linalg.dot(dq, dq)
        if denom <= 0.0:
            return G
        return G + np.outer(dr - linalg.matvec(G, dq), dq) / denom


class KnownSystem(System):
    """The known system: g and dg/dq from the Pinocchio model of the arm."""

    kind = "known"

    def __init__(self, arm: Arm):
        super().__init__(arm.name, arm.dof, arm.lower, arm.upper, arm.continuous)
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


def _rotation_mean(Rs: list[np.ndarray]) -> np.ndarray:
    """R_1 exp(mean_i log(R_1^T R_i)): the average of rotations close to each other."""
    R1 = Rs[0]
    w = sum(pin.log3(linalg.matmul(R1.T, R)) for R in Rs[1:]) / len(Rs)
    return linalg.matmul(R1, pin.exp3(w))


class PlantSystem(System):
    """Base of the systems that observe a plant (unknown, broyden, nominal).

    What it adds to :class:`System`:

    - every observation is checked: a position of shape (3,), a rotation of shape (3, 3),
      finite; anything else raises :class:`InvalidObservation` naming the plant and q;
    - a noisy plant (``plant.noise = sigma`` [m]) refuses a stop threshold below its noise
      floor, ``tol < NOISE_FLOOR_K * c * sigma / sqrt(repeats)`` (c = 1 for the 2- and
      inf-norms, sqrt(3) for the 1-norm; the same for ``rot_tol`` against the orientation
      noise in the pose task).  With K = 2, at the exact solution an averaged observation
      passes the 2-norm test with probability P(chi_3 < 2) = 0.74, so the stop rule is
      decided in a few observations;
    - ``repeats = k``: an observation whose first reading is within
      ``tol + AVERAGE_BAND * c * sigma`` of the target (where the stop test and the last
      steps are decided by the noise) is the mean of k readings at the same q, each counted;
      its noise is sigma / sqrt(k).  Farther away one reading is used.  Outside a solve (no
      problem known) every observation is the mean of k readings.  Once the solve's
      ``time_limit`` has passed, an average stops at the readings taken so far (the method
      then ends with ``time_limit``: a huge k cannot hold a solve past its limit).
      Finite-difference probes are single readings.
    """

    def __init__(self, plant: Plant, repeats: int = 1):
        super().__init__(plant.name, plant.dof, plant.lower, plant.upper,
                         getattr(plant, "continuous", None))
        if not (isinstance(repeats, (int, np.integer)) and not isinstance(repeats, bool)
                and repeats >= 1):
            raise InvalidParameter(f"repeats must be an integer >= 1, got {repeats!r}")
        self.plant, self.repeats = plant, int(repeats)
        self.noise = float(getattr(plant, "noise", 0.0))
        self.rot_noise = float(getattr(plant, "rot_noise", self.noise))
        self._problem = None   # the problem of the current solve (check_problem)
        self._deadline: float | None = None   # perf_counter() at its time limit
        self._pose: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # last (q, p, R)

    # ------------------------------------------------------------------ noise and stop rule
    def noise_floor(self, norm: str = "2", rotation: bool = False) -> float:
        """NOISE_FLOOR_K * c * sigma / sqrt(repeats): the smallest stop threshold accepted."""
        sigma = self.rot_noise if rotation else self.noise
        return NOISE_FLOOR_K * _NORM_FACTOR.get(norm, 1.0) * sigma / math.sqrt(self.repeats)

    def check_problem(self, problem, task: str = "position") -> None:
        """Refuse a tolerance below the noise floor; remember the problem for averaging."""
        floor = self.noise_floor(problem.norm)
        if problem.tol < floor:
            raise ToleranceBelowNoise(
                f"stop threshold tol = {problem.tol:.3g} m is below the noise floor of the "
                f"{self.kind} system on {self.name!r}: {NOISE_FLOOR_K:g} * sigma / sqrt(repeats) "
                f"= {floor:.3g} m (sigma = {self.noise:.3g} m, repeats = {self.repeats}, "
                f"{problem.norm}-norm); raise tol or repeats (repeats >= "
                f"{math.ceil((self.noise_floor(problem.norm) * math.sqrt(self.repeats) / problem.tol) ** 2)})"
            )
        if task == "pose":
            rfloor = self.noise_floor("2", rotation=True)
            if problem.rot_tol < rfloor:
                raise ToleranceBelowNoise(
                    f"orientation threshold rot_tol = {problem.rot_tol:.3g} rad is below the "
                    f"noise floor {rfloor:.3g} rad of the {self.kind} system on {self.name!r} "
                    f"(orientation noise {self.rot_noise:.3g} rad, repeats = {self.repeats})"
                )
        self._problem = problem
        limit = getattr(problem, "time_limit", None)
        self._deadline = None if limit is None else time.perf_counter() + limit

    def _out_of_time(self) -> bool:
        """The current solve's time limit has passed (no limit, or no solve: never)."""
        return self._deadline is not None and time.perf_counter() >= self._deadline

    def reset_counts(self) -> None:
        super().reset_counts()
        self._pose = None

    def _near_target(self, p: np.ndarray, R: np.ndarray | None = None) -> bool:
        pr = self._problem
        if pr is None:
            return True
        c = _NORM_FACTOR.get(pr.norm, 1.0)
        if pr.error_norm(pr.target - p) >= pr.tol + AVERAGE_BAND * c * self.noise:
            return False
        if R is None or pr.target_rotation is None:
            return True
        w = linalg.norm(pin.log3(linalg.matmul(pr.target_rotation, R.T)))
        return w < pr.rot_tol + AVERAGE_BAND * self.rot_noise

    # ------------------------------------------------------------------ observations
    def _bad(self, q: np.ndarray, what: str) -> InvalidObservation:
        return InvalidObservation(f"plant {self.name!r} returned {what} at q = {np.asarray(q).tolist()}")

    def _reading(self, q: np.ndarray) -> np.ndarray:
        """One counted, checked position reading of the plant."""
        self.counts.observations += 1
        raw = self.plant.observe(q)
        try:
            r = np.asarray(raw, dtype=float)
        except (TypeError, ValueError):
            raise self._bad(q, f"{type(raw).__name__} {raw!r}, not a 3-vector of floats") from None
        if r.shape != (3,):
            raise self._bad(q, f"an observation of shape {r.shape}; expected (3,) "
                               "(the end-point position [m])")
        if not math.isfinite(r[0] + r[1] + r[2]):
            raise self._bad(q, f"a non-finite observation {r.tolist()}")
        return r

    def _pose_reading(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One counted, checked pose reading (position [m], rotation matrix)."""
        self.counts.observations += 1
        if not hasattr(self.plant, "observe_pose"):
            raise UnsupportedTask(f"plant {self.name!r} observes the end position only, not a pose")
        raw = self.plant.observe_pose(q)
        try:
            p, R = (np.asarray(x, dtype=float) for x in raw)
        except (TypeError, ValueError):
            raise self._bad(q, f"{raw!r}, not a pair (position (3,), rotation (3, 3))") from None
        if p.shape != (3,) or R.shape != (3, 3):
            raise self._bad(q, f"a pose of shapes {p.shape}, {R.shape}; expected (3,), (3, 3)")
        if not (np.isfinite(p).all() and np.isfinite(R).all()):
            raise self._bad(q, "a pose with non-finite entries")
        return p, R

    def observe(self, q: np.ndarray) -> np.ndarray:
        """End point g(q) [m] as observed: one reading, or the mean of ``repeats`` readings
        near the target (see the class docstring); every reading is counted."""
        r = self._reading(q)
        if self.repeats > 1 and self._near_target(r):
            total, m = r.copy(), 1
            while m < self.repeats and not self._out_of_time():   # the time limit holds here too
                total += self._reading(q)
                m += 1
            r = total / m
        return r

    def observe_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-frame position [m] and rotation as observed (averaged as :meth:`observe`)."""
        p, R = self._pose_reading(q)
        if self.repeats > 1 and self._near_target(p, R):
            reads = [(p, R)]
            while len(reads) < self.repeats and not self._out_of_time():
                reads.append(self._pose_reading(q))
            p = sum(x[0] for x in reads) / len(reads)
            R = _rotation_mean([x[1] for x in reads])
        self._pose = (np.array(q, float), p, R)
        return p, R

    def _pose_at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pose at q: the last observed one if it was observed at this q, else observed."""
        if self._pose is not None and np.array_equal(self._pose[0], q):
            return self._pose[1], self._pose[2]
        return self.observe_pose(q)


class UnknownSystem(PlantSystem):
    """The unknown system: only observations; Jacobian by the paper's eq. 14-18.

    Column i of dg/dq is (g(q + d e_i) - g(q)) / d (eq. 17 without its sign, see module
    docstring), one extra observation per joint (eq. 15-16); ``probe`` is d [rad].
    ``scheme="central"`` uses (g(q + d e_i) - g(q - d e_i)) / 2d, two observations per joint.

    Pose task: the 6 x n Jacobian by the same differences of the observed pose, the angular
    rows from log(R(q + d e_i) R(q)^T) / d (world frame; central: log(R_+ R_-^T) / 2d);
    the pose at q is the one the method has just observed there (no extra observation).

    Under noise sigma a forward difference has a column error of at most M d / 2 + 2 sigma / d
    per component (M: a bound on |d^2 g / dq_i^2|), smallest at d = 2 sqrt(sigma / M); a
    central one M d^2 / 6 + sigma / d, smallest at d = (3 sigma / M)^(1/3).
    """

    kind = "unknown"

    def __init__(self, plant: Plant, probe: float = 1e-6, scheme: str = "forward",
                 repeats: int = 1):
        super().__init__(plant, repeats)
        if not (isinstance(probe, numbers.Real) and not isinstance(probe, bool)
                and math.isfinite(probe) and probe != 0.0):
            raise InvalidParameter(f"probe displacement must be a non-zero number, got {probe!r}")
        if scheme not in ("forward", "central"):
            raise InvalidParameter(f"scheme must be 'forward' or 'central', got {scheme!r}")
        self.probe, self.scheme = float(probe), scheme

    def _jacobian(self, q: np.ndarray, r: np.ndarray | None) -> np.ndarray:
        d = self.probe
        G = np.empty((3, self.dof))
        if self.scheme == "forward" and r is None:
            r = self.observe(q)
        for i in range(self.dof):
            dq = np.zeros(self.dof)
            dq[i] = d
            if self.scheme == "forward":
                G[:, i] = (self._reading(q + dq) - r) / d
            else:
                G[:, i] = (self._reading(q + dq) - self._reading(q - dq)) / (2 * d)
        return G

    def _pose_jacobian(self, q: np.ndarray) -> np.ndarray:
        d = self.probe
        G = np.empty((6, self.dof))
        if self.scheme == "forward":
            p, R = self._pose_at(q)
        for i in range(self.dof):
            dq = np.zeros(self.dof)
            dq[i] = d
            pp, Rp = self._pose_reading(q + dq)
            if self.scheme == "forward":
                G[:3, i] = (pp - p) / d
                G[3:, i] = pin.log3(linalg.matmul(Rp, R.T)) / d
            else:
                pm, Rm = self._pose_reading(q - dq)
                G[:3, i] = (pp - pm) / (2 * d)
                G[3:, i] = pin.log3(linalg.matmul(Rp, Rm.T)) / (2 * d)
        return G


class NominalSystem(PlantSystem):
    """Observations from the plant (the "true" arm), Jacobians from a nominal model.

    dg/dq (and the 6 x n pose Jacobian) is the analytic Jacobian of ``model`` (a
    :class:`models.Arm`, e.g. the URDF the plant was built from before calibration) at the
    current q: one Jacobian update, no observation.  The model must have the plant's joints
    in the plant's order.
    """

    kind = "nominal"

    def __init__(self, plant: Plant, model: Arm, repeats: int = 1):
        super().__init__(plant, repeats)
        if not isinstance(model, Arm):
            raise InvalidParameter(f"nominal system: model must be a models.Arm, got {type(model).__name__}")
        plant_joints = list(getattr(plant, "joint_names", []))
        if list(model.joint_names) != plant_joints or model.dof != plant.dof:
            raise InvalidParameter(
                f"nominal model {model.name!r} has joints {list(model.joint_names)}, the plant "
                f"{plant.name!r} has {plant_joints}: they must be the same joints in the same order"
            )
        self.model = model

    def _jacobian(self, q: np.ndarray, r: np.ndarray | None) -> np.ndarray:
        return self.model.jacobian(q, check=False)

    def _pose_jacobian(self, q: np.ndarray) -> np.ndarray:
        return self.model.frame_jacobian(q, check=False)
