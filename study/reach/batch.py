"""Many IK targets in one call: ``methods.solve_many`` where it exists, else a stand-in.

:func:`solve_many` has the signature and result fields of ``methods.solve_many`` (q (N, n),
converged (N,), status, error, rot_error).  STAND-IN, TO DELETE WHEN ``methods.solve_many``
LANDS: :func:`_loop` below calls :func:`methods.solve` once per row, row i with the seed
:func:`row_seed` (``solve_many``'s row seed, splitmix64(seed + (i + 1) gamma) >> 1, gamma =
0x9E3779B97F4A7C15), so that its rows are the rows ``solve_many`` promises (row i equals
``methods.solve`` with that seed) and the map keeps its bits when the real one lands.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

import methods


_MASK = (1 << 64) - 1
_GAMMA = 0x9E3779B97F4A7C15


def row_seed(seed: int, i: int) -> int:
    """The seed of row i of a batch of stream ``seed``: splitmix64(seed + (i + 1) gamma) >> 1."""
    z = (seed + (i + 1) * _GAMMA) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    z ^= z >> 31
    return z >> 1


@dataclass
class BatchResult:
    """The fields of ``methods.solve_many``'s result this study reads."""

    q: np.ndarray           # (N, n)
    converged: np.ndarray   # (N,) bool
    status: np.ndarray      # (N,) str
    error: np.ndarray       # (N,) position error [m]
    rot_error: np.ndarray   # (N,) rotation error [rad] (NaN for the position task)


def _loop(arm: Any, targets: np.ndarray, *, rotations: np.ndarray | None = None,
          q0: np.ndarray | None = None, method: str | None = None, tol: float = 1e-4,
          rot_tol: float = 1e-3, restarts: int = 20, max_iter: int = 30, seed: int = 0,
          limits: bool = True, threads: int | None = None) -> BatchResult:
    """STAND-IN for ``methods.solve_many`` (delete on merge): a Python loop of
    :func:`methods.solve`, row i with :func:`row_seed` (seed, i)."""
    targets = np.ascontiguousarray(targets, float)
    N = targets.shape[0]
    n = arm.dof
    Q = np.empty((N, n))
    conv = np.zeros(N, bool)
    status = np.empty(N, object)
    err, rerr = np.empty(N), np.full(N, np.nan)
    q0s = None if q0 is None else np.ascontiguousarray(np.broadcast_to(q0, (N, n)), float)
    rots = None if rotations is None else np.ascontiguousarray(rotations, float)
    for i in range(N):
        res = methods.solve(arm, targets[i], rotation=None if rots is None else rots[i],
                            q0=None if q0s is None else q0s[i], method=method, tol=tol,
                            rot_tol=rot_tol, restarts=restarts, max_iter=max_iter, seed=row_seed(seed, i),
                            limits=limits)
        Q[i], conv[i], status[i], err[i] = res.q, res.converged, str(res.status), res.error
        if res.rot_error is not None:
            rerr[i] = res.rot_error
    return BatchResult(Q, conv, status, err, rerr)


def solve_many(arm: Any, targets: np.ndarray, **kw: Any) -> BatchResult:
    """``methods.solve_many(arm, targets, **kw)`` if the library has it, else :func:`_loop`."""
    real = getattr(methods, "solve_many", None)
    if real is None:
        return _loop(arm, targets, **kw)
    res = real(arm, targets, **kw)
    N = len(res.q)
    pos = getattr(res, "position_error", None)
    rot = getattr(res, "rotation_error", None)
    return BatchResult(np.asarray(res.q), np.asarray(res.converged, bool),
                       np.asarray(getattr(res, "status", np.full(N, ""))),
                       np.full(N, np.nan) if pos is None else np.asarray(pos, float),
                       np.full(N, np.nan) if rot is None else np.asarray(rot, float))


def native() -> bool:
    """Whether ``methods.solve_many`` exists (False: the stand-in loop runs)."""
    return getattr(methods, "solve_many", None) is not None
