"""The compiled functions (numba ``njit``, cached): FK, Jacobian, step, whole solve.

Imported only when numba is available, through :func:`methods.kernel.cache.load` (which
chooses the cache directory and says when :func:`run` compiles).  One entry point is compiled
at import (:func:`run`, one signature); :func:`fk_and_jacobian` and :func:`one_step` (for
tests) compile at their first call.  Every function takes the
chain arrays of :class:`methods.kernel.chain.Chain` (``Chain.arrays()``) as its last
arguments: one compiled code serves every arm.  Units: q [rad] (or [m] for prismatic joints),
positions [m], rotation errors [rad].
"""

from __future__ import annotations

import numpy as np
from numba import carray, njit, prange, types
from numba.extending import intrinsic

from .cache import prepare

_CACHE = prepare()   # where the machine code is cached (see methods.kernel.cache)

# statuses, in the order of methods.kernel.methods.STATUSES; BAD_START: q0 non-finite or
# outside the limits (the caller raises, naming the joint); REFUTED: the loop stopped as
# converged but the final check of the returned q disagrees (:func:`run`); BAD_TARGET: a
# non-finite target or a rotation that is not one (:func:`run`; the caller raises)
CONVERGED, MAX_ITER, SINGULAR, DIVERGED, STALLED, NO_PROGRESS, BAD_START = 0, 1, 2, 3, 4, 5, 6
REFUTED, BAD_TARGET = 7, 8
#: :func:`solve` stopped after its budget of joint updates; called again with ``resume`` it
#: goes on where it stopped (its state is in ``ws``, ``out`` and ``trace``)
PAUSED = 9
#: the most rows a trace keeps: iterates 0 .. TRACE_ROWS - 2 and the last one (the row
#: TRACE_ROWS - 1 is overwritten by every later iterate); the counts stay exact
TRACE_ROWS = 10_000
#: floats of the resume state at the end of the scratch (see :func:`run`)
STATE = 11
#: int64 columns of the packed chain ji (see :meth:`methods.kernel.chain.Chain.arrays`)
JI = 7
#: slack of the final check's limit test [rad or m] (as methods.solve.LIMIT_SLACK)
LIMIT_SLACK = 1e-9
# step rules
SUGIHARA, CHAN, NEWTON = 0, 1, 2
SINGULAR_RCOND = 1e-12
#: polish (ipar[5]): the undamped Newton step within this factor of tol and rot_tol
POLISH_FACTOR = 100.0
TWO_PI = 2.0 * np.pi
DIVERGENCE_FACTOR = 1e3
#: the joint-limit trap test ends an attempt at its second update in a row that fails it (one:
#: on the tuning split, 4,000 panda pose targets, 13 more targets missed than without the
#: test; two: 1)
HELD_STRIKES = 2

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


@intrinsic
def _data(typingctx, arr):
    """The data pointer of a C-contiguous array (a ``CPointer`` of its dtype), for
    :func:`_borrow` and :func:`_grid` (any other layout does not type: its entries are not
    where a C-ordered view of the pointer would read them)."""
    if not isinstance(arr, types.Array) or arr.layout != "C":
        return None

    def codegen(context, builder, signature, args):
        return context.make_array(signature.args[0])(context, builder, args[0]).data

    return types.CPointer(arr.dtype)(arr), codegen


@intrinsic
def _call_fk(typingctx, fk, q, org, zax, R, p, rot):
    """Call the forward kinematics at address ``fk`` (a function compiled for one chain by
    :mod:`methods.kernel.specialize`: void(q, org, zax, R, p, rot) on the data pointers of
    C-contiguous float64 arrays, ``rot`` an int64) as :func:`forward` (q, org, zax, R_out,
    p_out, ..., rot) is called."""
    arrays = (q, org, zax, R, p)
    if not (isinstance(fk, types.Integer) and isinstance(rot, types.Boolean) and all(
            isinstance(a, types.Array) and a.layout == "C" and a.dtype == types.float64 for a in arrays)):
        return None

    def codegen(context, builder, signature, args):
        from llvmlite import ir
        ptrs = [context.make_array(t)(context, builder, v).data
                for t, v in zip(signature.args[1:6], args[1:6])]
        fnty = ir.FunctionType(ir.VoidType(), [ir.DoubleType().as_pointer()] * 5 + [ir.IntType(64)])
        target = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(target, ptrs + [builder.zext(args[6], ir.IntType(64))])
        return context.get_dummy_value()

    return types.void(fk, q, org, zax, R, p, rot), codegen


@njit(cache=_CACHE, inline="always", error_model="numpy")
def _borrow(a):
    """The C-contiguous array ``a`` again, as an array that does not own its memory (no
    meminfo): its views then skip numba's reference counting, an atomic increment and
    decrement each (measured: 10 views and a reshape 46 -> 21 ns).  The same memory, the same
    numbers; valid while ``a`` lives (the caller's argument: the whole call)."""
    return carray(_data(a), a.shape)


@njit(cache=_CACHE, inline="always", error_model="numpy")
def _grid(a, rows, cols):
    """The first rows x cols entries of the 1-d C-contiguous array ``a`` as a C-ordered
    rows x cols array: ``a[:rows * cols].reshape((rows, cols))``, the same memory, built from
    the data pointer (numba's reshape calls a helper that checks the strides: the prologue's six
    reshapes were 0.2-0.4 us of a solve).  The caller makes sure ``a`` holds rows x cols
    entries."""
    return carray(_data(a), (rows, cols))


@njit(cache=_CACHE, error_model="numpy")
def uniform(seed, m):
    """The m-th uniform number in [0, 1) of stream ``seed``: splitmix64 of seed + (m+1) gamma,
    top 53 bits (counter-based, so the Python twin in :mod:`methods.kernel.starts` draws the
    same numbers)."""
    z = np.uint64(seed) + np.uint64(m + 1) * _GAMMA
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * (1.0 / 9007199254740992.0)


@njit(cache=_CACHE, error_model="numpy")
def draw_start(seed, k, lo, hi, q):
    """Start k of stream ``seed``: q_i = lo_i + (hi_i - lo_i) u_{k n + i}."""
    n = q.shape[0]
    for i in range(n):
        q[i] = lo[i] + (hi[i] - lo[i]) * uniform(seed, k * n + i)


# sincos: fdlibm's kernels (__kernel_sin, __kernel_cos) after a two-term Cody-Waite reduction
_PIO2_1 = 1.57079632673412561417e+00    # the first 33 bits of pi / 2: k * _PIO2_1 is exact
_PIO2_1T = 6.07710050650619224932e-11   # pi / 2 - _PIO2_1
_INV_PIO2 = 6.36619772367581382433e-01
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
#: |x| beyond which :func:`sincos` calls the library (the reduction's error grows with |x|)
SINCOS_RANGE = 1e5


