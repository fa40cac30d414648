"""The compiled per-tick tracker (numba ``njit``, cached): one call per control tick.

One code for every arm: the chain arrays of :meth:`methods.kernel.chain.Chain.arrays` are the
last arguments.  :func:`tick` makes one step s (q_{k+1} = q_k + s) of the tracker of
:mod:`methods.track.compiled`:

1. the box lo <= s <= hi from the velocity, acceleration and position limits
   (:func:`box`, the same bounds as :func:`methods.track.limits.step_box`);
2. the tick's target T = g(q_k) + (x_{k+1} - x_k) + gain (x_k - g(q_k))  (x_{k+1} itself at
   gain 1; for a pose, R_T = exp(log(R_{k+1} R_k^T) + gain log(R_k R(q_k)^T)) R(q_k));
3. ``iters`` damped least-squares steps toward T, each the exact minimiser of
   ||G ds - e||^2 + lam ||ds||^2 within the box (an active-set method: :func:`box_lsq`),
   each from the forward kinematics and Jacobian at q_k + s (the first
   from the given observation and Jacobian instead, ``mode = 1``, in a closed loop on a plant);
   with the look-ahead (``P_NLOOK`` > 0) weighted, ||G ds - e||^2 + lam ds^T W ds, W the
   weights :func:`lookahead` moves ahead of time along the path;
4. on the model (``mode = 0``) the forward kinematics at q_k + s: the tick's error.

Units: q [rad or m], positions [m], rotations as row-major 3 x 3, errors [m] and [rad].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..numba_cache import prepare

_CACHE, _DIR = prepare(__import__("pathlib").Path(__file__))

#: layout of ``out``: s (n), then these slots
OUT_ERR, OUT_ROT, OUT_CLAMPED, OUT_SOLVES, OUT_FK = 0, 1, 2, 3, 4
OUT_SLOTS = 5


def scratch_shape(n: int, k: int) -> tuple[int, int]:
    """The shape of :func:`tick`'s scratch W for n coordinates and k chain joints."""
    return 2 * k + 45, max(n, 6)


#: layout of ``par``
P_GAIN, P_LAM, P_ITERS, P_ROWS, P_MODE, P_ROTW = 0, 1, 2, 3, 4, 5
#: the look-ahead weights (:func:`lookahead`): samples in ``tgt`` after its 24, rho, grow,
#: decay, w_max, the prediction renewed every P_PERIOD-th tick
P_NLOOK, P_RHO, P_GROW, P_DECAY, P_WMAX, P_PERIOD = 6, 7, 8, 9, 10, 11
#: the release rounds of each step (:func:`box_lsq`; :func:`release_rounds` for the exact step)
P_RELEASE = 12
PAR_SLOTS = 13
#: ``given``: the observation (p 3, R 9, G 6 n) from this slot, then the look-ahead state kept
#: by the tick: the weights (n, start 1), the marks of :func:`lookahead` (n, start 0) and the
#: ticks to the next prediction (1, start 0)
GIVEN_WEIGHTS = 12


def given_size(n: int) -> int:
    """The length of :func:`tick`'s ``given`` for n coordinates."""
    return GIVEN_WEIGHTS + 8 * n + 1


