"""How far the path the end point actually takes leaves the straight start-target segment.

The arm moves along the joint-space segment between consecutive iterates, so the end point's
path is g(q_k + t dq_k), t in [0, 1], dq_k = q_{k+1} - q_k, not the polyline through the
iterates.  At a continuous joint (``continuous``, see :attr:`models.Arm.continuous`) whose
angle the method wrapped across +-pi, dq_k is the step actually taken: the representative of
q_{k+1} - q_k in [-pi, pi), not the long way round.
:func:`path_metrics` samples that path (all samples of a trace in one forward-kinematics batch,
then vectorised distances) and measures, with a = g(q_0), b the target, L = ||b - a||, u = (b - a) / L:

- ``segment_deviation``: max_p ||p - (a + clip(u.(p - a), 0, L) u)||, the distance from the
  closed segment [a, b] (a path that runs past the target is as far off as it ran past);
- ``line_deviation``: max_p ||(I - u u')(p - a)||, the distance from the infinite line
  (blind to running past either end; kept for comparison with older reports);
- ``overshoot``: max(0, max_p u.(p - a) - L), the largest progress beyond the target [m];
- ``length_ratio``: the length of the sampled path (the polyline through its samples) / L.

:func:`path_deviation` is the (segment or line) deviation alone, as the reports quote it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from . import linalg


def line_distances(r: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances [m] of the points ``r`` (k x 3, or one point) from the infinite line through
    a and b (from a itself when a = b): ||(I - u u')(r - a)||, u = (b - a) / ||b - a||."""
    r = np.asarray(r, float)
    if r.ndim == 1:   # one point (a method's per-step test): plain floats, no temporaries
        return np.array([_line_distance_1(r, a, b)])
    u = np.asarray(b, float) - np.asarray(a, float)
    w = r - a
    n = linalg.norm(u)
    if n == 0.0:
        return np.sqrt(np.einsum("ij,ij->i", w, w))
    u = u / n
    w = w - np.outer(linalg.matvec(w, u), u)
    return np.sqrt(np.einsum("ij,ij->i", w, w))


