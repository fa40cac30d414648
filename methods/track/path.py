"""A path to follow: desired end positions (and rotations) over time, and seeded generators.

A :class:`Path` holds samples ``times`` (strictly increasing [s]), ``positions`` (k x 3 [m])
and optionally ``rotations`` (k x 3 x 3, world frame); between samples it interpolates
linearly in position and along the geodesic in rotation,

    x(t) = x_i + u (x_{i+1} - x_i),   R(t) = R_i exp(u log(R_i^T R_{i+1})),
    u = (t - t_i) / (t_{i+1} - t_i).

A generated path also keeps its closed form (``exact``), so a tracker sampling it at any dt
reads the curve itself, not the interpolation.

Generators (:func:`line`, :func:`circle`, :func:`figure_eight`, :func:`pose_path`) are seeded
and scaled to the arm's reach: a configuration q_c is drawn in the middle half of the joint
ranges (``numpy.random.default_rng(seed)``), the path starts at the end point g(q_c) (so
``Path.q0 = q_c`` starts the arm on the path, at rest) and its size is ``scale`` times the
arm's reach.  Every generator moves along its curve by the quintic time law

    s(t) = 10 u^3 - 15 u^4 + 6 u^5,  u = t / T,

(s' and s'' are 0 at both ends: the arm starts and stops at rest), with T the shortest duration
whose peak speed is ``speed`` [m/s] (and, for a turn, peak angular speed ``rot_speed``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pinocchio as pin

from models import Arm

from .. import linalg
from .errors import InvalidPath

#: peak of s'(u) for the quintic time law
PEAK = 1.875


def _as_path_array(name: str, a: object, shape_tail: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidPath(f"path {name}: not an array of numbers ({exc})") from None
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        want = "(k," + "".join(f" {d}," for d in shape_tail).rstrip(",") + ")"
        raise InvalidPath(f"path {name} has shape {arr.shape}; expected {want}")
    bad = ~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1)
    if bad.any():
        raise InvalidPath(f"path {name} has non-finite entries at sample {int(np.argmax(bad))}")
    return arr


@dataclass(frozen=True)
class Path:
    """Desired end positions [m] (and rotations) at ``times`` [s]; see the module docstring.

    ``q0``: a configuration at which the arm's end frame is at the path's start (generators
    set it; None otherwise).  ``exact``: the closed form t -> (x(t), R(t) or None).
    """

    times: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray | None = None
    name: str = "path"
    q0: np.ndarray | None = None
    exact: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray | None]] | None = field(
        default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = _as_path_array("times", self.times, ())
        if t.shape[0] < 2:
            raise InvalidPath(f"path {self.name!r}: times has {t.shape[0]} sample(s); at least 2 needed")
        dt = np.diff(t)
        if not (dt > 0).all():
            i = int(np.argmax(~(dt > 0)))
            raise InvalidPath(f"path {self.name!r}: times must be strictly increasing; times[{i + 1}] = "
                              f"{t[i + 1]!r} <= times[{i}] = {t[i]!r}")
        p = _as_path_array("positions", self.positions, (3,))
        if p.shape[0] != t.shape[0]:
            raise InvalidPath(f"path {self.name!r}: {p.shape[0]} positions for {t.shape[0]} times")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", p)
        if self.rotations is not None:
            R = _as_path_array("rotations", self.rotations, (3, 3))
            if R.shape[0] != t.shape[0]:
                raise InvalidPath(f"path {self.name!r}: {R.shape[0]} rotations for {t.shape[0]} times")
            ortho = np.abs(np.einsum("kij,kil->kjl", R, R) - np.eye(3)).max(axis=(1, 2))
            det = np.linalg.det(R)
            bad = (ortho > 1e-6) | (np.abs(det - 1.0) > 1e-6)
            if bad.any():
                i = int(np.argmax(bad))
                raise InvalidPath(f"path {self.name!r}: rotations[{i}] is not a rotation matrix "
                                  f"(|R^T R - I| = {ortho[i]:.3g}, det = {det[i]:.6g})")
            object.__setattr__(self, "rotations", R)
        if self.q0 is not None:
            object.__setattr__(self, "q0", np.asarray(self.q0, float).copy())

    @classmethod
    def from_arrays(cls, times: object, positions: object, rotations: object | None = None,
                    name: str = "path") -> "Path":
        """A path from ``(times, positions)`` or ``(times, positions, rotations)`` arrays."""
        return cls(np.asarray(times, float) if not isinstance(times, np.ndarray) else times,
                   positions, rotations, name)

    @property
    def pose(self) -> bool:
        """Whether the path prescribes rotations (the pose task)."""
        return self.rotations is not None

    @property
    def start(self) -> float:
        return float(self.times[0])

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Desired positions (k x 3) and rotations (k x 3 x 3, or None) at times ``t``
        (clamped to the path's time span)."""
        t = np.clip(np.asarray(t, float), self.times[0], self.times[-1])
        if self.exact is not None:
            return self.exact(t)
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.times.shape[0] - 2)
        u = (t - self.times[i]) / (self.times[i + 1] - self.times[i])
        p = self.positions[i] + u[:, None] * (self.positions[i + 1] - self.positions[i])
        if self.rotations is None:
            return p, None
        R = np.empty((t.shape[0], 3, 3))
        for k in range(t.shape[0]):
            Ri = self.rotations[i[k]]
            w = pin.log3(linalg.matmul(Ri.T, self.rotations[i[k] + 1]))
            R[k] = linalg.matmul(Ri, pin.exp3(u[k] * w))
        return p, R


