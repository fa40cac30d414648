"""``methods.solve``: inverse kinematics in one call, restarts inside, the answer checked.

>>> import methods
>>> res = methods.solve("panda", [0.4, 0.2, 0.5])                 # doctest: +SKIP
>>> res.converged, res.q, res.counts.restarts                     # doctest: +SKIP

The default method is ``kernel-lm`` with w = 0.1 and clamping (Levenberg-Marquardt compiled
whole, see :mod:`methods.kernel`; clamping: a joint the step pushes beyond the bound it sits on
is held and the step solved again, see :mod:`methods.kernel.methods`): the fastest of the
registered methods that succeeds on every catalog arm in ``python -m study bench``.  Without
numba it falls back, with a warning, to the Python method of the same rule (``lm`` with w = 0.1,
plain clipping); a kernel method asked for by name does the same.

Restarts (every method, so the bench has one timing boundary): attempt 0 starts from ``q0``
(default: start 0 of the seeded stream of :mod:`methods.kernel.starts`), attempt k >= 1 from
start k of that stream, until the returned q passes the check or ``restarts`` more attempts
have failed.  The kernel runs the attempts inside its compiled call; other methods run one
:meth:`Method.solve` per attempt, from the same starts.

``converged`` is decided by a check of the returned q, never taken from the method: the
forward kinematics at the returned q is within ``tol`` [m] of the target (2-norm) and, for the
pose task, the rotation error ||log(R_d R(q)^T)|| is below ``rot_tol`` [rad], and q is within
the joint limits (1e-9 slack) when ``limits``.  A method that reports convergence the check
refutes gets status ``max_iter`` and a message saying so.  Which forward kinematics:

- the fast path (a kernel method, the same arm and settings as an earlier call, the target
  in one of the forms the fast call reads (:mod:`methods.targets`) -- a 3-vector as a float64
  array, a list or a tuple, a float64 4 x 4 matrix, a ``pinocchio.SE3``, a spatialmath
  ``SE3`` -- with ``rotation`` None or a float64 3 x 3 array, and ``q0`` a float64 array or
  None): the kernel's own, at
  the returned q, checked inside the same compiled call after the loop ends
  (:func:`methods.kernel._jit.run`).  It equals Pinocchio's to 1e-12 (tested at 1000
  configurations per arm), and skipping a Pinocchio call, a second dispatch and the
  ``IKResult``'s five trace arrays (built lazily, :class:`methods.kernel.methods.KernelResult`)
  is what makes the call a few microseconds.  Everything that does not change between calls
  (arm, method, tolerances, budget) was validated on the first call and packed once
  (:class:`methods.kernel.methods.FastKernel`; the position task with an array, list or tuple
  target is called from here, the other forms through the FastKernel's call: every Python
  call costs about 1 us on a cold cache); the shapes, finiteness, limits of q0 and the
  rotation's orthonormality are checked inside the compiled call, and any input it refuses
  is handed to the full path, which raises the error that names the problem;
- every other call (the first one, other target forms, the Python methods): Pinocchio's
  (:func:`check`).

Counts add up over the attempts (``counts.restarts`` = attempts - 1); the trace is the last
attempt's.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import sys
import time
import warnings
from typing import Any

import numpy as np
import pinocchio as pin

import models
from models import Arm

from . import kernel
from .cache import LRU, ArmCache
from .errors import InvalidParameter, InvalidProblem, OutOfReach, UnsupportedTask
from .problem import Problem
from .registry import available, entry, get, parse_spec
from .result import IKResult, Status
from .system import Counts, KnownSystem
from .kernel.methods import BAD_START, PAUSED, REFUTED, SLICE_MAX, KernelResult
from .targets import parse_target, real_array

#: methods.solve's default (each setting chosen on the tuning split, seed 12345: docs/api.md)
DEFAULT_METHOD = "kernel-lm:w=0.1:clamp=true:polish=true:pose_stall_window=4:pose_stall_ratio=0.9"
#: the formulation a call with ``posture=`` or ``secondary=`` uses unless ``method`` names one:
#: the compiled kernel with a null-space term, the best of 8 converged attempts (it meets every
#: goal of reports/redundancy); without numba ``task-priority`` (off the fast path)
REDUNDANCY_METHOD = "kernel-nullspace:branches=8" if kernel.AVAILABLE else "task-priority"
LIMIT_SLACK = 1e-9

_ARMS: dict[str, Arm] = {}
#: what is built once per Arm object (bounded: least recently used out, see methods.cache)
_SYSTEMS = ArmCache()
_BOXES = ArmCache()
_LIMITS = ArmCache()
#: method spec -> instance; settings -> packed arrays
_METHODS = LRU(64)
_PACKED = LRU(256)
#: (arm name or id, method, tol, rot_tol, restarts, max_iter, limits, pose) -> (Arm,
#: FastKernel.call)
_FAST = LRU(32)
#: (method, id of the arm argument) -> the arguments of its last fast call (compared by
#: identity: a loop of calls passes the same objects, which is cheaper to see than a key to
#: build and hash) and its FastKernel.call; the entry holds the arm, so its id is not reused;
#: cleared past LAST_MAX entries
_LAST: dict[Any, tuple] = {}
LAST_MAX = 64
_NO_LAST = (object(),) * 7 + (None, None)
ndarray, F64 = np.ndarray, np.dtype(np.float64)
_refs, _clock, _new = sys.getrefcount, time.perf_counter, object.__new__
#: the smallest tol [m] and rot_tol [rad] accepted: below it the check would compare
#: floating-point rounding of the forward kinematics (~1e-16 m on a 1 m arm)
TOL_MIN = 1e-12


def _arm(arm: str | Arm) -> Arm:
    if isinstance(arm, Arm):
        return arm
    if not isinstance(arm, str):
        raise InvalidProblem(f"arm must be a catalog name or a models.Arm, got {type(arm).__name__}")
    if arm not in _ARMS:
        if arm not in models.CATALOG:
            raise InvalidProblem(f"arm {arm!r} is not a catalog arm; catalog arms are "
                                 f"{sorted(models.CATALOG)} (load others with models.load_arm)")
        _ARMS[arm] = models.load_arm(arm)
    return _ARMS[arm]


def _box(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """The box the arm's restart starts are drawn in (cached per arm)."""
    return _BOXES.of(arm, lambda a: kernel.starts.draw_box(a.lower, a.upper))


