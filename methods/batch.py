"""``methods.solve_many``: many targets in one call, a compiled loop threaded over them.

>>> import methods, numpy as np
>>> res = methods.solve_many("panda", np.array([[0.4, 0.2, 0.5], [0.3, -0.2, 0.6]]))  # doctest: +SKIP
>>> res.converged, res.q, res.frame()                                                 # doctest: +SKIP

Row i is the call ``methods.solve(arm, targets[i], rotation=rotations[i], q0=q0[i],
method=method, tol=tol, rot_tol=rot_tol, restarts=restarts, max_iter=max_iter,
seed=row_seed(seed, i), limits=limits)``: the same q bit for bit, the same status and
counts, whatever the number of threads (tested for 1 and 2).  Row seeds (:func:`row_seed`):

    seed_i = splitmix64(seed + (i + 1) gamma) >> 1,   gamma = 0x9E3779B97F4A7C15,

the generator of :mod:`methods.kernel.starts` (so neighbouring rows and neighbouring seeds get
unrelated restart streams), shifted to 63 bits (a valid ``seed`` of :func:`methods.solve`).

Kernel methods (the default, :data:`methods.solve.DEFAULT_METHOD`, and ``kernel-newton``): one
compiled loop over the targets (:func:`methods.kernel._jit.run_many`),
each row the compiled solve of :func:`methods.solve`'s fast path (:func:`methods.kernel._jit.run`),
the rows split into chunks run in parallel by numba's ``prange`` on ``threads`` threads
(default: numba's thread count, the machine's cores; numba's threading layer, OpenMP where it
is installed).  A batch of ``SPECIALIZED_ROWS`` rows or more runs on forward kinematics
compiled for its arm (:mod:`methods.kernel.specialize`: the same numbers bit for bit, in about
two thirds of the time; compiled once per machine).  Other methods (and the kernel methods
without numba) loop over the rows in Python, calling :func:`methods.solve`, behind the same API.

Before any work the whole batch is validated (targets, rotations, q0, the settings): a bad
row raises :class:`InvalidProblem` naming its index, and nothing runs.  A target beyond the
arm's reach (:func:`methods.solve.check_reach`, which makes :func:`methods.solve` raise
:class:`OutOfReach`) is not an error here: the row is not solved and gets status
``out_of_reach`` (a map over a box keeps its corners).

Bounded and interruptible: the compiled loop runs in slices of at most ``SLICE`` evaluations
(forward kinematics) per chunk, returning to Python between slices, where a pending signal is
handled (Ctrl-C raises KeyboardInterrupt) and the clock is read; with ``time_limit`` [s] the
rows not finished when it has passed get status ``time_limit`` (a row cut mid-solve keeps its
q and counts so far; a row never started its start q and zero counts, errors inf).

Thread-safe: a call writes only its own arrays; several Python threads may call at once
(numba's OpenMP and TBB layers allow concurrent parallel calls; its fallback ``workqueue``
layer does not, and numba then raises).  Under GNU OpenMP a process that has run a batch on 2
or more threads must not fork() without exec (the child is terminated); ``threads=1`` runs
:func:`methods.kernel._jit.run_many_serial` (no parallel region, the same numbers), after which
fork() is safe: start workers with ``spawn`` or ``forkserver``, and pass ``threads=1`` in
single-threaded workers.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from . import kernel
from .cache import LRU
from .errors import InvalidProblem, UnsupportedTask
from .result import Status
from .solve import _arm, _box, _int, _method, _tol, solve
from .targets import _rotation_of, _spatialmath, parse_target, real_array

_MASK = (1 << 64) - 1
_GAMMA = 0x9E3779B97F4A7C15
#: evaluations (forward kinematics) per chunk between two returns to Python (a few tens of
#: milliseconds on one thread): Ctrl-C and the time limit are seen within a slice
SLICE = 20_000
#: the fewest rows a batch has to run on forward kinematics compiled for its arm (see
#: :func:`_fk_address`): 10,000 panda position rows take about 30 ms, the compile about 2 s
#: once per machine
SPECIALIZED_ROWS = 1000
#: chunks per thread: rows are split into threads x CHUNKS_PER_THREAD chunks, handed out to the
#: threads one at a time (numba's parallel chunk size 1), so slow rows do not idle a thread
CHUNKS_PER_THREAD = 8
#: the dtype of BatchResult.status: fixed-width strings wide enough for every Status value
STATUS_DTYPE = f"<U{max(len(s.value) for s in Status)}"
#: the rotation test of a batch row (as :func:`methods.targets.rotation_matrix`)
ORTHO_TOL = 1e-6


#: (arm id, method and parameters, settings) -> (arm, S, I, buffer size, name): the packed
#: settings and chain a batch's compiled loop reads (read-only there, so shared by concurrent
#: batches), built once per settings: a small batch would otherwise spend most of its time on it
_STATICS = LRU(32)


def _statics(m: Any, a: Any, tol: float, rot_tol: float, max_iter: int, restarts: int, limits: bool,
             pose: bool) -> tuple[np.ndarray, np.ndarray, int, str, tuple]:
    from .kernel.methods import FastKernel

    key = (id(a), m.name, repr(sorted(m.params().items())), tol, rot_tol, max_iter, restarts, limits, pose)
    hit = _STATICS.get(key)
    if hit is None or hit[0] is not a:
        fast = FastKernel(m, a, tol=tol, rot_tol=rot_tol, max_iter=max_iter, restarts=restarts,
                           limits=limits, pose=pose)
        hit = (a, fast.S, fast.I, fast.size, fast.name, (*fast.kernel.arrays, fast.n))
        _STATICS.put(key, hit)
    return hit[1], hit[2], hit[3], hit[4], hit[5]


def _fk_address(chain: tuple, rows: int, arm_name: str) -> int:
    """The ``fk`` of :func:`methods.kernel._jit.run_many` for a batch of ``rows`` rows: the
    forward kinematics compiled for the arm's chain (:func:`methods.kernel.specialize.address`,
    the same numbers in about two thirds of the time; compiled once per machine, about 2 s,
    then loaded from the cache) when the batch has at least SPECIALIZED_ROWS rows, else 0 (the
    kernel's generic one: a small batch does not wait for a compile)."""
    if rows < SPECIALIZED_ROWS:
        return 0
    from .kernel import specialize

    jf, ji, endT, n = chain
    return specialize.address(jf, ji, endT, n, arm_name)


def row_seed(seed: int, i: int) -> int:
    """The seed of row i of a batch of stream ``seed``: splitmix64(seed + (i + 1) gamma) >> 1
    (see the module docstring); an integer in [0, 2**63 - 1]."""
    z = (seed + (i + 1) * _GAMMA) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    z ^= z >> 31
    return z >> 1


def row_seeds(seed: int, count: int) -> np.ndarray:
    """:func:`row_seed` of rows 0 .. count - 1, as int64 (vectorized; the same integers)."""
    with np.errstate(over="ignore"):
        z = np.uint64(seed) + (np.arange(1, count + 1, dtype=np.uint64) * np.uint64(_GAMMA))
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(1)).astype(np.int64)


