"""``track(arm, path, dt=...)``: follow a path tick by tick within joint limits.

Every tick k (t_k = t_0 + k dt, k = 0 .. K-1, K = floor(duration / dt)) the end frame is
observed at q_k (one counted observation), a Jacobian is taken from the system (known:
the model's; nominal: the nominal model's; unknown: an online estimate, :mod:`.estimate`;
broyden: the system's own secant estimate), the formulation (:mod:`.formulations`) makes a
step s_k within the box of the velocity, acceleration and position limits
(:mod:`.limits`) and q_{k+1} = q_k + s_k.  The compiled ``kernel`` on the known system runs
the whole tick compiled (its forward kinematics are the model's observations, counted).

The errors of the result are measured on ``arm`` (for a plant: the true arm the plant was
built from) at every q_k, outside the loop and never counted as observations.  The time of
tick k is the whole per-tick body as the loop runs it (observe, Jacobian, step, the update
of q), timed from Python with ``perf_counter_ns``.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np
import pinocchio as pin

from models import Arm

from .. import linalg
from ..base import StepFailed, joint_step
from ..errors import InvalidParameter, InvalidProblem
from ..result import Status
from ..system import InvalidObservation, KnownSystem, System, UnknownSystem
from . import result as st
from . import compiled
from .compiled import tracker
from .estimate import ESTIMATORS, OnlineJacobian
from .formulations import Formulation, make
from .limits import Limits, check_dt, step_box, violations
from .path import Path
from .result import TrackResult
from .errors import InvalidPath

#: the tracking error [m] and rotation error [rad] below which every tick counts as tracked
DEFAULT_TOL, DEFAULT_ROT_TOL = 1e-2, 5e-2
#: the formulation used by default where the compiled kernel cannot run (no numba)
FALLBACK = "pinv"
#: on a noisy Broyden system, a secant update once the predicted motion reaches this many sigma
SECANT_NOISE_STEPS = 20.0


def as_path(path: Any) -> Path:
    """A :class:`Path`, or one from a ``(times, positions[, rotations])`` tuple of arrays."""
    if isinstance(path, Path):
        return path
    if isinstance(path, (tuple, list)) and len(path) in (2, 3):
        return Path.from_arrays(*path)
    raise InvalidPath("path must be a Path or a tuple (times, positions) or (times, positions, "
                      f"rotations) of arrays, got {type(path).__name__}")


def _start(arm: Arm, path: Path, q0: Any, pose: bool) -> np.ndarray:
    if q0 is None:
        if path.q0 is not None:
            q0 = path.q0
        else:
            from ..solve import solve

            x, R = path.sample(np.array([path.start]))
            res = solve(arm, x[0], rotation=None if R is None else R[0], tol=1e-9, rot_tol=1e-9)
            q0 = res.q
    try:
        q = np.array(q0, dtype=float)
    except (TypeError, ValueError):
        raise InvalidProblem(f"q0 must be {arm.dof} numbers, got {q0!r}") from None
    if q.shape != (arm.dof,) or not np.isfinite(q).all():
        raise InvalidProblem(f"q0 must be {arm.dof} finite numbers (the joints of {arm.name!r}), got {q0!r}")
    out = (q < arm.lower - 1e-12) | (q > arm.upper + 1e-12)
    out &= ~np.asarray(arm.continuous, bool)
    if out.any():
        i = int(np.argmax(out))
        raise InvalidProblem(f"q0 of joint {arm.joint_names[i]!r} is {q[i]:.6g}, outside its limits "
                             f"[{arm.lower[i]:.6g}, {arm.upper[i]:.6g}]")
    return q


class _Run:
    """What a formulation sees of the run: n, dt, the system and its Jacobian source."""

    def __init__(self, system: System, n: int, dt: float, pose: bool, estimator: str | None,
                 refresh: int | None):
        self.system, self.n, self.dt, self.pose = system, n, dt, pose
        self.online = None
        if type(system) is UnknownSystem or isinstance(system, UnknownSystem) and system.kind == "unknown":
            kind = estimator or ("kalman" if getattr(system, "noise", 0.0) > 0 else "broyden")
            self.online = OnlineJacobian(system, kind, refresh, pose)
        self._R: np.ndarray | None = None
        #: the desired end position of the current tick, the tick, every tick's packed targets
        #: (x_k, x_{k+1}, R_k, R_{k+1}: the path is known in advance) and v_max [rad/s]
        self.x_k = np.zeros(3)
        self.k = 0
        self.targets = np.zeros((0, 24))
        self.v_max = np.full(n, np.inf)
        #: the run's limits (:class:`.limits.Limits`; set by :func:`track`)
        self.limits: Limits | None = None
        #: on a noisy Broyden system: the held estimate and the (q, r) of its last update
        sigma = float(getattr(system, "noise", 0.0))
        self._secant_step = SECANT_NOISE_STEPS * sigma if system.kind == "broyden" and not pose else 0.0
        self._held: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def _noisy_secant(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Broyden's update with a noise-aware step: the secant pair (dq, dr) is taken from the
        last update's (q, r), and the update is made only once the predicted motion ||G dq||
        reaches ``SECANT_NOISE_STEPS`` sigma (a tick's motion, well below the noise, would
        write the readings' noise divided by ||dq|| into G)."""
        if self._held is None:
            G = np.array(self.system.renew_jacobian(q, p), float)
        else:
            G, qa, pa = self._held
            dq = joint_step(qa, q, self.system.continuous if self.system.any_continuous else None)
            if linalg.norm(linalg.matvec(G, dq)) < self._secant_step:
                return G
            G = self.system.secant_update(G, dq, p - pa)
        self._held = (G, np.array(q, float), np.array(p, float))
        return G

    def jacobian(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        if self.online is not None:
            return self.online(q, p, self._R)
        if self._secant_step > 0.0:
            return self._noisy_secant(q, p)
        if self.pose:
            return self.system.pose_jacobian(q)
        return self.system.jacobian(q, p)


def _targets(X: np.ndarray, Rd: np.ndarray | None) -> np.ndarray:
    """Per tick k the packed (x_k, x_{k+1}, R_k, R_{k+1}) (24 floats)."""
    K = X.shape[0] - 1
    Rf = (np.broadcast_to(np.eye(3), (K + 1, 3, 3)) if Rd is None else Rd).reshape(K + 1, 9)
    return np.ascontiguousarray(np.hstack([X[:-1], X[1:], Rf[:-1], Rf[1:]]))


def _ahead(tgt: np.ndarray, nlook: int, every: int, pose: bool) -> np.ndarray:
    """The tick rows of the compiled tick with the path ahead: after tick k's 24 floats, the
    displacements (x_{i+1} - x_i, log(R_{i+1} R_i^T)) of ticks i = k + 1 + j every, j < nlook
    (zeros past the end): the path is known in advance, so this is read, not predicted."""
    if nlook == 0:
        return tgt
    K = tgt.shape[0]
    D = np.zeros((K + 1, 6))
    D[:K, 0:3] = tgt[:, 3:6] - tgt[:, 0:3]
    if pose:
        for i in range(K):
            D[i, 3:6] = pin.log3(linalg.matmul(tgt[i, 15:24].reshape(3, 3), tgt[i, 6:15].reshape(3, 3).T))
    idx = np.arange(K)[:, None] + 1 + every * np.arange(nlook)[None, :]
    idx = np.minimum(idx, K)                      # row K: zeros
    return np.ascontiguousarray(np.hstack([tgt, D[idx].reshape(K, 6 * nlook)]))


def _dx(p: np.ndarray, R: np.ndarray | None, tg: np.ndarray, gain: float, pose: bool) -> np.ndarray:
    """The tick's desired displacement (see :mod:`.formulations`)."""
    xk, xk1 = tg[0:3], tg[3:6]
    dp = xk1 - p if gain == 1.0 else (xk1 - xk) + gain * (xk - p)
    if not pose:
        return dp
    Rk, Rk1 = tg[6:15].reshape(3, 3), tg[15:24].reshape(3, 3)
    if gain == 1.0:
        w = pin.log3(linalg.matmul(Rk1, R.T))
    else:
        w = pin.log3(linalg.matmul(Rk1, Rk.T)) + gain * pin.log3(linalg.matmul(Rk, R.T))
    return np.concatenate([dp, w])


def track(arm: Arm | str, path: Any, *, dt: float, v_max: Any = None, a_max: Any = None,
          method: "str | Formulation | None" = None, q0: Any = None, system: System | None = None,
          tol: float = DEFAULT_TOL, rot_tol: float = DEFAULT_ROT_TOL, estimator: str | None = None,
          refresh: int | None = None) -> TrackResult:
    """Follow ``path`` with ``arm`` at time step ``dt`` [s] (see the module docstring).

    v_max [rad/s], a_max [rad/s^2]: per-joint limits (a number or n numbers; None: the URDF's
    velocity limits, no acceleration limit).  method: a formulation name, spec
    ``name:param=value`` or instance (default the compiled ``kernel``).  q0: the start (at
    rest; default ``path.q0``, else an IK solution at the path's start).  system: a
    :class:`methods.System` (default the known system of ``arm``; for a plant, ``arm`` is the
    true arm errors are measured on).  tol [m], rot_tol [rad]: the error that counts as
    tracked.  estimator ("broyden" or "kalman"; default kalman on a noisy plant) and refresh
    (finite differences every ``refresh`` ticks; None: only at the start): the online
    Jacobian on the unknown system.
    """
    if isinstance(arm, str):
        from ..solve import _arm
        arm = _arm(arm)         # a catalog name, as methods.solve takes it (InvalidProblem if none)
    if not isinstance(arm, Arm):
        raise InvalidParameter(f"arm must be a catalog name or a models.Arm, got {type(arm).__name__}")
    path = as_path(path)
    dt = check_dt(dt, path.duration)
    lim = Limits.of(arm, dt, v_max, a_max)
    if method is None and compiled.UNAVAILABLE:
        warnings.warn(f"methods.track: the compiled kernel is unavailable ({compiled.UNAVAILABLE}); "
                      f"tracking with {FALLBACK!r} instead", RuntimeWarning, stacklevel=2)
        method = FALLBACK
    form = make(method)
    if estimator is not None and estimator not in ESTIMATORS:
        raise InvalidParameter(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
    if refresh is not None and not (isinstance(refresh, int) and not isinstance(refresh, bool)
                                    and refresh >= 1):
        raise InvalidParameter(f"refresh must be None or an integer >= 1, got {refresh!r}")
    for name, v in (("tol", tol), ("rot_tol", rot_tol)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InvalidParameter(f"{name} must be a finite number > 0, got {v!r}")
    system = KnownSystem(arm) if system is None else system
    if not isinstance(system, System):
        raise InvalidParameter(f"system must be a methods.System, got {type(system).__name__}")
    if system.dof != arm.dof:
        raise InvalidParameter(f"system {system.name!r} has {system.dof} joints, arm {arm.name!r} {arm.dof}")
    pose = path.pose
    q = _start(arm, path, q0, pose)
    system.reset_counts()
    K = int(math.floor(path.duration / dt + 1e-9))
    t = path.start + dt * np.arange(K + 1)
    X, Rd = path.sample(t)
    tgt = _targets(X, Rd)
    n = arm.dof
    Q = np.empty((K + 1, n))
    Q[0] = q
    times = np.empty(K)
    s_prev = np.zeros(n)
    run = _Run(system, n, dt, pose, estimator, refresh)
    run.targets, run.v_max, run.limits = tgt, lim.v_max, lim
    form.start(run)
    status, message, done = st.TRACKED, "", K
    perf = time.perf_counter_ns
    counts = system.counts
    known_kernel = form.compiled and type(system) is KnownSystem
    try:
        if form.compiled:
            ct = tracker(system.arm if known_kernel else arm)
            jm = compiled.jit()
            lr = lim.rows
            nlook = -(-form.lookahead // form.every) if form.lookahead else 0
            par = np.array([form.gain, form.lam, form.iters, 6 if pose else 3,
                            0 if known_kernel else 1, form.rot_weight, nlook, form.rho, form.grow,
                            form.decay, form.w_max, form.predict_every,
                            jm.release_rounds(n) if known_kernel or form.exact_on_plant else 0], float)
            given = np.zeros(jm.given_size(n))   # the look-ahead state after the observation
            given[jm.GIVEN_WEIGHTS + 6 * n:jm.GIVEN_WEIGHTS + 7 * n] = 1.0   # the weights
            out = np.zeros(n + 5)
            rows = list(_ahead(tgt, nlook, form.every, pose))
            call = ct.call
            if known_kernel:
                fk = solves = 0
                for k in range(K):
                    tg = rows[k]
                    t0 = perf()
                    call(q, s_prev, tg, lr, par, given, out)
                    times[k] = perf() - t0
                    Q[k + 1] = q
                    fk += out[n + 4]
                    solves += out[n + 3]
                    if not math.isfinite(out[n]):
                        status, message, done = st.DIVERGED, f"non-finite step at tick {k}", k + 1
                        break
                counts.observations += int(fk)
                counts.jacobian_updates += int(solves)
                counts.solver_calls += int(solves)
                counts.joint_updates += done
            else:
                for k in range(K):
                    t0 = perf()
                    if pose:
                        p, R = system.observe_pose(q)
                        run._R = R
                        given[3:12] = R.ravel()
                    else:
                        p = system.observe(q)
                    G = run.jacobian(q, p)
                    given[0:3] = p
                    given[12:12 + G.size] = G.ravel()
                    call(q, s_prev, rows[k], lr, par, given, out)
                    times[k] = perf() - t0
                    Q[k + 1] = q
                    counts.solver_calls += 1
                    counts.joint_updates += 1
                    if not np.isfinite(q).all():
                        status, message, done = st.DIVERGED, f"non-finite step at tick {k}", k + 1
                        break
        else:
            for k in range(K):
                t0 = perf()
                if pose:
                    p, R = system.observe_pose(q)
                    run._R = R
                else:
                    p, R = system.observe(q), None
                run.x_k, run.k = tgt[k, 0:3], k
                dx = _dx(p, R, tgt[k], form.gain, pose)
                lo, hi = step_box(q, s_prev, lim)
                s = form.step(run, q, p, dx, lo, hi)
                q = q + s
                s_prev = s
                times[k] = perf() - t0
                Q[k + 1] = q
                counts.joint_updates += 1
                if not np.isfinite(s).all():
                    status, message, done = st.DIVERGED, f"non-finite step at tick {k}", k + 1
                    break
    except StepFailed as exc:
        status = st.SOLVER_FAILED if exc.status is not Status.DIVERGED else st.DIVERGED
        message, done = f"tick {k}: {exc}", k
    except InvalidObservation as exc:
        status, message, done = st.DIVERGED, f"tick {k}: {exc}", k
    Q = Q[:done + 1]
    times = times[:done]
    return _result(arm, path, form, system, lim, t[:done + 1], Q, X[:done + 1],
                   None if Rd is None else Rd[:done + 1], times, status, message, tol, rot_tol)


def _result(arm: Arm, path: Path, form: Formulation, system: System, lim: Limits, t: np.ndarray,
            Q: np.ndarray, X: np.ndarray, Rd: np.ndarray | None, times: np.ndarray, status: str,
            message: str, tol: float, rot_tol: float) -> TrackResult:
    ok = np.isfinite(Q).all(axis=1)
    P = np.full((Q.shape[0], 3), np.nan)
    rot = None if Rd is None else np.full(Q.shape[0], np.nan)
    for k in np.flatnonzero(ok):
        T = arm.placement(Q[k])
        P[k] = T.translation
        if rot is not None:
            rot[k] = linalg.norm(pin.log3(linalg.matmul(Rd[k], T.rotation.T)))
    err = np.linalg.norm(X - P, axis=1)
    dq = np.vstack([np.zeros((1, Q.shape[1])), np.diff(Q, axis=0) / lim.dt])
    viol = violations(Q[ok], lim) if ok.any() else {"position": 0, "velocity": 0, "acceleration": 0}
    if status == st.TRACKED:
        bad = (err > tol) | (rot > rot_tol if rot is not None else False)
        if bad.any():
            far = np.linalg.norm(X - arm.reach_center, axis=1) > arm.reach
            k = int(np.argmax(bad))
            if far.any():
                j = int(np.argmax(far))
                status = st.OUT_OF_REACH
                message = (f"the path leaves the reach of {arm.name!r} at tick {j} (t = {t[j]:.4g} s: "
                           f"{np.linalg.norm(X[j] - arm.reach_center):.4g} m from its base, reach "
                           f"{arm.reach:.4g} m); error above tol = {tol:g} m from tick {k}, max "
                           f"{np.nanmax(err):.4g} m")
            else:
                status = st.DEVIATED
                message = (f"error above tol = {tol:g} m (or rot_tol = {rot_tol:g} rad) from tick {k} "
                           f"(t = {t[k]:.4g} s); max {np.nanmax(err):.4g} m")
    params = form.params()
    params.update(v_max=lim.v_max.tolist(), a_max=lim.a_max.tolist())
    return TrackResult(
        method=form.name, system=system.kind, arm=arm.name, path=path.name, dt=lim.dt,
        status=status, message=message, t=t, q=Q, dq=dq, desired=X, position=P, error=err,
        rot_error=rot, violations=viol, tick_time=times * 1e-9, counts=system.counts.copy(),
        params=params)