def _system(arm: Arm) -> KnownSystem:
    return _SYSTEMS.of(arm, KnownSystem)


def check_reach(arm: Arm, p: np.ndarray, tol: float) -> None:
    """Raise :class:`OutOfReach` when ||p - c|| > rho + tol (c, rho: the arm's
    ``reach_center`` and ``reach``, :meth:`models.Arm._reach`): then ||p - g(q)|| > tol for
    every q, no configuration can pass the check."""
    c = arm.reach_center.tolist()
    x, y, z = p.tolist()
    d = math.hypot(x - c[0], y - c[1], z - c[2])
    if d > arm.reach + tol:
        raise OutOfReach(f"target {p.tolist()} is {d:.6g} m from the base of arm {arm.name!r} "
                         f"(its first joint, at {c}), beyond the {arm.reach:.4g} m it can reach: "
                         f"no configuration comes within tol (a target in mm, not m?)")


def _spec(method: str | None) -> tuple[str, dict[str, Any]]:
    text = DEFAULT_METHOD if method is None else method
    if not isinstance(text, str):
        raise InvalidProblem(f"method must be a registered name (or name:param=value...), got {text!r}")
    try:
        return parse_spec(text)
    except InvalidParameter as exc:
        raise InvalidProblem(str(exc)) from exc


def _method(method: str | None) -> Any:
    """The method instance for a spec (cached); a kernel method without numba falls back."""
    key = DEFAULT_METHOD if method is None else method
    hit = _METHODS.get(key)
    if hit is not None:
        return hit
    name, params = _spec(method)
    if name in kernel.KERNEL_METHODS and not kernel.AVAILABLE:
        twin = kernel.KERNEL_METHODS[name]
        warnings.warn(f"methods.solve: {name} is unavailable ({kernel.UNAVAILABLE}); using the "
                      f"Python method {twin!r} of the same rule instead", RuntimeWarning, stacklevel=3)
        params = {k: v for k, v in params.items() if k not in ("restarts", "seed", "stall_window",
                                                                 "stall_ratio", "pose_stall_window",
                                                                 "pose_stall_ratio", "clamp", "polish",
                                                                 "pose_held_joints", "pose_held_ratio",
                                                                 "rot_weight")}
        name = twin
    entry(name)  # unknown / unavailable names raise, naming the registered methods
    m = get(name, **params)
    _METHODS.put(key, m)
    return m


#: the integers the compiled kernel takes are int64
INT_MAX = 2 ** 63 - 1