@dataclass
class BatchResult:
    """What :func:`solve_many` returns: one row per target.

    q : (N, n) joint coordinates; converged : (N,) bool (the check of :func:`methods.solve`);
    status : (N,) the rows' :class:`Status` values as strings (``Status(res.status[i])``),
    ``out_of_reach`` for a row beyond the arm's reach (not solved); position_error [m] and,
    for the pose task, rotation_error [rad] (N,) at the returned q (None for the position
    task; inf for a row not solved); restarts, joint_updates, jacobian_updates,
    observations : (N,) counts per row (DESIGN.md's convention, summed over the row's
    attempts); seeds : (N,) the row seeds (:func:`row_seed`); wall_time_s : the whole call;
    threads : the threads the compiled loop ran on (1 for the Python loop).
    """

    arm: str
    method: str
    task: str
    q: np.ndarray
    converged: np.ndarray
    status: np.ndarray
    position_error: np.ndarray
    rotation_error: np.ndarray | None
    restarts: np.ndarray
    joint_updates: np.ndarray
    jacobian_updates: np.ndarray
    observations: np.ndarray
    seeds: np.ndarray
    wall_time_s: float = 0.0
    threads: int = 1
    joint_names: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.q.shape[0])

    @property
    def success(self) -> float:
        """The fraction of rows converged (nan for an empty batch)."""
        return float(self.converged.mean()) if len(self) else math.nan

    def frame(self) -> Any:
        """A pandas DataFrame, one row per target: status, converged, errors, counts, seed and
        q (one column per joint, named ``q_<joint>``)."""
        import pandas as pd

        cols: dict[str, Any] = {
            "status": self.status, "converged": self.converged, "position_error": self.position_error,
        }
        if self.rotation_error is not None:
            cols["rotation_error"] = self.rotation_error
        cols.update(restarts=self.restarts, joint_updates=self.joint_updates,
                    jacobian_updates=self.jacobian_updates, observations=self.observations,
                    seed=self.seeds)
        names = self.joint_names or [str(j) for j in range(self.q.shape[1])]
        for j, name in enumerate(names):
            cols[f"q_{name}"] = self.q[:, j]
        return pd.DataFrame(cols)