@njit(cache=_CACHE, inline="always", error_model="numpy")
def forward(q, org, zax, R, p, jf, ji, endT):
    """End placement (R 3 x 3, p) at q and each chain joint's world origin and axis:
    oMi_j = oMi_parent * placement_j * M_j(theta_j), theta_j = mult_j q[idx_j] + offset_j."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    p0, p1, p2 = 0.0, 0.0, 0.0
    for j in range(ji.shape[0]):
        th = jf[j, 15] * q[ji[j, 1]] + jf[j, 16]
        t0, t1, t2 = jf[j, 9], jf[j, 10], jf[j, 11]
        p0, p1, p2 = (p0 + r00 * t0 + r01 * t1 + r02 * t2, p1 + r10 * t0 + r11 * t1 + r12 * t2,
                      p2 + r20 * t0 + r21 * t1 + r22 * t2)
        if ji[j, 2] != 0:
            a00, a01, a02, a10, a11, a12, a20, a21, a22 = r00, r01, r02, r10, r11, r12, r20, r21, r22
        else:
            b00, b01, b02, b10, b11, b12 = jf[j, 0], jf[j, 1], jf[j, 2], jf[j, 3], jf[j, 4], jf[j, 5]
            b20, b21, b22 = jf[j, 6], jf[j, 7], jf[j, 8]
            a00 = r00 * b00 + r01 * b10 + r02 * b20
            a01 = r00 * b01 + r01 * b11 + r02 * b21
            a02 = r00 * b02 + r01 * b12 + r02 * b22
            a10 = r10 * b00 + r11 * b10 + r12 * b20
            a11 = r10 * b01 + r11 * b11 + r12 * b21
            a12 = r10 * b02 + r11 * b12 + r12 * b22
            a20 = r20 * b00 + r21 * b10 + r22 * b20
            a21 = r20 * b01 + r21 * b11 + r22 * b21
            a22 = r20 * b02 + r21 * b12 + r22 * b22
        x, y, z = jf[j, 12], jf[j, 13], jf[j, 14]
        z0 = a00 * x + a01 * y + a02 * z
        z1 = a10 * x + a11 * y + a12 * z
        z2 = a20 * x + a21 * y + a22 * z
        zax[j, 0], zax[j, 1], zax[j, 2] = z0, z1, z2
        if ji[j, 0] == 0:   # revolute: R = A exp(th [a]x) (Rodrigues)
            org[j, 0], org[j, 1], org[j, 2] = p0, p1, p2
            c, s = math.cos(th), math.sin(th)
            v = 1.0 - c
            m00, m01, m02 = c + x * x * v, x * y * v - z * s, x * z * v + y * s
            m10, m11, m12 = y * x * v + z * s, c + y * y * v, y * z * v - x * s
            m20, m21, m22 = z * x * v - y * s, z * y * v + x * s, c + z * z * v
            r00 = a00 * m00 + a01 * m10 + a02 * m20
            r01 = a00 * m01 + a01 * m11 + a02 * m21
            r02 = a00 * m02 + a01 * m12 + a02 * m22
            r10 = a10 * m00 + a11 * m10 + a12 * m20
            r11 = a10 * m01 + a11 * m11 + a12 * m21
            r12 = a10 * m02 + a11 * m12 + a12 * m22
            r20 = a20 * m00 + a21 * m10 + a22 * m20
            r21 = a20 * m01 + a21 * m11 + a22 * m21
            r22 = a20 * m02 + a21 * m12 + a22 * m22
        else:   # prismatic: p += th z, R = A
            p0, p1, p2 = p0 + z0 * th, p1 + z1 * th, p2 + z2 * th
            org[j, 0], org[j, 1], org[j, 2] = p0, p1, p2
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = a00, a01, a02, a10, a11, a12, a20, a21, a22
    t0, t1, t2 = endT[9], endT[10], endT[11]
    p[0] = p0 + r00 * t0 + r01 * t1 + r02 * t2
    p[1] = p1 + r10 * t0 + r11 * t1 + r12 * t2
    p[2] = p2 + r20 * t0 + r21 * t1 + r22 * t2
    for c in range(3):
        b0, b1, b2 = endT[c], endT[3 + c], endT[6 + c]
        R[0, c] = r00 * b0 + r01 * b1 + r02 * b2
        R[1, c] = r10 * b0 + r11 * b1 + r12 * b2
        R[2, c] = r20 * b0 + r21 * b1 + r22 * b2


@njit(cache=_CACHE, inline="always", error_model="numpy")
def jacobian(org, zax, p, rows, jf, ji, G):
    """World-aligned frame Jacobian: column i sums mult_j [z_j x (p - o_j); z_j] (revolute)
    or mult_j [z_j; 0] (prismatic) over the joints driven by coordinate i."""
    for a in range(rows):
        for b in range(G.shape[1]):
            G[a, b] = 0.0
    for j in range(ji.shape[0]):
        c, m = ji[j, 1], jf[j, 15]
        z0, z1, z2 = zax[j, 0], zax[j, 1], zax[j, 2]
        if ji[j, 0] == 0:
            d0, d1, d2 = p[0] - org[j, 0], p[1] - org[j, 1], p[2] - org[j, 2]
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


@njit(cache=_CACHE, inline="always", error_model="numpy")
def log3(R, w):
    """w with exp([w]x) = R, |w| in [0, pi]: theta = atan2(|v| / 2, (tr R - 1) / 2),
    v = vee(R - R^T); near pi the axis from the diagonal of (R + R^T) / 2."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    v0, v1, v2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    s2 = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    th = math.atan2(0.5 * s2, c)
    if th < 1e-4:
        k = 0.5 + th * th / 12.0
        w[0], w[1], w[2] = k * v0, k * v1, k * v2
    elif th < math.pi - 1e-3:
        k = th / s2
        w[0], w[1], w[2] = k * v0, k * v1, k * v2
    else:
        d = 1.0 - c
        a0 = math.sqrt(max(0.0, (R[0, 0] - c) / d))
        a1 = math.sqrt(max(0.0, (R[1, 1] - c) / d))
        a2 = math.sqrt(max(0.0, (R[2, 2] - c) / d))
        if a0 >= a1 and a0 >= a2:
            a1 = 0.5 * (R[0, 1] + R[1, 0]) / (d * a0)
            a2 = 0.5 * (R[0, 2] + R[2, 0]) / (d * a0)
        elif a1 >= a2:
            a0 = 0.5 * (R[0, 1] + R[1, 0]) / (d * a1)
            a2 = 0.5 * (R[1, 2] + R[2, 1]) / (d * a1)
        else:
            a0 = 0.5 * (R[0, 2] + R[2, 0]) / (d * a2)
            a1 = 0.5 * (R[1, 2] + R[2, 1]) / (d * a2)
        if a0 * v0 + a1 * v1 + a2 * v2 < 0.0:
            a0, a1, a2 = -a0, -a1, -a2
        w[0], w[1], w[2] = th * a0, th * a1, th * a2


