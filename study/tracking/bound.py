"""The best tracking error within the limits, by an offline optimisation over the whole path.

A per-tick formulation decides each step from the present only.  With the path known in
advance, the whole joint trajectory q_0 .. q_K (q_0 the start, at rest) can be chosen at once:

    min  t
    s.t. ||g(q_k) - x_k|| <= t                               k = 0 .. K   (position error)
         ||vee(R_k^T R(q_k) - R(q_k)^T R_k)|| / 2 <= rot_max  k = 0 .. K   (pose path: sin of
                                                                           the rotation error)
         |q_{k+1} - q_k| <= v_max dt,  |q_{k+1} - 2 q_k + q_{k-1}| <= a_max dt^2  (q_{-1} = q_0)
         lower <= q_k <= upper

(CasADi, IPOPT; the forward kinematics written symbolically from the arm's pinocchio model:
a chain of fixed placements and revolute joints).  The constraints are the tracker's limits
(:mod:`methods.track.limits`) without its braking bound, a relaxation; IPOPT is a local
method, so the optimum found is the error of a trajectory that exists (it is checked by
:func:`methods.track.violations` and the arm's own forward kinematics), started from a
feasible one (a tracker's run), not a certificate that nothing better exists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models import Arm
from methods.track.limits import Limits, violations
from methods.track.path import Path


@dataclass(frozen=True)
class Bound:
    """The optimised trajectory: q (K+1 x n), its errors [m, rad] measured on the arm, the
    violations it has, IPOPT's status and the solve time [s]."""

    q: np.ndarray
    error: np.ndarray
    rot_error: np.ndarray | None
    violations: dict[str, int]
    status: str
    seconds: float

    @property
    def max_error(self) -> float:
        return float(np.max(self.error))

    @property
    def rms_error(self) -> float:
        return float(np.sqrt(np.mean(self.error ** 2)))


def _axis(joint: object) -> np.ndarray:
    name = joint.shortname()
    for tail, axis in (("X", (1.0, 0.0, 0.0)), ("Y", (0.0, 1.0, 0.0)), ("Z", (0.0, 0.0, 1.0))):
        if name in (f"JointModelR{tail}", f"JointModelRUB{tail}"):
            return np.array(axis)
    if name in ("JointModelRevoluteUnaligned", "JointModelRevoluteUnboundedUnaligned"):
        return np.asarray(joint.axis, float)
    raise ValueError(f"study.tracking.bound: joint type {name} is not a revolute joint")


def _rot(axis: np.ndarray, q: object) -> object:
    """Rodrigues: R = I + sin q [a]x + (1 - cos q) [a]x^2 (CasADi)."""
    import casadi as ca

    a = ca.DM(axis)
    K = ca.skew(a)
    return ca.DM.eye(3) + ca.sin(q) * K + (1 - ca.cos(q)) * (K @ K)


def fk_function(arm: Arm) -> object:
    """CasADi function q (user order, n) -> (p (3), R (3 x 3)) of the arm's end frame."""
    import casadi as ca

    model = arm.model
    n = arm.dof
    q = ca.SX.sym("q", n)
    to_model = np.asarray(arm._to_model)
    fid = arm.frame_id
    frame = model.frames[fid]
    chain = []
    j = frame.parentJoint
    while j > 0:
        chain.append(j)
        j = model.parents[j]
    R = ca.SX.eye(3)
    p = ca.SX.zeros(3)
    for j in reversed(chain):
        M = model.jointPlacements[j]
        p = p + R @ ca.DM(M.translation)
        R = R @ ca.DM(M.rotation)
        iv = model.joints[j].idx_v
        R = R @ _rot(_axis(model.joints[j]), q[int(to_model[iv])])
    p = p + R @ ca.DM(frame.placement.translation)
    R = R @ ca.DM(frame.placement.rotation)
    return ca.Function("fk", [q], [p, ca.reshape(R, 9, 1)])


