"""The compiled functions (numba ``njit``, ``cache=True``): FK, Jacobian, step, whole solve.

Imported only when numba is available (see :mod:`methods.kernel`).  Every function takes the
chain arrays of :class:`methods.kernel.chain.Chain` (``Chain.arrays()``) as its last
arguments: one compiled code serves every arm.  Units: q [rad] (or [m] for prismatic joints),
positions [m], rotation errors [rad].
"""

from __future__ import annotations

import numpy as np
from numba import njit

# statuses, in the order of methods.kernel.STATUSES
CONVERGED, MAX_ITER, SINGULAR, DIVERGED, STALLED, NO_PROGRESS = 0, 1, 2, 3, 4, 5
# step rules
SUGIHARA, CHAN, NEWTON = 0, 1, 2
SINGULAR_RCOND = 1e-12
DIVERGENCE_FACTOR = 1e3

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


@njit(cache=True)
def uniform(seed, m):
    """The m-th uniform number in [0, 1) of stream ``seed``: splitmix64 of seed + (m+1) gamma,
    top 53 bits (counter-based, so the Python twin in :mod:`methods.kernel.starts` draws the
    same numbers)."""
    z = np.uint64(seed) + np.uint64(m + 1) * _GAMMA
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def draw_start(seed, k, lo, hi, q):
    """Start k of stream ``seed``: q_i = lo_i + (hi_i - lo_i) u_{k n + i}."""
    n = q.shape[0]
    for i in range(n):
        q[i] = lo[i] + (hi[i] - lo[i]) * uniform(seed, k * n + i)


@njit(cache=True)
def _rodrigues(a, th, out):
    """exp(th [a]x) for a unit axis a."""
    c, s = np.cos(th), np.sin(th)
    v = 1.0 - c
    x, y, z = a[0], a[1], a[2]
    out[0, 0] = c + x * x * v
    out[0, 1] = x * y * v - z * s
    out[0, 2] = x * z * v + y * s
    out[1, 0] = y * x * v + z * s
    out[1, 1] = c + y * y * v
    out[1, 2] = y * z * v - x * s
    out[2, 0] = z * x * v - y * s
    out[2, 1] = z * y * v + x * s
    out[2, 2] = c + z * z * v