@njit(cache=_CACHE, inline="always", error_model="numpy")
def exp3(w, R):
    """R = exp([w]x) (Rodrigues; its Taylor series below |w| = 1e-8)."""
    th = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if th < 1e-8:
        a, b = 1.0, 0.5
    else:
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / (th * th)
    x, y, z = w[0], w[1], w[2]
    R[0, 0] = 1.0 - b * (y * y + z * z)
    R[1, 1] = 1.0 - b * (x * x + z * z)
    R[2, 2] = 1.0 - b * (x * x + y * y)
    R[0, 1], R[1, 0] = -a * z + b * x * y, a * z + b * x * y
    R[0, 2], R[2, 0] = a * y + b * x * z, -a * y + b * x * z
    R[1, 2], R[2, 1] = -a * x + b * y * z, a * x + b * y * z


@njit(cache=_CACHE, inline="always", error_model="numpy")
def brake(d, A):
    """The largest step s [rad] per tick from which the joint can still stop within d [rad]
    at an acceleration step A = a_max dt^2: s + s^2 / (2 A) <= d."""
    if d <= 0.0:
        return 0.0
    return A * (math.sqrt(1.0 + 2.0 * d / A) - 1.0)


@njit(cache=_CACHE, inline="always", error_model="numpy")
def box(q, s_prev, lim, lo, hi):
    """lo, hi: the bounds of the step s from lim = (v_max dt, a_max dt^2, lower, upper) rows:
    |s| <= v_max dt, |s - s_prev| <= a_max dt^2, lower <= q + s <= upper, and the braking
    bound |s| <= brake(distance to the limit ahead).  An empty box (rounding) becomes its
    middle point."""
    for i in range(q.shape[0]):
        V, A = lim[0, i], lim[1, i]
        dn, up = lim[2, i] - q[i], lim[3, i] - q[i]
        h, low = min(V, up), max(-V, dn)
        if A < np.inf:
            h = min(h, s_prev[i] + A, brake(up, A))
            low = max(low, s_prev[i] - A, -brake(-dn, A))
        if low > h:
            h = low = 0.5 * (low + h)
        lo[i], hi[i] = low, h


@njit(cache=_CACHE, inline="always", error_model="numpy")
def chol_solve(A, b, m, x, L):
    """Solve A x = b (m x m, symmetric positive definite) by Cholesky; False if not definite."""
    for j in range(m):
        s = A[j, j]
        for t in range(j):
            s -= L[j, t] * L[j, t]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, m):
            s = A[i, j]
            for t in range(j):
                s -= L[i, t] * L[j, t]
            L[i, j] = s / d
    for i in range(m):
        s = b[i]
        for t in range(i):
            s -= L[i, t] * x[t]
        x[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):
        s = x[i]
        for t in range(i + 1, m):
            s -= L[t, i] * x[t]
        x[i] = s / L[i, i]
    return True


