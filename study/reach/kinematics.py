"""Forward kinematics and manipulability of many configurations at once (numpy, vectorised).

The chain is the kernel's flat reading of the arm's Pinocchio model
(:func:`methods.kernel.chain.build_chain`), so nothing here is written for one arm: for the
joints j of the chain, in order,

    R_j = R_parent place_R_j Rot(axis_j, theta_j),   o_j = p_parent + R_parent place_p_j,
    p_j = o_j + R_parent place_R_j axis_j theta_j   (prismatic; revolute: p_j = o_j),

with theta_j = mult_j q[qidx_j] + offset_j and Rot(a, t) = I + sin t [a]x + (1 - cos t) [a]x^2
(Rodrigues); the end frame is (R_last end_R, p_last + R_last end_p).  The world-aligned
Jacobian of the end frame (Pinocchio's LOCAL_WORLD_ALIGNED) has, for joint j with world axis
z_j = R_j axis_j, the column (z_j x (p_e - o_j); z_j) for a revolute joint and (z_j; 0) for a
prismatic one, times mult_j, summed into the column of the user coordinate qidx_j.

Yoshikawa's manipulability is w(q) = sqrt(det(J J^T)) of that 6 x n Jacobian (3 x n for the
position rows alone).  Tests compare all of it with Pinocchio (``Arm.placement``,
``Arm.frame_jacobian``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from methods.kernel.chain import PRISMATIC, build_chain
from models import Arm


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


@dataclass
class Poses:
    """End-frame positions ``p`` (N, 3) [m], rotations ``R`` (N, 3, 3) and, when asked for,
    the 6 x n Jacobians ``J`` (N, 6, n) of N configurations."""

    p: np.ndarray
    R: np.ndarray
    J: np.ndarray | None = None


class BatchFK:
    """Vectorised forward kinematics of one arm (see the module docstring)."""

    def __init__(self, arm: Arm):
        self.arm = arm
        self.chain = build_chain(arm)
        c = self.chain
        self._K = [_skew(a) for a in c.axis]
        self._K2 = [k @ k for k in self._K]
        self._packed: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def poses(self, Q: np.ndarray, jacobian: bool = False) -> Poses:
        """The end frame at each row of ``Q`` (N, n) user coordinates."""
        Q = np.asarray(Q, float)
        c = self.chain
        N = Q.shape[0]
        R = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
        p = np.zeros((N, 3))
        orgs, zs = [], []
        for j in range(c.jtype.shape[0]):
            th = c.mult[j] * Q[:, c.qidx[j]] + c.offset[j]
            Rp = R @ c.place_R[j]                       # (N, 3, 3)
            o = p + R @ c.place_p[j]
            z = Rp @ c.axis[j]                          # world axis (N, 3)
            if c.jtype[j] == PRISMATIC:
                p = o + z * th[:, None]
                R = Rp
            else:
                s, co = np.sin(th), np.cos(th)
                rot = (np.eye(3) + s[:, None, None] * self._K[j]
                       + (1.0 - co)[:, None, None] * self._K2[j])
                R = Rp @ rot
                p = o
            orgs.append(o)
            zs.append(z)
        p_e = p + R @ c.end_p
        R_e = R @ c.end_R
        J = None
        if jacobian:
            J = np.zeros((N, 6, c.dof))
            for j in range(c.jtype.shape[0]):
                z = zs[j]
                if c.jtype[j] == PRISMATIC:
                    J[:, :3, c.qidx[j]] += c.mult[j] * z
                else:
                    J[:, :3, c.qidx[j]] += c.mult[j] * np.cross(z, p_e - orgs[j])
                    J[:, 3:, c.qidx[j]] += c.mult[j] * z
        return Poses(p_e, R_e, J)

    def positions(self, Q: np.ndarray) -> np.ndarray:
        return self.poses(Q).p

    def fast(self, Q: np.ndarray, manip: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P (N, 3), R (N, 3, 3), w (N,)) of the rows of ``Q``: compiled and threaded
        (:mod:`study.reach._jit`) where numba is available, else by :meth:`poses` (the same
        numbers to rounding); w is NaN when ``manip`` is False."""
        Q = np.ascontiguousarray(Q, float)
        N = Q.shape[0]
        jit = _jit()
        if jit is None:
            ps = self.poses(Q, jacobian=manip)
            w = manipulability(ps.J) if manip else np.full(N, np.nan)
            return ps.p, ps.R, w
        if self._packed is None:
            self._packed = self.chain.arrays()
        P, R, W = np.empty((N, 3)), np.empty((N, 3, 3)), np.full(N, np.nan)
        jit.batch_fk(Q, *self._packed, P, R, W, manip)
        return P, R, W


_JIT: list = []


def _jit() -> object | None:
    """:mod:`study.reach._jit` (compiled at first use), or None without numba."""
    if not _JIT:
        from methods import kernel
        mod = None
        if kernel.AVAILABLE:
            from . import _jit as mod  # type: ignore[no-redef]
        _JIT.append(mod)
    return _JIT[0]


def manipulability(J: np.ndarray) -> np.ndarray:
    """w = sqrt(det(J J^T)) of each Jacobian in ``J`` (N, m, n); 0 where the determinant
    rounds below zero (a singular J)."""
    A = J @ np.swapaxes(J, -1, -2)
    d = np.linalg.det(A)
    return np.sqrt(np.maximum(d, 0.0))


def manipulability_pinocchio(arm: Arm, Q: np.ndarray) -> np.ndarray:
    """w(q) of each row of ``Q`` from Pinocchio's frame Jacobian (``Arm.frame_jacobian``)."""
    out = np.empty(len(Q))
    for i, q in enumerate(np.asarray(Q, float)):
        J = arm.frame_jacobian(q)
        out[i] = np.sqrt(max(float(np.linalg.det(J @ J.T)), 0.0))
    return out


def uniform_rotations(n: int, seed: int) -> np.ndarray:
    """n rotation matrices (n, 3, 3) drawn uniformly on SO(3) (Haar measure), seeded: unit
    quaternions by Shoemake's method, q = (sqrt(1-u1) sin 2pi u2, sqrt(1-u1) cos 2pi u2,
    sqrt(u1) sin 2pi u3, sqrt(u1) cos 2pi u3) for u uniform on [0, 1)^3."""
    rng = np.random.default_rng([int(seed), 0x50C3])
    u1, u2, u3 = rng.random((3, n))
    x = np.sqrt(1 - u1) * np.sin(2 * np.pi * u2)
    y = np.sqrt(1 - u1) * np.cos(2 * np.pi * u2)
    z = np.sqrt(u1) * np.sin(2 * np.pi * u3)
    w = np.sqrt(u1) * np.cos(2 * np.pi * u3)
    R = np.empty((n, 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R