@njit(cache=_CACHE, inline="always", error_model="numpy")
def sincos(x):
    """(sin x, cos x) in plain double arithmetic, within 1 ulp of the library's (measured: max
    relative difference 2.2e-16 on 10^6 arguments in [-10^4, 10^4]) at half its cost (8 vs 15
    ns a pair), and the same bits on every CPU (no library code chosen by the CPU, no fused
    multiply-add: numba contracts nothing without fastmath).  x = k pi / 2 + r, |r| <= pi / 4,
    r = (x - k P1) - k P1t (P1 = 33 bits of pi / 2, so k P1 and the first difference are exact);
    sin r = r + r^3 (S1 + z S2 + ... + z^5 S6), cos r = 1 - (z / 2 - z^2 (C1 + ... + z^5 C6)),
    z = r^2 (fdlibm's minimax coefficients); the quadrant k mod 4 swaps and signs them (exactly).
    |x| > SINCOS_RANGE or non-finite: the library's np.sin, np.cos."""
    if not abs(x) <= SINCOS_RANGE:
        return np.sin(x), np.cos(x)
    k = np.floor(x * _INV_PIO2 + 0.5)
    r = (x - k * _PIO2_1) - k * _PIO2_1T
    z = r * r
    s = r + (z * r) * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    c = 1.0 - (0.5 * z - z * (z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))))
    m = int(k) & 3   # the quadrant without branches (random angles would mispredict them)
    odd = (m & 1) != 0
    return (1.0 - (m & 2)) * (c if odd else s), (1.0 - ((m + 1) & 2)) * (s if odd else c)


@njit(cache=_CACHE, inline="always", error_model="numpy")
def forward(q, org, zax, R_out, p_out, jf, ji, endT, rot):
    """End-frame placement (R_out, p_out; R_out only where ``rot``: the position task does not
    read it) at user coordinates q, and for every chain joint its
    world origin ``org[j]`` and world axis ``zax[j]`` (for the Jacobian).  ``jf``, ``ji``,
    ``endT``: the packed chain (:meth:`methods.kernel.chain.Chain.arrays`).  Written in scalars
    (the running placement in 12 locals): numba keeps them in registers."""
    for j in range(ji.shape[0]):   # the joint angles' cos and sin first, parked in zax (the
        th = jf[j, 15] * q[ji[j, 1]] + jf[j, 16]   # branches of sincos then do not interrupt the chain)
        sn, cs = sincos(th)
        zax[j, 0], zax[j, 1], zax[j, 2] = cs, sn, th
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    p0, p1, p2 = 0.0, 0.0, 0.0
    for j in range(ji.shape[0]):
        c, s, th = zax[j, 0], zax[j, 1], zax[j, 2]
        # p += R t_j;  T = R P_j   (the joint's placement in its parent)
        t0, t1, t2 = jf[j, 9], jf[j, 10], jf[j, 11]
        p0, p1, p2 = (p0 + r00 * t0 + r01 * t1 + r02 * t2, p1 + r10 * t0 + r11 * t1 + r12 * t2,
                      p2 + r20 * t0 + r21 * t1 + r22 * t2)
        kind = ji[j, 3]
        if kind == 1:   # the placement's rotation is the identity: T = R
            a00, a01, a02, a10, a11, a12, a20, a21, a22 = r00, r01, r02, r10, r11, r12, r20, r21, r22
        elif kind == 2:   # a signed permutation (rpy in multiples of pi / 2): column c of T is
            # column s_c of R times B[s_c, c] = +-1 (selects, not products: the same numbers)
            s0, s1, s2 = ji[j, 4], ji[j, 5], ji[j, 6]
            b0, b1, b2 = jf[j, 3 * s0], jf[j, 3 * s1 + 1], jf[j, 3 * s2 + 2]
            a00 = (r00 if s0 == 0 else (r01 if s0 == 1 else r02)) * b0
            a10 = (r10 if s0 == 0 else (r11 if s0 == 1 else r12)) * b0
            a20 = (r20 if s0 == 0 else (r21 if s0 == 1 else r22)) * b0
            a01 = (r00 if s1 == 0 else (r01 if s1 == 1 else r02)) * b1
            a11 = (r10 if s1 == 0 else (r11 if s1 == 1 else r12)) * b1
            a21 = (r20 if s1 == 0 else (r21 if s1 == 1 else r22)) * b1
            a02 = (r00 if s2 == 0 else (r01 if s2 == 1 else r02)) * b2
            a12 = (r10 if s2 == 0 else (r11 if s2 == 1 else r12)) * b2
            a22 = (r20 if s2 == 0 else (r21 if s2 == 1 else r22)) * b2
        else:
            b00, b01, b02 = jf[j, 0], jf[j, 1], jf[j, 2]
            b10, b11, b12 = jf[j, 3], jf[j, 4], jf[j, 5]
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
        if x == 0.0 and y == 0.0:   # an axis along a coordinate axis: one column of T (the
            z0, z1, z2 = a02 * z, a12 * z, a22 * z   # products with 0 skipped, the same numbers)
        elif x == 0.0 and z == 0.0:
            z0, z1, z2 = a01 * y, a11 * y, a21 * y
        elif y == 0.0 and z == 0.0:
            z0, z1, z2 = a00 * x, a10 * x, a20 * x
        else:
            z0 = a00 * x + a01 * y + a02 * z
            z1 = a10 * x + a11 * y + a12 * z
            z2 = a20 * x + a21 * y + a22 * z
        zax[j, 0], zax[j, 1], zax[j, 2] = z0, z1, z2
        if ji[j, 0] == 0:   # revolute: R = T exp(th [a]x)
            org[j, 0], org[j, 1], org[j, 2] = p0, p1, p2
            v = 1.0 - c
            # an axis along a coordinate axis (most URDF joints) skips the products with the
            # zero entries of exp(th [a]x): the same numbers as the general formula below
            if x == 0.0 and y == 0.0:
                m00, m01, m10, m11, m22 = c, -z * s, z * s, c, c + z * z * v
                r00, r01, r02 = a00 * m00 + a01 * m10, a00 * m01 + a01 * m11, a02 * m22
                r10, r11, r12 = a10 * m00 + a11 * m10, a10 * m01 + a11 * m11, a12 * m22
                r20, r21, r22 = a20 * m00 + a21 * m10, a20 * m01 + a21 * m11, a22 * m22
            elif x == 0.0 and z == 0.0:
                m00, m02, m11, m20, m22 = c, y * s, c + y * y * v, -y * s, c
                r00, r01, r02 = a00 * m00 + a02 * m20, a01 * m11, a00 * m02 + a02 * m22
                r10, r11, r12 = a10 * m00 + a12 * m20, a11 * m11, a10 * m02 + a12 * m22
                r20, r21, r22 = a20 * m00 + a22 * m20, a21 * m11, a20 * m02 + a22 * m22
            elif y == 0.0 and z == 0.0:
                m00, m11, m12, m21, m22 = c + x * x * v, c, -x * s, x * s, c
                r00, r01, r02 = a00 * m00, a01 * m11 + a02 * m21, a01 * m12 + a02 * m22
                r10, r11, r12 = a10 * m00, a11 * m11 + a12 * m21, a11 * m12 + a12 * m22
                r20, r21, r22 = a20 * m00, a21 * m11 + a22 * m21, a21 * m12 + a22 * m22
            else:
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
        else:   # prismatic: p += th z, R = T
            p0, p1, p2 = p0 + z0 * th, p1 + z1 * th, p2 + z2 * th
            org[j, 0], org[j, 1], org[j, 2] = p0, p1, p2
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = a00, a01, a02, a10, a11, a12, a20, a21, a22
    t0, t1, t2 = endT[9], endT[10], endT[11]
    p_out[0] = p0 + r00 * t0 + r01 * t1 + r02 * t2
    p_out[1] = p1 + r10 * t0 + r11 * t1 + r12 * t2
    p_out[2] = p2 + r20 * t0 + r21 * t1 + r22 * t2
    if not rot:
        return
    for c in range(3):
        b0, b1, b2 = endT[c], endT[3 + c], endT[6 + c]
        R_out[0, c] = r00 * b0 + r01 * b1 + r02 * b2
        R_out[1, c] = r10 * b0 + r11 * b1 + r12 * b2
        R_out[2, c] = r20 * b0 + r21 * b1 + r22 * b2


