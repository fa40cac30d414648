"""The compiled loop over many targets (numba ``njit(parallel=True)``, cached): :func:`run_many`.

Imported only through :func:`methods.kernel.cache.load_many` (which chooses the cache
directory and says on stderr when it compiles), by :func:`methods.solve_many`: a process that
never solves a batch never compiles it.  It calls :func:`._jit.run` for each target, the same
compiled solve as :func:`methods.solve`, so a row's numbers are those of that call.
"""

from __future__ import annotations

from numba import njit, prange

from . import _jit
from .cache import prepare_many

_CACHE = prepare_many()
_run = _jit.run
PAUSED = _jit.PAUSED
OUT = _jit.OUT

#: the one signature :func:`run_many` is compiled for
MANY_SIGNATURE = ("int64(float64[:, ::1], float64[:, ::1], int64[::1], float64[::1], int64[::1], "
                  "float64[:, ::1], int64[::1], int64[::1], int64[::1], int64[::1], int64[::1], int64, "
                  "float64[:, ::1], int64[::1])")


@njit(MANY_SIGNATURE, cache=_CACHE, parallel=True, nogil=True, error_model="numpy")
def run_many(Q0, TG, seeds, S, I, bufs, rows, bounds, cursor, paused, pobs, budget, OUTS, codes):
    """Solve the targets ``rows[bounds[c]:bounds[c + 1]]`` of every chunk c, the chunks in
    parallel (``prange``), each with its own scratch row ``bufs[c]``.

    Row i is :func:`._jit.run` (``Q0[i]``, ``TG[i]``, ``seeds[i]``, S, I): Q0 is N x n starts
    (or N x 0: start 0 of stream ``seeds[i]``), TG N x 3 (position) or N x 12 ([p, R row-major],
    pose).  Its out (q, attempts, joint updates, Jacobian updates, observations, trace length,
    the two final errors, the loop's status) is copied to ``OUTS[i]`` and its return code
    (:func:`._jit.run`'s: CONVERGED after the final check, REFUTED, the loop's status) to
    ``codes[i]``.

    Slices: each chunk makes at most ``budget`` evaluations (forward kinematics) in this call;
    a row whose solve is cut by the budget is paused (``paused[c]`` = 1, its state in
    ``bufs[c]``, ``pobs[c]`` its observations so far) and resumed by the next call, the same
    numbers as one call.  ``cursor[c]`` is the chunk's next position in ``rows`` (start at
    ``bounds[c]``).  Returns the number of chunks not finished: the caller calls again (reading
    the clock and handling signals in between) until it is 0.  Each chunk writes only its own
    entries of ``bufs``, ``cursor``, ``paused``, ``pobs`` and the rows of ``OUTS`` / ``codes``
    it solves: no shared state.
    """
    C = bounds.shape[0] - 1
    n = I[0]
    left_chunks = 0
    for c in prange(C):
        buf = bufs[c]
        used = 0
        while cursor[c] < bounds[c + 1]:
            left = budget - used
            if left <= 0:
                break
            i = rows[cursor[c]]
            code = _run(Q0[i], TG[i], seeds[i], S, I, buf, left, paused[c] != 0)
            if code == PAUSED:
                pobs[c] = int(buf[n + 3])
                paused[c] = 1
                used = budget
                break
            used += int(buf[n + 3]) - pobs[c]
            pobs[c] = 0
            paused[c] = 0
            for j in range(n + OUT):
                OUTS[i, j] = buf[j]
            codes[i] = code
            cursor[c] += 1
        if cursor[c] < bounds[c + 1]:
            left_chunks += 1
    return left_chunks