@njit(cache=True)
def _matmul3(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def forward(q, org, zax, R_out, p_out, place_R, place_p, jtype, axis, qidx, mult, offset,
            end_R, end_p):
    """End-frame placement (R_out, p_out) at user coordinates q, and for every chain joint its
    world origin ``org[j]`` and world axis ``zax[j]`` (for the Jacobian)."""
    R = np.eye(3)
    p = np.zeros(3)
    T = np.empty((3, 3))
    M = np.empty((3, 3))
    for j in range(jtype.shape[0]):
        pp = place_p[j]
        for i in range(3):
            p_out[i] = p[i] + R[i, 0] * pp[0] + R[i, 1] * pp[1] + R[i, 2] * pp[2]
        p[:] = p_out
        _matmul3(R, place_R[j], T)
        a = axis[j]
        for i in range(3):
            zax[j, i] = T[i, 0] * a[0] + T[i, 1] * a[1] + T[i, 2] * a[2]
        th = mult[j] * q[qidx[j]] + offset[j]
        if jtype[j] == 0:
            org[j, :] = p
            _rodrigues(a, th, M)
            _matmul3(T, M, R)
        else:
            for i in range(3):
                p[i] += zax[j, i] * th
            org[j, :] = p
            R[:, :] = T
    for i in range(3):
        p_out[i] = p[i] + R[i, 0] * end_p[0] + R[i, 1] * end_p[1] + R[i, 2] * end_p[2]
    _matmul3(R, end_R, R_out)


@njit(cache=True)
def jacobian(org, zax, p_end, rows, jtype, qidx, mult, G):
    """Geometric Jacobian of the end frame, world-aligned (Pinocchio's LOCAL_WORLD_ALIGNED):
    column i sums mult_j [z_j x (p_end - o_j); z_j] (revolute) or mult_j [z_j; 0] (prismatic)
    over the joints j driven by coordinate i.  ``rows`` = 3 (position) or 6 (pose)."""
    G[:, :] = 0.0
    for j in range(jtype.shape[0]):
        c, m = qidx[j], mult[j]
        z0, z1, z2 = zax[j, 0], zax[j, 1], zax[j, 2]
        if jtype[j] == 0:
            d0, d1, d2 = p_end[0] - org[j, 0], p_end[1] - org[j, 1], p_end[2] - org[j, 2]
            G[0, c] += m * (z1 * d2 - z2 * d1)
            G[1, c] += m * (z2 * d0 - z0 * d2)
            G[2, c] += m * (z0 * d1 - z1 * d0)
            if rows == 6:
                G[3, c] += m * z0
                G[4, c] += m * z1
                G[5, c] += m * z2
        else:
            G[0, c] += m * z0
            G[1, c] += m * z1
            G[2, c] += m * z2


@njit(cache=True)
def log3(R, out):
    """The rotation vector w with exp([w]x) = R (SO(3) log), |w| in [0, pi].

    theta = atan2(|v| / 2, (tr R - 1) / 2) with v = vee(R - R^T) = 2 sin(theta) a (accurate at
    both ends, unlike arccos near pi); w = theta v / |v|, by its Taylor series near 0; near pi
    the axis a is a column of (R + R^T) / 2 - cos(theta) I = (1 - cos theta) a a^T, its sign
    that of a . v.
    """
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    v0, v1, v2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    s2 = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)   # 2 sin(theta)
    th = np.arctan2(0.5 * s2, c)
    if th < 1e-4:   # theta / (2 sin theta) by its Taylor series
        k = 0.5 + th * th / 12.0
        out[0], out[1], out[2] = k * v0, k * v1, k * v2
    elif th < np.pi - 1e-3:
        k = th / s2
        out[0], out[1], out[2] = k * v0, k * v1, k * v2
    else:
        d = 1.0 - c
        i = 0
        if R[1, 1] > R[i, i]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        bii = R[i, i] - c
        k = 1.0 / np.sqrt(max(bii * d, 1e-300))
        a0 = (0.5 * (R[0, i] + R[i, 0]) - (c if i == 0 else 0.0)) * k
        a1 = (0.5 * (R[1, i] + R[i, 1]) - (c if i == 1 else 0.0)) * k
        a2 = (0.5 * (R[2, i] + R[i, 2]) - (c if i == 2 else 0.0)) * k
        if a0 * v0 + a1 * v1 + a2 * v2 < 0.0:
            a0, a1, a2 = -a0, -a1, -a2
        out[0], out[1], out[2] = th * a0, th * a1, th * a2


@njit(cache=True)
def _norm(f, m, norm):
    """||f[:m]||: norm 0 = 2-norm, 1 = inf-norm, 2 = 1-norm."""
    s = 0.0
    if norm == 0:
        for i in range(m):
            s += f[i] * f[i]
        return np.sqrt(s)
    for i in range(m):
        a = abs(f[i])
        if norm == 1:
            s = max(s, a)
        else:
            s += a
    return s


@njit(cache=True)
def error(target_p, target_R, pose, norm, p, R, f, T):
    """f = [p_d - p; log(R_d R^T)] (the rotation rows only when ``pose``); returns
    (||p_d - p|| in the problem's norm, ||log(R_d R^T)||_2)."""
    for i in range(3):
        f[i] = target_p[i] - p[i]
    e = _norm(f, 3, norm)
    if not pose:
        return e, 0.0
    for i in range(3):   # T = R_d R^T
        for j in range(3):
            T[i, j] = target_R[i, 0] * R[j, 0] + target_R[i, 1] * R[j, 1] + target_R[i, 2] * R[j, 2]
    w = f[3:6]
    log3(T, w)
    return e, np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])