def best_within_limits(arm: Arm, path: Path, q_init: np.ndarray, *, dt: float, a_max: float,
                       v_max: object = None, rot_max: float | None = None, free_from: int = 0,
                       max_iter: int = 300, print_level: int = 0) -> Bound:
    """Minimise the max position error over the path within the limits (module docstring).

    q_init (K+1 x n): a start trajectory (a tracker's q at the same dt), q_init[0] the fixed
    start.  free_from: q_init[0 .. free_from] are kept (a window: the ticks before it are the
    start trajectory's, and count in the errors), q_{free_from + 1} .. q_K are optimised.
    rot_max [rad]: the bound on the rotation error of a pose path (None: not constrained).
    Returns the trajectory with its errors measured by the arm's pinocchio model.
    """
    import time

    import casadi as ca

    lim = Limits.of(arm, dt, v_max, a_max)
    Q0 = np.asarray(q_init, float)
    K1, n = Q0.shape
    t = path.start + dt * np.arange(K1)
    X, Rd = path.sample(t)
    fk = fk_function(arm)
    V, A = lim.v_max * dt, lim.a_max * dt ** 2
    f0 = int(free_from)
    if not 0 <= f0 < K1 - 1:
        raise ValueError(f"free_from must be in [0, {K1 - 2}], got {free_from!r}")
    F = K1 - 1 - f0                           # free columns q_{f0+1} .. q_K
    qv = ca.SX.sym("q", n, F)
    e = ca.SX.sym("t")
    fixed = Q0[max(f0 - 1, 0):f0 + 1]          # q_{f0-1}, q_{f0} (q_{-1} = q_0: at rest)
    if f0 == 0:
        fixed = np.vstack([Q0[0], Q0[0]])
    Qall = ca.horzcat(ca.DM(fixed.T), qv)      # q_{f0-1} .. q_K
    X, Rd = X[f0:], (None if Rd is None else Rd[f0:])
    cols = [fk(Qall[:, k]) for k in range(1, F + 2)]     # SX: the expression graph of every tick
    P = ca.horzcat(*[c[0] for c in cols])
    Rf = ca.horzcat(*[c[1] for c in cols])
    g, lbg, ubg = [], [], []
    err2 = ca.sum1((1e3 * (P - ca.DM(X.T))) ** 2)     # [mm^2]: e is in mm
    g.append((err2 - e ** 2).T)
    lbg.append(-np.inf * np.ones(F + 1))
    ubg.append(np.zeros(F + 1))
    if Rd is not None and rot_max is not None:
        Rdf = Rd.reshape(F + 1, 9).T                   # row-major R_d; CasADi's Rf is column-major
        rows = []
        for (a, b), (c, d) in (((2, 1), (1, 2)), ((0, 2), (2, 0)), ((1, 0), (0, 1))):
            # (R_d^T R)_{ab} - (R_d^T R)_{cd} = sum_m Rd[m, a] R[m, b] - Rd[m, c] R[m, d]
            acc = 0
            for m in range(3):
                acc = (acc + ca.DM(Rdf[3 * m + a]).T * Rf[m + 3 * b, :]
                       - ca.DM(Rdf[3 * m + c]).T * Rf[m + 3 * d, :])
            rows.append(acc / 2)
        w2 = rows[0] ** 2 + rows[1] ** 2 + rows[2] ** 2
        g.append(w2.T)
        lbg.append(-np.inf * np.ones(F + 1))
        ubg.append(np.full(F + 1, math.sin(rot_max) ** 2))
    S = Qall[:, 2:] - Qall[:, 1:-1]                 # s_{f0} .. s_{K-1}
    Sp = Qall[:, 1:-1] - Qall[:, :-2]
    # scaled to +-1 and a hair inside, so that IPOPT's tolerances cannot become violations
    inside = 1.0 - 1e-7
    Vs = ca.DM(np.where(np.isfinite(V), V, 1.0))
    As = ca.DM(np.where(np.isfinite(A), A, 1.0))
    for rows, scale in ((S, V), (S - Sp, A)):
        g.append(ca.vec(rows / (Vs if scale is V else As)))
        b = np.where(np.isfinite(scale), inside, 1e9)
        lbg.append(np.tile(-b, F))
        ubg.append(np.tile(b, F))
    lo = np.where(np.isfinite(lim.lower), lim.lower, -1e3)
    hi = np.where(np.isfinite(lim.upper), lim.upper, 1e3)
    x = ca.vertcat(ca.vec(qv), e)
    lbx = np.concatenate([np.tile(lo, F), [0.0]])
    ubx = np.concatenate([np.tile(hi, F), [np.inf]])
    err0 = np.linalg.norm(_fk_np(arm, Q0[f0:]) - X, axis=1)
    x0 = np.concatenate([Q0[f0 + 1:].ravel(), [1e3 * float(err0.max())]])
    nlp = {"x": x, "f": e, "g": ca.vertcat(*g)}
    opts = {"ipopt.print_level": print_level, "print_time": False, "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-10,
            "ipopt.bound_relax_factor": 0.0, "ipopt.mu_strategy": "adaptive",
            "ipopt.linear_solver": "mumps"}
    solver = ca.nlpsol("bound", "ipopt", nlp, opts)
    t0 = time.perf_counter()
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    secs = time.perf_counter() - t0
    xs = np.asarray(sol["x"]).ravel()
    Q = np.vstack([Q0[:f0 + 1], xs[:-1].reshape(F, n)])
    Q = np.clip(Q, lim.lower, lim.upper)
    X, Rd = path.sample(t)
    err = np.linalg.norm(_fk_np(arm, Q) - X, axis=1)
    rot = None
    if Rd is not None:
        import pinocchio as pin
        rot = np.array([np.linalg.norm(pin.log3(Rd[k] @ arm.placement(Q[k]).rotation.T)) for k in range(K1)])
    return Bound(Q, err, rot, violations(Q, lim), str(solver.stats()["return_status"]), secs)


def _fk_np(arm: Arm, Q: np.ndarray) -> np.ndarray:
    return np.array([arm.placement(q).translation for q in Q])
