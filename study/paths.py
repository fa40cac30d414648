"""How straight an orbit is: distance of the end point from the start-target line.

The paper's claim is that the end point moves to the target straight.  Two measures:
at the iterates r_k only, and along the path the arm actually takes - forward kinematics
sampled on the joint-space segment between consecutive iterates, refined until the
maximum is stable to 1 %.
"""

from __future__ import annotations

import numpy as np

from models import Arm


def line_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances [m] of each row of ``points`` from the infinite line through a and b."""
    u = (b - a) / np.linalg.norm(b - a)
    w = np.asarray(points) - a
    return np.linalg.norm(w - np.outer(w @ u, u), axis=1)


def iterate_deviation(trace_r: np.ndarray, target: np.ndarray) -> float:
    """Largest distance [m] of the iterates' end points from the start-target line."""
    return float(line_distances(trace_r, trace_r[0], target).max())


def _sampled_max(arm: Arm, trace_q: np.ndarray, a: np.ndarray, b: np.ndarray, n: int) -> float:
    s = np.linspace(0.0, 1.0, n + 1)[1:-1]
    best = 0.0
    for q0, q1 in zip(trace_q[:-1], trace_q[1:]):
        if s.size:
            pts = np.array([arm.fk(q0 + t * (q1 - q0)) for t in s])
            best = max(best, float(line_distances(pts, a, b).max()))
    return best


def path_deviation(arm: Arm, trace_q: np.ndarray, target: np.ndarray,
                   rel_tol: float = 0.01, max_samples: int = 256) -> float:
    """Largest distance [m] from the start-target line of FK along the joint-space path.

    Each segment q_k -> q_{k+1} is cut into n equal pieces, n = 2, 4, 8, ... until
    the maximum (iterates included) changes by less than ``rel_tol``.
    """
    r = np.array([arm.fk(q) for q in trace_q])
    a = r[0]
    at_iterates = float(line_distances(r, a, target).max())
    prev = max(at_iterates, _sampled_max(arm, trace_q, a, target, 2))
    n = 4
    while n <= max_samples:
        cur = max(at_iterates, _sampled_max(arm, trace_q, a, target, n))
        if abs(cur - prev) <= rel_tol * max(cur, 1e-15):
            return cur
        prev, n = cur, 2 * n
    return prev
