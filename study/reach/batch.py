"""Many IK targets in one call for the map: :func:`methods.solve_many`, its rows as arrays.

:func:`solve_many` forwards to ``methods.solve_many`` (row i equals :func:`methods.solve` with
the row seed :func:`methods.row_seed` (seed, i)) and keeps the fields the map reads: q (N, n),
converged (N,), status, error [m] and rot_error [rad] (NaN for the position task).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

import methods

row_seed = methods.row_seed


@dataclass
class BatchResult:
    """The fields of ``methods.solve_many``'s result this study reads."""

    q: np.ndarray           # (N, n)
    converged: np.ndarray   # (N,) bool
    status: np.ndarray      # (N,) str
    error: np.ndarray       # (N,) position error [m]
    rot_error: np.ndarray   # (N,) rotation error [rad] (NaN for the position task)


def solve_many(arm: Any, targets: np.ndarray, **kw: Any) -> BatchResult:
    """``methods.solve_many(arm, targets, **kw)``, as :class:`BatchResult`."""
    res = methods.solve_many(arm, targets, **kw)
    N = len(res.q)
    rot = res.rotation_error
    return BatchResult(np.asarray(res.q), np.asarray(res.converged, bool), np.asarray(res.status),
                       np.asarray(res.position_error, float),
                       np.full(N, np.nan) if rot is None else np.asarray(rot, float))
