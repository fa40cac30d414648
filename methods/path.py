"""Deviation of the path the end point actually takes from the straight start-target line.

The arm moves along the joint-space segment between consecutive iterates, so the end point's
path is g(q_k + t (q_{k+1} - q_k)), t in [0, 1], not the polyline through the iterates.
:func:`path_deviation` samples that path and returns the largest distance from the line.
"""

from __future__ import annotations

from typing import Callable

import numpy as np


def line_distances(r: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances [m] of the points ``r`` (k x 3) from the infinite line through a and b."""
    r = np.atleast_2d(np.asarray(r, float))
    u = np.asarray(b, float) - np.asarray(a, float)
    w = r - a
    n = float(np.linalg.norm(u))
    if n == 0.0:
        return np.linalg.norm(w, axis=1)
    u = u / n
    return np.linalg.norm(w - np.outer(w @ u, u), axis=1)


def path_deviation(
    fk: Callable[[np.ndarray], np.ndarray], trace_q: np.ndarray, a: np.ndarray, b: np.ndarray,
    samples: int = 32,
) -> tuple[float, float]:
    """(largest deviation along the sampled path, largest deviation at the iterates) [m].

    ``fk`` maps q to the end point (e.g. ``Arm.fk``; not a counted observation), ``trace_q``
    are the iterates q_0..q_K, the line runs through ``a`` and ``b`` (start end point and
    target).  ``samples`` points per joint-space segment, end points included.
    """
    Q = np.asarray(trace_q, float)
    at_iterates = float(line_distances(np.array([fk(q) for q in Q]), a, b).max())
    if len(Q) < 2:
        return at_iterates, at_iterates
    t = np.linspace(0.0, 1.0, max(int(samples), 2))
    worst = at_iterates
    for q0, q1 in zip(Q[:-1], Q[1:]):
        pts = np.array([fk(q0 + s * (q1 - q0)) for s in t[1:-1]])
        if len(pts):
            worst = max(worst, float(line_distances(pts, a, b).max()))
    return worst, at_iterates
