"""``mpc``: a receding-horizon tick that leads where a joint will saturate.

The path is known in advance.  Every tick k the formulation plans the joint motion of the
next H = ``horizon`` ticks from q_k (and the last step s_{k-1}) and applies the plan's first
step.  The plan is time-blocked: node offsets 0 = j_0 < j_1 < .. < j_B = H [ticks] (1, 2, 4,
.. below ``block``, then every ``block``-th tick), node steps u_b [rad per tick], and the
step of tick k + j (j_b <= j < j_{b+1}, L_b = j_{b+1} - j_b) interpolates between them,

    s_{k+j} = u_b + (j - j_b) / L_b (u_{b+1} - u_b),
    Q_{b+1} = Q_b + (L_b + 1) / 2 u_b + (L_b - 1) / 2 u_{b+1},     Q_0 = q_k,

so that Q_b = q_{k+j_b} (Q = S u + q_k, S the sums of the interpolation).  The error at
node b is linearised along the plan qr (the last tick's plan, one tick on; at the first tick
the start, re-linearised ``warmup`` times):

    E_b = f(qr_b) + J(qr_b) (Q_b - qr_b),
    f(q) = (g(q) - x_{k+j_b},  w_rot log(R(q) R_{k+j_b}^T))   (rotation rows on a pose path,
                                                               J's angular rows x w_rot)

(J the world-aligned Jacobian; targets past the path's end are its end), and the plan is the
QP in u

    min   1/2 sum_b l_b ||E_b||^2 + 1/2 smooth sum_b ||u_{b+1} - u_b||^2 / L_b
    s.t.  lo <= u_0 <= hi        (the tick's exact box of :func:`methods.track.limits.step_box`,
                                  braking bound included)
          |u_b| <= v_max dt,  |u_{b+1} - u_b| <= L_b a_max dt^2,
          lower <= Q_b <= upper  (the rows of the joints whose limit is within v_max dt j_b)

(l_b = (L_{b-1} + L_b) / 2 the ticks node b stands for, so the sum approximates the sum of
squares over the horizon's ticks; errors in um and urad).  Where a joint will be asked for
more than v_max, the errors of the ticks after the saturation are in the plan before it
comes, so the plan leaves the path a little *before* the joint saturates and the error
ahead of the saturation and the lag behind it share the load; a per-tick formulation sees
only the next tick and lags.  (An epigraph of the max position error over the plan,
d^T E_b <= t for a polyhedron of directions d, w t added to the cost, was tried on the
tuning paths: up to w = 10 / um it moved the max position error by less than 1 %, and at
1000 / um DAQP failed, so it is not here.)  DAQP (dense
active set, warm-started from the last tick's active set) solves it; the first step is
clipped into the tick's box, so the limits are kept exactly.  The positions only bound the
plan: if they make the QP infeasible it is solved once more without them.

The predictions (g and J at the plan's nodes) are the model's: counted as observations and
Jacobian updates of the known system, the only system this formulation runs on.  ``gain`` is
unused (the plan starts from the observed q_k and measures its errors itself).
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .. import linalg
from ..base import StepFailed
from ..errors import InvalidParameter, MethodUnavailable, UnsupportedTask
from ..result import Status
from ..system import KnownSystem
from .formulations import Formulation, _nonneg, _positive, register_formulation

#: the errors and steps of the QP in this unit [m, rad] (um, urad)
UNIT = 1e-6
#: the most nodes a plan may have (its QP is dense: (nodes x joints) variables)
MAX_NODES = 100
#: DAQP's bound for "no bound" and its exit flags that give a usable solution
BIG = 1e20
_OK = (1, 2)


def nodes(horizon: int, block: int) -> np.ndarray:
    """The node offsets j_0 = 0 < j_1 < .. < j_B = horizon: 1, 2, 4, .. below ``block``, then
    every ``block``-th tick (the last one ``horizon``)."""
    fine = [0] + [2 ** i for i in range(32) if 2 ** i < min(block, horizon)]
    coarse = list(range(block, horizon, block)) + [horizon]
    return np.array(sorted(set(fine + coarse)), int)


def interpolation(j: np.ndarray) -> np.ndarray:
    """W (H x (B+1)): the steps of the H ticks as W v (v the node velocities, per joint)."""
    H = int(j[-1])
    W = np.zeros((H, j.size))
    for b in range(j.size - 1):
        L = j[b + 1] - j[b]
        u = np.arange(L) / L
        W[j[b]:j[b + 1], b] = 1.0 - u
        W[j[b]:j[b + 1], b + 1] = u
    return W


def sums(j: np.ndarray) -> np.ndarray:
    """S (B x (B+1)): Q_b - q_k = sum_b' S[b - 1, b'] u_b' for b = 1 .. B (the docstring)."""
    L = np.diff(j).astype(float)
    B = L.size
    S = np.zeros((B, B + 1))
    acc = np.zeros(B + 1)
    for b in range(B):
        acc[b] += (L[b] + 1) / 2
        acc[b + 1] += (L[b] - 1) / 2
        S[b] = acc
    return S