@njit(cache=_CACHE, inline="always", error_model="numpy")
def face_solve(G, e, m, lam, act, x, z, rest, A, y, L):
    """The minimiser z of ||G z - e||^2 + lam ||z||^2 on the face z_C = x_C (C: the joints
    with act != 0, held at x): with r = e - G_C x_C,

        z_F = G_F^T (G_F G_F^T + lam I)^-1 r        (|F| >= m: the m x m system), or
        z_F = (G_F^T G_F + lam I)^-1 G_F^T r        (|F| < m: the |F| x |F| one, in A, L),

    the same z, from the smaller (better conditioned) system.  False if it is not definite."""
    n = G.shape[1]
    nf = 0
    for b in range(n):
        z[b] = x[b]
        if act[b] == 0.0:
            nf += 1
    for a in range(m):
        s = e[a]
        for b in range(n):
            if act[b] != 0.0:
                s -= G[a, b] * x[b]
        rest[a] = s
    if nf == 0:
        return True
    if nf >= m:
        for a in range(m):
            for c in range(a + 1):
                s = 0.0
                for b in range(n):
                    if act[b] == 0.0:
                        s += G[a, b] * G[c, b]
                A[a, c] = s
                A[c, a] = s
            A[a, a] += lam
        if not chol_solve(A, rest, m, y, L):
            return False
        for b in range(n):
            if act[b] == 0.0:
                s = 0.0
                for a in range(m):
                    s += G[a, b] * y[a]
                z[b] = s
        return True
    t = 0
    for bt in range(n):         # A = G_F^T G_F + lam I, y = G_F^T r (nf < m <= 6 rows)
        if act[bt] != 0.0:
            continue
        u = 0
        for bu in range(bt + 1):
            if act[bu] == 0.0:
                s = 0.0
                for a in range(m):
                    s += G[a, bt] * G[a, bu]
                A[t, u] = s
                A[u, t] = s
                u += 1
        A[t, t] += lam
        s = 0.0
        for a in range(m):
            s += G[a, bt] * rest[a]
        y[t] = s
        t += 1
    if not chol_solve(A, y, nf, y, L):      # in place: x[i] is written after b[i] is read
        return False
    t = 0
    for b in range(n):
        if act[b] == 0.0:
            z[b] = y[t]
            t += 1
    return True


#: the most face solves of :func:`box_lsq`'s second phase, exact: ``RELEASE_ROUNDS`` n + 3
RELEASE_ROUNDS = 3


def release_rounds(n: int) -> int:
    """The ``rounds`` of :func:`box_lsq` that make its step exact for n joints."""
    return RELEASE_ROUNDS * n + 3