@njit(cache=_CACHE, inline="always", error_model="numpy")
def jacobian(org, zax, p_end, rows, jf, ji, G, direct):
    """Geometric Jacobian of the end frame, world-aligned (Pinocchio's LOCAL_WORLD_ALIGNED):
    column i sums mult_j [z_j x (p_end - o_j); z_j] (revolute) or mult_j [z_j; 0] (prismatic)
    over the joints j driven by coordinate i.  ``rows`` = 3 (position) or 6 (pose); ``direct``
    (:func:`one_joint_each`): joint j alone drives coordinate j, so each column is one term
    (0 + x = x: the same numbers, without clearing G first)."""
    k = ji.shape[0]
    if direct:   # joint j drives coordinate j alone: its column is written, not summed
        for j in range(k):
            m = jf[j, 15]
            z0, z1, z2 = zax[j, 0], zax[j, 1], zax[j, 2]
            if ji[j, 0] == 0:
                d0, d1, d2 = p_end[0] - org[j, 0], p_end[1] - org[j, 1], p_end[2] - org[j, 2]
                G[0, j] = m * (z1 * d2 - z2 * d1)
                G[1, j] = m * (z2 * d0 - z0 * d2)
                G[2, j] = m * (z0 * d1 - z1 * d0)
                if rows == 6:
                    G[3, j] = m * z0
                    G[4, j] = m * z1
                    G[5, j] = m * z2
            else:
                G[0, j] = m * z0
                G[1, j] = m * z1
                G[2, j] = m * z2
                if rows == 6:
                    G[3, j] = G[4, j] = G[5, j] = 0.0
        return
    G[:, :] = 0.0
    for j in range(k):
        c, m = ji[j, 1], jf[j, 15]
        z0, z1, z2 = zax[j, 0], zax[j, 1], zax[j, 2]
        if ji[j, 0] == 0:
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


@njit(cache=_CACHE, inline="always", error_model="numpy")
def one_joint_each(ji, n):
    """Whether chain joint j drives user coordinate j alone, for every j (no mimic joints)."""
    if ji.shape[0] != n:
        return False
    for j in range(n):
        if ji[j, 1] != j:
            return False
    return True


# called, not inlined at numba's level (pose task only, and long): inlined, the three of log3,
# spd_step and step6 took the first compile from 11.5 to 14.4 s at no measured speed-up
@njit(cache=_CACHE, error_model="numpy")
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


@njit(cache=_CACHE, inline="always", error_model="numpy")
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


@njit(cache=_CACHE, inline="always", error_model="numpy")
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


@njit(cache=_CACHE, inline="always", error_model="numpy")
def step3(G, f, lam, alpha, dq):
    """:func:`step` for 3 rows (the position task) in scalars: A = G G^T + lam I (every sum
    from 0.0, column index ascending, as the general loops), x = adj(A) f / det(A) (Cramer's
    rule on the symmetric 3 x 3: the cofactors are independent products, one division; the
    Cholesky factor it replaced chained three square roots and three divisions: the step alone
    on panda 92 -> 53 ns), dq = alpha G^T x.

    The same tests as :func:`spd_step`'s factor, on the same pivots: A = L D L^T has
    D = (a00, c22 / a00, det / c22) (c22 = a00 a11 - a10^2, the leading 2 x 2 minor); False
    when one is not > 0 or min D <= SINGULAR_RCOND max D, or dq is not finite.  The numbers
    agree with the factor's to rounding (relative 1e-14 on random panda Jacobians), not to the
    bit."""
    n = G.shape[1]
    a00 = a10 = a11 = a20 = a21 = a22 = 0.0
    for c in range(n):
        g0, g1, g2 = G[0, c], G[1, c], G[2, c]
        a00 += g0 * g0
        a10 += g1 * g0
        a11 += g1 * g1
        a20 += g2 * g0
        a21 += g2 * g1
        a22 += g2 * g2
    a00 += lam
    a11 += lam
    a22 += lam
    c00 = a11 * a22 - a21 * a21   # the cofactors (adj A is symmetric)
    c01 = a21 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    c11 = a00 * a22 - a20 * a20
    c12 = a10 * a20 - a00 * a21
    c22 = a00 * a11 - a10 * a10
    det = (a00 * c00 + a10 * c01) + a20 * c02
    if not (a00 > 0.0 and c22 > 0.0 and det > 0.0):
        return False
    d1 = c22 / a00
    d2 = det / c22
    if min(min(a00, d1), d2) <= SINGULAR_RCOND * max(max(a00, d1), d2):
        return False
    inv = 1.0 / det
    f0, f1, f2 = f[0], f[1], f[2]
    x0 = ((c00 * f0 + c01 * f1) + c02 * f2) * inv
    x1 = ((c01 * f0 + c11 * f1) + c12 * f2) * inv
    x2 = ((c02 * f0 + c12 * f1) + c22 * f2) * inv
    for c in range(n):
        v = alpha * (((0.0 + G[0, c] * x0) + G[1, c] * x1) + G[2, c] * x2)
        dq[c] = v
        if not np.isfinite(v):
            return False
    return True


@njit(cache=_CACHE, inline="always", error_model="numpy")
def step(G, f, rows, rule, w, w_n, alpha, A, x, dq):
    """dq = alpha G^T (G G^T + lambda I)^-1 f with lambda = w E + w_n (Sugihara), w E (Chan),
    0 (Newton's pseudo-inverse step, alpha = h), E = f'f / 2.  Returns False when
    G G^T + lambda I is numerically singular: a pivot <= 0, (smallest / largest pivot)^2 <=
    SINGULAR_RCOND, or a non-finite value (as :func:`methods.base.solve_spd`).  Six rows:
    :func:`step6`, the L D L^T factor of :func:`spd_step` written out in scalars (its bits);
    three rows: :func:`step3`, Cramer's rule with the same tests on the same pivots."""
    lam = 0.0
    if rule != NEWTON:
        E = 0.0
        for i in range(rows):
            E += f[i] * f[i]
        lam = w * 0.5 * E + (w_n if rule == SUGIHARA else 0.0)
    if rows == 3:
        return step3(G, f, lam, alpha, dq)
    return step6(G, f, lam, alpha, dq)


