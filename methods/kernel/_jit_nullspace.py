"""The compiled kernel with a null-space term (numba ``njit``, cached): :func:`solve`.

Imported through :func:`load` (after :func:`methods.kernel.cache.load`, which compiles or loads
:mod:`._jit`).  The forward kinematics, frame Jacobian, task error, the LM / Newton step and the
seeded starts are :mod:`._jit`'s own functions, inlined here.  numba keys the cache of this
module by this file only, so machine code compiled against an older :mod:`._jit` would be
loaded unchanged; :func:`_refresh` therefore keeps a stamp, the SHA-1 of ``_jit.py``, beside this
module's cache files, and deletes them (numba compiles again) when ``_jit.py`` changed.

Units: q [rad] (or [m] for prismatic joints), positions [m], rotation errors [rad].  The rule is
described in :mod:`methods.kernel_nullspace`.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from numba import njit

from ..numba_cache import prepare
from .cache import SOURCE as JIT_SOURCE, load as _load_jit

SOURCE = Path(__file__).resolve()
STAMP = SOURCE.stem + ".deps"


def _refresh(directory: Path | None) -> None:
    """Delete this module's cached machine code in ``directory`` when ``_jit.py`` is not the one
    it was compiled against (the stamp file), then write the stamp (best effort)."""
    if directory is None:
        from numba.core import config
        if not config.CACHE_DIR:
            return
        directory = Path(config.CACHE_DIR)
    try:
        digest = hashlib.sha1(JIT_SOURCE.read_bytes()).hexdigest()
        stamp = directory / STAMP
        if stamp.is_file() and stamp.read_text().strip() == digest:
            return
        for f in directory.rglob(f"{SOURCE.stem}.*.nb[ic]"):
            f.unlink(missing_ok=True)
        stamp.write_text(digest + "\n")
    except OSError:
        pass


_jit = _load_jit()
_CACHE, _DIR = prepare(SOURCE)
if _CACHE:
    _refresh(_DIR)

forward, jacobian, error, step, draw_start = (_jit.forward, _jit.jacobian, _jit.error, _jit.step,
                                              _jit.draw_start)
one_joint_each = _jit.one_joint_each
CONVERGED, MAX_ITER, SINGULAR, DIVERGED, STALLED, NO_PROGRESS, BAD_START = 0, 1, 2, 3, 4, 5, 6
#: the update budget of this call ran out (:func:`solve`'s ``budget``): the caller reads the
#: clock and calls again with a larger budget, or reports ``time_limit``
PAUSED = 9
SUGIHARA, NEWTON = _jit.SUGIHARA, _jit.NEWTON
TWO_PI = 2.0 * np.pi
DIVERGENCE_FACTOR = _jit.DIVERGENCE_FACTOR
#: a joint whose room to its bound (after the task step) is less than this fraction of its
#: secondary motion is held for the step (saturated) and the motion projected again; with more
#: room the whole secondary motion is shortened to fit (so it never stops short of a bound)
SAT_ROOM = 0.1
#: objectives
NONE, POSTURE, LIMITS, MANIPULABILITY = 0, 1, 2, 3
#: floats of ``out`` after q: attempts, joint updates, Jacobian updates, observations, trace
#: length, the final position and rotation errors, status, phi, converged attempts, chosen attempt
OUT = 11
#: fpar: tol, rot_tol, w, w_n, alpha, gain, dq_max, step_tol, fd_step, stall_ratio, dir_max
#: ipar: pose, objective, max_iter, restarts, branches, secondary_iter, limits, seed,
#:       stall_window, own_start, budget (joint updates of this call; 0: none), norm (of the
#:       position error: 0 2-norm, 1 inf-norm, 2 1-norm)
SIGNATURE = ("int64(float64[::1], float64[::1], float64[::1], float64[::1], float64[::1], "
             "float64[:, ::1], int64[:, ::1], float64[::1], float64[::1], int64[::1], float64[::1], "
             "float64[:, ::1], float64[:, ::1])")


@njit(cache=_CACHE, inline="always", error_model="numpy")
def phi_value(obj, q, qref, wts, lower, upper, m):
    """phi(q): posture 1/2 sum w_i (q_i - r_i)^2; limits 1/n' sum ((q_i - a_i) / (u_i - l_i))^2
    over the finite-limit joints; manipulability -m (m given); none 0."""
    n = q.shape[0]
    s = 0.0
    if obj == POSTURE:
        for i in range(n):
            d = q[i] - qref[i]
            s += wts[i] * d * d
        return 0.5 * s
    if obj == LIMITS:
        cnt = 0
        for i in range(n):
            if np.isfinite(lower[i]) and np.isfinite(upper[i]) and upper[i] > lower[i]:
                x = (q[i] - 0.5 * (lower[i] + upper[i])) / (upper[i] - lower[i])
                s += x * x
                cnt += 1
        return s / max(cnt, 1)
    if obj == MANIPULABILITY:
        return -m
    return 0.0


@njit(cache=_CACHE, inline="always", error_model="numpy")
def gram_factor(G, rows, eps, A):
    """A = G G^T + eps I (rows x rows) factored in place (Cholesky, lower triangle); returns the
    product of the pivots (sqrt(det A)), 0.0 where a pivot is not positive."""
    n = G.shape[1]
    for i in range(rows):
        for j in range(i + 1):
            s = 0.0
            for c in range(n):
                s += G[i, c] * G[j, c]
            A[i, j] = s
        A[i, i] += eps
    det = 1.0
    for j in range(rows):
        s = A[j, j]
        for c in range(j):
            s -= A[j, c] * A[j, c]
        if not s > 0.0:
            return 0.0
        d = np.sqrt(s)
        A[j, j] = d
        det *= d
        for i in range(j + 1, rows):
            s = A[i, j]
            for c in range(j):
                s -= A[i, c] * A[j, c]
            A[i, j] = s / d
    return det


@njit(cache=_CACHE, inline="always", error_model="numpy")
def chol_solve(A, rows, b):
    """b <- (L L^T)^-1 b with L the lower triangle of A (:func:`gram_factor`)."""
    for i in range(rows):
        s = b[i]
        for c in range(i):
            s -= A[i, c] * b[c]
        b[i] = s / A[i, i]
    for i in range(rows - 1, -1, -1):
        s = b[i]
        for c in range(i + 1, rows):
            s -= A[c, i] * b[c]
        b[i] = s / A[i, i]


@njit(SIGNATURE, cache=_CACHE, error_model="numpy")
def solve(q0, tgt, qref, wts, S, jf, ji, endT, fpar, ipar, out, trace, work):
    """The whole solve with a null-space term (the rule: :mod:`methods.kernel_nullspace`).

    q0: n coordinates (or empty: start 0 of stream ``seed``); tgt: [p_d, R_d row-major] (12;
    R_d ignored for the position task); qref, wts: the posture objective's reference and
    weights (n; read by posture only); S = [lower, upper, draw_lo, draw_hi, wrap] (5 n);
    jf, ji, endT: the chain (:meth:`methods.kernel.chain.Chain.arrays`); fpar, ipar: the
    settings (module constants); out: [q, OUT floats]; trace and work: (rows, n + 5) each, the
    chosen attempt's iterates [q, p, Jacobian computed, step coefficient] and the current
    attempt's (a full trace keeps rows 0 .. rows - 2 and moves the last row on).

    Returns the status (CONVERGED: some attempt met the task; the q returned meets it), BAD_START
    (q0 of the wrong length, non-finite, or with limits outside them; nothing run) or PAUSED
    (the update budget ran out).
    """
    n = S.shape[0] // 5
    lower, upper, draw_lo, draw_hi, wrap = S[:n], S[n:2 * n], S[2 * n:3 * n], S[3 * n:4 * n], S[4 * n:]
    tol, rot_tol, w, w_n, alpha = fpar[0], fpar[1], fpar[2], fpar[3], fpar[4]
    gain, dq_max, step_tol, fd_step, stall_rho, dir_max = (fpar[5], fpar[6], fpar[7], fpar[8],
                                                           fpar[9], fpar[10])
    pose, obj, max_iter, restarts, branches = ipar[0] != 0, ipar[1], ipar[2], ipar[3], ipar[4]
    secondary_iter, limits, seed, stall_k, own_start = ipar[5], ipar[6] != 0, ipar[7], ipar[8], ipar[9]
    budget, norm = ipar[10], ipar[11]
    cap = trace.shape[0]
    if q0.shape[0] != n and q0.shape[0] != 0:
        return BAD_START
    if q0.shape[0] == n:
        for i in range(n):
            if not np.isfinite(q0[i]) or (limits and (q0[i] < lower[i] - 1e-12 or q0[i] > upper[i] + 1e-12)):
                return BAD_START
    rows = 6 if pose else 3
    if not pose:
        rot_tol = np.inf
    k = ji.shape[0]
    direct = one_joint_each(ji, n)
    org, zax, org2, zax2 = np.empty((k, 3)), np.empty((k, 3)), np.empty((k, 3)), np.empty((k, 3))
    R, R2, T, target_R = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    p, p2, pb = np.empty(3), np.empty(3), np.empty(3)
    G, Gp, Gm, X = np.empty((rows, n)), np.empty((rows, n)), np.empty((rows, n)), np.empty((rows, n))
    A, A2 = np.empty((6, 6)), np.empty((6, 6))
    f, x, b = np.zeros(6), np.empty(6), np.empty(6)
    q, qn, qb, qt, dq, d, pv = (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                                np.empty(n), np.empty(n))
    errs = np.empty(stall_k + 1)
    sat, Gs = np.zeros(n), np.empty((rows, n))
    for i in range(3):
        for c in range(3):
            target_R[i, c] = tgt[3 + 3 * i + c]
    target_p = tgt[:3]
    wmax = 0.0
    for i in range(n):
        wmax = max(wmax, wts[i])
    hmax = 0.0   # the largest diagonal entry of the limit measure's Hessian, 2 / (n' span_i^2)
    nfin = 0
    for i in range(n):
        if np.isfinite(lower[i]) and np.isfinite(upper[i]) and upper[i] > lower[i]:
            nfin += 1
    for i in range(n):
        if np.isfinite(lower[i]) and np.isfinite(upper[i]) and upper[i] > lower[i]:
            hmax = max(hmax, 2.0 / (max(nfin, 1) * (upper[i] - lower[i]) ** 2))
    attempts = updates = jacs = obs = 0
    converged_attempts, chosen = 0, -1
    best_phi = np.inf
    status = MAX_ITER
    e = ew = 0.0
    out_len = 0
    paused = False
    attempt = 0
    while attempt <= restarts and not paused:
        attempts += 1
        # the attempt's start: q0; then (own_start) the objective's own minimiser; then the stream
        if attempt == 0:
            if q0.shape[0] == n:
                for i in range(n):
                    q[i] = q0[i]
            else:
                draw_start(seed, 0, draw_lo, draw_hi, q)
        elif attempt == 1 and own_start != 0 and (obj == POSTURE or obj == LIMITS):
            for i in range(n):
                if obj == POSTURE:
                    v = qref[i]
                elif np.isfinite(lower[i]) and np.isfinite(upper[i]):
                    v = 0.5 * (lower[i] + upper[i])
                else:
                    v = 0.5 * (draw_lo[i] + draw_hi[i])
                q[i] = min(max(v, lower[i]), upper[i]) if limits else v
        else:
            draw_start(seed, attempt, draw_lo, draw_hi, q)
        length = 0
        first_met = -1
        a_phi = np.inf
        a_row = -1
        e0 = 0.0
        min_before = np.inf
        a_status = MAX_ITER
        h_row = np.nan
        it = 0
        eta = 1.0
        last_phi = np.inf
        while True:
            forward(q, org, zax, R, p, jf, ji, endT, pose)   # the one call site
            obs += 1
            e, ew = error(target_p, target_R, pose, norm, p, R, f, T)
            row = length if length < cap else cap - 1
            for i in range(n):
                work[row, i] = q[i]
            work[row, n], work[row, n + 1], work[row, n + 2] = p[0], p[1], p[2]
            work[row, n + 3] = 0.0
            work[row, n + 4] = h_row
            length = row + 1
            if it == 0:
                e0 = e
            if paused:
                break
            done = e < tol and ew < rot_tol
            if done and obj == NONE:
                a_status = CONVERGED
                a_phi = 0.0
                a_row = row
                for i in range(n):
                    qb[i] = q[i]
                pb[0], pb[1], pb[2] = p[0], p[1], p[2]
                break
            jacobian(org, zax, p, rows, jf, ji, G, direct)   # at every iterate the loop goes on from
            jacs += 1
            work[length - 1, n + 3] = 1.0
            m = 0.0
            if obj == MANIPULABILITY:
                m = gram_factor(G, rows, 0.0, A2)
            if done:
                ph = phi_value(obj, q, qref, wts, lower, upper, m)
                # manipulability's step length: halved after a step that made phi worse (a
                # fixed-length step would zigzag about the optimum), else grown back to 1
                if last_phi < np.inf and obj == MANIPULABILITY:
                    eta = 0.5 * eta if ph > last_phi else min(1.0, 1.25 * eta)
                last_phi = ph
                if ph < a_phi:
                    a_phi, a_row = ph, row
                    for i in range(n):
                        qb[i] = q[i]
                    pb[0], pb[1], pb[2] = p[0], p[1], p[2]
                if first_met < 0:
                    first_met = it
                a_status = CONVERGED
            if it >= max_iter or (first_met >= 0 and it - first_met >= secondary_iter):
                break
            if not done and first_met < 0:
                u = np.sqrt(e * e + ew * ew)
                if not np.isfinite(e) or not np.isfinite(ew) or e > DIVERGENCE_FACTOR * max(e0, tol):
                    a_status = DIVERGED
                    break
                errs[it % (stall_k + 1)] = u
                if stall_k > 0 and it >= stall_k:
                    old = (it - stall_k) % (stall_k + 1)
                    min_before = min(min_before, errs[old])
                    win = np.inf
                    for r in range(stall_k + 1):
                        if r != old:
                            win = min(win, errs[r])
                    if win >= stall_rho * min_before:
                        a_status = NO_PROGRESS
                        break
            # the task step: alpha G^T (G G^T + lambda I)^-1 f, lambda = w E + w_n
            if not step(G, f, rows, SUGIHARA, w, w_n, alpha, A, x, dq):
                if not done:
                    a_status = SINGULAR
                break
            # the secondary direction d (a descent direction of phi)
            if obj == POSTURE:
                for i in range(n):
                    d[i] = -wts[i] * (q[i] - qref[i]) / wmax
            elif obj == LIMITS:
                for i in range(n):
                    if np.isfinite(lower[i]) and np.isfinite(upper[i]) and upper[i] > lower[i]:
                        span = upper[i] - lower[i]
                        d[i] = -(2.0 * (q[i] - 0.5 * (lower[i] + upper[i])) / (nfin * span * span)) / hmax
                    else:
                        d[i] = 0.0
            elif obj == MANIPULABILITY:
                # grad log m_k = sum_rc (A^-1 G)_rc dG_rc / dq_k, dG by central differences of
                # the kernel's Jacobian (2 n more forward kinematics and Jacobians, counted)
                tr_ = 0.0
                for r in range(rows):
                    for c in range(n):
                        tr_ += G[r, c] * G[r, c]
                gram_factor(G, rows, 1e-12 * max(tr_, 1e-300), A2)
                for c in range(n):
                    for r in range(rows):
                        b[r] = G[r, c]
                    chol_solve(A2, rows, b)
                    for r in range(rows):
                        X[r, c] = b[r]
                for kk in range(n):
                    for s in range(2):
                        for i in range(n):
                            qt[i] = q[i]
                        qt[kk] += fd_step if s == 0 else -fd_step
                        forward(qt, org2, zax2, R2, p2, jf, ji, endT, pose)
                        jacobian(org2, zax2, p2, rows, jf, ji, Gp if s == 0 else Gm, direct)
                    obs += 2
                    jacs += 2
                    g = 0.0
                    for r in range(rows):
                        for c in range(n):
                            g += X[r, c] * (Gp[r, c] - Gm[r, c])
                    d[kk] = g / (2.0 * fd_step)
                big = 0.0
                for i in range(n):
                    big = max(big, abs(d[i]))
                if big > dir_max:
                    for i in range(n):
                        d[i] *= dir_max / big
            null_big = 0.0
            if obj != NONE:
                # its projection on the null space of the task and of the saturated joints
                # (those at a bound that d pushes beyond it, held: as Flacco et al.'s saturation in
                # the null space): d_S - G_S^T (G_S G_S^T)^-1 G_S d_S, G_S and d_S without them
                for i in range(n):
                    sat[i] = 0.0
                for pass_ in range(n + 1):
                    for r in range(rows):
                        s_ = 0.0
                        for c in range(n):
                            Gs[r, c] = 0.0 if sat[c] != 0.0 else G[r, c]
                            s_ += Gs[r, c] * (0.0 if sat[c] != 0.0 else d[c])
                        b[r] = s_
                    if not step(Gs, b, rows, NEWTON, 0.0, 0.0, 1.0, A, x, pv):
                        for i in range(n):   # singular: no secondary motion this step
                            pv[i] = 0.0 if sat[i] != 0.0 else d[i]
                    for i in range(n):
                        pv[i] = 0.0 if sat[i] != 0.0 else gain * eta * (d[i] - pv[i])
                    if obj == MANIPULABILITY and done:   # a step of length gain eta direction_max
                        big = 0.0
                        dbig = 0.0
                        for i in range(n):
                            big = max(big, abs(pv[i]))
                            dbig = max(dbig, abs(d[i]))
                        # (none where the projection is rounding: a task with no null space)
                        scale = gain * eta * dir_max / big if big > 1e-8 * gain * eta * dbig else 0.0
                        for i in range(n):
                            pv[i] *= scale
                    more = False
                    if limits:
                        for i in range(n):
                            if wrap[i] != 0.0 or sat[i] != 0.0:
                                continue
                            # held when less than SAT_ROOM of its secondary motion fits
                            # before the bound (else the motion is only shortened, below)
                            if (pv[i] > 0.0 and upper[i] - q[i] - dq[i] < SAT_ROOM * pv[i]) or (
                                    pv[i] < 0.0 and lower[i] - q[i] - dq[i] > SAT_ROOM * pv[i]):
                                sat[i] = 1.0 if pv[i] > 0.0 else -1.0
                                more = True
                    if not more:
                        break
                # a held joint goes the rest of the way to its bound (the room left after the
                # task step, less than SAT_ROOM of what it was asked: the task error this adds is
                # the LM step's to correct), so it is held at the bound, not short of it
                for i in range(n):
                    if sat[i] != 0.0 and done:   # (before the task is met: held where it is)
                        room = (upper[i] if sat[i] > 0.0 else lower[i]) - q[i] - dq[i]
                        pv[i] = room if room * sat[i] > 0.0 else 0.0
                # shortened so that it pushes no joint into a limit where the task step does not
                frac = 1.0
                if limits:
                    for i in range(n):
                        if wrap[i] != 0.0 or pv[i] == 0.0 or sat[i] != 0.0:
                            continue
                        lo, hi = lower[i] - q[i], upper[i] - q[i]
                        if dq[i] >= lo and dq[i] <= hi:
                            room = (hi - dq[i]) if pv[i] > 0.0 else (lo - dq[i])
                            frac = min(frac, room / pv[i])
                    frac = max(frac, 0.0)
                for i in range(n):
                    v = frac * pv[i]
                    dq[i] += v
                    null_big = max(null_big, abs(v))
            if done and null_big < step_tol:   # phi is stationary on the task's solution set
                break
            big = 0.0
            for i in range(n):
                big = max(big, abs(dq[i]))
            h_row = alpha
            if big > dq_max:
                for i in range(n):
                    dq[i] *= dq_max / big
            moved = False
            for i in range(n):
                v = q[i] + dq[i]
                if not np.isfinite(v):
                    moved = False
                    break
                if limits:
                    if wrap[i] != 0.0:
                        if v > upper[i]:
                            v -= TWO_PI * np.ceil((v - upper[i]) / TWO_PI)
                        elif v < lower[i]:
                            v += TWO_PI * np.ceil((lower[i] - v) / TWO_PI)
                    v = min(max(v, lower[i]), upper[i])
                qn[i] = v
                moved = moved or v != q[i]
            if not moved:
                if not done and first_met < 0:
                    a_status = STALLED
                break
            for i in range(n):
                q[i] = qn[i]
            updates += 1
            it += 1
            if budget > 0 and updates >= budget:
                paused = True   # evaluate the q reached (trace row), then stop
        if paused:
            a_status = PAUSED
        # the attempt's answer: its best iterate within the task (one more update to go back)
        if a_status == CONVERGED and a_row != length - 1:
            row = length if length < cap else cap - 1
            for i in range(n):
                work[row, i] = qb[i]
            work[row, n], work[row, n + 1], work[row, n + 2] = pb[0], pb[1], pb[2]
            work[row, n + 3] = 0.0
            work[row, n + 4] = np.nan
            length = row + 1
            updates += 1
        keep = False
        if a_status == CONVERGED:
            converged_attempts += 1
            keep = a_phi < best_phi or chosen < 0 or status != CONVERGED
        else:
            keep = status != CONVERGED   # nothing converged yet: the latest attempt is the answer
        if keep:
            if a_status == CONVERGED:
                best_phi = a_phi
                for i in range(n):
                    out[i] = qb[i]
                forward(qb, org2, zax2, R2, p2, jf, ji, endT, pose)   # its errors (no count: seen before)
                e, ew = error(target_p, target_R, pose, norm, p2, R2, b, T)
            else:
                for i in range(n):
                    out[i] = q[i]
            out[n + 5], out[n + 6] = e, ew
            chosen = attempt
            status = a_status
            out_len = length
            for r in range(length):
                for c in range(n + 5):
                    trace[r, c] = work[r, c]
        if status == CONVERGED and (obj == NONE or converged_attempts >= branches):
            break
        attempt += 1
    out[n], out[n + 1], out[n + 2], out[n + 3], out[n + 4] = attempts, updates, jacs, obs, out_len
    out[n + 7], out[n + 8], out[n + 9], out[n + 10] = status, best_phi, converged_attempts, chosen
    return PAUSED if paused else status