def _threads(threads: Any) -> int:
    """The thread count (default: numba's, the cores), validated."""
    import numba

    most = int(numba.config.NUMBA_NUM_THREADS)
    if threads is None:
        return most
    if not (isinstance(threads, numbers.Integral) and not isinstance(threads, bool) and 1 <= threads <= most):
        raise InvalidProblem(f"threads must be an integer in [1, {most}] (numba's thread count, set by the "
                             f"environment variable NUMBA_NUM_THREADS), got {threads!r}")
    return int(threads)


def _time_limit(v: Any) -> float | None:
    if v is None:
        return None
    if not (isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) and v > 0
            and math.isfinite(v)):
        raise InvalidProblem(f"time_limit must be a positive number of seconds or None, got {v!r}")
    return float(v)


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _check_rotations(R: np.ndarray, what: str) -> None:
    """Every R[i] a rotation (R^T R = I to 1e-6, det > 0): else name the first bad row."""
    bad = ~np.isfinite(R).all(axis=(1, 2))
    if bad.any():
        i = _first_bad(bad)
        raise InvalidProblem(f"{what}[{i}] has non-finite entries: {R[i].tolist()}")
    # R^T R - I from the columns' six dot products and det R = c0 . (c1 x c2), elementwise on
    # the nine entries as contiguous rows (no per-matrix LAPACK call: 0.03 against 0.6 us a row)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = np.ascontiguousarray(R.reshape(-1, 9).T)
    dev = np.zeros(R.shape[0])
    for d in (r00 * r00 + r10 * r10 + r20 * r20 - 1.0, r01 * r01 + r11 * r11 + r21 * r21 - 1.0,
              r02 * r02 + r12 * r12 + r22 * r22 - 1.0, r00 * r01 + r10 * r11 + r20 * r21,
              r00 * r02 + r10 * r12 + r20 * r22, r01 * r02 + r11 * r12 + r21 * r22):
        np.maximum(dev, np.abs(d), out=dev)
    det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
    bad = (dev > ORTHO_TOL) | ~(det > 0)
    if bad.any():
        i = _first_bad(bad)
        raise InvalidProblem(f"{what}[{i}] is not a rotation matrix (R^T R != I or det R <= 0): "
                             f"{R[i].tolist()}")


