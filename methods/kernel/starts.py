"""Seeded restart starts, the same numbers in Python and in the compiled kernel.

Start k of stream ``seed`` is q_i = lo_i + (hi_i - lo_i) u_{k n + i}, i = 0..n-1, with u_m the
top 53 bits of splitmix64(seed + (m + 1) gamma) / 2^53 (gamma = 0x9E3779B97F4A7C15).  The
generator is counter-based, so any start is drawn without the ones before it, and the
kernel's :func:`methods.kernel._jit.draw_start` draws exactly these numbers: a Python method
restarted by :func:`methods.solve` gets the starts the kernel gets.

Joints without finite limits (|bound| > 1e10 or non-finite) are drawn in [-pi, pi].
"""

from __future__ import annotations

import numpy as np

_MASK = (1 << 64) - 1
_GAMMA = 0x9E3779B97F4A7C15
UNBOUNDED = 1e10


def uniform(seed: int, m: int) -> float:
    """The m-th uniform number in [0, 1) of stream ``seed`` (seed >= 0)."""
    z = (seed + (m + 1) * _GAMMA) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    z ^= z >> 31
    return (z >> 11) * (1.0 / 9007199254740992.0)


def draw_box(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box starts are drawn in: the limits, [-pi, pi] where a joint has none."""
    lo, hi = np.array(lower, float), np.array(upper, float)
    free = ~(np.isfinite(lo) & np.isfinite(hi) & (np.abs(lo) < UNBOUNDED) & (np.abs(hi) < UNBOUNDED))
    lo[free], hi[free] = -np.pi, np.pi
    return lo, hi


def start(seed: int, k: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Start k of stream ``seed`` in the box [lo, hi] (from :func:`draw_box`)."""
    n = lo.shape[0]
    u = np.array([uniform(seed, k * n + i) for i in range(n)])
    return lo + (hi - lo) * u