@njit(cache=_CACHE, inline="always", error_model="numpy")
def box_lsq(G, e, m, lam, blo, bhi, ds, act, z, rest, A, y, L, rounds):
    """ds = argmin ||G ds - e||^2 + lam ||ds||^2 subject to blo <= ds <= bhi (G: m x n, the
    first m rows), by an active-set method on the n joint steps; act[i] = -1 / +1 marks a
    joint held at blo / bhi, 0 a free one.

    1. Greedy start: the unconstrained step G^T (G G^T + lam I)^-1 e; every free joint that
       leaves the box is held at the bound it crosses and the free ones solved again on that
       face (:func:`face_solve`), at most n + 1 rounds.  Where no joint leaves the box this
       is the whole answer (lam as given).
    2. Otherwise (lam at least 1e-12 ||G||_F^2 from here on, definite) the primal active-set
       iteration from that feasible point: on a face's minimiser, the gradient
       g = G^T (G ds - e) + lam ds is the held joints' KKT multiplier; a joint held at bhi
       with g_i > tol (or at blo with g_i < -tol; tol = 1e-12 max_i (|G|^T (|G ds| + |e|) +
       lam |ds|)_i, the rounding scale of g) would lower the objective by moving inward, and
       the worst of them is released.  Each face solve z is then approached from ds,
       ds + alpha (z - ds) with the largest alpha in [0, 1] inside the box; a joint that
       blocks is held at its bound.  Every step keeps ds feasible and lowers the objective;
       at most ``rounds`` face solves (:func:`release_rounds`), then ds (feasible) as it
       is; ``rounds`` = 0: the greedy start alone (no joint released).

    Returns the number of joints held at a bound (-1: the first phase's system was not
    definite, ds = 0)."""
    n = G.shape[1]
    floor = 0.0
    for a in range(m):
        for b in range(n):
            floor += G[a, b] * G[a, b]
    floor = 1e-12 * max(floor, 1.0)
    for i in range(n):
        act[i] = 0.0
        ds[i] = 0.0
    lam_r = lam
    moved = False
    for rnd in range(n + 1):
        if not face_solve(G, e, m, lam_r, act, ds, z, rest, A, y, L):
            for i in range(n):
                ds[i] = 0.0
            return -1
        moved = False
        for b in range(n):
            if act[b] == 0.0:
                if z[b] > bhi[b]:
                    ds[b], act[b], moved = bhi[b], 1.0, True
                elif z[b] < blo[b]:
                    ds[b], act[b], moved = blo[b], -1.0, True
                else:
                    ds[b] = z[b]
        if not moved:
            break
        lam_r = max(lam, floor)
    held = 0
    for b in range(n):
        if act[b] != 0.0:
            held += 1
    if held == 0:
        return 0
    lam_r = max(lam, floor)
    stationary = not moved          # ds is its face's minimiser
    for rnd in range(rounds):
        if stationary:
            for a in range(m):      # rest = G ds - e, y = |G ds| + |e| (scratch)
                r = 0.0
                for c in range(n):
                    r += G[a, c] * ds[c]
                rest[a] = r - e[a]
                y[a] = abs(r) + abs(e[a])
            scale = 0.0
            for b in range(n):      # z = the gradient g, scale its rounding scale
                sg, sc = lam_r * ds[b], lam_r * abs(ds[b])
                for a in range(m):
                    sg += G[a, b] * rest[a]
                    sc += abs(G[a, b]) * y[a]
                z[b] = sg
                scale = max(scale, sc)
            tol = 1e-12 * scale
            worst, wg = -1, tol
            for b in range(n):
                gb = z[b] * act[b]      # > 0: the held joint would lower the objective inward
                if gb > wg:
                    worst, wg = b, gb
            if worst < 0:
                break
            act[worst] = 0.0
        if not face_solve(G, e, m, lam_r, act, ds, z, rest, A, y, L):
            break
        alpha, blk, side = 1.0, -1, 0.0
        for b in range(n):
            if act[b] == 0.0:
                d = z[b] - ds[b]
                if z[b] > bhi[b] and d > 0.0:
                    t = (bhi[b] - ds[b]) / d
                    if t < alpha:
                        alpha, blk, side = t, b, 1.0
                elif z[b] < blo[b] and d < 0.0:
                    t = (blo[b] - ds[b]) / d
                    if t < alpha:
                        alpha, blk, side = t, b, -1.0
        alpha = max(alpha, 0.0)
        for b in range(n):
            if act[b] == 0.0:
                ds[b] = z[b] if blk < 0 else ds[b] + alpha * (z[b] - ds[b])
        if blk >= 0:
            ds[blk] = bhi[blk] if side > 0.0 else blo[blk]
            act[blk] = side
        stationary = blk < 0
    held = 0
    for b in range(n):
        ds[b] = min(max(ds[b], blo[b]), bhi[b])
        if act[b] != 0.0:
            held += 1
    return held