def _rows_of(targets: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """(P (N, 3), R (N, 3, 3) or None) from an (N, 3) or (N, 4, 4) array, else row by row."""
    if isinstance(targets, (str, bytes)):
        raise InvalidProblem(f"targets must be an (N, 3) or (N, 4, 4) array or a sequence of targets, "
                             f"got the string {targets!r}")
    A = None
    if isinstance(targets, np.ndarray) or (isinstance(targets, (list, tuple)) and targets
                                           and not isinstance(targets[0], pin.SE3)
                                           and _spatialmath(targets[0]) is None):
        try:
            A = np.asarray(targets)
        except (ValueError, TypeError):
            A = None   # ragged: row by row names the row
    if A is not None and A.dtype.kind != "O":   # object entries (SE3, huge ints): row by row
        A = real_array("targets", A)
        if A.ndim == 2 and A.shape[1] == 3:
            bad = None if np.isfinite(A).all() else ~np.isfinite(A).all(axis=1)   # rows: only if one is
            if bad is not None:
                i = _first_bad(bad)
                raise InvalidProblem(f"targets[{i}] has non-finite entries: {A[i].tolist()}")
            return np.ascontiguousarray(A), None
        if A.ndim == 3 and A.shape[1:] == (4, 4):
            bad = ~np.isfinite(A[:, :3, 3]).all(axis=1)
            if bad.any():
                i = _first_bad(bad)
                raise InvalidProblem(f"targets[{i}] position has non-finite entries: {A[i, :3, 3].tolist()}")
            bad = ~np.isclose(A[:, 3], [0.0, 0.0, 0.0, 1.0]).all(axis=1)
            if bad.any():
                i = _first_bad(bad)
                raise InvalidProblem(f"targets[{i}]: a 4 x 4 matrix must be homogeneous (last row "
                                     f"0 0 0 1), got last row {A[i, 3].tolist()}")
            R = np.ascontiguousarray(A[:, :3, :3])
            _check_rotations(R, "targets rotation")
            return np.ascontiguousarray(A[:, :3, 3]), R
        if A.shape != (0,):
            raise InvalidProblem(f"targets must be an (N, 3) or (N, 4, 4) array, got shape {A.shape}")
        return np.empty((0, 3)), None
    try:
        rows = list(targets)
    except TypeError:
        raise InvalidProblem(f"targets must be an (N, 3) or (N, 4, 4) array or a sequence of targets, "
                             f"got {type(targets).__name__}") from None
    P, Rs = np.empty((len(rows), 3)), []
    for i, t in enumerate(rows):
        try:
            p, R = parse_target(t)
        except InvalidProblem as exc:
            raise InvalidProblem(f"targets[{i}]: {exc}") from exc
        if i and (R is None) != (Rs[0] is None):
            raise InvalidProblem(f"targets[{i}] is a {'position' if R is None else 'pose'} target, "
                                 f"targets[0] a {'pose' if R is None else 'position'} one: one task per "
                                 f"batch")
        P[i] = p
        Rs.append(R)
    if not rows or Rs[0] is None:
        return P, None
    return P, np.ascontiguousarray(np.stack(Rs))


def _rotations(rotations: Any, N: int) -> np.ndarray:
    """(N, 3, 3) rotations from an (N, 3, 3) or a (3, 3) array (every row) or a sequence of
    rotations in any form of ``rotation=`` (array, SE3, SO3)."""
    if isinstance(rotations, (str, bytes)):
        raise InvalidProblem(f"rotations must be (N, 3, 3) rotation matrices, got the string {rotations!r}")
    if isinstance(rotations, np.ndarray) or (isinstance(rotations, (list, tuple)) and rotations
                                             and not isinstance(rotations[0], pin.SE3)
                                             and _spatialmath(rotations[0]) is None):
        R = real_array("rotations", rotations)
        if R.shape == (3, 3):
            R = np.broadcast_to(R, (N, 3, 3))
        if R.shape != (N, 3, 3):
            raise InvalidProblem(f"rotations must be ({N}, 3, 3) (one per target) or (3, 3), got shape "
                                 f"{R.shape}")
    else:
        try:
            rows = list(rotations)
        except TypeError:
            raise InvalidProblem(f"rotations must be (N, 3, 3) rotation matrices, got "
                                 f"{type(rotations).__name__}") from None
        if len(rows) != N:
            raise InvalidProblem(f"rotations has {len(rows)} entries for {N} targets")
        R = np.empty((N, 3, 3))
        for i, r in enumerate(rows):
            m = real_array(f"rotations[{i}]", _rotation_of(r))
            if m.shape != (3, 3):
                raise InvalidProblem(f"rotations[{i}] must be 3 x 3, got shape {m.shape}")
            R[i] = m
    R = np.ascontiguousarray(R, dtype=float)
    _check_rotations(R, "rotations")
    return R


def _starts(a: Any, q0: Any, N: int, limits: bool) -> np.ndarray | None:
    """(N, n) starts from (n,) (every row) or (N, n), validated; None: start 0 of each row's
    stream."""
    if q0 is None:
        return None
    Q = real_array("q0", q0)
    n = a.dof
    if Q.shape == (n,):
        Q = np.broadcast_to(Q, (N, n))
    if Q.shape != (N, n):
        raise InvalidProblem(f"q0 must be ({n},) or ({N}, {n}) joint coordinates for arm {a.name!r}, "
                             f"got shape {Q.shape}")
    # whole-array tests where every row is fine (the common case); the rows only if one is not
    fine = bool(np.isfinite(Q).all()) and (not limits or bool(((Q >= a.lower - 1e-12)
                                                              & (Q <= a.upper + 1e-12)).all()))
    bad = np.zeros(N, bool) if fine else ~np.isfinite(Q).all(axis=1)
    if bad.any():
        i = _first_bad(bad)
        raise InvalidProblem(f"q0[{i}] has non-finite entries: {Q[i].tolist()}")
    if limits and not fine:
        out = (Q < a.lower - 1e-12) | (Q > a.upper + 1e-12)
        bad = out.any(axis=1)
        if bad.any():
            i = _first_bad(bad)
            j = int(np.flatnonzero(out[i])[0])
            raise InvalidProblem(f"q0[{i}] is outside the joint limits at joint {a.joint_names[j]!r}: "
                                 f"q0[{i}][{j}] = {Q[i, j]:.6g} not in [{a.lower[j]:.6g}, {a.upper[j]:.6g}]")
    return np.ascontiguousarray(Q, dtype=float)


def solve_many(arm: Any, targets: Any, *, rotations: Any = None, q0: Any = None, method: str | None = None,
               tol: float = 1e-4, rot_tol: float = 1e-3, restarts: int = 20, max_iter: int = 30,
               seed: int = 0, limits: bool = True, threads: int | None = None,
               time_limit: float | None = None) -> BatchResult:
    """Solve every target of ``targets`` (see the module docstring): row i is
    :func:`methods.solve` of ``targets[i]`` with ``seed=row_seed(seed, i)``.

    targets : (N, 3) positions [m], (N, 4, 4) homogeneous matrices, or a sequence of any
        target form of :func:`methods.solve` (one task per batch).  rotations : (N, 3, 3)
        target orientations (or one 3 x 3 for every row, or a sequence of SE3 / SO3): the pose
        task.  q0 : (n,) for every row or (N, n); default start 0 of each row's stream.
    method, tol [m], rot_tol [rad], restarts, max_iter, limits : as :func:`methods.solve`.
    seed : the batch's stream (>= 0; row seeds by :func:`row_seed`).  threads : threads of the
    compiled loop, 1 .. numba's thread count (default that count); time_limit [s] : None or
    positive.  Raises :class:`InvalidProblem` (naming the bad row's index) before any work.
    """
    t_start = time.perf_counter()
    a = _arm(arm)
    tol, rot_tol = _tol("tol", tol), _tol("rot_tol", rot_tol)
    restarts, max_iter = _int("restarts", restarts, 0), _int("max_iter", max_iter, 1)
    seed = _int("seed", seed, 0)
    if limits is not True and limits is not False and not isinstance(limits, np.bool_):
        raise InvalidProblem(f"limits must be True or False, got {limits!r}")
    limits = bool(limits)
    deadline_s = _time_limit(time_limit)
    m = _method(method)
    kernel_method = isinstance(m, kernel.methods.KernelMethod)
    nthreads = _threads(threads) if kernel_method else 1
    if kernel_method:
        kernel.methods.check_budget(restarts=restarts, max_iter=max_iter, stall_window=m.window(False))
    P, R = _rows_of(targets)
    N = P.shape[0]
    if rotations is not None:
        if R is not None:
            raise InvalidProblem("rotations are given twice: by `rotations` and by the targets' own "
                                 "(4 x 4 or SE3); give one")
        R = _rotations(rotations, N)
    task = "pose" if R is not None else "position"
    if task not in m.tasks:
        raise UnsupportedTask(f"method {m.name!r} supports task(s) {list(m.tasks)}, not {task!r}")
    Q0 = _starts(a, q0, N, limits)
    seeds = row_seeds(seed, N)
    c = a.reach_center
    dx, dy, dz = np.ascontiguousarray((P - c).T)   # (x^2 + y^2) + z^2: the order of a sum over the row
    d = np.sqrt(dx * dx + dy * dy + dz * dz)
    far = d > a.reach + tol
    n = a.dof
    q = np.empty((N, n))
    err = np.full(N, math.inf)
    rot_err = np.full(N, math.inf) if R is not None else None
    counts = np.zeros((4, N), np.int64)   # restarts, joint updates, Jacobian updates, observations
    status = np.empty(N, dtype=STATUS_DTYPE)   # not object: 0.2 us a row; every row is written:
    status[far] = Status.OUT_OF_REACH.value    # the solved ones below, the others at the end
    converged = np.zeros(N, bool)
    done = far.copy()
    deadline = None if deadline_s is None else t_start + deadline_s
    name = m.name
    if kernel_method and N:
        name = _kernel_rows(m, a, P, R, Q0, seeds, far, tol, rot_tol, restarts, max_iter, limits, nthreads,
                            deadline, q, err, rot_err, counts, status, converged, done)
    elif N:
        for i in range(N):
            if far[i]:
                continue
            if deadline is not None and time.perf_counter() >= deadline:
                break
            res = solve(a, P[i], rotation=None if R is None else R[i], q0=None if Q0 is None else Q0[i],
                          method=method, tol=tol, rot_tol=rot_tol, restarts=restarts, max_iter=max_iter,
                          seed=int(seeds[i]), limits=limits)
            q[i], err[i], status[i], converged[i] = res.q, res.error, res.status.value, res.converged
            if rot_err is not None:
                rot_err[i] = res.rot_error
            c_ = res.counts
            counts[:, i] = (c_.restarts, c_.joint_updates, c_.jacobian_updates, c_.observations)
            done[i] = True
            name = res.method
    # rows not solved (beyond reach; not reached before the time limit): their start q
    lo, hi = _box(a)
    for i in np.flatnonzero(~done | far):
        if not done[i]:
            status[i] = Status.TIME_LIMIT.value
        q[i] = Q0[i] if Q0 is not None else kernel.starts.start(int(seeds[i]), 0, lo, hi)
    return BatchResult(arm=a.name, method=name, task=task, q=q, converged=converged,
                       status=status, position_error=err, rotation_error=rot_err,
                       restarts=counts[0], joint_updates=counts[1], jacobian_updates=counts[2],
                       observations=counts[3], seeds=seeds, wall_time_s=time.perf_counter() - t_start,
                       threads=nthreads, joint_names=list(a.joint_names))


def _kernel_rows(m: Any, a: Any, P: np.ndarray, R: np.ndarray | None, Q0: np.ndarray | None,
                 seeds: np.ndarray, far: np.ndarray, tol: float, rot_tol: float, restarts: int,
                 max_iter: int, limits: bool, threads: int, deadline: float | None, q: np.ndarray,
                 err: np.ndarray, rot_err: np.ndarray | None, counts: np.ndarray, status: np.ndarray,
                 converged: np.ndarray, done: np.ndarray) -> str:
    """The compiled loop (:func:`methods.kernel._jit.run_many`) over the rows within reach,
    in slices; fills the output arrays in place, returns the method's name."""
    import numba

    from .kernel import cache as kcache
    from .kernel.methods import BAD_START, OUT, PAUSED, REFUTED, STATUSES

    run_many = kcache.load_many(serial=threads == 1)   # one thread: no parallel region
    S, I, size, name, chain = _statics(m, a, tol, rot_tol, max_iter, restarts, limits, R is not None)
    N, n = P.shape[0], a.dof
    RR = np.empty((N, 0)) if R is None else R.reshape(N, 9)   # (both contiguous: validated so)
    Q0c = np.empty((N, 0)) if Q0 is None else Q0
    rows = np.flatnonzero(~far).astype(np.int64)
    fk = _fk_address(chain, len(rows), a.name)
    C = max(1, min(len(rows), threads * CHUNKS_PER_THREAD))
    bounds = np.linspace(0, len(rows), C + 1).round().astype(np.int64)
    cursor = bounds[:-1].copy()
    paused = np.zeros(C, np.int64)
    pobs = np.zeros(C, np.int64)
    bufs = np.empty((C, size))
    tgs = np.empty((C, 12))
    W = rot_err if rot_err is not None else np.empty(N)   # (position: the rotation error unused)
    codes = np.full(N, -1, np.int64)
    budget = SLICE if deadline is None else 64

    def loop(budget: int) -> None:
        while len(rows):
            left = run_many(Q0c, P, RR, seeds, S, I, bufs, tgs, rows, bounds, cursor, paused, pobs, budget,
                            q, err, W, counts, codes, fk)
            if left == 0 or (deadline is not None and time.perf_counter() >= deadline):
                break
            budget = min(8 * budget, SLICE)

    if threads == 1:   # the serial loop: no parallel region, no thread settings to set
        loop(budget)
    else:
        before = numba.get_num_threads()
        numba.set_num_threads(threads)
        try:
            with numba.parallel_chunksize(1):
                loop(budget)
        finally:
            numba.set_num_threads(before)
    for c in np.flatnonzero(paused):   # cut by the time limit mid-solve: its state so far
        i = rows[cursor[c]]
        o = bufs[c, :n + OUT]
        q[i], err[i], W[i] = o[:n], o[n + 5], o[n + 6]
        counts[:, i] = o[n:n + 4]
        counts[0, i] -= 1
        codes[i] = PAUSED
    solved = codes >= 0
    for i in np.flatnonzero(solved & (codes >= BAD_START) & (codes != REFUTED) & (codes != PAUSED)):
        raise InvalidProblem(f"targets[{i}]: the compiled solve refused the row (code {codes[i]}): "
                             f"target {P[i].tolist()}")
    # (q, the errors and the counts are written by the compiled loop itself)
    at = slice(None) if len(rows) == N and solved.all() else solved   # all solved: a slice, not a mask
    c = codes[at]
    names = np.array([s.value for s in STATUSES] + [Status.MAX_ITER.value] * 3 + [Status.TIME_LIMIT.value],
                     dtype=STATUS_DTYPE)   # codes 0-5, BAD_START, REFUTED, BAD_TARGET (refused above), PAUSED
    status[at] = names[c]
    converged[at] = c == 0
    done[at] = True
    return name
