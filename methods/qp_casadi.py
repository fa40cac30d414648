"""``qp-casadi``: the QP step of ``qp-osqp`` formulated in CasADi, solved by a conic plugin."""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass

import numpy as np

from .errors import InvalidParameter, MethodUnavailable
from .base import StepFailed
from .qp_osqp import TrackingQP
from .registry import register
from .result import Status
from .system import Counts
from .lazy import lazy

ca = lazy("casadi")   # imported at the first use, not on import methods

#: CasADi conic plugins this method is written for.
PLUGINS = ("qpoases", "osqp")


class CasadiBoxQP:
    """min 1/2 x'Px + c'x s.t. l <= x <= u through ``casadi.conic`` (built once per solve).

    Counts every call in ``counts.solver_calls`` and, where the plugin reports it
    (qpOASES does, CasADi's OSQP interface reports -1), its iterations in
    ``counts.solver_iterations``.  A call the plugin does not report as successful raises
    :class:`StepFailed` (``solver_failed``) with the plugin's return status.
    """

    def __init__(self, n: int, counts: Counts, plugin: str, *, eps_abs: float = 1e-6,
                 eps_rel: float = 1e-6, polish: bool = True, max_iter: int = 4000):
        check_plugin(plugin)
        self.plugin, self.counts = plugin, counts
        if plugin == "osqp":
            opts = {"osqp": {"verbose": False, "eps_abs": eps_abs, "eps_rel": eps_rel,
                             "polish": polish, "max_iter": int(max_iter)}}
        elif plugin == "qpoases":
            opts = {"printLevel": "none", "nWSR": int(max_iter)}
        else:  # pragma: no cover - guarded by check_plugin
            opts = {}
        opts["error_on_fail"] = False
        # qpOASES writes its copyright banner to sys.stdout when the Function is built, even
        # with printLevel "none"
        with contextlib.redirect_stdout(io.StringIO()):
            self.solver = ca.conic("step", plugin, {"h": ca.Sparsity.dense(n, n),
                                                    "a": ca.Sparsity(0, n)}, opts)

    def solve(self, P: np.ndarray, c: np.ndarray, l: np.ndarray, u: np.ndarray) -> np.ndarray:
        bad = np.flatnonzero(l > u)
        if bad.size:
            raise StepFailed(Status.INFEASIBLE, f"bounds l > u at joint index(es) {bad.tolist()}")
        if not (np.isfinite(P).all() and np.isfinite(c).all()):
            raise StepFailed(Status.DIVERGED, "non-finite QP data (the Jacobian or the error "
                                              "has non-finite entries); the solver not called")
        try:
            out = self.solver(h=P, g=c, lbx=l, ubx=u)
            st = self.solver.stats()
        except Exception as exc:  # noqa: BLE001 - CasADi raises RuntimeError from its plugins
            raise StepFailed(Status.SOLVER_FAILED, f"CasADi conic plugin {self.plugin!r} raised "
                                                   f"{type(exc).__name__}: {exc}") from exc
        self.counts.solver_calls += 1
        if int(st.get("iter_count", -1)) > 0:
            self.counts.solver_iterations += int(st["iter_count"])
        x = np.asarray(out["x"], float).ravel()
        if not st.get("success", False) or not np.all(np.isfinite(x)):
            raise StepFailed(
                Status.SOLVER_FAILED,
                f"CasADi conic plugin {self.plugin!r}: {st.get('return_status', 'unknown status')}",
            )
        return x


def check_plugin(plugin: str) -> None:
    """InvalidParameter for a plugin this method is not written for, MethodUnavailable for
    one CasADi cannot load here; both name the plugin."""
    if plugin not in PLUGINS:
        raise InvalidParameter(f"parameter plugin={plugin!r} is not one of {list(PLUGINS)}")
    if not ca.has_conic(plugin):
        loadable = [p for p in PLUGINS if ca.has_conic(p)]
        raise MethodUnavailable(
            f"CasADi conic plugin {plugin!r} is not available in this CasADi build "
            f"(casadi {ca.__version__}); available here: {loadable or 'none'}"
        )


@register("qp-casadi", description="QP step of qp-osqp in CasADi (conic: qpoases / osqp plugin)")
@dataclass
class QpCasadi(TrackingQP):
    """The QP step of ``qp-osqp`` formulated with ``casadi.conic``, plugin a parameter.

    Each iterate k renews G = dg/dq at q_k and solves

        min_dq  1/2 w ||G dq - h f||^2 + 1/2 lambda ||dq||^2,   f = r_d - g(q_k)
        s.t.    |dq_i| <= dq_max,  lower <= q_k + dq <= upper (if problem.enforce_limits)

    as the conic problem  min 1/2 dq'P dq + c'dq,  lbx <= dq <= ubx  with
    P = w G'G + lambda I, c = -w h G'f; q_{k+1} = q_k + dq.  The conic Function is built once
    per solve (dense Hessian pattern) and called with new values each step.

    h, weight, damping, dq_max, solver_max_iter : as in ``qp-osqp`` (units there).
    eps_abs, eps_rel, polish : passed to the ``osqp`` plugin (ignored by ``qpoases``).
    plugin : "qpoases" (active set, exact) or "osqp" (ADMM).  An unknown name raises
        InvalidParameter; a plugin this CasADi cannot load raises MethodUnavailable, both
        naming it.  A step the plugin does not solve returns status ``solver_failed`` with
        the plugin's return status.
    """

    plugin: str = "qpoases"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_plugin(self.plugin)

    def make_qp(self, n: int, counts: Counts) -> CasadiBoxQP:
        return CasadiBoxQP(n, counts, self.plugin, eps_abs=self.eps_abs, eps_rel=self.eps_rel,
                           polish=self.polish, max_iter=self.solver_max_iter)