@njit(cache=True)
def step(G, f, rows, rule, w, w_n, alpha, A, x, dq):
    """dq = alpha G^T (G G^T + lambda I)^-1 f with lambda = w E + w_n (Sugihara), w E (Chan),
    0 (Newton's pseudo-inverse step, alpha = h), E = f'f / 2; the m x m system by Cholesky.
    Returns False (dq untouched) when G G^T + lambda I is numerically singular: a pivot <= 0,
    (smallest / largest pivot)^2 <= SINGULAR_RCOND, or a non-finite value (as
    :func:`methods.base.solve_spd`)."""
    n = G.shape[1]
    lam = 0.0
    if rule != NEWTON:
        E = 0.0
        for i in range(rows):
            E += f[i] * f[i]
        lam = w * 0.5 * E + (w_n if rule == SUGIHARA else 0.0)
    for i in range(rows):
        for j in range(i + 1):
            s = 0.0
            for c in range(n):
                s += G[i, c] * G[j, c]
            A[i, j] = s
        A[i, i] += lam
    lo, hi = np.inf, 0.0
    for j in range(rows):   # A = L L^T in the lower triangle
        s = A[j, j]
        for c in range(j):
            s -= A[j, c] * A[j, c]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        A[j, j] = d
        lo, hi = min(lo, d), max(hi, d)
        for i in range(j + 1, rows):
            s = A[i, j]
            for c in range(j):
                s -= A[i, c] * A[j, c]
            A[i, j] = s / d
    if lo * lo <= SINGULAR_RCOND * hi * hi:
        return False
    for i in range(rows):   # L y = f, then L^T x = y
        s = f[i]
        for c in range(i):
            s -= A[i, c] * x[c]
        x[i] = s / A[i, i]
    for i in range(rows - 1, -1, -1):
        s = x[i]
        for c in range(i + 1, rows):
            s -= A[c, i] * x[c]
        x[i] = s / A[i, i]
    for c in range(n):
        s = 0.0
        for i in range(rows):
            s += G[i, c] * x[i]
        dq[c] = alpha * s
        if not np.isfinite(dq[c]):
            return False
    return True