@register_formulation("mpc")
@dataclass
class Mpc(Formulation):
    """Receding-horizon plan of the next ``horizon`` ticks in blocks of ``block`` ticks
    (module docstring): the sum of squares of the errors over the plan, ``w_rot`` [m/rad] the
    weight of the rotation error, ``smooth`` [1] of the step changes; ``warmup``
    re-linearisations at the first tick, ``solver_max_iter`` DAQP's iteration limit.  The
    plan has at most ``MAX_NODES`` nodes (log2(block) + horizon / block + 1)."""

    horizon: int = 300
    block: int = 40
    w_rot: float = 1.0
    smooth: float = 1e-2
    warmup: int = 5
    solver_max_iter: int = 10000

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, least in (("horizon", 2), ("block", 1), ("warmup", 0), ("solver_max_iter", 1)):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= least):
                raise InvalidParameter(f"parameter {name} must be an integer >= {least}, got {v!r}")
        if self.block > self.horizon:
            raise InvalidParameter(f"parameter block must be at most horizon ({self.horizon}), "
                                   f"got {self.block!r}")
        count = nodes(self.horizon, self.block).size
        if count > MAX_NODES:
            raise InvalidParameter(f"parameters horizon = {self.horizon} and block = {self.block} give a "
                                   f"plan of {count} nodes; at most {MAX_NODES} (a longer block)")
        _positive("w_rot", self.w_rot)
        _nonneg("smooth", self.smooth)

    # -- set-up ------------------------------------------------------------------------
    def start(self, run):
        if importlib.util.find_spec("daqp") is None:
            raise MethodUnavailable("tracking method 'mpc' solves its plan with DAQP, which is not "
                                    "installed (pip install daqp; it is in the peers extra)")
        if not isinstance(run.system, KnownSystem):
            raise UnsupportedTask(f"tracking method 'mpc' predicts along its plan with the model: it "
                                  f"runs on the known system only, not on {run.system.kind!r}")
        self._run = run
        n, dt, lim = run.n, run.dt, run.limits
        tg = run.targets
        K = tg.shape[0]
        self._X = np.vstack([tg[:, 0:3], tg[-1:, 3:6]])                       # x_0 .. x_K
        self._R = np.vstack([tg[:, 6:15], tg[-1:, 15:24]]).reshape(K + 1, 3, 3)
        self._j = j = nodes(self.horizon, self.block)
        self._W = interpolation(j)
        self._S = S = sums(j)
        B = self._B = j.size - 1
        L = np.diff(j).astype(float)
        r = self._r = 6 if run.pose else 3
        nu = (B + 1) * n
        self._nu = nu
        nz = nu
        # the weights of the errors: l_b per node, the rotation rows in um-equivalents
        lw = (np.concatenate([[0.0], L]) + np.concatenate([L, [0.0]]))[1:] / 2
        self._lam = np.repeat(lw, r)
        # constant rows: the step changes, the plan's positions (the epigraph's rows follow)
        I = np.eye(n)
        D = np.zeros((B * n, nz))
        for b in range(B):
            D[b * n:(b + 1) * n, b * n:(b + 1) * n] = -I
            D[b * n:(b + 1) * n, (b + 1) * n:(b + 2) * n] = I
        P = np.zeros((B * n, nz))
        P[:, :nu] = np.kron(S, I)
        self._Pk = P
        #: how far each joint can move by node b (v_max dt j_b): a position row only where the
        #: limit is nearer (the others cannot bind)
        self._travel = np.outer(j[1:], np.where(np.isfinite(lim.v_max), lim.v_max * dt, np.inf)).ravel()
        vm = np.where(np.isfinite(lim.v_max), lim.v_max * dt, BIG) / UNIT
        am = np.where(np.isfinite(lim.a_max), lim.a_max * dt ** 2, BIG) / UNIT
        self._ub_u = np.minimum(np.tile(vm, B + 1), BIG)
        self._d_hi = np.minimum(np.repeat(L, n) * np.tile(am, B), BIG)
        self._lower = np.where(np.isfinite(lim.lower), lim.lower, -BIG * UNIT)
        self._upper = np.where(np.isfinite(lim.upper), lim.upper, BIG * UNIT)
        self._A0 = D
        # the cost: smoothness (S_b ||u_{b+1} - u_b||^2 / L_b) and a small proximal term
        Hs = np.zeros((B + 1, B + 1))
        for b in range(B):
            g = self.smooth / L[b]
            Hs[b, b] += g
            Hs[b + 1, b + 1] += g
            Hs[b, b + 1] -= g
            Hs[b + 1, b] -= g
        self._Hs = np.kron(Hs, I)
        self._model = None
        self._plan = None            # q_k .. q_{k+H} of the last plan
        self.relaxed = 0             # ticks solved again without the plan's position bounds

    # -- one tick ----------------------------------------------------------------------
    def _errors(self, k: int, qr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """f (B r, in um) and the Jacobians (B x r x n, rotation rows x w_rot) at the plan qr."""
        sys_, r, n = self._run.system, self._r, self._run.n
        K = self._X.shape[0] - 1
        Jv = np.empty((self._B, r, n))
        F = np.empty((self._B, r))
        for b in range(self._B):
            m = min(k + int(self._j[b + 1]), K)
            q = qr[b]
            if self._run.pose:
                p, R = sys_.observe_pose(q)
                J = sys_.pose_jacobian(q)
                F[b, :3] = p - self._X[m]
                F[b, 3:] = self.w_rot * pin.log3(linalg.matmul(R, self._R[m].T))
                Jv[b, :3], Jv[b, 3:] = J[:3], self.w_rot * J[3:]
            else:
                p = sys_.observe(q)
                F[b] = p - self._X[m]
                Jv[b] = sys_.jacobian(q, p)
        return F.ravel() / UNIT, Jv

    def _qp(self, q: np.ndarray, qr: np.ndarray, F: np.ndarray, Jv: np.ndarray, lo: np.ndarray,
            hi: np.ndarray) -> np.ndarray:
        """The node steps u (B+1 x n) [rad] of the plan (module docstring)."""
        n, B, r, nu = self._run.n, self._B, self._r, self._nu
        # E = F + J (Q - qr) / UNIT = F0 + G u,  Q = q + UNIT S u,  G_b = S_b (x) J_b; the
        # products by blocks, G^T L G = sum_b S_b^T S_b (x) J_b^T L_b J_b (einsum's own loops)
        S = self._S
        F0 = F.reshape(B, r) + np.einsum("bci,bi->bc", Jv, (q - qr) / UNIT)
        lam = self._lam.reshape(B, r)
        M = np.einsum("bci,bc,bcj->bij", Jv, lam, Jv)
        Huu = np.einsum("bk,blij->kilj", S, np.einsum("bl,bij->blij", S, M)).reshape(nu, nu)
        H = Huu + self._Hs + 1e-9 * np.trace(Huu) / nu * np.eye(nu)
        f = np.einsum("bk,bi->ki", S, np.einsum("bci,bc->bi", Jv, lam * F0)).ravel()
        ub = self._ub_u.copy()
        lb = -ub
        ub[:n], lb[:n] = hi / UNIT, lo / UNIT
        dn, up = np.tile(self._lower - q, B), np.tile(self._upper - q, B)
        near = (-dn < self._travel) | (up < self._travel)
        pos_lo, pos_hi = dn[near] / UNIT, up[near] / UNIT
        A = np.vstack([self._A0, self._Pk[near]]) if near.any() else self._A0
        a, npos = nu + self._A0.shape[0], int(near.sum())      # the position rows in b*
        # simple bounds: u; general rows: the step changes, the plan's positions near a limit
        bu = np.concatenate([ub[:nu], self._d_hi, pos_hi])
        bl = np.concatenate([lb[:nu], -self._d_hi, pos_lo])
        x = self._daqp(H, f, A, bu, bl)
        if x is None:        # infeasible: the plan's positions, solved once without them
            self.relaxed += 1
            bu[a:a + npos], bl[a:a + npos] = BIG, -BIG
            x = self._daqp(H, f, A, bu, bl, cold=True)
            if x is None:
                raise StepFailed(Status.INFEASIBLE, "the plan's QP is infeasible within the tick's box")
        return x.reshape(B + 1, n) * UNIT

    def _daqp(self, H, f, A, bu, bl, cold: bool = False) -> np.ndarray | None:
        import daqp

        counts = self._run.system.counts
        bu, bl = np.minimum(bu, BIG), np.maximum(bl, -BIG)
        if not (np.isfinite(H).all() and np.isfinite(f).all() and np.isfinite(A).all()):
            raise StepFailed(Status.DIVERGED, "non-finite QP data (the plan's errors or Jacobians); "
                                              "DAQP not called")
        sense = np.zeros(bu.size, np.int32)
        if not cold and self._model is not None and self._model[1].size == bu.size:
            lam = self._model[1]
            sense[lam > 0] = 1
            sense[lam < 0] = 3
        m = daqp.Model()
        m.settings = {"iter_limit": int(self.solver_max_iter)}
        m.setup(np.ascontiguousarray(H), f, np.ascontiguousarray(A), bu, bl, sense)
        x, _, flag, info = m.solve()
        counts.solver_calls += 1
        counts.solver_iterations += int(info["iterations"])
        if flag not in _OK and not cold:
            return self._daqp(H, f, A, bu, bl, cold=True)
        if flag == -1:
            return None
        if flag not in _OK or not np.isfinite(x).all():
            raise StepFailed(Status.SOLVER_FAILED,
                             f"DAQP: exit flag {flag} after {info['iterations']} iterations")
        self._model = (m, np.asarray(info["lam"], float))
        return np.asarray(x, float)

    def _plan_from(self, q: np.ndarray, u: np.ndarray) -> None:
        steps = linalg.matmul(self._W, u)
        self._plan = np.vstack([q, q + np.cumsum(steps, axis=0)])

    def _shifted(self) -> np.ndarray:
        """The last plan one tick on, at the nodes j_1 .. j_B (the end extrapolated)."""
        P = self._plan
        ext = np.vstack([P, 2 * P[-1] - P[-2]])
        return ext[self._j[1:] + 1]

    def step(self, run, q, p, dx, lo, hi):
        if self._plan is None:
            qr = np.broadcast_to(q, (self._B, run.n)).copy()
            for _ in range(self.warmup):
                self._plan_from(q, self._qp(q, qr, *self._errors(run.k, qr), lo, hi))
                qr = self._plan[self._j[1:]]
        else:
            qr = self._shifted()
        u = self._qp(q, qr, *self._errors(run.k, qr), lo, hi)
        self._plan_from(q, u)
        return np.clip(u[0], lo, hi)