# called, not inlined at numba's level (pose task only, and long): inlined, the three of log3,
# spd_step and step6 took the first compile from 11.5 to 14.4 s at no measured speed-up
@njit(cache=_CACHE, error_model="numpy")
def spd_step(G, f, rows, lam, alpha, A, x, dq):
    """The rest of :func:`step` for ``rows`` rows: A = G G^T + lam I, its factor A = L D L^T
    (L unit lower, D diagonal: the square-root-free Cholesky, whose pivots D_j are the squares
    of the Cholesky factor's, so the same tests) in place -- L in the strict lower triangle,
    W = L D (transposed) in the strict upper, 1 / D_j on the diagonal --, x = A^-1 f by
    L y = f, L^T x = D^-1 y, dq = alpha G^T x (False: singular or non-finite)."""
    n = G.shape[1]
    for i in range(rows):
        for j in range(i + 1):
            s = 0.0
            for c in range(n):
                s += G[i, c] * G[j, c]
            A[i, j] = s
        A[i, i] += lam
    lo, hi = np.inf, 0.0
    for j in range(rows):   # D_j = A_jj - sum_c L_jc W_jc, W_ij = A_ij - sum_c L_ic W_jc
        s = A[j, j]
        for c in range(j):
            s -= A[j, c] * A[c, j]
        if not s > 0.0:
            return False
        inv = 1.0 / s
        A[j, j] = inv   # the pivot's reciprocal: one division a column, not one an entry
        lo, hi = min(lo, s), max(hi, s)
        for i in range(j + 1, rows):
            t = A[i, j]
            for c in range(j):
                t -= A[i, c] * A[c, j]
            A[j, i] = t
            A[i, j] = t * inv
    if lo <= SINGULAR_RCOND * hi:   # (smallest / largest Cholesky pivot)^2 = min D / max D
        return False
    for i in range(rows):   # L y = f
        s = f[i]
        for c in range(i):
            s -= A[i, c] * x[c]
        x[i] = s
    for i in range(rows - 1, -1, -1):   # L^T x = D^-1 y
        s = x[i] * A[i, i]
        for c in range(i + 1, rows):
            s -= A[c, i] * x[c]
        x[i] = s
    for c in range(n):
        s = 0.0
        for i in range(rows):
            s += G[i, c] * x[i]
        dq[c] = alpha * s
        if not np.isfinite(dq[c]):
            return False
    return True


# called, not inlined at numba's level (pose task only, and long): inlined, the three of log3,
# spd_step and step6 took the first compile from 11.5 to 14.4 s at no measured speed-up
@njit(cache=_CACHE, error_model="numpy")
def step6(G, f, lam, alpha, dq):
    """:func:`spd_step` for 6 rows (the pose task) written out in scalars (generated): the same
    operations in the same order as its loops, so the same bits, with the 21 entries of
    G G^T, the L D L^T factor and the solution in registers instead of the 6 x 6 scratch.  The
    square-root-free factor (see :func:`spd_step`): the Cholesky factor it replaces chained six
    square roots, each before its column's division (the step on random 6 x 7 G: 185 -> 147 ns,
    the numbers within 5e-14 relative)."""
    n = G.shape[1]
    a00 = 0.0
    a10 = a11 = 0.0
    a20 = a21 = a22 = 0.0
    a30 = a31 = a32 = a33 = 0.0
    a40 = a41 = a42 = a43 = a44 = 0.0
    a50 = a51 = a52 = a53 = a54 = a55 = 0.0
    for c in range(n):
        g0, g1, g2, g3, g4, g5 = G[0, c], G[1, c], G[2, c], G[3, c], G[4, c], G[5, c]
        a00 += g0 * g0
        a10 += g1 * g0
        a11 += g1 * g1
        a20 += g2 * g0
        a21 += g2 * g1
        a22 += g2 * g2
        a30 += g3 * g0
        a31 += g3 * g1
        a32 += g3 * g2
        a33 += g3 * g3
        a40 += g4 * g0
        a41 += g4 * g1
        a42 += g4 * g2
        a43 += g4 * g3
        a44 += g4 * g4
        a50 += g5 * g0
        a51 += g5 * g1
        a52 += g5 * g2
        a53 += g5 * g3
        a54 += g5 * g4
        a55 += g5 * g5
    a00 += lam
    a11 += lam
    a22 += lam
    a33 += lam
    a44 += lam
    a55 += lam
    s = a00
    if not s > 0.0:
        return False
    p0 = s
    r0 = 1.0 / s
    t = a10
    w10 = t
    l10 = t * r0
    t = a20
    w20 = t
    l20 = t * r0
    t = a30
    w30 = t
    l30 = t * r0
    t = a40
    w40 = t
    l40 = t * r0
    t = a50
    w50 = t
    l50 = t * r0
    s = a11
    s -= l10 * w10
    if not s > 0.0:
        return False
    p1 = s
    r1 = 1.0 / s
    t = a21
    t -= l20 * w10
    w21 = t
    l21 = t * r1
    t = a31
    t -= l30 * w10
    w31 = t
    l31 = t * r1
    t = a41
    t -= l40 * w10
    w41 = t
    l41 = t * r1
    t = a51
    t -= l50 * w10
    w51 = t
    l51 = t * r1
    s = a22
    s -= l20 * w20
    s -= l21 * w21
    if not s > 0.0:
        return False
    p2 = s
    r2 = 1.0 / s
    t = a32
    t -= l30 * w20
    t -= l31 * w21
    w32 = t
    l32 = t * r2
    t = a42
    t -= l40 * w20
    t -= l41 * w21
    w42 = t
    l42 = t * r2
    t = a52
    t -= l50 * w20
    t -= l51 * w21
    w52 = t
    l52 = t * r2
    s = a33
    s -= l30 * w30
    s -= l31 * w31
    s -= l32 * w32
    if not s > 0.0:
        return False
    p3 = s
    r3 = 1.0 / s
    t = a43
    t -= l40 * w30
    t -= l41 * w31
    t -= l42 * w32
    w43 = t
    l43 = t * r3
    t = a53
    t -= l50 * w30
    t -= l51 * w31
    t -= l52 * w32
    w53 = t
    l53 = t * r3
    s = a44
    s -= l40 * w40
    s -= l41 * w41
    s -= l42 * w42
    s -= l43 * w43
    if not s > 0.0:
        return False
    p4 = s
    r4 = 1.0 / s
    t = a54
    t -= l50 * w40
    t -= l51 * w41
    t -= l52 * w42
    t -= l53 * w43
    w54 = t
    l54 = t * r4
    s = a55
    s -= l50 * w50
    s -= l51 * w51
    s -= l52 * w52
    s -= l53 * w53
    s -= l54 * w54
    if not s > 0.0:
        return False
    p5 = s
    r5 = 1.0 / s
    lo, hi = min(np.inf, p0), max(0.0, p0)
    lo, hi = min(lo, p1), max(hi, p1)
    lo, hi = min(lo, p2), max(hi, p2)
    lo, hi = min(lo, p3), max(hi, p3)
    lo, hi = min(lo, p4), max(hi, p4)
    lo, hi = min(lo, p5), max(hi, p5)
    if lo <= SINGULAR_RCOND * hi:
        return False
    s = f[0]
    x0 = s
    s = f[1]
    s -= l10 * x0
    x1 = s
    s = f[2]
    s -= l20 * x0
    s -= l21 * x1
    x2 = s
    s = f[3]
    s -= l30 * x0
    s -= l31 * x1
    s -= l32 * x2
    x3 = s
    s = f[4]
    s -= l40 * x0
    s -= l41 * x1
    s -= l42 * x2
    s -= l43 * x3
    x4 = s
    s = f[5]
    s -= l50 * x0
    s -= l51 * x1
    s -= l52 * x2
    s -= l53 * x3
    s -= l54 * x4
    x5 = s
    s = x5 * r5
    x5 = s
    s = x4 * r4
    s -= l54 * x5
    x4 = s
    s = x3 * r3
    s -= l43 * x4
    s -= l53 * x5
    x3 = s
    s = x2 * r2
    s -= l32 * x3
    s -= l42 * x4
    s -= l52 * x5
    x2 = s
    s = x1 * r1
    s -= l21 * x2
    s -= l31 * x3
    s -= l41 * x4
    s -= l51 * x5
    x1 = s
    s = x0 * r0
    s -= l10 * x1
    s -= l20 * x2
    s -= l30 * x3
    s -= l40 * x4
    s -= l50 * x5
    x0 = s
    for c in range(n):
        s = 0.0
        s += G[0, c] * x0
        s += G[1, c] * x1
        s += G[2, c] * x2
        s += G[3, c] * x3
        s += G[4, c] * x4
        s += G[5, c] * x5
        v = alpha * s
        dq[c] = v
        if not np.isfinite(v):
            return False
    return True