@njit(cache=True)
def solve(q0, lower, upper, draw_lo, draw_hi, target_p, target_R, pose, norm, after_step, tol,
          rot_tol, max_iter, restarts, seed, limits, rule, w, w_n, alpha, stall_k, stall_rho,
          q_out, counts, trace_q, trace_p, trace_jac,
          place_R, place_p, jtype, axis, qidx, mult, offset, end_R, end_p):
    """The whole solve: attempt 0 from q0, attempt k >= 1 from start k of stream ``seed``
    (:func:`draw_start` within [draw_lo, draw_hi]), until one converges or ``restarts`` more
    attempts have failed.  Each attempt is the every-step-Jacobian loop of
    :class:`methods.base.JacobianEveryStep`: stop test (before the step, or after it when
    ``after_step``), divergence test, Jacobian, :func:`step`, clip to [lower, upper] when
    ``limits``, stalled when q does not move; it also ends with no-progress when the smallest
    progress error (||f|| position, hypot(||f_p||, ||f_w||) pose) over the last ``stall_k``
    joint updates is not below ``stall_rho`` times the smallest before them (``stall_k`` = 0:
    never).  Writes the returned q (the last attempt's) to ``q_out``, the last attempt's
    iterates to ``trace_q``/``trace_p``/``trace_jac`` and
    counts = [attempts, joint updates, Jacobian updates, observations, trace length];
    returns the last attempt's status code.
    """
    n = q0.shape[0]
    k6 = jtype.shape[0]
    rows = 6 if pose else 3
    org = np.empty((k6, 3))
    zax = np.empty((k6, 3))
    R = np.empty((3, 3))
    p = np.empty(3)
    T = np.empty((3, 3))
    f = np.zeros(6)
    G = np.empty((rows, n))
    A = np.empty((6, 6))
    x = np.empty(6)
    dq = np.empty(n)
    q = np.empty(n)
    qn = np.empty(n)
    errs = np.empty(max_iter + 1)
    status = MAX_ITER
    updates = jacs = obs = 0
    attempts = 0
    length = 0
    for attempt in range(restarts + 1):
        attempts += 1
        if attempt == 0:
            q[:] = q0
        else:
            draw_start(seed, attempt, draw_lo, draw_hi, q)
        forward(q, org, zax, R, p, place_R, place_p, jtype, axis, qidx, mult, offset, end_R, end_p)
        obs += 1
        e, ew = error(target_p, target_R, pose, norm, p, R, f, T)
        e0 = e
        errs[0] = np.hypot(e, ew)
        length = 1
        trace_q[0, :] = q
        trace_p[0, :] = p
        trace_jac[0] = 0
        min_before = np.inf
        status = MAX_ITER
        for it in range(max_iter):
            done = e < tol and ew < rot_tol
            if done and not after_step:
                status = CONVERGED
                break
            if not np.isfinite(e) or not np.isfinite(ew) or e > DIVERGENCE_FACTOR * max(e0, tol):
                status = DIVERGED
                break
            if stall_k > 0 and it >= stall_k and not done:
                min_before = min(min_before, errs[it - stall_k])
                win = np.inf
                for u in range(it - stall_k + 1, it + 1):
                    win = min(win, errs[u])
                if win >= stall_rho * min_before:
                    status = NO_PROGRESS
                    break
            jacobian(org, zax, p, rows, jtype, qidx, mult, G)
            jacs += 1
            trace_jac[length - 1] = 1
            if not step(G, f, rows, rule, w, w_n, alpha, A, x, dq):
                status = SINGULAR
                break
            moved = False
            for i in range(n):
                v = q[i] + dq[i]
                if limits:
                    v = min(max(v, lower[i]), upper[i])
                qn[i] = v
                moved = moved or v != q[i]
            if not moved:
                status = STALLED
                break
            q[:] = qn
            updates += 1
            forward(q, org, zax, R, p, place_R, place_p, jtype, axis, qidx, mult, offset,
                    end_R, end_p)
            obs += 1
            trace_q[length, :] = q
            trace_p[length, :] = p
            trace_jac[length] = 0
            length += 1
            if done:   # after_step: the stop test on the error before this step
                status = CONVERGED
                break
            e, ew = error(target_p, target_R, pose, norm, p, R, f, T)
            errs[it + 1] = np.hypot(e, ew)
        if status == MAX_ITER and not after_step and e < tol and ew < rot_tol:
            status = CONVERGED
        if status == CONVERGED:
            break
    q_out[:] = q
    counts[0], counts[1], counts[2], counts[3], counts[4] = attempts, updates, jacs, obs, length
    return status


@njit(cache=True)
def fk_and_jacobian(q, G, R_out, p_out, place_R, place_p, jtype, axis, qidx, mult, offset,
                    end_R, end_p):
    """End placement and the 6 x n world-aligned frame Jacobian at q (for tests and callers)."""
    k = jtype.shape[0]
    org = np.empty((k, 3))
    zax = np.empty((k, 3))
    forward(q, org, zax, R_out, p_out, place_R, place_p, jtype, axis, qidx, mult, offset,
            end_R, end_p)
    jacobian(org, zax, p_out, 6, jtype, qidx, mult, G)


@njit(cache=True)
def one_step(q, target_p, target_R, pose, rule, w, w_n, alpha, dq,
             place_R, place_p, jtype, axis, qidx, mult, offset, end_R, end_p):
    """The step :func:`solve` takes from q (unclipped), into dq; False if singular."""
    n = q.shape[0]
    k = jtype.shape[0]
    rows = 6 if pose else 3
    org = np.empty((k, 3))
    zax = np.empty((k, 3))
    R = np.empty((3, 3))
    p = np.empty(3)
    T = np.empty((3, 3))
    f = np.zeros(6)
    G = np.empty((rows, n))
    forward(q, org, zax, R, p, place_R, place_p, jtype, axis, qidx, mult, offset, end_R, end_p)
    error(target_p, target_R, pose, 0, p, R, f, T)
    jacobian(org, zax, p, rows, jtype, qidx, mult, G)
    return step(G, f, rows, rule, w, w_n, alpha, np.empty((6, 6)), np.empty(6), dq)