# --------------------------------------------------------------------------- generators
def quintic(u: np.ndarray) -> np.ndarray:
    """s(u) = 10 u^3 - 15 u^4 + 6 u^5 on [0, 1] (clamped outside)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


#: configurations drawn per generated path; the best conditioned is kept
DRAWS = 8


def _catalog_arm(arm: Arm | str) -> Arm:
    """``arm``, or the catalog arm of that name (as :func:`methods.solve` takes it)."""
    from ..solve import _arm
    return _arm(arm)


def _center(arm: Arm, rng: np.random.Generator) -> np.ndarray:
    """Of DRAWS configurations in the middle half of the joint ranges, the one whose 6 x n
    frame Jacobian (rows scaled by the reach: both in metres) has the largest smallest
    singular value (away from singularities)."""
    lo, hi = np.clip(arm.lower, -np.pi, np.pi), np.clip(arm.upper, -np.pi, np.pi)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    best, score = None, -1.0
    for _ in range(DRAWS):
        q = mid + 0.5 * half * rng.uniform(-1.0, 1.0, arm.dof)
        J = arm.frame_jacobian(q).copy()
        J[3:] *= arm.reach
        sv = np.linalg.svd(J if arm.dof >= 6 else J[:3], compute_uv=False)
        if sv[-1] > score:
            best, score = q, float(sv[-1])
    return best


def _frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Two orthonormal unit vectors (a random plane)."""
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    b = rng.normal(size=3)
    b -= a * (a @ b)
    return a, b / np.linalg.norm(b)


def _setup(arm: Arm | str, seed: int, scale: float) -> tuple[Arm, np.ndarray, np.ndarray, np.ndarray, float]:
    """What every generator draws, in this order from ``default_rng(seed)``: the arm, the
    centre configuration q_c, a random plane (a, b) and the size ``scale`` x reach [m]."""
    arm = _catalog_arm(arm)
    rng = np.random.default_rng(seed)
    q_c = _center(arm, rng)
    a, b = _frame(rng)
    return arm, q_c, a, b, scale * arm.reach