@njit(cache=_CACHE, inline="always", error_model="numpy")
def lookahead(G, m, tgt, nlook, lim, rotw, wt, rho, M, L, rest, y, peak, up):
    """The weights of the weighted least norm, from the path ahead: for each of the ``nlook``
    samples d_j (6 floats each after the tick's 24 in ``tgt``: a future tick's displacement,
    position and rotation vector), v_j = W^-1 G^T (G W^-1 G^T)^-1 d_j; a joint whose peak
    |v_ij| exceeds rho V_i is marked up[i] = 1 (its weight to grow), every other one 0 (to
    decay).  G W^-1 G^T not definite: the marks are kept."""
    n = G.shape[1]
    for a in range(m):
        for c in range(a + 1):
            sm = 0.0
            for b in range(n):
                sm += G[a, b] * G[c, b] / wt[b]
            M[a, c] = sm
            M[c, a] = sm
    tr = 0.0
    for a in range(m):
        tr += M[a, a]
    for a in range(m):
        M[a, a] += 1e-12 * tr
    for a in range(m):
        rest[a] = 0.0
    if not chol_solve(M, rest, m, y, L):     # factors M into L once
        return
    for b in range(n):
        peak[b] = 0.0
    for j in range(nlook):
        base = 24 + 6 * j
        for a in range(m):      # y = M^-1 d_j by the factor L (L L^T = M)
            sm = tgt[base + a] if a < 3 else rotw * tgt[base + a]
            for t in range(a):
                sm -= L[a, t] * y[t]
            y[a] = sm / L[a, a]
        for a in range(m - 1, -1, -1):
            sm = y[a]
            for t in range(a + 1, m):
                sm -= L[t, a] * y[t]
            y[a] = sm / L[a, a]
        for b in range(n):
            sm = 0.0
            for a in range(m):
                sm += G[a, b] * y[a]
            v = abs(sm) / wt[b]
            if v > peak[b]:
                peak[b] = v
    for b in range(n):
        up[b] = 1.0 if peak[b] > rho * lim[0, b] else 0.0


