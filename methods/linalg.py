"""Small dense linear algebra in a fixed order of operations: the same bits on every CPU.

numpy's ``@``, ``np.dot``, ``np.linalg`` and ``scipy.linalg.lapack`` call OpenBLAS, whose
kernel is chosen per CPU at run time (Haswell, SkylakeX, Zen, Prescott, ...): the kernels
sum in different orders and some fuse a*b + c into one rounding, so a 3 x 7 product, a norm
or a Cholesky solve differs in its last bits from one machine to another, and a long
iteration turns that into different results.  The routines here are written as explicit
loops whose every product and sum is one IEEE-754 operation in a fixed order: compiled by
numba (``njit(cache=True)``, no fastmath, so no reordering and no fused multiply-add), or,
without numba (or with ``IKREFORM_NO_NUMBA`` set), run as the same loops in Python floats
and elementwise numpy operations (each correctly rounded).  Both give the same bits, on
every x86-64 or other IEEE machine.

Sums run over the index in increasing order starting from 0.0:

    dot(a, b) = (((0 + a_0 b_0) + a_1 b_1) + ...) ,   norm(a) = sqrt(dot(a, a))
    matvec(A, x)_i = dot(A_i., x),   rmatvec(A, x)_j = dot(A_.j, x)   (A^T x)
    matmul(A, B)_ij = dot(A_i., B_.j),   gram(G) = G G^T,   gram_t(G) = G^T G

The sizes are the methods' own (m <= 6 rows, n <= 7 joints, 3 x 3 rotations); nothing here
is meant for large matrices.
"""

from __future__ import annotations

import math
import os

import numpy as np

#: the environment variable that turns numba off (shared with :mod:`methods.kernel`)
NO_NUMBA_ENV = "IKREFORM_NO_NUMBA"


def _numba_njit():
    if os.environ.get(NO_NUMBA_ENV, "") not in ("", "0"):
        return None
    try:
        from numba import njit
    except Exception:  # noqa: BLE001 - no (or a broken) numba: the Python loops below
        return None
    return njit


_njit = _numba_njit()
#: True when the routines are numba-compiled (else the Python twins, with the same bits)
COMPILED = _njit is not None


# ---------------------------------------------------------------------------- compiled
# Each loop below is the definition of its routine's order of operations; the Python twins
# (``_py_*``) follow the same order.