def _int(name: str, v: Any, least: int) -> int:
    if type(v) is int and least <= v <= INT_MAX:   # the common case first: this runs on every call
        return v
    if not (isinstance(v, numbers.Integral) and not isinstance(v, bool) and least <= v <= INT_MAX):
        raise InvalidProblem(f"{name} must be an integer in [{least}, 2**63 - 1], got {v!r}")
    return int(v)


def _tol(name: str, v: Any) -> float:
    if type(v) is float and TOL_MIN <= v < math.inf:
        return v
    if not (isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)
            and v > 0):
        raise InvalidProblem(f"{name} must be a positive number, got {v!r}")
    if v < TOL_MIN:
        raise InvalidProblem(f"{name} = {v!r} is below {TOL_MIN:g}: the check would compare the "
                             f"rounding of the forward kinematics, not a distance")
    return float(v)


def check(arm: Arm, q: np.ndarray, target: np.ndarray, R_t: np.ndarray | None, tol: float,
          rot_tol: float, limits: bool) -> tuple[bool, float, float, float]:
    """The independent check: (passed, position error [m], rotation error [rad], limit
    violation [rad or m]) at q by Pinocchio's forward kinematics.  In plain floats: a few small
    numpy reductions would cost more than the compiled solve."""
    if q.shape != (arm.dof,):
        return False, math.inf, math.inf, math.inf
    if R_t is None:
        p, rot = arm.fk(q, check=False), 0.0
    else:
        T = arm.placement(q)
        p = T.translation
        wx, wy, wz = pin.log3(R_t @ T.rotation.T).tolist()
        rot = math.sqrt(wx * wx + wy * wy + wz * wz)
    (x, y, z), (tx, ty, tz) = p.tolist(), target.tolist()
    pos = math.hypot(x - tx, y - ty, z - tz)   # no OverflowError for a far target
    if not (pos < tol and (R_t is None or rot < rot_tol)):   # also False for NaN
        ok = False
    elif not limits:
        ok = True
    else:
        ok = True
        for v, lo, hi in zip(q.tolist(), *_limits(arm)):
            if not lo <= v <= hi:
                ok = False
                break
    if ok:
        return True, pos, rot, 0.0 if limits else _violation(arm, q)
    if not (math.isfinite(pos) and math.isfinite(rot)):
        return False, math.inf, math.inf, math.inf
    return False, pos, rot, _violation(arm, q)


def _violation(arm: Arm, q: np.ndarray) -> float:
    return max(float(np.maximum(arm.lower - q, q - arm.upper).max()), 0.0)


def _limits(arm: Arm) -> tuple[list[float], list[float]]:
    """The limits with the check's slack, as lists (cached per arm)."""
    return _LIMITS.of(arm, lambda a: ((a.lower - LIMIT_SLACK).tolist(),
                                      (a.upper + LIMIT_SLACK).tolist()))