@njit(cache=_CACHE, error_model="numpy")
def tick(q, s_prev, tgt, lim, par, given, out, W, jf, ji, endT):
    """One tick (see the module docstring).  ``tgt`` = (x_k, x_{k+1}, R_k, R_{k+1}) (24);
    ``par`` (:data:`PAR_SLOTS`); ``given`` = (p, R, G) observed at q_k (3 + 9 + 6 n; read
    when ``mode = 1``), then the look-ahead state (:data:`GIVEN_WEIGHTS`, :func:`given_size`);
    ``out`` = (s (n), error, rotation error, joints held at a bound (summed over the steps),
    solves, FK evaluations); ``W`` the scratch (:func:`scratch_shape`).  Updates in place: q <- q + s,
    s_prev <- s."""
    n, k = q.shape[0], ji.shape[0]
    gain, lam = par[P_GAIN], par[P_LAM]
    iters, m, mode, rotw = int(par[P_ITERS]), int(par[P_ROWS]), int(par[P_MODE]), par[P_ROTW]
    # every work array is a view of the scratch W (no allocation per tick)
    org, zax = W[0:k, 0:3], W[k:2 * k, 0:3]
    b = 2 * k
    R, RT, M = W[b:b + 3, 0:3], W[b + 3:b + 6, 0:3], W[b + 6:b + 9, 0:3]
    G, A, L = W[b + 9:b + 15, 0:n], W[b + 15:b + 21, 0:6], W[b + 21:b + 27, 0:6]
    r = b + 27
    p, pT, w, w2 = W[r, 0:3], W[r + 1, 0:3], W[r + 2, 0:3], W[r + 3, 0:3]
    e, rest, y = W[r + 4, 0:6], W[r + 5, 0:6], W[r + 6, 0:6]
    lo, hi, blo, bhi = W[r + 7, 0:n], W[r + 8, 0:n], W[r + 9, 0:n], W[r + 10, 0:n]
    s, ds, x, act, z = W[r + 11, 0:n], W[r + 12, 0:n], W[r + 13, 0:n], W[r + 14, 0:n], W[r + 15, 0:n]
    peak, dsc = W[r + 16, 0:n], W[r + 17, 0:n]
    nlook = int(par[P_NLOOK])
    g0 = GIVEN_WEIGHTS + 6 * n
    wt, up = given[g0:g0 + n], given[g0 + n:g0 + 2 * n]
    for i in range(n):
        s[i] = 0.0
    box(q, s_prev, lim, lo, hi)
    nfk, nsolve, nclamp = 0, 0, 0
    if mode == 0:
        forward(q, org, zax, R, p, jf, ji, endT)
        nfk += 1
    else:
        iters = 1
        for a in range(3):
            p[a] = given[a]
            for b in range(3):
                R[a, b] = given[3 + 3 * a + b]
        for a in range(m):
            for b in range(n):
                G[a, b] = given[12 + a * n + b]
    # the tick's target
    for a in range(3):
        pT[a] = tgt[3 + a] if gain == 1.0 else p[a] + (tgt[3 + a] - tgt[a]) + gain * (tgt[a] - p[a])
    if m == 6:
        if gain == 1.0:
            for a in range(3):
                for b in range(3):
                    RT[a, b] = tgt[15 + 3 * a + b]
        else:   # w = log(R_{k+1} R_k^T) + gain log(R_k R^T);  R_T = exp(w) R
            for a in range(3):
                for b in range(3):
                    sm = 0.0
                    for c in range(3):
                        sm += tgt[15 + 3 * a + c] * tgt[6 + 3 * b + c]
                    M[a, b] = sm
            log3(M, w)
            for a in range(3):
                for b in range(3):
                    sm = 0.0
                    for c in range(3):
                        sm += tgt[6 + 3 * a + c] * R[b, c]
                    M[a, b] = sm
            log3(M, w2)
            for a in range(3):
                w[a] += gain * w2[a]
            exp3(w, M)
            for a in range(3):
                for b in range(3):
                    sm = 0.0
                    for c in range(3):
                        sm += M[a, c] * R[c, b]
                    RT[a, b] = sm
    for it in range(iters):
        if it > 0:
            for i in range(n):
                x[i] = q[i] + s[i]
            forward(x, org, zax, R, p, jf, ji, endT)
            nfk += 1
        if mode == 0:
            jacobian(org, zax, p, m, jf, ji, G)
        for a in range(3):
            e[a] = pT[a] - p[a]
        if m == 6:
            for a in range(3):
                for b in range(3):
                    sm = 0.0
                    for c in range(3):
                        sm += RT[a, c] * R[b, c]
                    M[a, b] = sm
            log3(M, w)
            for a in range(3):
                e[3 + a] = rotw * w[a]
            if rotw != 1.0:
                for a in range(3, 6):
                    for b in range(n):
                        G[a, b] *= rotw
        if nlook > 0:   # the weighted least norm: ds = D u, G D, the box / D, D = W^-1/2
            if it == 0:
                if given[g0 + 2 * n] <= 0.0:      # the prediction, every P_PERIOD-th tick
                    lookahead(G, m, tgt, nlook, lim, rotw, wt, par[P_RHO], A, L, rest, y, peak, up)
                    given[g0 + 2 * n] = par[P_PERIOD] - 1.0
                else:
                    given[g0 + 2 * n] -= 1.0
                for b in range(n):      # every tick: the marked weights grow, the others decay
                    if up[b] != 0.0:
                        wt[b] = min(wt[b] * par[P_GROW], par[P_WMAX])
                    else:
                        wt[b] = max(wt[b] / par[P_DECAY], 1.0)
                    dsc[b] = 1.0 / math.sqrt(wt[b])
            for a in range(m):
                for b in range(n):
                    G[a, b] *= dsc[b]
            for i in range(n):
                blo[i], bhi[i] = (lo[i] - s[i]) / dsc[i], (hi[i] - s[i]) / dsc[i]
        else:
            for i in range(n):
                blo[i], bhi[i] = lo[i] - s[i], hi[i] - s[i]
        c = box_lsq(G, e, m, lam, blo, bhi, ds, act, z, rest, A, y, L, int(par[P_RELEASE]))
        nsolve += 1
        if c < 0:
            break
        nclamp += c
        if nlook > 0:
            for i in range(n):
                ds[i] *= dsc[i]
        for i in range(n):
            s[i] = min(max(s[i] + ds[i], lo[i]), hi[i])
    for i in range(n):
        out[i] = s[i]
        s_prev[i] = s[i]
    out[n + OUT_ERR] = np.nan
    out[n + OUT_ROT] = np.nan
    if mode == 0:   # the error at q_{k+1} against the desired x_{k+1}, R_{k+1}
        for i in range(n):
            x[i] = q[i] + s[i]
        forward(x, org, zax, R, p, jf, ji, endT)
        nfk += 1
        d0, d1, d2 = tgt[3] - p[0], tgt[4] - p[1], tgt[5] - p[2]
        out[n + OUT_ERR] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        for a in range(3):
            for b in range(3):
                sm = 0.0
                for c in range(3):
                    sm += tgt[15 + 3 * a + c] * R[b, c]
                M[a, b] = sm
        log3(M, w)
        out[n + OUT_ROT] = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    for i in range(n):
        q[i] += s[i]
    out[n + OUT_CLAMPED] = nclamp
    out[n + OUT_SOLVES] = nsolve
    out[n + OUT_FK] = nfk