def _dot_loop(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


def _norm_loop(a):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * a[i]
    return math.sqrt(s)


def _matvec_loop(A, x):
    m, n = A.shape
    y = np.empty(m)
    for i in range(m):
        s = 0.0
        for j in range(n):
            s += A[i, j] * x[j]
        y[i] = s
    return y


def _rmatvec_loop(A, x):
    m, n = A.shape
    y = np.empty(n)
    for j in range(n):
        s = 0.0
        for i in range(m):
            s += A[i, j] * x[i]
        y[j] = s
    return y


def _matmul_loop(A, B):
    m, k = A.shape
    n = B.shape[1]
    C = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            s = 0.0
            for t in range(k):
                s += A[i, t] * B[t, j]
            C[i, j] = s
    return C


def _gram_loop(G):
    m, n = G.shape
    A = np.empty((m, m))
    for i in range(m):
        for j in range(i + 1):
            s = 0.0
            for t in range(n):
                s += G[i, t] * G[j, t]
            A[i, j] = s
            A[j, i] = s
    return A


def _gram_t_loop(G):
    m, n = G.shape
    A = np.empty((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for t in range(m):
                s += G[t, i] * G[t, j]
            A[i, j] = s
            A[j, i] = s
    return A


def _cholesky_solve_loop(A, b, lam):
    """(x, info, lo, hi) for (A + lam I) x = b: Cholesky L L^T of A + lam I read from its
    lower triangle (info = k > 0: the leading minor of order k is not positive definite,
    x undefined), lo and hi the smallest and largest diagonal entry of L."""
    m = A.shape[0]
    L = np.zeros((m, m))
    x = np.zeros(m)
    lo, hi = math.inf, 0.0
    for j in range(m):
        s = A[j, j] + lam
        for t in range(j):
            s -= L[j, t] * L[j, t]
        if not s > 0.0:           # also NaN
            return x, j + 1, lo, hi
        d = math.sqrt(s)
        L[j, j] = d
        lo = min(lo, d)
        hi = max(hi, d)
        for i in range(j + 1, m):
            s = A[i, j]
            for t in range(j):
                s -= L[i, t] * L[j, t]
            L[i, j] = s / d
    for i in range(m):            # L y = b
        s = b[i]
        for t in range(i):
            s -= L[i, t] * x[t]
        x[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):  # L^T x = y
        s = x[i]
        for t in range(i + 1, m):
            s -= L[t, i] * x[t]
        x[i] = s / L[i, i]
    return x, 0, lo, hi


def _spd_step_loop(G, f, lam):
    """(G^T (G G^T + lam I)^-1 f, info, lo, hi, sum of x) in one call (see the loops above)."""
    A = _gram(G)
    x, info, lo, hi = _cholesky_solve(A, f, lam)
    total = 0.0
    for i in range(x.shape[0]):
        total += x[i]
    return _rmatvec(G, x), info, lo, hi, total


# ---------------------------------------------------------------------------- Python twins
# The same order of operations in Python floats / elementwise numpy (each op correctly
# rounded, as in the compiled loops).  Vectorised over the output entries, sequential over
# the summed index.

def _py_dot(a, b):
    s = 0.0
    for x, y in zip(np.asarray(a, float).tolist(), np.asarray(b, float).tolist()):
        s += x * y
    return s


def _py_norm(a):
    s = 0.0
    for x in np.asarray(a, float).tolist():
        s += x * x
    return math.sqrt(s)


def _py_matmul(A, B):
    A, B = np.asarray(A, float), np.asarray(B, float)
    C = np.zeros((A.shape[0], B.shape[1]))
    for t in range(A.shape[1]):
        C += A[:, t, None] * B[None, t, :]     # 0.0 + p is p exactly: the loop's first sum
    return C


def _py_matvec(A, x):
    return _py_matmul(A, np.asarray(x, float)[:, None])[:, 0]


def _py_rmatvec(A, x):
    return _py_matmul(np.asarray(A, float).T, np.asarray(x, float)[:, None])[:, 0]


def _py_gram(G):
    G = np.asarray(G, float)
    return _py_matmul(G, G.T)


def _py_gram_t(G):
    G = np.asarray(G, float)
    return _py_matmul(G.T, G)


def _py_cholesky_solve(A, b, lam):
    a = np.asarray(A, float).tolist()
    rhs = np.asarray(b, float).tolist()
    m = len(a)
    L = [[0.0] * m for _ in range(m)]
    x = [0.0] * m
    lo, hi = math.inf, 0.0
    for j in range(m):
        s = a[j][j] + lam
        for t in range(j):
            s -= L[j][t] * L[j][t]
        if not s > 0.0:
            return np.zeros(m), j + 1, lo, hi
        d = math.sqrt(s)
        L[j][j] = d
        lo, hi = min(lo, d), max(hi, d)
        for i in range(j + 1, m):
            s = a[i][j]
            for t in range(j):
                s -= L[i][t] * L[j][t]
            L[i][j] = s / d
    for i in range(m):
        s = rhs[i]
        for t in range(i):
            s -= L[i][t] * x[t]
        x[i] = s / L[i][i]
    for i in range(m - 1, -1, -1):
        s = x[i]
        for t in range(i + 1, m):
            s -= L[t][i] * x[t]
        x[i] = s / L[i][i]
    return np.array(x), 0, lo, hi


def _py_spd_step(G, f, lam):
    x, info, lo, hi = _py_cholesky_solve(_py_gram(G), f, lam)
    total = 0.0
    for v in x.tolist():
        total += v
    return _py_rmatvec(G, x), info, lo, hi, total


PYTHON = {
    "dot": _py_dot, "norm": _py_norm, "matvec": _py_matvec, "rmatvec": _py_rmatvec,
    "matmul": _py_matmul, "gram": _py_gram, "gram_t": _py_gram_t,
    "cholesky_solve": _py_cholesky_solve, "spd_step": _py_spd_step,
}

if _njit is not None:
    from numba import types as _t

    # one compiled version per routine (layout 'A', read-only: any float64 array converts to
    # it, C or Fortran order, a view, a read-only array), compiled (or loaded from the cache)
    # on its first call, so that a process that never calls one pays nothing for it
    _V = _t.Array(_t.float64, 1, "A", readonly=True)
    _M = _t.Array(_t.float64, 2, "A", readonly=True)

    from pathlib import Path as _Path

    from .numba_cache import prepare as _prepare_cache

    _CACHE, _ = _prepare_cache(_Path(__file__))   # beside the sources, or a fallback directory

    import threading as _threading

    _LAZY: dict[str, tuple] = {}   # name -> (loop, signature) of the routines not compiled yet
    _COMPILE_LOCK = _threading.RLock()

    def _compiled(name):
        """The compiled routine ``name``, compiling it (and first the routines its loop calls:
        numba types those calls when it compiles the caller) where that has not happened yet."""
        with _COMPILE_LOCK:
            if name in _LAZY:
                f, args = _LAZY[name]
                for dep in f.__code__.co_names:
                    if dep in _LAZY:
                        _compiled(dep)
                globals()[name] = _njit([args], cache=_CACHE, error_model="numpy")(f)
                del _LAZY[name]
            return globals()[name]

    def _compile(name, f, *args):
        """A stand-in for the compiled ``f`` (module global ``name``) that compiles it on its
        first call and puts the compiled function in its place: later calls go straight to it."""
        _LAZY[name] = (f, args)

        def first_call(*a):
            return _compiled(name)(*a)
        return first_call

    _dot = _compile("_dot", _dot_loop, _V, _V)
    _norm = _compile("_norm", _norm_loop, _V)
    _matvec = _compile("_matvec", _matvec_loop, _M, _V)
    _rmatvec = _compile("_rmatvec", _rmatvec_loop, _M, _V)
    _matmul = _compile("_matmul", _matmul_loop, _M, _M)
    _gram = _compile("_gram", _gram_loop, _M)
    _gram_t = _compile("_gram_t", _gram_t_loop, _M)
    _cholesky_solve = _compile("_cholesky_solve", _cholesky_solve_loop, _M, _V, _t.float64)
    _spd_step = _compile("_spd_step", _spd_step_loop, _M, _V, _t.float64)
else:
    _dot, _norm, _matvec, _rmatvec = _py_dot, _py_norm, _py_matvec, _py_rmatvec
    _matmul, _gram, _gram_t = _py_matmul, _py_gram, _py_gram_t
    _cholesky_solve, _spd_step = _py_cholesky_solve, _py_spd_step


# ---------------------------------------------------------------------------- public
def _f(a: np.ndarray) -> np.ndarray:
    """A float64 array (numba compiles one version per dtype and layout)."""
    return a if isinstance(a, np.ndarray) and a.dtype == np.float64 else np.asarray(a, float)


def dot(a: np.ndarray, b: np.ndarray) -> float:
    """a^T b = sum_i a_i b_i, summed in increasing i (vectors of equal length)."""
    return float(_dot(_f(a), _f(b)))


def norm(a: np.ndarray) -> float:
    """||a||_2 = sqrt(sum_i a_i^2), summed in increasing i."""
    return float(_norm(_f(a)))


def matvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x (m x n times n)."""
    return _matvec(_f(A), _f(x))


def rmatvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A^T x (A m x n, x of length m): the row vector x^T A as a vector."""
    return _rmatvec(_f(A), _f(x))


def matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B (m x k times k x n); pass ``B.T`` for A B^T (a view: no copy)."""
    return _matmul(_f(A), _f(B))


def gram(G: np.ndarray) -> np.ndarray:
    """G G^T (m x m, exactly symmetric)."""
    return _gram(_f(G))


def gram_t(G: np.ndarray) -> np.ndarray:
    """G^T G (n x n, exactly symmetric)."""
    return _gram_t(_f(G))


def cholesky_solve(A: np.ndarray, b: np.ndarray, lam: float = 0.0
                   ) -> tuple[np.ndarray, int, float, float]:
    """Solve (A + lam I) x = b for a symmetric positive definite A by Cholesky, L L^T.

    Returns ``(x, info, lo, hi)``: info 0 on success, else k > 0 when the leading minor of
    order k is not positive definite (LAPACK dpotrf's convention; x is then zeros); lo and hi
    the smallest and largest diagonal entry of L.  Only the lower triangle of A is read.
    """
    x, info, lo, hi = _cholesky_solve(_f(A), _f(b), float(lam))
    return x, int(info), float(lo), float(hi)


def spd_step(G: np.ndarray, f: np.ndarray, lam: float = 0.0
             ) -> tuple[np.ndarray, int, float, float, float]:
    """dq = G^T (G G^T + lam I)^-1 f in one call: ``(dq, info, lo, hi, sum(x))`` with x the
    m-vector solved for and info, lo, hi as in :func:`cholesky_solve`."""
    dq, info, lo, hi, total = _spd_step(_f(G), _f(f), float(lam))
    return dq, int(info), float(lo), float(hi), float(total)