@njit(cache=_CACHE, error_model="numpy")
def workspace_size(n, k, window):
    """Length of the float scratch the solve's work arrays are cut from (see
    :func:`_carve`): bounded by the no-progress ``window`` (a ring of window + 1 errors),
    whatever max_iter is."""
    return 3 * (9 + 2 * k + 1) + 6 * n + 36 + 12 + 3 * n + window + 1 + STATE


@njit(cache=_CACHE, error_model="numpy")
def trace_rows(max_iter):
    """Rows of the trace: max_iter + 1, at most TRACE_ROWS."""
    return min(max_iter + 1, TRACE_ROWS)


@njit(cache=_CACHE, inline="always", error_model="numpy")
def _carve(ws, n, k):
    """The work arrays as views of the scratch ws: W3 (the 3-column ones: R_d, joint origins,
    joint axes, R, T and p, by row slices, which cost nothing), G (6 x n), A (6 x 6) and v1
    (f, x, dq, q, q_new, the error history), the 2-d ones by :func:`_grid` (ws holds
    :func:`workspace_size` entries: the caller checks)."""
    m3 = 9 + 2 * k + 1
    W3 = _grid(ws, m3, 3)
    o = 3 * m3
    G = _grid(ws[o:], 6, n)
    o += 6 * n
    A = _grid(ws[o:], 6, 6)
    o += 36
    return W3, G, A, ws[o:]


#: floats of run's ``out`` after q: attempts, joint updates, Jacobian updates, observations,
#: trace length, the two final errors, the loop's status
OUT = 8


def buffer_size(n, k, max_iter, window):
    """Length of :func:`run`'s ``buf`` for n coordinates, k chain joints, max_iter and the
    no-progress window: bounded whatever max_iter is."""
    return n + OUT + trace_rows_py(max_iter) * (n + 5) + _py(workspace_size)(n, k, window) + 12 + n


def _py(f):
    """The Python function of a numba dispatcher (called from Python: no compilation for its
    argument types), or f itself where numba's JIT is disabled."""
    return getattr(f, "py_func", f)


#: :func:`trace_rows` for Python callers
trace_rows_py = _py(trace_rows)


#: the one signature :func:`run` is compiled for: other array types (another dtype, a
#: non-contiguous or read-only array) raise TypeError instead of compiling again
RUN_SIGNATURE = ("int64(float64[::1], float64[::1], int64, float64[::1], int64[::1], float64[::1], "
                 "int64, boolean, int64)")


