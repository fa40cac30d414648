"""Deviation of the path the end point actually takes from the straight start-target line.

The arm moves along the joint-space segment between consecutive iterates, so the end point's
path is g(q_k + t (q_{k+1} - q_k)), t in [0, 1], not the polyline through the iterates.
:func:`path_deviation` samples that path and returns the largest distance from the line.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from . import linalg


def line_distances(r: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances [m] of the points ``r`` (k x 3, or one point) from the infinite line through
    a and b (from a itself when a = b)."""
    r = np.atleast_2d(np.asarray(r, float))
    u = np.asarray(b, float) - np.asarray(a, float)
    w = r - a
    n = linalg.norm(u)
    if n == 0.0:
        return np.linalg.norm(w, axis=1)
    u = u / n
    return np.linalg.norm(w - np.outer(linalg.matvec(w, u), u), axis=1)


def _sampled_max(fk: Callable[[np.ndarray], np.ndarray], Q: np.ndarray, a: np.ndarray,
                 b: np.ndarray, pieces: int) -> float:
    t = np.linspace(0.0, 1.0, pieces + 1)[1:-1]
    worst = 0.0
    for q0, q1 in zip(Q[:-1], Q[1:]):
        pts = np.array([fk(q0 + s * (q1 - q0)) for s in t])
        worst = max(worst, float(line_distances(pts, a, b).max()))
    return worst


def path_deviation(
    fk: Callable[[np.ndarray], np.ndarray], trace_q: np.ndarray, a: np.ndarray, b: np.ndarray,
    samples: int | None = None, rel_tol: float = 0.01, max_pieces: int = 256,
) -> tuple[float, float]:
    """(largest deviation along the path, largest deviation at the iterates) [m].

    ``fk`` maps q to the end point (e.g. ``Arm.fk``; not a counted observation), ``trace_q``
    are the iterates q_0..q_K, the line runs through ``a`` and ``b`` (start end point and
    target).  With ``samples`` given, each joint-space segment is sampled at that many
    points, end points included.  Without, each segment is cut into 2, 4, 8, ... pieces until
    the maximum changes by less than ``rel_tol`` (1 %), at most ``max_pieces``.
    """
    Q = np.asarray(trace_q, float)
    at_iterates = float(line_distances(np.array([fk(q) for q in Q]), a, b).max())
    if len(Q) < 2:
        return at_iterates, at_iterates
    if samples is not None:
        return max(at_iterates, _sampled_max(fk, Q, a, b, max(int(samples), 2) - 1)), at_iterates
    prev = max(at_iterates, _sampled_max(fk, Q, a, b, 2))
    pieces = 4
    while pieces <= max_pieces:
        cur = max(at_iterates, _sampled_max(fk, Q, a, b, pieces))
        if abs(cur - prev) <= rel_tol * max(cur, 1e-15):
            return cur, at_iterates
        prev, pieces = cur, 2 * pieces
    return prev, at_iterates
