"""Fixed-order arithmetic for the few small products the models need (3-vectors, 3 x 3).

The same order of operations as :mod:`methods.linalg` (which ``models`` must not import: data
flows models -> methods), so the same bits on every CPU: each sum starts from 0.0 and adds the
products in increasing index order, one IEEE-754 rounding per operation, in Python floats
(no BLAS kernel, no fused multiply-add)::

    norm(a) = sqrt(((0 + a_0 a_0) + a_1 a_1) + ...),   matvec(A, x)_i = sum_j A_ij x_j,
    matmul(A, B)_ij = sum_k A_ik B_kj
"""

from __future__ import annotations

import math

import numpy as np


def norm(a: np.ndarray) -> float:
    """||a||_2 in the fixed order above."""
    s = 0.0
    for v in np.asarray(a, float).tolist():
        s += v * v
    return math.sqrt(s)


def matvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x in the fixed order above."""
    xs = np.asarray(x, float).tolist()
    out = []
    for row in np.asarray(A, float).tolist():
        s = 0.0
        for a, b in zip(row, xs):
            s += a * b
        out.append(s)
    return np.array(out)


def matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B in the fixed order above."""
    cols = np.asarray(B, float).T.tolist()
    return np.array([matvec(np.array(cols), np.array(row)).tolist()
                     for row in np.asarray(A, float).tolist()]).reshape(len(A), len(cols))
