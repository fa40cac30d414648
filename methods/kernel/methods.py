"""``kernel-lm`` and ``kernel-newton``: the every-step-Jacobian rules of :mod:`methods.lm` and
:mod:`methods.newton_const`, run whole inside one compiled call (:func:`._jit.run`).

Rule (same as the Python methods, same floating-point step to 1e-12, tested):
q_{k+1} = clip(q_k + alpha G^T (G G^T + lambda_k I)^-1 f_k), G = dg/dq (3 x n, position task)
or the 6 x n world-aligned frame Jacobian with f = [p_d - p; log(R_d R^T)] (pose task);
lambda_k = w E_k + w_n (Sugihara), w E_k (Chan-Lawrence), 0 (Newton, alpha = h),
E_k = f_k' f_k / 2.

Restarts: ``restarts`` more attempts from seeded starts (:mod:`.starts`) after a failed one
(``restarts = 0``, the default of the registered methods, is one attempt like every method;
:func:`methods.solve` passes its own).  An attempt fails on the iteration cap, a singular
step, divergence, a step the limits cut to zero (stalled), or no progress: the smallest error
over the last ``stall_window`` joint updates is not below ``stall_ratio`` times the smallest
before them (5 and 10^-0.5: ||f||^2 falling less than 10x over 5 updates; 10 updates for the
pose task, ``pose_stall_window``; with the window set to 0 the problem's own
``progress_window`` / ``progress_ratio`` apply instead, and with that None too the test is
off).  Chosen on a tuning split (targets of seed 12345, not the
bench's seed 0), 300 targets, 20 restarts of 30 updates: on panda position the window 5 cut
the mean updates per target from 16.6 to 9.6 at equal success (299/300); on panda pose 5 cost
success (294 vs 298/300) and 10 kept it at 40 instead of 79 updates.

Stop rule: :meth:`methods.Problem.met`, as the Python loop applies it: a start (of any
attempt) within tol is converged with 0 joint updates; under ``stop_test = "after_step"`` a
later iterate within tol counts only if the iterate before it was within tol too (the step
taken from a point within tol must land within tol), else the loop goes on.

Counts (DESIGN.md convention, over all attempts): joint updates = changes of q; Jacobian
updates = Jacobians computed; observations = forward kinematics evaluated (each attempt's
start and one per joint update); ``restarts`` = attempts - 1 (also in ``message``); exact
whatever the trace keeps.
Reduced trace: the iterates of the last attempt only (the one whose q is returned), with
``trace_renewed`` where that attempt computed a Jacobian, at most ``_jit.TRACE_ROWS`` (10,000)
rows: past that, the rows keep iterates 0 .. 9,998 and the last row the final iterate (so
the trace's last row is always the returned q).  With one attempt (the registered default)
of at most 9,999 updates that is the whole run, so counts equal the trace.  No buffer grows
with ``max_iter``: the trace is capped, the no-progress test keeps a ring of window + 1 errors.

Bounded runs: the no-progress test above, the iteration cap, the caps of the budget
(``MAX_RESTARTS``, ``MAX_ITER``, ``MAX_WINDOW``: :class:`InvalidProblem` / :class:`InvalidParameter`
beyond them), and the problem's ``time_limit`` [s].  Every solve runs the compiled loop in
slices of evaluations (:func:`run_sliced`; the loop's state stays in its buffer, so the
numbers are those of one call), returning to Python between slices, where a pending signal
is handled (Ctrl-C ends any solve within a slice, a few milliseconds).  With a time limit the
slices are 1, then 8x more per slice up to ``SLICE_MAX``, and the clock is read between them
(numba's nopython mode has no clock), ending with status ``time_limit`` once it has passed.

Polish (``polish=true``, off for the registered ``kernel-lm`` so that its rule stays that of
the Python method; on in :func:`methods.solve`'s default, ``methods.solve.DEFAULT_METHOD``):
within 100 x tol (and rot_tol) of the target the step is the undamped Newton step (lambda = 0,
step 1; the damped step where that one is singular, and where clamping holds a joint: the
held column leaves a square, often near-singular system, on which the undamped step
overshoots -- on a panda pose target at tol 1e-6 m it threw an attempt at 1.6e-5 m back to
3.7e-2 m).  Near the target lambda = w E + w_n is about the constant w_n, which leaves the
convergence linear: at tol 1e-6 m pose attempts stall a few tol short and end ``no_progress``
or ``max_iter``; one or two Newton steps from there converge.  Chosen on the tuning split (the
bench's hard sets at seed 12345, 200 targets per arm and set, 3 repeats): the pose targets
ik_LM solves and ``kernel-lm:w=0.1:clamp=true`` misses fell from 3 (tight kinova 2, ur5 1) to
0, every other set and arm at equal success and time ratio; on the bench's seed 0 from 7 to 2
(the two left, outstretched and tight panda, end every attempt at a joint limit short of the
target: the clamped iteration's own minimum there is 1.2e-5 m and 3.3e-4 m).

The pose task's joint-limit trap test and rotation weight (``pose_held_joints``,
``pose_held_ratio``, ``rot_weight``; off, 0.9 and 1 in every default, :func:`methods.solve`'s
too): with the test, an attempt with ``pose_held_joints`` or more joints held at a bound ends at
its second update in a row whose progress error is not below ``pose_held_ratio`` times the
attempt's smallest before it, except the last attempt (nothing follows to spend what it saves:
a single attempt runs as without it); the weight scales the step's rotation rows.  Measured on
the tuning split (4,000 random pose targets per arm at seed 12345, 20 restarts, the default
plus ``pose_held_joints=2:pose_held_ratio=0.9:rot_weight=0.5``): evaluations a target panda
22.99 -> 19.48, xarm7 14.82 -> 13.87, kinova 13.71 -> 12.62, ur5 12.43 -> 11.76 at equal
success, the hard sets (1,000 pose targets per arm and set) 15,992 -> 15,991 of 16,000; but the
weight cost the reach map (tol 2.5 cm, rot_tol 1e-3 rad, single attempts) 1.1 % of its
orientation pairs (775,751 -> 767,278: its gain depends on the ratio of the tolerances), and the
test alone (panda 20.36) lost targets (random 3997 -> 3996, hard sets 15,992 -> 15,989; one
strike instead of two: 13 of 4,000).  Neither is in a default.

Periodic joints (a revolute joint whose range is 2 pi or more: continuous joints, which
:class:`models.Arm` gives as angles in [-pi, pi], and ranges such as ur5's and xarm7's [-2 pi,
2 pi]): with the limits on, a step that leaves the range is brought back into it by a multiple
of 2 pi -- the same joint angle, the same forward kinematics -- instead of clipped at the
bound, and clamping never holds one.  Clipped, a long early step (small damping far from the
target) stops at the bound, an angle the step did not aim at; the toolbox's ``ik_LM``
iterates without limits and checks them at the end.  On 200 random pose targets, single
attempts from the same starts solved (numpy replay of the rule, 30 updates): kinova 62 ->
149 (ik_LM 88 %), and in the kernel kinova 122 -> 254 of 300 (ik_LM 263).  (The Python
methods clip; on arms without such joints, panda among them, the two agree.)

Clamping (``clamp=true``, off by default so the rule stays that of the Python method; the
default of :func:`methods.solve`): with the limits on, a joint that sits on a bound and that
the step would push beyond it is held for this step: its Jacobian column is zeroed and the
step solved again, so the other joints take the whole step instead of a clipped one (an
active-set step; plain clipping otherwise).  On a tuning split (targets of seed 12345, not the
bench's 0; 300 targets, 20 restarts of 30 updates) it raised panda pose success from 298 to
299/300 at 17 instead of 27 median updates, panda position from 299 to 300/300, and cut the
mean updates on xarm7, ur5 and kinova (9.3/9.2/11.3 to 7.1/8.7/8.3) at equal success
(300/300).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin

from models import Arm

from ..base import Method, positive
from ..cache import ArmCache
from ..errors import InvalidParameter, InvalidProblem, UnsupportedTask
from ..lm import W_N_DEFAULT
from ..lm import check_parameters as check_lm_parameters
from ..problem import Problem
from ..registry import register, register_unavailable
from ..result import IKResult, Status
from ..system import Counts, KnownSystem, System
from .chain import Chain, build_chain
from ..targets import _spatialmath
from .starts import draw_box

#: status codes of the compiled solve, in order
STATUSES = (Status.CONVERGED, Status.MAX_ITER, Status.SINGULAR, Status.DIVERGED, Status.STALLED,
            Status.NO_PROGRESS)
STATUS_MESSAGES = ("", "no convergence in {max_iter} joint updates", "G G^T + lambda I is "
                   "numerically singular", "error exceeds the divergence bound", "the step leaves "
                   "q unchanged (cut to zero by the joint limits)", "no progress: the error fell "
                   "less than 1/ratio over the last window of joint updates")
SUGIHARA, CHAN, NEWTON = 0, 1, 2
BAD_START, REFUTED, BAD_TARGET, PAUSED = 6, 7, 8, 9
#: evaluations (forward kinematics: attempt starts and joint updates) per compiled call: every
#: solve runs in slices of at most SLICE_MAX (a few milliseconds), returning to Python between
#: them, which handles a pending signal there (Ctrl-C ends any solve within a slice).  With a
#: time limit the first slice makes 1 (as :class:`methods.base.Progress`, which reads the
#: clock after update 1), each next one 8x more up to SLICE_MAX, the clock read between them
SLICE_MAX = 4096
#: the caps of a solve's budget (a named error past them, instead of hours or a MemoryError):
#: attempts after the first, joint updates per attempt, the no-progress window (its ring of
#: window + 1 errors is allocated per solve; a window beyond the trace's rows is meaningless)
MAX_RESTARTS = 10 ** 9
MAX_ITER = 10 ** 9
MAX_WINDOW = 10_000
#: floats of a compiled solve's ``out`` after q (as ``_jit.OUT``)
OUT = 8
NORM_CODES = {"2": 0, "inf": 1, "1": 2}
STALL_WINDOW, STALL_RATIO = 5, 10 ** -0.5
#: the pose task's window: 5 cut panda pose success on the tuning split (294/300 vs 298/300
#: without the test), 10 keeps it (298/300) at half the updates (40 vs 79 per target)
POSE_STALL_WINDOW = 10
#: the pose task's ratio (as the position task's unless set).  methods.solve's default sets
#: window 4 and ratio 0.9 with clamp and polish (a pose attempt whose error fell less than 10 %
#: over 4 updates, a joint-limit trap, ends): on the tuning split panda pose 26.4 -> 23.0
#: evaluations a target at equal success (2997/3000); the registered defaults stay, as that
#: setting cost kernel-newton success (96.8 -> 94.5 % of 2,000) and kernel-lm:w=0.1's some
POSE_STALL_RATIO = STALL_RATIO
#: the pose task's joint-limit trap test (``pose_held_joints`` > 0): an attempt with that many
#: joints held at a bound ends at the first update whose progress error is not below this
#: ratio times the attempt's smallest before it (see :func:`._jit.run`)
POSE_HELD_RATIO = 0.9
#: kernel method -> the Python method of the same rule (what methods.solve falls back to)
KERNEL_METHODS = {"kernel-lm": "lm", "kernel-newton": "newton-const"}
_HAS_RESTARTS_COUNT = "restarts" in {f.name for f in dataclasses.fields(Counts)}


def _c(x: Any) -> np.ndarray:
    """x as a writeable C-contiguous float array: the one layout the kernel is compiled for
    (numba compiles again for a read-only or Fortran-ordered array)."""
    return np.require(x, dtype=float, requirements=["C", "W"])


class KernelRun(NamedTuple):
    """What one compiled solve returns (see :func:`methods.kernel._jit.run`)."""

    status: Status
    q: np.ndarray
    attempts: int
    joint_updates: int
    jacobian_updates: int
    observations: int
    trace_q: np.ndarray
    trace_p: np.ndarray
    trace_jac: np.ndarray   # bool: a Jacobian was computed at this iterate
    trace_h: np.ndarray     # the step coefficient (alpha or h) that reached the iterate; nan at 0
    error: float            # final ||p_d - p|| (2-norm, or the problem's norm) [m]
    rot_error: float        # final ||log(R_d R^T)|| [rad] (0 for the position task)


class ArmKernel:
    """The compiled solve bound to one arm's :class:`Chain` (build with :func:`kernel_for`).

    Thread-safe: nothing is written to the object after construction; every call packs its
    target and takes its output buffer afresh, and passes the seed as an argument, so calls
    from several threads on one ArmKernel give the numbers of the same calls made serially."""

    def __init__(self, arm: Arm):
        from .cache import load

        self._jit = _jit = load()   # compiled (or loaded from numba's cache) at first use
        self.arm = arm
        self.chain: Chain = build_chain(arm)
        self.arrays = self.chain.arrays()
        self.lower, self.upper = np.array(arm.lower, float), np.array(arm.upper, float)
        self.draw_lo, self.draw_hi = draw_box(self.lower, self.upper)
        self.box = np.ascontiguousarray(np.stack([self.lower, self.upper, self.draw_lo, self.draw_hi]))
        self._eye = np.eye(3)
        self._run = _jit.run
        self.n = self.chain.dof
        self.k = int(self.chain.jtype.shape[0])
        self.wrap = periodic_joints(self.chain, self.lower, self.upper)

    def pack(self, *, tol: float, rot_tol: float, max_iter: int, restarts: int, limits: bool,
             rule: int, w: float, w_n: float, alpha: float, pose: bool,
             stall_window: int = STALL_WINDOW, stall_ratio: float = STALL_RATIO, norm: int = 0,
             after_step: bool = False, clamp: bool = False, polish: bool = False,
             held_joints: int = 0, held_ratio: float = 1.0,
             rot_weight: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """The settings packed as the compiled solve takes them (``fpar``, ``ipar``); a caller
        that solves many targets with the same settings packs once.  Raises
        :class:`InvalidProblem` for a budget beyond the caps (``MAX_RESTARTS``,
        ``MAX_ITER``, ``MAX_WINDOW``)."""
        check_budget(restarts=restarts, max_iter=max_iter, stall_window=stall_window)
        return (np.array([tol, rot_tol if pose else math.inf, w, w_n, alpha, stall_ratio, held_ratio,
                          rot_weight], float),
                np.array([pose, norm, after_step, max_iter, restarts, polish, limits, rule, stall_window,
                          clamp, held_joints], np.int64))

    def static(self, packed: tuple[np.ndarray, np.ndarray],
               box: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The arrays :func:`._jit.run` takes (``S`` float, ``I`` int64): the limits and draw
        box (``box``: 4 x n, default the arm's), the continuous joints, the packed settings and
        the chain."""
        fpar, ipar = packed
        jf, ji, endT = self.arrays
        box = self.box if box is None else box
        S = np.concatenate([box.reshape(-1), self.wrap, fpar, jf.reshape(-1), endT])
        I = np.concatenate([np.array([self.n, ji.shape[0]], np.int64), ipar, ji.reshape(-1)])
        return np.ascontiguousarray(S, float), np.ascontiguousarray(I, np.int64)

    def buffer(self, max_iter: int, window: int) -> np.ndarray:
        """A new output buffer for :func:`._jit.run` (see :func:`._jit.buffer_size`)."""
        return np.empty(self._jit.buffer_size(self.n, self.k, max_iter, window))

    def call(self, q0: np.ndarray, target: np.ndarray, rotation: np.ndarray | None,
             packed: tuple[np.ndarray, np.ndarray], seed: int,
             box: np.ndarray | None = None,
             time_limit: float | None = None) -> tuple[int, np.ndarray, np.ndarray]:
        """One compiled solve: (the loop's own status code, out, trace) as :func:`._jit.run`
        writes them (out = [q, attempts, joint updates, Jacobian updates, observations, trace
        length, errors, status]).  ``q0``: n floats (the kernel checks it is finite and,
        with limits, within them: :class:`InvalidProblem` otherwise); ``box``: [lower; upper;
        draw box] (default the arm's).  The solve runs in slices (:func:`run_sliced`), so
        Ctrl-C ends it within a slice; ``time_limit`` [s]: it ends with code PAUSED (status
        ``time_limit``) once the clock read after a slice passes it."""
        fpar, ipar = packed
        n = self.n
        S, I = self.static(packed, box)
        tgt = np.empty(12 if rotation is not None else 3)   # a fresh target: thread-safe
        tgt[:3] = target
        if rotation is not None:
            tgt[3:] = np.asarray(rotation, float).reshape(9)
        buf = self.buffer(int(ipar[3]), int(ipar[8]))
        code = run_sliced(self._run, _c(q0), tgt, int(seed), S, I, buf, time_limit)
        box = self.box if box is None else box
        if code == BAD_START:
            raise InvalidProblem(self.bad_start(q0, box[0], box[1], bool(ipar[6])))
        if code == BAD_TARGET:
            raise InvalidProblem("target must be 3 finite coordinates [m] and the rotation a 3 x 3 "
                                 f"rotation matrix, got {np.asarray(target).tolist()} and "
                                 f"{None if rotation is None else np.asarray(rotation).tolist()}")
        rows = self._jit.trace_rows_py(int(ipar[3]))
        o = n + self._jit.OUT
        out = buf[:o]
        trace = buf[o:o + rows * (n + 5)].reshape(rows, n + 5)
        return (PAUSED if code == PAUSED else int(out[n + 7])), out, trace

    def result(self, name: str, code: int, out: np.ndarray, trace: np.ndarray, wall: float,
               params: dict[str, Any], max_iter: int) -> IKResult:
        """The :class:`IKResult` of :meth:`call`'s output (reduced trace: the last attempt,
        at most ``_jit.TRACE_ROWS`` rows)."""
        n = self.n
        attempts, updates, jacs, obs, L, e = out[n:n + 6].tolist()
        attempts = int(attempts)
        tr = trace[:int(L)]
        if code == PAUSED:
            status, message = Status.TIME_LIMIT, "time limit reached"
        else:
            status = STATUSES[code]
            message = STATUS_MESSAGES[code].format(max_iter=max_iter) if code else ""
        if attempts > 1:
            message = f"{attempts} attempts ({attempts - 1} restarts); last: {message or 'converged'}"
        counts = (Counts(int(updates), int(jacs), int(obs), restarts=attempts - 1)  # type: ignore[call-arg]
                  if _HAS_RESTARTS_COUNT else Counts(int(updates), int(jacs), int(obs)))
        return IKResult(
            method=name, system="known", status=status, q=out[:n], r=tr[-1, n:n + 3],
            error=e, counts=counts, trace_q=tr[:, :n], trace_r=tr[:, n:n + 3], trace_h=tr[:, n + 4],
            trace_renewed=tr[:, n + 3] > 0, wall_time_s=wall, message=message, params=params,
        )

    def run(self, q0: np.ndarray, target: np.ndarray, rotation: np.ndarray | None, *, tol: float,
            rot_tol: float, max_iter: int, restarts: int, seed: int, limits: bool, rule: int,
            w: float, w_n: float, alpha: float, stall_window: int = STALL_WINDOW,
            stall_ratio: float = STALL_RATIO, lower: np.ndarray | None = None,
            upper: np.ndarray | None = None, norm: int = 0, after_step: bool = False,
            clamp: bool = False, time_limit: float | None = None, polish: bool = False,
            held_joints: int = 0, held_ratio: float = 1.0, rot_weight: float = 1.0) -> KernelRun:
        """One compiled solve, its output unpacked (for tests and :class:`KernelMethod`)."""
        box = None
        if lower is not None or upper is not None:
            lo = self.lower if lower is None else lower
            hi = self.upper if upper is None else upper
            box = np.ascontiguousarray(np.stack([lo, hi, *draw_box(lo, hi)]), dtype=float)
        packed = self.pack(tol=tol, rot_tol=rot_tol, max_iter=max_iter, restarts=restarts,
                           limits=limits, rule=rule, w=w, w_n=w_n, alpha=alpha,
                           pose=rotation is not None, stall_window=stall_window,
                           stall_ratio=stall_ratio, norm=norm, after_step=after_step, clamp=clamp,
                           polish=polish, held_joints=held_joints, held_ratio=held_ratio,
                           rot_weight=rot_weight)
        code, out, trace = self.call(np.array(q0, dtype=float), np.asarray(target, float),
                                     None if rotation is None else np.asarray(rotation, float),
                                     packed, seed, box, time_limit)
        n = self.n
        attempts, updates, jacs, obs, L, e, ew = out[n:n + 7].tolist()
        tr = trace[:int(L)]
        status = Status.TIME_LIMIT if code == PAUSED else STATUSES[code]
        return KernelRun(status, out[:n], int(attempts), int(updates), int(jacs), int(obs),
                         tr[:, :n], tr[:, n:n + 3], tr[:, n + 3] > 0, tr[:, n + 4], e, ew)

    def bad_start(self, q0: np.ndarray, lower: np.ndarray, upper: np.ndarray, limits: bool) -> str:
        """What is wrong with a start the kernel refused (non-finite or outside the limits)."""
        q0 = np.asarray(q0, float)
        if not np.all(np.isfinite(q0)):
            return f"q0 has non-finite entries: {q0.tolist()}"
        bad = np.flatnonzero((q0 < lower - 1e-12) | (q0 > upper + 1e-12))
        j = int(bad[0])
        names = [self.arm.joint_names[i] for i in bad]
        return (f"start q0 is outside the joint limits at joint(s) {names}: q0[{j}] = {q0[j]:.6g} "
                f"not in [{lower[j]:.6g}, {upper[j]:.6g}]")

    def fk_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position [m], rotation, 6 x n world-aligned frame Jacobian) at user q."""
        G, R, p = np.empty((6, self.chain.dof)), np.empty((3, 3)), np.empty(3)
        self._jit.fk_and_jacobian(_c(q), G, R, p, *self.arrays)
        return p, R, G

    def one_step(self, q: np.ndarray, target: np.ndarray, rotation: np.ndarray | None, rule: int,
                 w: float, w_n: float, alpha: float) -> np.ndarray | None:
        """The unclipped step the solve takes from q (None: singular)."""
        dq = np.empty(self.chain.dof)
        pose = rotation is not None
        ok = self._jit.one_step(_c(q), _c(target),
                                _c(rotation) if pose else self._eye, pose, rule, float(w), float(w_n),
                                float(alpha), dq, *self.arrays)
        return dq if ok else None


_MISSING = object()
_SE3 = pin.SE3
_new = object.__new__
_LAZY = ("method", "system", "status", "q", "r", "error", "counts", "trace_q", "trace_r", "trace_h",
         "trace_renewed", "wall_time_s", "message", "params", "trace_secant", "rot_error")


class KernelResult(IKResult):
    """The :class:`IKResult` of :class:`FastKernel`: the same fields, each cut from the
    kernel's output buffer when first read (``q``, ``r`` and the traces are views of it) --
    a solve costs a few microseconds, and building fifteen fields, five trace arrays and a
    message the caller may never read would double that.  Assigning a field works as on an
    IKResult; so does ``dataclasses.replace`` (its copy has every field set)."""

    def __init__(self, *args: Any, _fast: tuple | None = None, **kwargs: Any):
        if _fast is None:   # dataclasses.replace, copy: an ordinary IKResult
            IKResult.__init__(self, *args, **kwargs)
            return
        # (the FastKernel, its output buffer, the status code, wall time [s])
        self.__dict__["_f"] = _fast

    def __reduce__(self) -> tuple:
        """Pickle and copy as an ordinary :class:`IKResult` with every field read (the
        output buffer and the :class:`FastKernel` stay behind)."""
        return (_ikresult, (), {f.name: getattr(self, f.name) for f in dataclasses.fields(IKResult)})

    def _trace(self) -> np.ndarray:
        fast, buf = self.__dict__["_f"][:2]
        n = fast.n
        L = int(buf[n + 4])
        o = n + OUT
        return buf[o:o + L * (n + 5)].reshape(L, n + 5)

    def _compute(self, name: str) -> Any:
        fast, buf, code, wall = self.__dict__["_f"]
        n = fast.n
        if name == "q":
            return buf[:n]
        if name == "status":
            return STATUSES[code] if code < BAD_START else Status.MAX_ITER
        if name == "error":
            return float(buf[n + 5])
        if name == "rot_error":
            return float(buf[n + 6]) if fast.pose else None
        if name == "method":
            return fast.name
        if name == "system":
            return "known"
        if name == "wall_time_s":
            return wall
        if name == "params":
            return dict(fast.params)
        if name == "counts":
            a, u, j, o = (int(x) for x in buf[n:n + 4].tolist())
            return (Counts(u, j, o, restarts=a - 1)  # type: ignore[call-arg]
                    if _HAS_RESTARTS_COUNT else Counts(u, j, o))
        if name == "message":
            attempts = int(buf[n])
            if code == REFUTED:
                lo, hi = fast.limits
                q = buf[:n]
                viol = max(float(np.maximum(lo - q, q - hi).max()), 0.0)
                message = (f"the loop reported convergence but the final check refutes it: position "
                           f"error {buf[n + 5]:.3g} m, rotation error {buf[n + 6]:.3g} rad, limit "
                           f"violation {viol:.3g}")
            else:
                message = STATUS_MESSAGES[code].format(max_iter=fast.max_iter) if code else ""
            if attempts > 1:
                message = f"{attempts} attempts ({attempts - 1} restarts); last: {message or 'converged'}"
            return message
        tr = self._trace()
        if name == "r":
            return tr[-1, n:n + 3]
        if name == "trace_q":
            return tr[:, :n]
        if name == "trace_r":
            return tr[:, n:n + 3]
        if name == "trace_h":
            return tr[:, n + 4]
        if name == "trace_renewed":
            return tr[:, n + 3] > 0
        return np.zeros(tr.shape[0], bool)   # trace_secant: the kernels make no secant updates


def _lazy(name: str) -> property:
    key = "_lazy_" + name

    def get(self: KernelResult) -> Any:
        v = self.__dict__.get(key, _MISSING)
        if v is _MISSING:
            v = self.__dict__[key] = self._compute(name)
        return v

    def set_(self: KernelResult, value: Any) -> None:
        self.__dict__[key] = value

    return property(get, set_)


for _name in _LAZY:
    setattr(KernelResult, _name, _lazy(_name))


def _ikresult() -> IKResult:
    """An empty IKResult for :meth:`KernelResult.__reduce__` (its state then set)."""
    return _new(IKResult)


class FastKernel:
    """The public fast path of :func:`methods.solve` for one (arm, kernel method, settings):
    everything that does not change from call to call (the method's rule, the packed
    settings, the chain, the limits) is validated and packed once, at construction; a call
    checks only what it is given (target, rotation, q0, seed) and makes one compiled call,
    :func:`._jit.run`, whose final check decides ``converged`` (see there).

    :meth:`__call__` returns None when an input needs the full path of :func:`methods.solve`
    (a form other than a float array, a start or target the kernel refuses): that path then
    validates it and raises the error that names the problem.
    """

    def __init__(self, method: "KernelMethod", arm: Arm, *, tol: float, rot_tol: float,
                 max_iter: int, restarts: int, limits: bool, pose: bool):
        self.arm, self.pose, self.name = arm, pose, method.name
        self.kernel = kernel_for(arm)
        _jit = self.kernel._jit
        code, w, w_n, alpha = method.rule()
        packed = self.kernel.pack(tol=tol, rot_tol=rot_tol, max_iter=max_iter, restarts=restarts,
                                  limits=limits, rule=code, w=w, w_n=w_n, alpha=alpha, pose=pose,
                                  stall_window=method.window(pose), stall_ratio=method.ratio(pose),
                                  clamp=bool(method.clamp), polish=bool(method.polish),
                                  **method.pose_terms(pose))
        self.S, self.I = self.kernel.static(packed)
        self.n = self.kernel.n
        self.size = _jit.buffer_size(self.n, self.kernel.k, max_iter, method.window(pose))
        self.max_iter = max_iter
        self.limits = (self.kernel.lower, self.kernel.upper)
        self.params = method.params()
        self._run = _jit.run
        self._entry = compiled_entry(_jit.run)
        self._empty = np.empty(0)
        self.pool = new_pool(self.size)
        #: a third buffer, used when both of ``pool`` are held (a caller that keeps its
        #: results): its output is copied into a compact array the result keeps
        self.scratch = [np.empty(self.size)]
        #: the target vector of each buffer (pool 0, pool 1, scratch): owned with it
        self.slots = [target_slot(pose) for _ in range(3)]
        #: what :func:`methods.solve` needs to make the commonest calls itself (position task:
        #: an array, list or tuple target), as this call would (None for the pose task); the
        #: last item is n + OUT (out's length: the trace length at n + 4, its rows n + 5 wide)
        self.inline = None if pose else (self._entry, self.S, self.I, self.pool, self.scratch,
                                         self.slots, self._empty, self, self.n + OUT)

        self.call = self._closure()

    def _closure(self) -> Any:
        """The call as a closure over its constants (locals are faster than attributes, and a
        call that follows other work finds few of them in the CPU's caches: every object the
        Python side touches costs there).

        It takes the target in the common forms of :mod:`methods.targets` (a float64 array, a
        list or tuple of 3 real numbers, a float64 4 x 4 matrix, a ``pinocchio.SE3``, a
        spatialmath ``SE3``; ``rotation`` a float64 3 x 3 array) and reads it straight into the
        target vector of its output buffer's slot (:func:`target_slot`; a float64 array
        position target is passed as it is), then calls :func:`._jit.run`'s
        compiled entry point directly (:func:`compiled_entry`), so the array types numba's
        dispatcher would check are checked here first: ``q0`` and the target must be native
        float64 ndarrays (``q0`` 1-D and C-contiguous; anything else goes to the full path,
        which converts or refuses it).

        The output buffer: one of the pool's two that nothing else holds (by reference
        count, :func:`take_buffer`), so ``res = solve(...)`` in a loop never allocates; when
        both are held (a caller that keeps its results) the scratch buffer, whose used part
        (out and the last attempt's trace rows, about 1 KB) is then copied for the result --
        a fresh full-size buffer per kept result cost 3-4 us on a cold cache (new memory);
        only when the scratch one is held too (threads) a new one.

        Thread-safe: the closure's constants are only read; a slot's target vector is written
        only by the caller that holds its buffer, the seed is an argument, so calls from
        several threads give the numbers of the same calls made serially.  The solve runs in
        slices of ``SLICE_MAX`` evaluations (one call for all but the longest solves), Python
        handling signals between them: Ctrl-C ends it."""
        run, S, I, size, empty, pose = self._entry, self.S, self.I, self.size, self._empty, self.pose
        fast, pool, scratch, slots = self, self.pool, self.scratch, self.slots
        clock, ndarray, refs, new, SE3 = time.perf_counter, np.ndarray, sys.getrefcount, np.empty, _SE3
        slice_, paused, idx, n = SLICE_MAX, PAUSED, _POSE_INDEX, self.n
        rows_at, out, row = n + 4, n + OUT, n + 5
        triple = _triple

        def call(target: Any, rotation: Any, q0: Any, seed: int) -> KernelResult | None:
            if q0 is None:
                q0 = empty
            elif (type(q0) is not ndarray or q0.dtype is not F64 or q0.ndim != 1
                  or q0.strides[0] != 8):
                return None
            # a buffer nothing else holds (its refcount: the list's slot, this name, the argument)
            k, buf = 0, pool[0]
            if refs(buf) > 3:
                k, buf = 1, pool[1]
                if refs(buf) > 3:
                    k, buf = 2, scratch[0]
                    if refs(buf) > 3:
                        k, buf = 3, new(size)
            slot = slots[k] if k < 3 else target_slot(pose)
            t = type(target)
            if not pose:
                if t is ndarray:
                    if target.dtype is not F64 or target.ndim != 1 or target.strides[0] != 8:
                        return None
                    tv = target
                elif (t is list or t is tuple) and rotation is None:
                    if not triple(target, slot):
                        return None
                    tv = slot
                else:
                    return None
            else:
                tv, P, R, tail, v16 = slot
                if t is ndarray and target.dtype is F64:
                    if target.shape == (4, 4) and rotation is None:
                        target.take(idx, out=v16)   # [p, R row-major, last row]
                        a, b, c, d = tail.tolist()
                        if not (a == 0.0 and b == 0.0 and c == 0.0 and d == 1.0):
                            return None
                        rotation = R
                    elif target.shape == (3,):
                        P[...] = target
                    else:
                        return None
                elif t is SE3 and rotation is None:
                    P[...] = target.translation
                    R[...] = target.rotation
                    rotation = R
                elif t is list or t is tuple:
                    if not triple(target, P):
                        return None
                elif rotation is None and t.__module__.startswith("spatialmath"):
                    A = _spatialmath(target)
                    if type(A) is not ndarray or A.dtype is not F64 or A.shape != (4, 4):
                        return None
                    A.take(idx, out=v16)
                    a, b, c, d = tail.tolist()
                    if not (a == 0.0 and b == 0.0 and c == 0.0 and d == 1.0):
                        return None
                    rotation = R
                else:
                    return None
                if rotation is not R:
                    if type(rotation) is not ndarray or rotation.dtype is not F64 or rotation.shape != (3, 3):
                        return None
                    R[...] = rotation
            try:   # shapes, finiteness and limits are checked inside (a huge seed: OverflowError)
                t0 = clock()
                code = run(q0, tv, seed, S, I, buf, slice_, False, 0)
                while code == paused:   # Python handles a pending Ctrl-C here
                    code = run(q0, tv, seed, S, I, buf, slice_, True, 0)
                wall = clock() - t0
            except (TypeError, ValueError, OverflowError):
                return None
            if code >= BAD_START and code != REFUTED:
                return None
            if k == 2:   # the scratch buffer: the result keeps a copy of what it reads (out and
                # the trace rows written: a kept result's memory is new memory, each page of it
                # a page fault, so the fewer bytes the better)
                buf = buf[:out + int(buf.item(rows_at)) * row].copy()
            res = _new(KernelResult)   # the lazy fields read _f (KernelResult.__init__ is for copies)
            res._f = (fast, buf, code, wall)
            return res

        return call

    def __call__(self, target: np.ndarray, rotation: Any, q0: Any, seed: int) -> KernelResult | None:
        """One solve; ``target`` an ndarray, ``seed`` an int >= 0 (the caller checks these)."""
        return self.call(target, rotation, q0, seed)


def periodic_joints(chain: Chain, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """1.0 at the user coordinates whose angle may be moved by 2 pi within the limits: every
    chain joint they drive is revolute with multiplier +-1 (so the end frame is 2 pi periodic
    in them) and upper - lower >= 2 pi (continuous joints, [-pi, pi], and e.g. ur5's and
    xarm7's [-2 pi, 2 pi]); 0.0 elsewhere."""
    wrap = np.zeros(chain.dof)
    for i in range(chain.dof):
        mine = chain.qidx == i
        if (mine.any() and np.all(chain.jtype[mine] == 0) and np.all(np.abs(chain.mult[mine]) == 1.0)
                and upper[i] - lower[i] >= 2 * np.pi - 1e-9):
            wrap[i] = 1.0
    return wrap


def run_sliced(run: Any, q0: np.ndarray, target: np.ndarray, seed: int, S: np.ndarray, I: np.ndarray,
               buf: np.ndarray, time_limit: float | None = None) -> int:
    """:func:`._jit.run` in slices of joint updates (see ``SLICE_MAX``): Python handles
    signals between slices (Ctrl-C raises KeyboardInterrupt there), and with ``time_limit``
    [s] the clock is read between them (slices of 1, 8, 64, ... evaluations), returning
    PAUSED once it has passed.  The numbers are those of one call."""
    if time_limit is None:
        code = run(q0, target, seed, S, I, buf, SLICE_MAX, False, 0)
        while code == PAUSED:
            code = run(q0, target, seed, S, I, buf, SLICE_MAX, True, 0)
        return code
    deadline = time.perf_counter() + time_limit
    budget = 1
    code = run(q0, target, seed, S, I, buf, budget, False, 0)
    while code == PAUSED and time.perf_counter() < deadline:
        budget = min(8 * budget, SLICE_MAX)
        code = run(q0, target, seed, S, I, buf, budget, True, 0)
    return code


def check_budget(*, restarts: int, max_iter: int, stall_window: int,
                 error: type[Exception] = InvalidProblem) -> None:
    """Raise ``error`` naming the parameter when a budget is not an integer within its cap
    (0 <= restarts <= MAX_RESTARTS, 1 <= max_iter <= MAX_ITER, 0 <= stall_window <=
    MAX_WINDOW)."""
    for name, v, least, most in (("restarts", restarts, 0, MAX_RESTARTS),
                                 ("max_iter", max_iter, 1, MAX_ITER),
                                 ("stall_window", stall_window, 0, MAX_WINDOW)):
        if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and least <= v <= most):
            raise error(f"{name} must be an integer in [{least}, {most:_}], got {v!r}")


def new_pool(size: int, slots: int = 2) -> list[np.ndarray]:
    """Output buffers for :func:`take_buffer`: two, so that ``res = solve(...)`` in a loop
    (the last result alive during the next call) never allocates."""
    return [np.empty(size) for _ in range(slots)]


def take_buffer(pool: list[np.ndarray], size: int, _refs: Any = sys.getrefcount) -> np.ndarray:
    """An output buffer for one compiled call: a buffer of ``pool`` that nothing else holds,
    or a new one (which then takes slot 0; the old one stays with whoever holds it).

    A :class:`KernelResult` keeps its buffer (its fields are views of it), so a buffer is
    free exactly when its reference count is the pool's slot, this function's name and
    ``getrefcount``'s argument: no result, no view of one, no copy of one holds it.  A result
    is therefore never overwritten by a later call (threads too: a caller's own name counts
    while it holds the buffer, and the compiled call keeps the GIL).  Why a pool: after a
    call of another library (pink, in the bench) the caches are cold and ``np.empty`` alone
    took 3.5-4 us of a 15.9 us ur5 call (11.9 us with a free buffer)."""
    for k in range(len(pool)):
        buf = pool[k]
        if _refs(buf) <= 3:
            return buf
    buf = pool[0] = np.empty(size)
    return buf


#: the dtype the compiled entry takes (native float64: one object, compared by identity)
F64 = np.dtype(np.float64)

#: where the pose target vector [p, R row-major] and the last row are in a row-major 4 x 4
#: homogeneous matrix (one ``take`` fills a slot's 16 floats)
_POSE_INDEX = np.array([3, 7, 11, 0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, 15], np.intp)


def target_slot(pose: bool) -> Any:
    """The target vector of one output buffer, as the compiled call takes it: 3 floats
    (position), or for the pose task (v, P, R, tail, v16): v = [p, R row-major] (12 floats,
    the first of v16, whose last 4, ``tail``, take a 4 x 4 matrix's last row), P and R views of
    its position and 3 x 3 rotation."""
    if not pose:
        return np.empty(3)
    v16 = np.empty(16)
    return v16[:12], v16[:3], v16[3:12].reshape(3, 3), v16[12:], v16


def _triple(target: Any, into: np.ndarray) -> bool:
    """Write a list or tuple of 3 real numbers (float, int or numpy float64; not bool) into
    ``into``; False for anything else (the full path then converts or refuses it)."""
    if len(target) != 3:
        return False
    x, y, z = target
    if not (type(x) is float and type(y) is float and type(z) is float):
        for v in (x, y, z):   # real numbers only (a bool is an int: refused here, named later)
            if not (type(v) is float or type(v) is int or type(v) is np.float64):
                return False
        try:
            into[0], into[1], into[2] = float(x), float(y), float(z)
        except OverflowError:   # an int beyond the float range: the full path names it
            return False
        return True
    into[0] = x
    into[1] = y
    into[2] = z
    return True


def compiled_entry(dispatcher: Any) -> Any:
    """The compiled entry point of a numba function with one signature (``RUN_SIGNATURE``):
    the wrapper that unboxes the arguments and runs the machine code, without the dispatcher's
    type resolution in front of it; or the dispatcher itself where there is no such entry
    (``NUMBA_DISABLE_JIT``, another numba).

    Measured on ur5 in the bench's conditions (the call after a pink solve, caches cold):
    the dispatcher adds 1.2-1.6 us to a 12-13.5 us compiled call (0.2-0.3 us warm).  The
    entry point checks no types (numba's unboxing compares only the item size), so its
    caller must pass exactly the signature's types: :meth:`FastKernel._closure` does."""
    try:
        return dispatcher.overloads[dispatcher.signatures[0]].entry_point
    except (AttributeError, IndexError, KeyError):
        return dispatcher


_KERNELS = ArmCache()


def kernel_for(arm: Arm) -> ArmKernel:
    """The :class:`ArmKernel` of ``arm``, built once per Arm object (cached, bounded: see
    :mod:`methods.cache`)."""
    return _KERNELS.of(arm, ArmKernel)


def make_counts(run: KernelRun) -> Counts:
    if _HAS_RESTARTS_COUNT:
        return Counts(run.joint_updates, run.jacobian_updates, run.observations,
                      restarts=run.attempts - 1)  # type: ignore[call-arg]
    return Counts(run.joint_updates, run.jacobian_updates, run.observations)



def check_call(method: Method, problem: Problem, system: System, task: str | None) -> str:
    """The task of a compiled method's ``solve`` call (None: from the problem), checked: one
    the method supports, the known system (the kernel is compiled from the arm's model), a
    3-vector target, a rotation for the pose task."""
    if task is None:
        task = "pose" if problem.target_rotation is not None else "position"
    if task not in method.tasks:
        raise UnsupportedTask(f"method {method.name!r} supports task(s) {list(method.tasks)}, not {task!r}")
    if not isinstance(system, KnownSystem):
        raise InvalidProblem(f"method {method.name!r} is compiled from the arm's model; it runs on "
                             f"the known system only, not on {getattr(system, 'kind', system)!r}")
    if problem.target.shape != (3,):
        raise InvalidProblem(f"target must have 3 entries, got shape {problem.target.shape}")
    if task == "pose" and problem.target_rotation is None:
        raise InvalidProblem("task 'pose' needs problem.target_rotation (3 x 3)")
    return task


@dataclass
class KernelMethod(Method):
    """Common frame of the kernel methods: validation as :meth:`Method.solve`, then one
    compiled call.  A subclass gives its rule as (code, w, w_n, alpha)."""

    tasks = ("position", "pose")
    restarts: int = 0
    seed: int = 0
    stall_window: int = STALL_WINDOW
    stall_ratio: float = STALL_RATIO
    pose_stall_ratio: float = POSE_STALL_RATIO
    pose_stall_window: int = POSE_STALL_WINDOW
    clamp: bool = False
    polish: bool = False
    pose_held_joints: int = 0
    pose_held_ratio: float = POSE_HELD_RATIO
    rot_weight: float = 1.0

    def window(self, pose: bool) -> int:
        """The no-progress window of the task (0: off)."""
        return self.pose_stall_window if pose else self.stall_window

    def pose_terms(self, pose: bool) -> dict[str, Any]:
        """The pose task's own settings, as :meth:`ArmKernel.pack` takes them: the joint-limit
        trap test (``held_joints`` 0: off) and the rotation rows' weight; the position task has
        neither."""
        if not pose:
            return {"held_joints": 0, "held_ratio": 1.0, "rot_weight": 1.0}
        return {"held_joints": int(self.pose_held_joints), "held_ratio": float(self.pose_held_ratio),
                "rot_weight": float(self.rot_weight)}

    def ratio(self, pose: bool) -> float:
        """The no-progress ratio of the task."""
        return self.pose_stall_ratio if pose else self.stall_ratio

    def rule(self) -> tuple[int, float, float, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def params(self) -> dict[str, Any]:
        """The parameters (computed once: a kernel call is a few microseconds)."""
        cached = self.__dict__.get("_params_cache")
        if cached is None:
            cached = self.__dict__["_params_cache"] = super().params()
        return dict(cached)

    def _check_common(self) -> None:
        for name in ("restarts", "seed", "stall_window", "pose_stall_window", "pose_held_joints"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 0):
                raise InvalidParameter(f"parameter {name} must be an integer >= 0, got {v!r}")
        if self.seed > 2 ** 63 - 1:
            raise InvalidParameter(f"parameter seed must be an integer in [0, 2**63 - 1], got {self.seed!r}")
        for name, most in (("restarts", MAX_RESTARTS), ("stall_window", MAX_WINDOW),
                           ("pose_stall_window", MAX_WINDOW)):
            if getattr(self, name) > most:
                raise InvalidParameter(f"parameter {name} must be an integer in [0, {most:_}], "
                                       f"got {getattr(self, name)!r}")
        positive("stall_ratio", self.stall_ratio, at_most=1.0)
        positive("pose_stall_ratio", self.pose_stall_ratio, at_most=1.0)
        positive("pose_held_ratio", self.pose_held_ratio, at_most=1.0)
        positive("rot_weight", self.rot_weight)
        for name in ("clamp", "polish"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise InvalidParameter(f"parameter {name} must be true or false, got {getattr(self, name)!r}")

    def solve(self, problem: Problem, system: System, task: str | None = None) -> IKResult:
        task = check_call(self, problem, system, task)
        problem.check_start(system.lower, system.upper)
        rotation = problem.target_rotation if task == "pose" else None
        own = self.window(rotation is not None)   # the method's test, else the problem's
        window, ratio = (own, self.ratio(rotation is not None)) if own > 0 else (
            problem.progress_window or 0, problem.progress_ratio)
        kernel = kernel_for(system.arm)
        code, w, w_n, alpha = self.rule()
        t0 = time.perf_counter()
        run = kernel.run(
            np.array(problem.q0), problem.target, rotation,
            tol=problem.tol, rot_tol=problem.rot_tol, max_iter=problem.max_iter,
            restarts=self.restarts, seed=self.seed, limits=problem.enforce_limits, rule=code, w=w,
            w_n=w_n, alpha=alpha,
            stall_window=int(window), stall_ratio=float(ratio),
            lower=_c(system.lower),
            upper=_c(system.upper),
            norm=NORM_CODES[problem.norm], after_step=problem.stop_test == "after_step",
            clamp=bool(self.clamp), time_limit=problem.time_limit, polish=bool(self.polish),
            **self.pose_terms(rotation is not None),
        )
        wall = time.perf_counter() - t0
        return result_of(self.name, run, problem.max_iter, wall, self.params(), problem.time_limit)


def result_of(name: str, run: KernelRun, max_iter: int, wall: float,
              params: dict[str, Any], time_limit: float | None = None) -> IKResult:
    """The :class:`IKResult` of a compiled run (reduced trace: the last attempt)."""
    message = ""
    if run.status is Status.TIME_LIMIT:
        message = (f"time limit {time_limit:g} s reached after {run.joint_updates} joint updates "
                   f"(error {run.error:.6g})")
    elif run.status is not Status.CONVERGED:
        message = STATUS_MESSAGES[STATUSES.index(run.status)].format(max_iter=max_iter)
    if run.attempts > 1:
        message = f"{run.attempts} attempts ({run.attempts - 1} restarts); last: {message or 'converged'}"
    return IKResult(
        method=name, system="known", status=run.status, q=run.q, r=run.trace_p[-1],
        error=run.error, counts=make_counts(run), trace_q=run.trace_q, trace_r=run.trace_p,
        trace_h=run.trace_h, trace_renewed=run.trace_jac, wall_time_s=wall, message=message,
        params=params,
    )


@dataclass
class KernelLm(KernelMethod):
    """Levenberg-Marquardt (the rule of ``lm``, Sugihara / Chan-Lawrence), compiled whole.

    variant : "sugihara" (lambda = w E + w_n) or "chan-lawrence" (lambda = w E).
    w : weight of E in lambda [1/rad^2]; w_n : constant damping [m^2/rad^2] (Sugihara);
    alpha : step size in (0, 1].  restarts, seed : seeded restarts inside the call;
    stall_window, stall_ratio : the no-progress test (window 0: off); pose_stall_window,
    pose_stall_ratio : its
    window for the pose task.  pose_held_joints, pose_held_ratio : the pose task's joint-limit
    trap test (0: off): with at least that many joints held at a bound, an attempt ends at the
    first update whose progress error is not below pose_held_ratio times its smallest before it
    (two such updates in a row; never the last attempt).  rot_weight [m/rad] : the weight of the
    pose task's rotation rows in the step (it minimises ||f_p||^2 + rot_weight^2 ||f_w||^2; tol
    and rot_tol are tested on the unweighted errors).  clamp : hold the joints the step pushes
    beyond a bound they sit on, and solve the step again without them (see the module docstring;
    off by default: the rule of ``lm``).  polish : within 100 x tol (and rot_tol) of the target,
    take the undamped Newton step (lambda = 0, step 1; the damped step where that one is
    singular or a joint is held) instead of the damped one, whose constant damping w_n stalls an
    attempt a few tol short on tight tolerances (off by default: the rule of ``lm``).
    """

    variant: str = "sugihara"
    w: float = 1.0
    w_n: float = W_N_DEFAULT
    alpha: float = 1.0

    def __post_init__(self) -> None:
        check_lm_parameters(self.variant, self.w, self.w_n, self.alpha)   # lm's checks
        self._check_common()

    def rule(self) -> tuple[int, float, float, float]:
        return (SUGIHARA if self.variant == "sugihara" else CHAN), self.w, self.w_n, self.alpha


@dataclass
class KernelNewton(KernelMethod):
    """Pseudo-inverse Newton with constant h (the rule of ``newton-const``), compiled whole;
    default h = 1, the full Newton step.  Other parameters as ``kernel-lm``."""

    h: float = 1.0

    def __post_init__(self) -> None:
        positive("h", self.h, at_most=1.0)
        self._check_common()

    def rule(self) -> tuple[int, float, float, float]:
        return NEWTON, 0.0, 0.0, self.h


def register_methods(unavailable_reason: str) -> None:
    """Register the kernel methods, or record them as unavailable with the reason."""
    if unavailable_reason:
        for name in KERNEL_METHODS:
            register_unavailable(name, unavailable_reason)
        return
    register("kernel-lm", description="Levenberg-Marquardt (Sugihara / Chan-Lawrence), whole solve "
             "compiled (numba)", tasks=("position", "pose"), systems=("known",))(KernelLm)
    register("kernel-newton", description="pseudo-inverse Newton, constant h (default 1), whole "
             "solve compiled (numba)", tasks=("position", "pose"), systems=("known",))(KernelNewton)