@njit(RUN_SIGNATURE, cache=_CACHE, error_model="numpy")
def run(q0, target, seed, S, I, buf, budget, resume, fk):
    """The one compiled entry of a solve (:func:`methods.solve`, the kernel methods): the
    whole solve, then the final check of the q it returns.

    Arguments.  The settings and the chain packed once per (arm, settings) by
    :meth:`methods.kernel.methods.ArmKernel.static`: S (float) = [lower, upper, draw_lo,
    draw_hi, wrap (5 n) | fpar (8) | jf (17 k) | endT (12)] (wrap_i = 1 for an angle whose
    range is 2 pi or more: with limits a step that leaves the range is brought back by a
    multiple of 2 pi, the same joint angle, instead of clipped at the bound),
    I (int64) = [n, k | ipar (11) | ji (JI k)], fpar = [tol, rot_tol, w, w_n, alpha,
    stall_rho, held_rho, rot_w], ipar = [pose, norm, after_step, max_iter, restarts, polish, limits,
    rule, stall_k, clamp, held_k]; q0: n coordinates, or an
    empty array for start 0 of stream ``seed`` (:func:`draw_start`); target: p_d (3 entries,
    position task) or [p_d, R_d row-major] (12, pose task); buf (written, length
    :func:`buffer_size`): [out (n + OUT) | trace (:func:`trace_rows` x (n + 5)) | scratch].
    Nothing is allocated inside and nothing outside ``buf`` is written: calls on different
    buffers never share state (threads).  fk: 0 (the forward kinematics :func:`forward`, read
    from the packed chain), or the address of the one compiled for this chain by
    :mod:`methods.kernel.specialize` (the same numbers, bit for bit, in about two thirds of
    the time); nothing else may be passed.

    The solve: attempt 0 from the start, attempt k >= 1 from start k of stream ``seed``
    (:func:`draw_start` within the draw box), until one converges or ``restarts`` more
    attempts have failed.  Each attempt is the every-step-Jacobian loop of
    :class:`methods.base.JacobianEveryStep`: the stop rule of :meth:`methods.Problem.met`
    (``done``: ||f_p|| < tol and ||f_w|| < rot_tol; converged when done at the attempt's start,
    or, with ``after_step``, when done at this iterate and at the one before it: the step from
    a point within tol must land within tol), divergence test, Jacobian, :func:`step`, clip to
    [lower, upper] when ``limits``, stalled when q does not move (a singular or stalled step
    from a point within tol ends converged there, as in the Python loop); it also ends with
    no-progress when the smallest progress error (||f|| position, hypot(||f_p||, ||f_w||)
    pose) over the last ``stall_k`` joint updates is not below ``stall_rho`` times the
    smallest before them (``stall_k`` = 0: never; a ring of stall_k + 1 errors); and, with
    limits and ``held_k`` > 0, when at least ``held_k`` joints are held at a bound (q_i equal
    to it: clipped there) and the progress error is not below ``held_rho`` times the smallest
    before it in the attempt at ``HELD_STRIKES`` iterates in a row (a joint-limit trap: the
    attempt ends there instead of after the stall window; never the last attempt, which no
    other follows: a single attempt, ``restarts`` = 0, runs as without the test).  Pose task:
    the rotation rows of f and G are weighted by ``rot_w`` [m/rad] (the step minimises
    ||f_p||^2 + rot_w^2 ||f_w||^2;
    the tests read the unweighted errors).  One loop
    over the iterates of all attempts, each pass (1) starting an attempt where one is due,
    (2) evaluating the forward kinematics and error at q (an attempt's start, or the q a step
    reached), (3) deciding: stop the attempt, or step.

    Compile time (about 46 s before, on a quiet machine): :func:`forward` and :func:`error`
    have one call site each, so their code is inlined once; the solve is written out here,
    not inlined from a function of its own (numba copies an inlined function's IR block by
    block, each copy taking the function's whole scope: inlining the solve took more than
    half of the compile time); one entry point compiles at import.

    Writes out = [q (n), attempts, joint updates, Jacobian updates, observations, trace
    length, final ||f_p||, final ||f_w||, the loop's own status] and the last attempt's
    iterates to trace = [q (n), p (3), Jacobian computed (1), h (1)] per row (at most
    :func:`trace_rows` rows: past that the last row holds the latest iterate).

    Slices: budget > 0: once this call has evaluated that many iterates (forward kinematics:
    attempt starts and joint updates alike, so a run of attempts that end at their start
    pauses too) the loop stops before the next evaluation and returns PAUSED, its state in
    ``buf``; called again with ``resume`` (the same q0, target, seed and buf) it goes on, the
    same numbers as one call.  Callers run every solve in slices this way, so that Python
    handles signals (Ctrl-C) and reads the clock between them.

    Final check (the loop's own status is not trusted): on the errors of the forward
    kinematics at the returned q (the loop evaluates them after every change of q),
    ||p_d - p|| < tol, ||log(R_d R^T)|| < rot_tol (pose), and, with limits, lower - 1e-9 <=
    q <= upper + 1e-9.  Returns CONVERGED when it passes; REFUTED when the loop claimed
    convergence and it does not; else the loop's status.  (Recomputing the forward kinematics
    once more for the check cost 0.5-0.8 us of a ~9 us call on a cold cache.)  BAD_START
    (nothing run) for a start of the wrong length, non-finite or (with limits) outside them;
    BAD_TARGET for a non-finite target, or a rotation with max |R^T R - I| > 1e-6 or det R <= 0.
    """
    # the arguments as arrays that do not own their memory: the ~40 views below are then free
    # of reference counting (:func:`_borrow`)
    q0, target, S, I, buf = _borrow(q0), _borrow(target), _borrow(S), _borrow(I), _borrow(buf)
    n, k = I[0], I[1]
    if S.shape[0] < 5 * n + 20 + 17 * k or I.shape[0] < 13 + JI * k:   # (the 2-d views below
        return BAD_TARGET                                              # are not bounds-checked)
    lower, upper, draw_lo, draw_hi = S[:n], S[n:2 * n], S[2 * n:3 * n], S[3 * n:4 * n]
    wrap = S[4 * n:5 * n]
    o = 5 * n
    fpar = S[o:o + 8]
    jf = _grid(S[o + 8:], k, 17)
    endT = S[o + 8 + 17 * k:o + 20 + 17 * k]
    ipar = I[2:13]
    ji = _grid(I[13:], k, JI)
    pose = ipar[0] != 0
    max_iter = ipar[3]
    size = workspace_size(n, k, ipar[8])
    cap = trace_rows(max_iter)
    ws = buf[n + OUT + cap * (n + 5):]
    if ws.shape[0] < size + 12 + n:
        return BAD_TARGET
    tgt = ws[size:size + 12]
    if q0.shape[0] != n and q0.shape[0] != 0:
        return BAD_START
    start = q0 if q0.shape[0] != 0 else ws[size + 12:size + 12 + n]
    if not resume:
        if pose:
            if target.shape[0] != 12:
                return BAD_TARGET
            for i in range(12):
                tgt[i] = target[i]
            for i in range(3):
                for j in range(3):
                    dot = 0.0
                    for c in range(3):
                        dot += tgt[3 + 3 * c + i] * tgt[3 + 3 * c + j]
                    if not abs(dot - (1.0 if i == j else 0.0)) <= 1e-6:
                        return BAD_TARGET
            Rt = tgt[3:]
            det = (Rt[0] * (Rt[4] * Rt[8] - Rt[5] * Rt[7]) - Rt[1] * (Rt[3] * Rt[8] - Rt[5] * Rt[6])
                   + Rt[2] * (Rt[3] * Rt[7] - Rt[4] * Rt[6]))
            if not det > 0.0:
                return BAD_TARGET
        else:
            if target.shape[0] != 3:
                return BAD_TARGET
            for i in range(3):
                tgt[i] = target[i]
            for i in range(3, 12):
                tgt[i] = 0.0
            tgt[3] = tgt[7] = tgt[11] = 1.0
        if not (np.isfinite(tgt[0]) and np.isfinite(tgt[1]) and np.isfinite(tgt[2])):
            return BAD_TARGET
        if q0.shape[0] == 0:
            draw_start(seed, 0, draw_lo, draw_hi, start)
    out = buf[:n + OUT]
    trace = _grid(buf[n + OUT:], cap, n + 5)
    # the solve
    k6 = k
    pose = ipar[0] != 0
    norm, after_step, max_iter, restarts = ipar[1], ipar[2] != 0, ipar[3], ipar[4]
    limits, rule, stall_k = ipar[6] != 0, ipar[7], ipar[8]
    polish = ipar[5] != 0
    clamp = limits and ipar[9] != 0
    tol, rot_tol, w, w_n, alpha, stall_rho = fpar[0], fpar[1], fpar[2], fpar[3], fpar[4], fpar[5]
    held_k, held_rho, rot_w = ipar[10] if limits else 0, fpar[6], fpar[7]
    weigh = pose and rot_w != 1.0   # (a weight of 1 leaves f and G as they are: skipped)
    for i in range(n):
        if not np.isfinite(start[i]) or (limits and (start[i] < lower[i] - 1e-12
                                                     or start[i] > upper[i] + 1e-12)):
            out[n] = 0.0
            out[n + 7] = BAD_START
            return BAD_START
    W3, G6, A, v1 = _carve(ws, n, k6)
    target_R = W3[0:3]
    R = W3[3:6]
    T = W3[6:9]
    org = W3[9:9 + k6]
    zax = W3[9 + k6:9 + 2 * k6]
    p = W3[9 + 2 * k6]
    rows = 6 if pose else 3
    direct = one_joint_each(ji, n)
    G = G6[:rows]
    f = v1[0:6]
    x = v1[6:12]
    dq = v1[12:12 + n]
    q = v1[12 + n:12 + 2 * n]
    qn = v1[12 + 2 * n:12 + 3 * n]
    ring = stall_k + 1
    errs = v1[12 + 3 * n:13 + 3 * n + stall_k]
    state = v1[13 + 3 * n + stall_k:13 + 3 * n + stall_k + STATE]
    target_p = tgt[:3]
    for i in range(3):
        for c in range(3):
            target_R[i, c] = tgt[3 + 3 * i + c]
    if not pose:
        rot_tol = np.inf
    # phase: 0 start an attempt, 1 evaluate the q a step reached, 2 decide at an evaluated q
    if resume:
        attempts, updates, jacs, obs, length = (int(out[n]), int(out[n + 1]), int(out[n + 2]),
                                                int(out[n + 3]), int(out[n + 4]))
        attempt, it, phase, status = int(state[0]), int(state[1]), int(state[7]), int(state[8])
        slot = it % ring
        e, ew, e0, min_before, prev_done = state[2], state[3], state[4], state[5], state[6] != 0.0
        best, strikes = state[9], int(state[10])
    else:
        for i in range(6):
            f[i] = 0.0
        updates = jacs = obs = attempts = length = 0
        attempt, it, phase, status = 0, 0, 0, MAX_ITER
        slot = 0
        e = ew = e0 = 0.0
        min_before = best = np.inf
        strikes = 0
        prev_done = False
    used = 0
    paused = False
    while True:
        if phase != 2:
            if budget > 0 and used >= budget:   # pause before the next evaluation
                state[0], state[1], state[7], state[8] = attempt, it, phase, status
                state[2], state[3], state[4], state[5] = e, ew, e0, min_before
                state[6], state[9], state[10] = 1.0 if prev_done else 0.0, best, strikes
                paused = True
                break
            if phase == 0:
                if attempt > restarts:
                    break
                attempts += 1
                if attempt == 0:
                    for i in range(n):
                        q[i] = start[i]
                else:
                    draw_start(seed, attempt, draw_lo, draw_hi, q)
                it = 0
                slot = 0   # it % ring, kept without a division per iterate
                length = 0
                min_before = best = np.inf
                strikes = 0
                prev_done = False
            if fk != 0:   # the forward kinematics compiled for this chain (the same numbers)
                _call_fk(fk, q, org, zax, R, p, pose)
            else:
                forward(q, org, zax, R, p, jf, ji, endT, pose)   # the one call site
            obs += 1
            used += 1
            e, ew = error(target_p, target_R, pose, norm, p, R, f, T)   # the one call site
            if weigh:   # the step's rotation rows weighted (the errors e, ew are not)
                f[3], f[4], f[5] = rot_w * f[3], rot_w * f[4], rot_w * f[5]
            row = length if length < cap else cap - 1   # a full trace: the last row moves on
            for i in range(n):
                trace[row, i] = q[i]
            trace[row, n], trace[row, n + 1], trace[row, n + 2] = p[0], p[1], p[2]
            trace[row, n + 3] = 0.0
            trace[row, n + 4] = np.nan if phase == 0 else alpha
            length = row + 1
            errs[slot] = np.sqrt(e * e + ew * ew)
            if phase == 0:
                e0 = e
            phase = 2
        # decide at iterate `it` of attempt `attempt`
        done = e < tol and ew < rot_tol
        status = -1
        if it >= max_iter:   # the cap: converged if this iterate meets the stop rule
            status = CONVERGED if done and (not after_step or prev_done) else MAX_ITER
        elif done and (not after_step or it == 0 or prev_done):   # Problem.met
            status = CONVERGED
        elif not np.isfinite(e) or not np.isfinite(ew) or e > DIVERGENCE_FACTOR * max(e0, tol):
            status = DIVERGED
        elif stall_k > 0 and it >= stall_k and not done:
            # the ring holds iterates it - stall_k .. it (all of this attempt): the window is
            # every slot but the oldest's
            old = slot + 1 if slot + 1 < ring else 0   # (it - stall_k) % ring = (it + 1) % ring
            min_before = min(min_before, errs[old])
            win = np.inf
            for u in range(ring):
                if u != old:
                    win = min(win, errs[u])
            if win >= stall_rho * min_before:
                status = NO_PROGRESS
        if held_k > 0:   # the joint-limit trap test (off: no bookkeeping)
            held = 0   # joints held at a bound (clipped there; an angle that wraps is not)
            if status < 0 and attempt < restarts and it >= 1 and not done and errs[slot] >= held_rho * best:
                for i in range(n):
                    if wrap[i] == 0.0 and (q[i] == lower[i] or q[i] == upper[i]):
                        held += 1
            strikes = strikes + 1 if held >= held_k else 0
            if strikes >= HELD_STRIKES:
                status = NO_PROGRESS
            best = min(best, errs[slot])   # the smallest progress error up to this iterate
        if status < 0:
            jacobian(org, zax, p, rows, jf, ji, G, direct)
            if weigh:
                for i in range(n):
                    G[3, i], G[4, i], G[5, i] = rot_w * G[3, i], rot_w * G[4, i], rot_w * G[5, i]
            jacs += 1
            trace[length - 1, n + 3] = 1.0
            singular = False
            # polish: near the target (within POLISH_FACTOR x tol and rot_tol) the undamped
            # Newton step (lambda = 0, h = 1); the damped one where it is singular
            rule_now, alpha_now = rule, alpha
            if polish and e < POLISH_FACTOR * tol and ew < POLISH_FACTOR * rot_tol:
                rule_now, alpha_now = NEWTON, 1.0
            solve_pass = 0
            while True:   # one call site of step: the code is inlined once
                if not step(G, f, rows, rule_now, w, w_n, alpha_now, A, x, dq):
                    if rule_now != rule or alpha_now != alpha:
                        rule_now, alpha_now = rule, alpha
                        continue
                    singular = True
                    break
                if not clamp or solve_pass == 1:
                    break
                solve_pass = 1
                # clamping: joints at a bound the step pushes beyond it are held (their
                # Jacobian columns zeroed) and the step solved again
                again = False
                for i in range(n):
                    v = q[i] + dq[i]
                    if wrap[i] != 0.0:   # a step beyond a bound is wrapped, not cut
                        continue
                    if (v < lower[i] and q[i] <= lower[i]) or (v > upper[i] and q[i] >= upper[i]):
                        for r in range(rows):
                            G[r, i] = 0.0
                        again = True
                if not again:
                    break
                # a joint held: the damped step on the reduced system (polish's undamped step
                # there overshoots: the held column leaves a square, often near-singular system)
                rule_now, alpha_now = rule, alpha
            if singular:   # after_step: no step from a point within tol, but it meets tol
                status = CONVERGED if done else SINGULAR
            else:
                moved = False
                for i in range(n):
                    v = q[i] + dq[i]
                    if limits:
                        if wrap[i] != 0.0:   # a range of 2 pi or more: the same angle inside it
                            if v > upper[i]:
                                v -= TWO_PI * np.ceil((v - upper[i]) / TWO_PI)
                            elif v < lower[i]:
                                v += TWO_PI * np.ceil((lower[i] - v) / TWO_PI)
                        v = min(max(v, lower[i]), upper[i])
                    qn[i] = v
                    moved = moved or v != q[i]
                if not moved:
                    status = CONVERGED if done else STALLED
                else:
                    for i in range(n):
                        q[i] = qn[i]
                    updates += 1
                    prev_done = done
                    it += 1
                    slot = slot + 1 if slot + 1 < ring else 0
                    phase = 1
        if status >= 0:   # the attempt ends
            if status == CONVERGED:
                break
            attempt += 1
            phase = 0
    for i in range(n):
        out[i] = q[i]
    out[n], out[n + 1], out[n + 2], out[n + 3], out[n + 4] = attempts, updates, jacs, obs, length
    out[n + 5], out[n + 6] = e, ew
    if paused:
        status = PAUSED
    out[n + 7] = status
    code = status
    if code == PAUSED:
        return code
    # the final check, on the q written to out
    q = out[:n]
    e, ew = out[n + 5], out[n + 6]   # the errors of FK at the returned q
    ok = e < fpar[0] and (not pose or ew < fpar[1])
    if ok and ipar[6] != 0:
        for i in range(n):
            if not (lower[i] - LIMIT_SLACK <= q[i] <= upper[i] + LIMIT_SLACK):
                ok = False
    if ok:
        return CONVERGED
    return REFUTED if code == CONVERGED else code