def solve(arm: str | Arm, target: Any, *, rotation: Any = None, q0: Any = None,
          method: str | None = None, tol: float = 1e-4, rot_tol: float = 1e-3, restarts: int = 20,
          max_iter: int = 30, seed: int = 0, limits: bool = True, posture: Any = None,
          secondary: Any = None) -> IKResult:
    """Joint coordinates q that put ``arm``'s end frame at ``target`` (see the module docstring).

    arm : catalog name (loaded once, cached) or a :class:`models.Arm`.
    target : 3-vector [m] (list, tuple or array), 4 x 4 homogeneous matrix, ``pinocchio.SE3``
        or spatialmath ``SE3`` (their rotation is the target orientation; see
        :mod:`methods.targets`).  rotation : 3 x 3 target orientation (or an SE3 / SO3 whose
        rotation is taken); any rotation makes the task ``pose``.
    q0 : first start (default: start 0 of the seeded stream); within the limits when ``limits``.
    method : registered name or ``name:param=value...`` (default :data:`DEFAULT_METHOD`,
        ``kernel-lm:w=0.1:clamp=true:polish=true:pose_stall_window=4:pose_stall_ratio=0.9``).
    tol [m], rot_tol [rad] : the check's thresholds (and the method's stop rule), >= 1e-12.
    restarts : further attempts after a failed one; max_iter : joint updates per attempt.
    seed : the restart stream (>= 0); limits : keep q within the joint limits.
    Raises :class:`InvalidProblem` for bad inputs, naming the problem (:class:`OutOfReach`
    for a target farther than the arm reaches), the same whichever path the call takes.
    The result's ``rot_error`` is the check's rotation error [rad] (pose task; None for
    position).
    posture : a reference posture q_ref [rad] (n,): spend the free joints on the weighted
        distance to it (:class:`methods.secondary.Secondary` "posture"); secondary : a
        :class:`methods.secondary.Secondary`, or the name of an objective ("limits",
        "manipulability"; "posture" with ``posture=``).  Either routes the call off the fast
        path to a redundancy formulation (:mod:`methods.redundant`; default
        ``REDUNDANCY_METHOD``, or ``method`` if it is one; a kernel method goes to
        ``kernel-nullspace``, its restarts and seed those of the call); ``max_iter`` then bounds
        the task phase and the secondary phase together (per attempt; give it room, e.g. 300).
    """
    if posture is None and secondary is None and (method is None or type(method) is str):   # fast path
        # the task by the target's form (the fast call reads the form itself, or gives None)
        t = type(target)
        nr = rotation is None and (t is not ndarray or target.ndim == 1) and (
            t is ndarray or t is list or t is tuple)
        # the same settings as the last fast call of this method?
        last = (method, id(arm))   # per arm object too: calls may alternate between arms
        a0, t0, r0, re0, mi0, l0, nr0, call, inline = _LAST.get(last, _NO_LAST)
        if not (arm is a0 and tol is t0 and rot_tol is r0 and restarts is re0 and max_iter is mi0
                and limits is l0 and nr is nr0):
            call = None
            # exact types only: True == 1 == 1.0 would find the entry of tol=1.0
            if (type(tol) is float and type(rot_tol) is float and type(restarts) is int
                    and type(max_iter) is int and type(limits) is bool):
                hit = _FAST.get((arm if type(arm) is str else id(arm), method, tol, rot_tol,
                                 restarts, max_iter, limits, nr))
                if hit is not None and (type(arm) is str or hit[0] is arm):
                    call, inline = hit[1], hit[2]
                    if len(_LAST) > LAST_MAX:
                        _LAST.clear()
                    _LAST[last] = (arm, tol, rot_tol, restarts, max_iter, limits, nr, call, inline)
        if call is not None and type(seed) is int and seed >= 0:
            # the commonest calls (a position target as a float64 array or a list or tuple of
            # floats, q0 an array or None) made here as FastKernel's call would make them: a
            # Python call fewer, ~1 us on a cold cache; the others by that call
            res = None
            if inline is not None:   # (the position task only)
                run, S, I, pool, scratch, slots, empty, fast, o = inline
                # a buffer nothing else holds (its refcount: the list's slot, this name, the argument)
                k, buf = 0, pool[0]
                if _refs(buf) > 3:
                    k, buf = 1, pool[1]
                    if _refs(buf) > 3:   # both held (kept results): the scratch buffer
                        k, buf = 2, scratch[0]
                        if _refs(buf) > 3:
                            buf = None
                tv = None
                if buf is None:
                    pass
                elif t is ndarray:
                    if target.dtype is F64 and target.strides[0] == 8:
                        tv = target
                elif len(target) == 3:   # a list or tuple of floats: into the buffer's target vector
                    x, y, z = target
                    if type(x) is float and type(y) is float and type(z) is float:
                        tv = slots[k]
                        tv[0] = x
                        tv[1] = y
                        tv[2] = z
                if tv is not None and (q0 is None or (type(q0) is ndarray and q0.dtype is F64
                                                      and q0.ndim == 1 and q0.strides[0] == 8)):
                    q = empty if q0 is None else q0
                    try:   # as FastKernel's call (see there)
                        t0 = _clock()
                        code = run(q, tv, seed, S, I, buf, SLICE_MAX, False, 0)
                        while code == PAUSED:   # Python handles a pending Ctrl-C here
                            code = run(q, tv, seed, S, I, buf, SLICE_MAX, True, 0)
                        wall = _clock() - t0
                    except (TypeError, ValueError, OverflowError):
                        code = BAD_START
                    if code < BAD_START or code == REFUTED:
                        if k == 2:   # the result keeps a copy of what it reads (out, trace rows)
                            buf = buf[:o + int(buf.item(o - 4)) * (o - 3)].copy()
                        res = _new(KernelResult)
                        res._f = (fast, buf, code, wall)
            if res is None:
                res = call(target, rotation, q0, seed)
            if res is not None:
                if res._f[2]:   # (fast kernel, buffer, status code, wall time): not converged
                    check_reach(_arm(arm), parse_target(target, rotation)[0], tol)   # say why it could not
                return res
    a = _arm(arm)
    p, R_t = parse_target(target, rotation)
    tol, rot_tol = _tol("tol", tol), _tol("rot_tol", rot_tol)
    restarts, max_iter = _int("restarts", restarts, 0), _int("max_iter", max_iter, 1)
    seed = _int("seed", seed, 0)
    if limits is not True and limits is not False and not isinstance(limits, np.bool_):
        raise InvalidProblem(f"limits must be True or False, got {limits!r}")
    check_reach(a, p, tol)
    sec = _secondary(posture, secondary)
    if sec is not None:
        m = _method(REDUNDANCY_METHOD if method is None else method)
        from .redundant import RedundancyMethod
        if isinstance(m, kernel.methods.KernelMethod) or getattr(m, "name", "") == "kernel-nullspace":
            from .kernel_nullspace import for_kernel   # the compiled kernel with a null-space term
            m = for_kernel(m, restarts, seed)
        if not isinstance(m, RedundancyMethod):
            raise InvalidProblem(
                f"method {m.name!r} takes no secondary objective; use a redundancy formulation "
                f"({', '.join(sorted(n for n in available() if _redundant(n)))}) or leave method None")
        sec.check(a.lower, a.upper)
    else:
        m = _method(method)
    task = "pose" if R_t is not None else "position"
    if task not in m.tasks:
        raise UnsupportedTask(f"method {m.name!r} supports task(s) {list(m.tasks)}, not {task!r}")
    if q0 is None:
        q_start = kernel.starts.start(seed, 0, *_box(a))
    else:
        q_start = real_array("q0", q0)
        if q_start.shape != (a.dof,):
            raise InvalidProblem(f"q0 must be {a.dof} finite joint coordinates for arm {a.name!r}, "
                                 f"got shape {q_start.shape}")
    kernel_method = isinstance(m, kernel.methods.KernelMethod)
    if not kernel_method and q0 is not None:   # the kernel checks its start itself
        bad = not np.all(np.isfinite(q_start)) or (limits and not a.within_limits(q_start, 1e-12))
        if bad:
            lo, hi = (a.lower, a.upper) if limits else (np.full(a.dof, -np.inf), np.full(a.dof, np.inf))
            raise InvalidProblem(_bad_start(a, q_start, lo, hi))
    if kernel_method:
        res = _solve_kernel(m, a, p, R_t, q_start, tol, rot_tol, restarts, max_iter, seed, limits)
        if type(tol) is float and type(rot_tol) is float and (method is None or type(method) is str):
            _remember(arm, a, m, method, tol, rot_tol, restarts, max_iter, limits, R_t is not None)
    elif getattr(m, "name", "") == "kernel-nullspace":   # restarts and branches inside its call
        res = m.solve(Problem(q_start, p, tol=tol, max_iter=max_iter, enforce_limits=limits,
                              target_rotation=R_t, rot_tol=rot_tol, secondary=sec), _system(a), task)
    else:
        res = _solve_python(m, a, p, R_t, q_start, *_box(a), tol, rot_tol, restarts, max_iter, seed,
                            limits, task, sec)
    ok, pos, rot, viol = check(a, res.q, p, R_t, tol, rot_tol, limits)
    res.error = pos
    res.rot_error = rot if R_t is not None else None
    if ok:
        res.status = Status.CONVERGED
    elif res.status is Status.CONVERGED:
        res.status = Status.MAX_ITER
        res.message = (f"the method reported convergence but the check refutes it: position error "
                       f"{pos:.3g} m, rotation error {rot:.3g} rad, limit violation {viol:.3g}")
    return res


