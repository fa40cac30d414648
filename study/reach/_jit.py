"""Compiled forward kinematics and manipulability of many configurations (numba, threaded).

The same chain and formulas as the kernel's solve (:func:`methods.kernel._jit.forward` and
:func:`methods.kernel._jit.jacobian`, inlined here), looped over rows with ``prange``; w =
sqrt(det(J J^T)) from the Cholesky factor of the 6 x 6 matrix A = J J^T (det A = prod L_ii^2,
so w = prod L_ii; 0 where a pivot is not positive: J is singular).  Imported only where numba
is available (:mod:`study.reach.kinematics` falls back to numpy otherwise).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit, prange

from methods.kernel.cache import load
from methods.numba_cache import prepare

_CACHE, _ = prepare(Path(__file__))
_K = load()
forward, jacobian, one_joint_each = _K.forward, _K.jacobian, _K.one_joint_each


@njit(cache=_CACHE, error_model="numpy", parallel=True)
def batch_fk(Q, jf, ji, endT, P, R, W, want_w):  # pragma: no cover - compiled
    """Rows i of ``Q`` (N, n): end position P[i] (3), rotation R[i] (3 x 3) and, when
    ``want_w``, manipulability W[i] of the 6 x n world-aligned Jacobian."""
    N, n = Q.shape
    k = ji.shape[0]
    for i in prange(N):
        org = np.empty((k, 3))
        zax = np.empty((k, 3))
        forward(Q[i], org, zax, R[i], P[i], jf, ji, endT, True)
        if want_w:
            G = np.empty((6, n))
            jacobian(org, zax, P[i], 6, jf, ji, G, one_joint_each(ji, n))
            A = G @ G.T
            w = 1.0
            for c in range(6):
                s = A[c, c]
                for m in range(c):
                    s -= A[c, m] * A[c, m]
                if not s > 0.0:
                    w = 0.0
                    break
                d = np.sqrt(s)
                A[c, c] = d
                w *= d
                for r in range(c + 1, 6):
                    t = A[r, c]
                    for m in range(c):
                        t -= A[r, m] * A[c, m]
                    A[r, c] = t / d
            W[i] = w


@njit(cache=_CACHE, error_model="numpy")
def reduce_hits(s, W, R, Rk, offset, best_w, best_g, seed_val, seed_g):  # pragma: no cover
    """For each row i with voxel s[i] >= 0 (in row order, so ties keep the first): the row
    of largest W per voxel (best_w, best_g: its global number offset + i) and, per (voxel,
    k*) with k* the orientation of largest trace(Rk[k]^T R[i]), the row of largest trace."""
    K = Rk.shape[0]
    for i in range(s.shape[0]):
        v = s[i]
        if v < 0:
            continue
        if W[i] > best_w[v]:
            best_w[v] = W[i]
            best_g[v] = offset + i
        kb, tb = 0, -np.inf
        for k in range(K):
            t = 0.0
            for a in range(3):
                for b in range(3):
                    t += Rk[k, a, b] * R[i, a, b]
            if t > tb:
                kb, tb = k, t
        key = v * K + kb
        if tb > seed_val[key]:
            seed_val[key] = tb
            seed_g[key] = offset + i
