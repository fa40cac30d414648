"""Per-tick formulations, registered by name: how one tick turns the desired motion into a
joint step s within the box lo <= s <= hi (:func:`methods.track.limits.step_box`).

Every formulation sees, at tick k, the observed end position p (and rotation R) at q_k, the
tick's desired displacement dx (3, or 6 for a pose: position; rotation vector, world frame)

    dx = (x_{k+1} - x_k) + gain (x_k - p)      (feed-forward plus feedback; at gain 1 this is
                                                x_{k+1} - p: the whole error asked for),

and a Jacobian source ``run.jacobian(q)`` (counted by the system).  G = dg/dq.

``pinv``      s = c + alpha (G^+ dx - c): the pseudo-inverse step G^T (G G^T)^-1 dx scaled
              toward c = clip(0, lo, hi) (the feasible step nearest rest) by the largest
              alpha in [0, 1] that keeps it in the box: the velocity scaling of the
              classical controllers, direction kept.
``dls``       s = clip(G^T (G G^T + lam I)^-1 dx, lo, hi): damped least squares, clipped.
``qp``        min ||G v - dx / dt||^2 + lam ||v||^2 s.t. lo / dt <= v <= hi / dt, s = v dt:
              a QP with the velocity, acceleration and position bounds (OSQP, set up once,
              warm-started from the previous tick, as pink does).
``corridor``  the paper's corridor in the loop: the Jacobian is held across ticks and
              corrected by a rank-one secant update from each tick's observed motion; it is
              renewed only when the observed p leaves the corridor: farther than ``corridor``
              [m] from the desired x_k, or from the prediction p_{k-1} + G s_{k-1}.
              Clamp-and-re-solve DLS step.
``lookahead`` the QP with a weighted least norm driven by the path ahead (its docstring).
``mpc``       a receding-horizon plan of the next ticks, its first step applied
              (:mod:`methods.track.mpc`).
``kernel``    the compiled tick (:mod:`methods.track._jit`): ``iters`` clamp-and-re-solve DLS
              steps per tick made exact (a held joint whose KKT multiplier has the wrong
              sign released again: the minimiser of ||G ds - e||^2 + lam ||ds||^2 within
              the box) from the model's forward kinematics and Jacobian (a corrector
              after the first), or one from the observation and the Jacobian estimate in a
              closed loop on a plant (there the greedy clamp alone).  The default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Callable

import numpy as np
import pinocchio as pin

from .. import linalg
from ..base import StepFailed
from ..corridor_line import clamped_step
from ..errors import UnknownParameter
from ..registry import parse_spec
from ..result import Status
from ..errors import InvalidParameter
from .errors import UnknownFormulation

FORMULATIONS: dict[str, type] = {}


def register_formulation(name: str) -> Callable[[type], type]:
    def deco(cls: type) -> type:
        if name in FORMULATIONS:
            raise ValueError(f"a tracking formulation named {name!r} is already registered")
        cls.name = name
        FORMULATIONS[name] = cls
        return cls
    return deco


def formulations() -> list[str]:
    """The registered formulation names."""
    return list(FORMULATIONS)


def _positive(name: str, value: Any, at_most: float | None = None) -> None:
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
          and value > 0)
    if not ok or (at_most is not None and value > at_most):
        rng = f"in (0, {at_most:g}]" if at_most is not None else "> 0"
        raise InvalidParameter(f"parameter {name} must be a finite number {rng}, got {value!r}")


def _factors(obj: Any, *names: str) -> None:
    """Each named parameter a finite number >= 1 (a factor that grows or decays a weight)."""
    for name in names:
        v = getattr(obj, name)
        number = isinstance(v, (int, float)) and not isinstance(v, bool)
        if not (number and math.isfinite(v) and v >= 1.0):
            raise InvalidParameter(f"parameter {name} must be a finite number >= 1, got {v!r}")


def _nonneg(name: str, value: Any) -> None:
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
          and value >= 0)
    if not ok:
        raise InvalidParameter(f"parameter {name} must be a finite number >= 0, got {value!r}")


def make(spec: "str | Formulation | None", **params: Any) -> "Formulation":
    """A formulation from a name, a spec ``name:param=value`` or an instance (None: kernel)."""
    if spec is None:
        spec = "kernel"
    if isinstance(spec, Formulation):
        return spec
    if not isinstance(spec, str):
        raise UnknownFormulation(f"method must be a formulation name or instance, got {spec!r}")
    name, kw = parse_spec(spec)
    kw.update(params)
    if name not in FORMULATIONS:
        raise UnknownFormulation(f"unknown tracking method {name!r}; registered: {', '.join(FORMULATIONS)}")
    cls = FORMULATIONS[name]
    valid = [f.name for f in fields(cls)]
    bad = sorted(set(kw) - set(valid))
    if bad:
        raise UnknownParameter(name, bad, valid)
    return cls(**kw)


@dataclass
class Formulation:
    """Base: ``gain`` in (0, 1] is the feedback gain of dx (see the module docstring)."""

    gain: float = 1.0
    name = "base"
    compiled = False

    def __post_init__(self) -> None:
        _positive("gain", self.gain, at_most=1.0)

    def params(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def start(self, run: Any) -> None:
        """Called once before the first tick."""

    def step(self, run: Any, q: np.ndarray, p: np.ndarray, dx: np.ndarray, lo: np.ndarray,
             hi: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


def _pinv(G: np.ndarray, dx: np.ndarray, lam: float) -> np.ndarray:
    g = G.ravel()
    floor = 1e-12 * max(linalg.dot(g, g), 1.0)
    s, info, _, _, _ = linalg.spd_step(G, dx, max(lam, floor))
    if info:
        raise StepFailed(Status.SINGULAR, "G G^T + lam I is not positive definite")
    return s


@register_formulation("pinv")
@dataclass
class Pinv(Formulation):
    """Pseudo-inverse step with feed-forward and velocity scaling (direction kept)."""

    def step(self, run, q, p, dx, lo, hi):
        G = run.jacobian(q, p)
        s = _pinv(G, dx, 0.0)
        c = np.clip(0.0, lo, hi)
        d = s - c
        alpha = 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(d > 0, (hi - c) / d, np.inf)
            dn = np.where(d < 0, (lo - c) / d, np.inf)
        alpha = float(min(1.0, np.min(up), np.min(dn)))
        return np.clip(c + max(alpha, 0.0) * d, lo, hi)


@register_formulation("dls")
@dataclass
class Dls(Formulation):
    """Damped least squares, clipped to the box; lam [m^2] the damping."""

    lam: float = 1e-4

    def __post_init__(self) -> None:
        super().__post_init__()
        _nonneg("lam", self.lam)

    def step(self, run, q, p, dx, lo, hi):
        return np.clip(_pinv(run.jacobian(q, p), dx, self.lam), lo, hi)


@register_formulation("qp")
@dataclass
class Qp(Formulation):
    """QP in the joint velocity v with the box of the velocity, acceleration and position
    bounds (OSQP, warm-started); lam [m^2] the regularisation of ||v||^2."""

    lam: float = 1e-8
    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    solver_max_iter: int = 10000

    def __post_init__(self) -> None:
        super().__post_init__()
        _nonneg("lam", self.lam)
        _positive("eps_abs", self.eps_abs)
        _positive("eps_rel", self.eps_rel)

    def start(self, run):
        from ..qp_osqp import OsqpQP

        n = run.n
        self._qp = OsqpQP(n, np.eye(n, dtype=bool), run.system.counts, eps_abs=self.eps_abs,
                          eps_rel=self.eps_rel, polish=False, max_iter=int(self.solver_max_iter))
        self._I = np.eye(n)

    def step(self, run, q, p, dx, lo, hi):
        G = run.jacobian(q, p)
        return self._solve(run, G, dx, lo, hi, self.lam * self._I)

    def _solve(self, run, G, dx, lo, hi, reg):
        """min ||G v - dx / dt||^2 + v^T reg v over the box [lo, hi] / dt; the joint step v dt."""
        dt = run.dt
        P = 2.0 * (linalg.gram_t(G) + reg)
        c = -2.0 * linalg.rmatvec(G, dx / dt)
        v = self._qp.solve(P, c, self._I, lo / dt, hi / dt)
        return np.clip(v * dt, lo, hi)


@register_formulation("lookahead")
@dataclass
class Lookahead(Qp):
    """The QP with a weighted least norm whose weights look ahead along the known path:
    min ||G v - dx / dt||^2 + mu v^T W v within the box (W = diag(w), mu [m^2] small: W
    chooses the motion in the null space, never against the task).  Every tick the joint
    velocities the path will ask for in the next ``horizon`` ticks (every ``every``-th) are
    predicted by the weighted least-norm inverse at the present Jacobian,

        v_j = W^-1 G^T (G W^-1 G^T)^-1 (x_{k+j+1} - x_{k+j}) / dt,

    and a joint whose predicted peak |v_ij| exceeds ``rho`` v_max,i has its weight multiplied by
    ``grow`` (up to ``w_max``), the others divided by ``decay`` (down to 1): the motion moves to
    the other joints ahead of time, at the rate the acceleration bound allows, instead of
    when the joint saturates.  (Weighted least norm, Chan & Dubey; here for the velocity
    limits and driven by the path ahead.)"""

    mu: float = 1e-8
    horizon: int = 300
    every: int = 10
    rho: float = 0.6
    grow: float = 1.05
    decay: float = 1.001
    w_max: float = 1e4

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive("mu", self.mu)
        _positive("rho", self.rho)
        _positive("w_max", self.w_max)
        _factors(self, "grow", "decay")
        for name in ("horizon", "every"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise InvalidParameter(f"parameter {name} must be an integer >= 1, got {v!r}")

    def start(self, run):
        super().start(run)
        self._w = np.ones(run.n)

    def _demand(self, run, G: np.ndarray) -> np.ndarray:
        """Peak predicted |v_i| / v_max,i over the horizon (module docstring)."""
        tg = run.targets
        ks = np.arange(run.k + 1, min(run.k + 1 + self.horizon, tg.shape[0]), self.every)
        if ks.size == 0:
            return np.zeros(run.n)
        d = tg[ks, 3:6] - tg[ks, 0:3]
        if G.shape[0] == 6:
            w = [pin.log3(linalg.matmul(r[15:24].reshape(3, 3), r[6:15].reshape(3, 3).T)) for r in tg[ks]]
            d = np.hstack([d, np.array(w)])
        Gw = G / self._w
        M = linalg.matmul(Gw, G.T)
        v = Gw.T @ np.linalg.solve(M + 1e-12 * np.trace(M) * np.eye(M.shape[0]), d.T) / run.dt
        vm = np.where(np.isfinite(run.v_max), run.v_max, np.inf)
        return np.max(np.abs(v), axis=1) / vm

    def step(self, run, q, p, dx, lo, hi):
        G = run.jacobian(q, p)
        r = self._demand(run, G)
        up = r > self.rho
        self._w = np.where(up, np.minimum(self._w * self.grow, self.w_max),
                           np.maximum(self._w / self.decay, 1.0))
        return self._solve(run, G, dx, lo, hi, self.mu * np.diag(self._w))


@register_formulation("corridor")
@dataclass
class Corridor(Formulation):
    """Held Jacobian with secant updates, renewed when the observed motion leaves the
    corridor [m]; clamp-and-re-solve DLS step (lam [m^2])."""

    corridor: float = 1e-4
    lam: float = 1e-8

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive("corridor", self.corridor)
        _nonneg("lam", self.lam)

    def start(self, run):
        self._G = None
        self._pred = None
        self._last = None

    def step(self, run, q, p, dx, lo, hi):
        off_path = linalg.norm(run.x_k - p) > self.corridor
        if self._G is None or off_path or linalg.norm(p - self._pred) > self.corridor:
            self._G = np.array(run.jacobian(q, p), float)
        else:   # the observed motion corrects the held Jacobian (no observation)
            q_prev, p_prev, s_prev = self._last
            self._G[:3] = run.system.secant_update(self._G[:3], s_prev, p - p_prev)
        s, _ = clamped_step(self._G, dx, self.lam, lo, hi)
        self._pred = p + linalg.matvec(self._G[:3], s)
        self._last = (q, p, s)
        return s


@register_formulation("kernel")
@dataclass
class Kernel(Formulation):
    """The compiled tick: ``iters`` damped least-squares steps (lam [m^2]) per tick on the
    model, each the exact minimiser of ||G ds - e||^2 + lam ||ds||^2 within the box
    (:func:`methods.track._jit.box_lsq`); in a closed loop on a plant the greedy clamp alone
    (the joints that leave the box held, none released) unless ``exact_on_plant``: from an
    estimated Jacobian and noisy readings the exact minimiser fits the noise through the null
    space (panda circle, Broyden, sigma = 0.5 mm, seed 2: 3.6 mm RMS against 0.53 mm).
    ``rot_weight`` [m/rad] weighs the rotation rows of a pose.  With ``lookahead`` > 0
    [ticks] the steps are weighted least norm, ||G ds - e||^2 + lam ds^T W ds, the weights
    moved ahead of time from the velocities the path asks for in the next ``lookahead``
    ticks (every ``every``-th; rho, grow, decay, w_max as :class:`Lookahead`'s), that demand
    predicted every ``predict_every``-th tick (the joints marked to grow or decay kept in
    between; the weights move every tick); 0 (the default): the plain minimum norm.  (With
    the exact step the default follows the kinova circle to 0.0131 mm within the limits,
    pink 0.0134 mm beyond them; the greedy clamp it replaces deviated by 22.8 mm.  The
    look-ahead weights do not help the exact step, 0.41 mm there; the ``lookahead`` QP gives
    0.70 mm solved to OSQP's eps 1e-10, its 0.0009 mm only at eps 1e-7.)"""

    lam: float = 1e-6
    iters: int = 2
    rot_weight: float = 1.0
    lookahead: int = 0
    every: int = 10
    rho: float = 0.6
    grow: float = 1.05
    decay: float = 1.001
    w_max: float = 1e4
    predict_every: int = 1
    exact_on_plant: bool = False
    compiled = True

    def __post_init__(self) -> None:
        super().__post_init__()
        _nonneg("lam", self.lam)
        _positive("rot_weight", self.rot_weight)
        _positive("rho", self.rho)
        _positive("w_max", self.w_max)
        _factors(self, "grow", "decay")
        for name, least in (("lookahead", 0), ("every", 1), ("predict_every", 1)):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= least):
                raise InvalidParameter(f"parameter {name} must be an integer >= {least}, got {v!r}")
        if not isinstance(self.exact_on_plant, bool):
            raise InvalidParameter(f"parameter exact_on_plant must be true or false, "
                                   f"got {self.exact_on_plant!r}")
        if not (isinstance(self.iters, int) and not isinstance(self.iters, bool) and 1 <= self.iters <= 20):
            raise InvalidParameter(f"parameter iters must be an integer in [1, 20], got {self.iters!r}")


__all__ = ["FORMULATIONS", "Formulation", "make", "formulations", "register_formulation", "StepFailed"]