def _make(name: str, arm: Arm, q_c: np.ndarray, speed: float, samples_dt: float,
          curve: Callable[[np.ndarray], np.ndarray],
          rotation: Callable[[np.ndarray], np.ndarray] | None = None, angle: float = 0.0,
          rot_speed: float = 0.5) -> Path:
    """The path x(t) = g(q_c) + curve(s(t / T)) (curve(0) = 0), R(t) = rotation(s) R(q_c), T
    the shortest duration whose peak speed is at most ``speed`` [m/s] (and peak angular
    speed at most ``rot_speed`` [rad/s] for a turn by ``angle`` [rad])."""
    for what, v in (("speed", speed), ("rot_speed", rot_speed), ("samples_dt", samples_dt)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InvalidPath(f"path {name!r}: {what} must be a finite number > 0, got {v!r}")
    u = np.linspace(0.0, 1.0, 4001)
    c = curve(quintic(u))
    peak = float(np.max(np.linalg.norm(np.diff(c, axis=0), axis=1)) / (u[1] - u[0]))
    T = max(peak / speed, PEAK * abs(angle) / rot_speed, 10 * samples_dt)
    T0 = arm.placement(q_c)
    p0, R0 = T0.translation.copy(), T0.rotation.copy()

    def exact(t: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        s = quintic(np.asarray(t, float) / T)
        p = p0 + curve(s)
        if rotation is None:
            return p, None
        return p, np.einsum("kij,jl->kil", rotation(s), R0)

    times = np.arange(0.0, T + 0.5 * samples_dt, samples_dt)
    times[-1] = T
    p, R = exact(times)
    return Path(times, p, R, name=name, q0=q_c, exact=exact)


def line(arm: Arm | str, seed: int = 0, scale: float = 0.15, speed: float = 0.25,
         samples_dt: float = 1e-3) -> Path:
    """A straight segment of length ``scale`` x reach from g(q_c), out and back:
    x = g(q_c) + L (1 - cos(2 pi s)) / 2 a (at rest at both ends and where it turns)."""
    arm, q_c, a, _, L = _setup(arm, seed, scale)
    return _make("line", arm, q_c, speed, samples_dt,
                 lambda s: (0.5 * L * (1.0 - np.cos(2 * np.pi * s)))[:, None] * a)


def circle(arm: Arm | str, seed: int = 0, scale: float = 0.08, speed: float = 0.25,
           samples_dt: float = 1e-3) -> Path:
    """One turn of a circle of radius ``scale`` x reach through g(q_c), in a seeded plane."""
    arm, q_c, a, b, r = _setup(arm, seed, scale)

    def curve(s: np.ndarray) -> np.ndarray:
        th = 2 * np.pi * s
        return r * ((np.cos(th) - 1.0)[:, None] * a + np.sin(th)[:, None] * b)

    return _make("circle", arm, q_c, speed, samples_dt, curve)


def figure_eight(arm: Arm | str, seed: int = 0, scale: float = 0.08, speed: float = 0.25,
                 samples_dt: float = 1e-3) -> Path:
    """A figure-eight through g(q_c): r (sin th a + sin(2 th) / 2 b), th = 2 pi s."""
    arm, q_c, a, b, r = _setup(arm, seed, scale)

    def curve(s: np.ndarray) -> np.ndarray:
        th = 2 * np.pi * s
        return r * (np.sin(th)[:, None] * a + (0.5 * np.sin(2 * th))[:, None] * b)

    return _make("figure-eight", arm, q_c, speed, samples_dt, curve)


def pose_path(arm: Arm | str, seed: int = 0, scale: float = 0.1, angle: float = 0.4,
              speed: float = 0.15, rot_speed: float = 0.3, samples_dt: float = 1e-3) -> Path:
    """A straight segment of ``scale`` x reach while the end frame turns by ``angle`` [rad]
    about a seeded world axis: R(t) = exp(s(t) angle [a]x) R(q_c)."""
    arm, q_c, a, b, L = _setup(arm, seed, scale)

    def rotation(s: np.ndarray) -> np.ndarray:
        return np.stack([pin.exp3(angle * si * b) for si in s])

    return _make("pose", arm, q_c, speed, samples_dt, lambda s: (L * s)[:, None] * a, rotation,
                 angle, rot_speed)


#: the generators by name
GENERATORS: dict[str, Callable[..., Path]] = {
    "line": line, "circle": circle, "figure-eight": figure_eight, "pose": pose_path,
}


def joint_path(arm: Arm | str, q_of_t: Callable[[np.ndarray], np.ndarray], duration: float,
               pose: bool = False, samples_dt: float = 1e-3, name: str = "joint-path") -> Path:
    """The path g(q(t)) of a joint trajectory ``q_of_t`` (k times -> k x n): one the arm can
    follow exactly (when q(t) is within its limits)."""
    arm = _catalog_arm(arm)
    def exact(t: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        Q = q_of_t(np.atleast_1d(t))
        Ts = [arm.placement(q) for q in Q]
        p = np.array([T.translation for T in Ts])
        return p, (np.array([T.rotation for T in Ts]) if pose else None)

    times = np.arange(0.0, duration + 0.5 * samples_dt, samples_dt)
    times[-1] = duration
    p, R = exact(times)
    return Path(times, p, R, name=name, q0=q_of_t(np.array([0.0]))[0], exact=exact)