def _redundant(name: str) -> bool:
    from .redundant import RedundancyMethod
    cls = entry(name).cls
    return isinstance(cls, type) and issubclass(cls, RedundancyMethod) and not entry(name).external


def _secondary(posture: Any, secondary: Any) -> Any:
    """The :class:`methods.secondary.Secondary` of ``posture=`` / ``secondary=`` (None: none)."""
    from .secondary import OBJECTIVES, Secondary
    if secondary is None and posture is None:
        return None
    if isinstance(secondary, Secondary):
        if posture is not None:
            raise InvalidProblem("give posture= or a Secondary objective, not both")
        return secondary
    if secondary is None or secondary == "posture":
        if posture is None:
            raise InvalidProblem("secondary='posture' needs posture=q_ref, the reference posture")
        return Secondary("posture", q_ref=real_array("posture", posture))
    if isinstance(secondary, str) and secondary in OBJECTIVES:
        if posture is not None:
            raise InvalidProblem(f"posture= is the posture objective's q_ref; secondary={secondary!r} "
                                 f"takes none (one objective at a time)")
        return Secondary(secondary)
    raise InvalidProblem(f"secondary must be a methods.secondary.Secondary or one of {list(OBJECTIVES)}, "
                         f"got {secondary!r}")


def _remember(arm: str | Arm, a: Arm, m: Any, method: str | None, tol: float, rot_tol: float,
              restarts: int, max_iter: int, limits: bool, pose: bool) -> None:
    """Keep a :class:`kernel.methods.FastKernel` for these (validated) settings: the next call
    with the same arm, method and settings and a target form the fast call reads takes
    the fast path."""
    key = (arm if type(arm) is str else id(arm), method, tol, rot_tol, restarts, max_iter, limits,
           not pose)
    hit = _FAST.get(key)
    if hit is None or hit[0] is not a:
        fast = kernel.methods.FastKernel(m, a, tol=tol, rot_tol=rot_tol, max_iter=max_iter,
                                         restarts=restarts, limits=bool(limits), pose=pose)
        _FAST.put(key, (a, fast.call, fast.inline))