@njit(cache=_CACHE, parallel=True, nogil=True, error_model="numpy")
def run_many(Q0, P, RR, seeds, S, I, bufs, tgs, rows, bounds, cursor, paused, pobs, budget, Q, E, W, K,
             codes, fk):
    """The compiled loop of :func:`methods.solve_many`: solve the targets
    ``rows[bounds[c]:bounds[c + 1]]`` of every chunk c, the chunks in parallel (``prange``),
    each with its own scratch row ``bufs[c]``.

    Row i is :func:`run` (``Q0[i]``, target, ``seeds[i]``, S, I, fk): Q0 is N x n starts
    (or N x 0: start 0 of stream ``seeds[i]``); the target is ``P[i]`` (N x 3, position: RR is
    N x 0) or [``P[i]``, ``RR[i]``] (RR N x 9, R row-major: pose), put together in the chunk's
    ``tgs[c]`` (C x 12).  Its out is written to the results: q to ``Q[i]`` (N x n), the final
    position and rotation errors to ``E[i]`` and ``W[i]``, the counts (restarts = attempts - 1,
    joint updates, Jacobian updates, observations) to ``K[:, i]`` (4 x N int64), and its return
    code (:func:`._jit.run`'s: CONVERGED after the final check, REFUTED, the loop's status) to
    ``codes[i]``.

    Slices: each chunk makes at most ``budget`` evaluations (forward kinematics) in this call;
    a row whose solve is cut by the budget is paused (``paused[c]`` = 1, its state in
    ``bufs[c]``, ``pobs[c]`` its observations so far) and resumed by the next call, the same
    numbers as one call.  ``cursor[c]`` is the chunk's next position in ``rows`` (start at
    ``bounds[c]``).  Returns the number of chunks not finished: the caller calls again (reading
    the clock and handling signals in between) until it is 0.  Each chunk writes only its own
    entries of ``bufs``, ``cursor``, ``paused``, ``pobs`` and the rows of the results it
    solves: no shared state.

    Here, beside :func:`run`, so that numba's cache of it (keyed by this file) is renewed
    whenever the solve changes; compiled at its first call (by the first batch, not at import:
    :func:`methods.kernel.cache.load_many` says so on stderr).
    """
    left_chunks = 0
    for c in prange(bounds.shape[0] - 1):
        left_chunks += many_chunk(c, Q0, P, RR, seeds, S, I, bufs, tgs, rows, bounds, cursor, paused,
                                  pobs, budget, Q, E, W, K, codes, fk)
    return left_chunks