def _line_distance_1(r: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    rx, ry, rz = r.tolist()
    ax, ay, az = np.asarray(a, float).tolist()
    bx, by, bz = np.asarray(b, float).tolist()
    ux, uy, uz = bx - ax, by - ay, bz - az
    wx, wy, wz = rx - ax, ry - ay, rz - az
    n2 = ux * ux + uy * uy + uz * uz
    if n2 == 0.0:
        return (wx * wx + wy * wy + wz * wz) ** 0.5
    t = (wx * ux + wy * uy + wz * uz) / n2
    dx, dy, dz = wx - t * ux, wy - t * uy, wz - t * uz
    return (dx * dx + dy * dy + dz * dz) ** 0.5


def segment_distances(r: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances [m] of the points ``r`` (k x 3, or one point) from the closed segment [a, b]:
    ||r - (a + t (b - a))||, t = clip((r - a).(b - a) / ||b - a||^2, 0, 1)."""
    r = np.atleast_2d(np.asarray(r, float))
    a, b = np.asarray(a, float), np.asarray(b, float)
    u = b - a
    w = r - a
    n2 = linalg.dot(u, u)
    t = np.zeros(len(r)) if n2 == 0.0 else np.clip(linalg.matvec(w, u) / n2, 0.0, 1.0)
    d = w - np.outer(t, u)
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def progress_beyond(r: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Signed progress [m] of the points ``r`` beyond b along the line from a to b:
    u.(r - a) - ||b - a|| (> 0: past the target; 0 everywhere when a = b)."""
    r = np.atleast_2d(np.asarray(r, float))
    a, b = np.asarray(a, float), np.asarray(b, float)
    u = b - a
    n = linalg.norm(u)
    if n == 0.0:
        return np.zeros(len(r))
    return linalg.matvec(r - a, u / n) - n


def arm_batch_fk(arm: Any) -> Callable[[np.ndarray], np.ndarray]:
    """Q (m x n) -> end points (m x 3) of ``arm`` (a :class:`models.Arm`; Pinocchio's forward
    kinematics per row, unchecked: about 2 us a point, and no counted observation)."""
    fk = arm.fk
    return lambda Q: np.array([fk(q, False) for q in np.atleast_2d(Q)]).reshape(-1, 3)


# ---------------------------------------------------------------------------- path metrics
@dataclass(frozen=True)
class PathMetrics:
    """What the sampled end-point path did relative to the start-target segment (all [m]
    but ``length_ratio``; see the module docstring).  ``*_at_iterates``: the same at the
    iterates only."""

    segment_deviation: float
    line_deviation: float
    overshoot: float
    length_ratio: float
    segment_at_iterates: float
    line_at_iterates: float


def _steps(Q: np.ndarray, continuous: np.ndarray | None) -> np.ndarray:
    """dq_k = q_{k+1} - q_k (K x n), a continuous joint's entry wrapped into [-pi, pi)."""
    D = Q[1:] - Q[:-1]
    if continuous is not None and np.any(continuous):
        c = np.asarray(continuous, bool)
        D[:, c] -= 2 * np.pi * np.floor((D[:, c] + np.pi) / (2 * np.pi))
    return D


def _samples(Q: np.ndarray, pieces: int, continuous: np.ndarray | None = None) -> np.ndarray:
    """The joint-space path q_k + (j / pieces) dq_k (:func:`_steps`), j = 0 .. pieces - 1, in
    path order, and the last iterate: (K * pieces + 1) x n."""
    K = len(Q) - 1
    t = np.arange(pieces) / pieces
    pts = Q[:-1, None, :] + t[None, :, None] * _steps(Q, continuous)[:, None, :]
    return np.vstack([pts.reshape(K * pieces, -1), Q[-1:]])


def path_metrics(
    fk_batch: Callable[[np.ndarray], np.ndarray], trace_q: np.ndarray, a: np.ndarray,
    b: np.ndarray, samples: int = 8, continuous: np.ndarray | None = None,
) -> PathMetrics:
    """:class:`PathMetrics` of the path through the iterates ``trace_q`` (q_0..q_K), each
    joint-space segment sampled at ``samples`` points, end points included (>= 2).

    ``fk_batch`` maps configurations (m x n) to end points (m x 3), e.g.
    :func:`arm_batch_fk`; ``a`` is the start end point, ``b`` the target; ``continuous``
    (n booleans, e.g. ``arm.continuous``; None: none) the joints stepped by their wrapped
    difference.
    """
    Q = np.atleast_2d(np.asarray(trace_q, float))
    a, b = np.asarray(a, float), np.asarray(b, float)
    pieces = max(int(samples), 2) - 1
    P = np.asarray(fk_batch(_samples(Q, pieces, continuous) if len(Q) > 1 else Q), float)
    it = P[::pieces] if len(Q) > 1 else P
    seg, line = segment_distances(P, a, b), line_distances(P, a, b)
    L = linalg.norm(b - a)
    length = float(np.sum(np.sqrt(np.sum(np.diff(P, axis=0) ** 2, axis=1))))
    return PathMetrics(
        segment_deviation=float(seg.max()), line_deviation=float(line.max()),
        overshoot=max(0.0, float(progress_beyond(P, a, b).max())),
        length_ratio=length / L if L > 0 else (0.0 if length == 0 else float("inf")),
        segment_at_iterates=float(segment_distances(it, a, b).max()),
        line_at_iterates=float(line_distances(it, a, b).max()))


def _sampled_max(fk: Callable[[np.ndarray], np.ndarray], Q: np.ndarray, a: np.ndarray,
                 b: np.ndarray, pieces: int, dist, continuous: np.ndarray | None) -> float:
    t = np.linspace(0.0, 1.0, pieces + 1)[1:-1]
    worst = 0.0
    for q0, d in zip(Q[:-1], _steps(Q, continuous)):
        pts = np.array([fk(q0 + s * d) for s in t])
        worst = max(worst, float(dist(pts, a, b).max()))
    return worst


def path_deviation(
    fk: Callable[[np.ndarray], np.ndarray], trace_q: np.ndarray, a: np.ndarray, b: np.ndarray,
    samples: int | None = None, rel_tol: float = 0.01, max_pieces: int = 256,
    measure: str = "segment", continuous: np.ndarray | None = None,
) -> tuple[float, float]:
    """(largest deviation along the path, largest deviation at the iterates) [m].

    ``fk`` maps q to the end point (e.g. ``Arm.fk``; not a counted observation), ``trace_q``
    are the iterates q_0..q_K, the segment (``measure="segment"``, the default) or the
    infinite line (``measure="line"``) runs through ``a`` and ``b`` (start end point and
    target).  With ``samples`` given, each joint-space segment is sampled at that many
    points, end points included.  Without, each segment is cut into 2, 4, 8, ... pieces until
    the maximum changes by less than ``rel_tol`` (1 %), at most ``max_pieces``.
    ``continuous`` (e.g. ``arm.continuous``) as in :func:`path_metrics`.
    """
    dists = {"segment": segment_distances, "line": line_distances}
    if measure not in dists:
        from .errors import InvalidParameter
        raise InvalidParameter(f"path_deviation: measure {measure!r} is not one of {list(dists)}")
    dist = dists[measure]
    Q = np.asarray(trace_q, float)
    at_iterates = float(dist(np.array([fk(q) for q in Q]), a, b).max())
    if len(Q) < 2:
        return at_iterates, at_iterates
    if samples is not None:
        pieces = max(int(samples), 2) - 1
        return max(at_iterates, _sampled_max(fk, Q, a, b, pieces, dist, continuous)), at_iterates
    prev = max(at_iterates, _sampled_max(fk, Q, a, b, 2, dist, continuous))
    pieces = 4
    while pieces <= max_pieces:
        cur = max(at_iterates, _sampled_max(fk, Q, a, b, pieces, dist, continuous))
        if abs(cur - prev) <= rel_tol * max(cur, 1e-15):
            return cur, at_iterates
        prev, pieces = cur, 2 * pieces
    return prev, at_iterates