def _bad_start(a: Arm, q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> str:
    if not np.all(np.isfinite(q)):
        return f"q0 has non-finite entries: {q.tolist()}"
    bad = np.flatnonzero((q < lower - 1e-12) | (q > upper + 1e-12))
    j = int(bad[0])
    return (f"q0 is outside the joint limits at joint(s) {[a.joint_names[i] for i in bad]}: "
            f"q0[{j}] = {q[j]:.6g} not in [{lower[j]:.6g}, {upper[j]:.6g}]")


def _solve_kernel(m: Any, a: Arm, p: np.ndarray, R_t: np.ndarray | None, q_start: np.ndarray,
                  tol: float, rot_tol: float, restarts: int, max_iter: int, seed: int,
                  limits: bool) -> IKResult:
    k = kernel.methods.kernel_for(a)
    key = (id(m), tol, rot_tol, max_iter, restarts, limits, R_t is not None)
    hit = _PACKED.get(key)   # the entry holds the method: its id is not reused while it lives
    packed = hit[1] if hit is not None and hit[0] is m else None
    if packed is None:   # the same settings call after call: packed once
        code, w, w_n, alpha = m.rule()
        packed = k.pack(
            tol=tol, rot_tol=rot_tol, max_iter=max_iter, restarts=restarts, limits=limits, rule=code,
            w=w, w_n=w_n, alpha=alpha, pose=R_t is not None, stall_window=m.window(R_t is not None),
            stall_ratio=m.ratio(R_t is not None), clamp=bool(m.clamp), polish=bool(m.polish),
            **m.pose_terms(R_t is not None))
        _PACKED.put(key, (m, packed))
    t0 = time.perf_counter()
    code, out, trace = k.call(q_start, p, R_t, packed, seed)
    wall = time.perf_counter() - t0
    return k.result(m.name, code, out, trace, wall, m.params(), max_iter)


def _solve_python(m: Any, a: Arm, p: np.ndarray, R_t: np.ndarray | None, q_start: np.ndarray,
                  lo: np.ndarray, hi: np.ndarray, tol: float, rot_tol: float, restarts: int,
                  max_iter: int, seed: int, limits: bool, task: str, secondary: Any = None) -> IKResult:
    system = KnownSystem(a)   # per call: a system keeps the counts of its solve (threads)
    window = kernel.methods.POSE_STALL_WINDOW if R_t is not None else kernel.methods.STALL_WINDOW
    extra = {"progress_window": window, "progress_ratio": kernel.methods.STALL_RATIO}
    total = Counts()
    wall = 0.0
    res = None
    for k in range(restarts + 1):
        q_k = q_start if k == 0 else kernel.starts.start(seed, k, lo, hi)
        problem = Problem(q_k, p, tol=tol, max_iter=max_iter, enforce_limits=limits,
                          target_rotation=R_t, rot_tol=rot_tol, secondary=secondary, **extra)
        res = m.solve(problem, system, task)
        wall += res.wall_time_s
        for f in dataclasses.fields(Counts):
            setattr(total, f.name, getattr(total, f.name) + getattr(res.counts, f.name))
        if check(a, res.q, p, R_t, tol, rot_tol, limits)[0]:
            break
    assert res is not None  # restarts >= 0: at least one attempt
    total.restarts = k
    res.counts, res.wall_time_s = total, wall
    if k:
        res.message = f"{k + 1} attempts ({k} restarts); last: {res.message or str(res.status)}"
    return res