@njit(cache=_CACHE, nogil=True, error_model="numpy")
def run_many_serial(Q0, P, RR, seeds, S, I, bufs, tgs, rows, bounds, cursor, paused, pobs, budget, Q, E, W,
                    K, codes, fk):
    """:func:`run_many` on the calling thread, no parallel region (``threads=1``: no OpenMP
    runtime started, so the process may still fork()); the same rows, the same numbers."""
    left_chunks = 0
    for c in range(bounds.shape[0] - 1):
        left_chunks += many_chunk(c, Q0, P, RR, seeds, S, I, bufs, tgs, rows, bounds, cursor, paused,
                                  pobs, budget, Q, E, W, K, codes, fk)
    return left_chunks


@njit(cache=_CACHE, inline="always", error_model="numpy")
def many_chunk(c, Q0, P, RR, seeds, S, I, bufs, tgs, rows, bounds, cursor, paused, pobs, budget, Q, E, W, K,
               codes, fk):
    """Chunk c of :func:`run_many` (its rows in order, at most ``budget`` evaluations);
    returns 1 when the chunk is not finished, else 0."""
    # borrowed (:func:`_borrow`): the row views below then cost no reference counts
    Q0, P, RR, bufs, tgs = _borrow(Q0), _borrow(P), _borrow(RR), _borrow(bufs), _borrow(tgs)
    n = I[0]
    buf = bufs[c]
    pose = RR.shape[1] != 0
    tg = tgs[c]
    used = 0
    # the chunk's cursor, pause flag and observations in locals, written back once: the
    # entries of neighbouring chunks share cache lines, so writing them at every row would
    # move those lines between the threads (false sharing)
    at, end, was_paused, before = cursor[c], bounds[c + 1], paused[c] != 0, pobs[c]
    while at < end:
        left = budget - used
        if left <= 0:
            break
        i = rows[at]
        if pose:
            for j in range(3):
                tg[j] = P[i, j]
            for j in range(9):
                tg[3 + j] = RR[i, j]
            code = run(Q0[i], tg, seeds[i], S, I, buf, left, was_paused, fk)
        else:
            code = run(Q0[i], P[i], seeds[i], S, I, buf, left, was_paused, fk)
        if code == PAUSED:
            pobs[c] = int(buf[n + 3])
            paused[c] = 1
            cursor[c] = at
            return 1
        used += int(buf[n + 3]) - before
        before = 0
        was_paused = False
        for j in range(n):
            Q[i, j] = buf[j]
        E[i], W[i] = buf[n + 5], buf[n + 6]
        K[0, i] = int(buf[n]) - 1
        for j in range(1, 4):
            K[j, i] = int(buf[n + j])
        codes[i] = code
        at += 1
    cursor[c] = at
    pobs[c] = before
    paused[c] = 1 if was_paused else 0
    return 1 if at < end else 0


@njit(cache=_CACHE, error_model="numpy")
def fk_and_jacobian(q, G, R_out, p_out, jf, ji, endT):
    """End placement and the 6 x n world-aligned frame Jacobian at q (for tests and callers)."""
    k = ji.shape[0]
    org = np.empty((k, 3))
    zax = np.empty((k, 3))
    forward(q, org, zax, R_out, p_out, jf, ji, endT, True)
    jacobian(org, zax, p_out, 6, jf, ji, G, one_joint_each(ji, q.shape[0]))


@njit(cache=_CACHE, error_model="numpy")
def one_step(q, target_p, target_R, pose, rule, w, w_n, alpha, dq, jf, ji, endT):
    """The step :func:`solve` takes from q (unclipped), into dq; False if singular."""
    n = q.shape[0]
    k = ji.shape[0]
    rows = 6 if pose else 3
    org = np.empty((k, 3))
    zax = np.empty((k, 3))
    R = np.empty((3, 3))
    p = np.empty(3)
    T = np.empty((3, 3))
    f = np.zeros(6)
    G = np.empty((rows, n))
    forward(q, org, zax, R, p, jf, ji, endT, pose)
    error(target_p, target_R, pose, 0, p, R, f, T)
    jacobian(org, zax, p, rows, jf, ji, G, one_joint_each(ji, n))
    return step(G, f, rows, rule, w, w_n, alpha, np.empty((6, 6)), np.empty(6), dq)
