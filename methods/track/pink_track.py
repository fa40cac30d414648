"""pink at the same dt and limits, as a peer of :func:`methods.track.track` (known system).

Every tick pink's ``solve_ik`` solves one QP (``daqp``) for the velocity v minimising
||J v dt - gain e||^2 + damping ||v dt||^2 (e the FrameTask's error to the desired pose of
tick k+1: position rows only, ``orientation_cost = 0``, for a position path) subject to
pink's ConfigurationLimit, VelocityLimit(v_max) and, with a_max, AccelerationLimit(a_max)
(told the last velocity every tick); then q <- q (+) v dt.  The tick time is the whole
per-tick body timed from Python (set_target, solve_ik, integrate, set_last_integration), the
boundary of :func:`methods.track.track`'s tick.  The result is a :class:`TrackResult`, its
errors and violations measured exactly as the tracker's.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pinocchio as pin

from models import Arm

from ..errors import MethodUnavailable
from ..system import KnownSystem
from . import result as st
from .limits import Limits, check_dt
from .loop import _result, _start, as_path, DEFAULT_ROT_TOL, DEFAULT_TOL
from .result import TrackResult


class _PinkForm:
    """What :func:`methods.track.loop._result` reads of a formulation."""

    name = "pink"

    def __init__(self, **params: Any):
        self._params = params

    def params(self) -> dict[str, Any]:
        return dict(self._params)


def track_pink(arm: Arm, path: Any, *, dt: float, v_max: Any = None, a_max: Any = None,
               q0: Any = None, gain: float = 1.0, damping: float = 1e-12, solver: str = "daqp",
               tol: float = DEFAULT_TOL, rot_tol: float = DEFAULT_ROT_TOL) -> TrackResult:
    """pink following ``path`` (see the module docstring); limits as :func:`track`'s."""
    try:
        import pink
        from pink.limits import AccelerationLimit, ConfigurationLimit, VelocityLimit
    except Exception as exc:  # noqa: BLE001 - a missing or broken pink: say so
        raise MethodUnavailable(f"pink cannot be imported ({type(exc).__name__}: {exc})") from exc
    path = as_path(path)
    dt = check_dt(dt, path.duration)
    lim = Limits.of(arm, dt, v_max, a_max)
    pose = path.pose
    q = _start(arm, path, q0, pose)
    K = int(math.floor(path.duration / dt + 1e-9))
    t = path.start + dt * np.arange(K + 1)
    X, Rd = path.sample(t)
    model = arm.model
    to_model = np.asarray(arm._to_model)   # model tangent index i <- user index to_model[i]
    config = pink.Configuration(model, model.createData(), arm.model_configuration(q))
    task = pink.tasks.FrameTask(arm.end_frame, position_cost=1.0,
                                orientation_cost=1.0 if pose else 0.0, gain=gain)
    vm = np.where(np.isfinite(lim.v_max), lim.v_max, 1e20)[to_model]
    limits: list[Any] = [ConfigurationLimit(model), VelocityLimit(model, vm)]
    acc = None
    if np.isfinite(lim.a_max).any():
        acc = AccelerationLimit(model, np.where(np.isfinite(lim.a_max), lim.a_max, 1e20)[to_model])
        limits.append(acc)
    Q = np.empty((K + 1, arm.dof))
    Q[0] = q
    times = np.empty(K)
    system = KnownSystem(arm)
    status, message, done = st.TRACKED, "", K
    eye = np.eye(3)
    perf = time.perf_counter_ns
    for k in range(K):
        target = pin.SE3(Rd[k + 1] if pose else eye, X[k + 1])
        t0 = perf()
        task.set_target(target)
        try:
            v = pink.solve_ik(config, [task], dt, solver=solver, damping=damping, limits=limits)
        except Exception as exc:  # noqa: BLE001 - pink, qpsolvers, daqp on a bad QP
            status, done = st.SOLVER_FAILED, k
            message = f"tick {k}: pink.solve_ik raised {type(exc).__name__}: {exc}"
            break
        config.integrate_inplace(v, dt)
        if acc is not None:
            acc.set_last_integration(v, dt)
        times[k] = perf() - t0
        system.counts.solver_calls += 1
        system.counts.jacobian_updates += 1
        system.counts.observations += 1
        system.counts.joint_updates += 1
        Q[k + 1] = arm.user_configuration(config.q)
    form = _PinkForm(gain=gain, damping=damping, solver=solver)
    return _result(arm, path, form, system, lim, t[:done + 1], Q[:done + 1], X[:done + 1],
                   None if Rd is None else Rd[:done + 1], times[:done], status, message, tol, rot_tol)
