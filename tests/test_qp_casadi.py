"""qp-casadi: the same QP as qp-osqp, step by step, through both plugins; the closed form."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import methods
from methods import qp_casadi

from .conftest import PAPER_Q0, PAPER_TARGET

TIGHT = dict(eps_abs=1e-10, eps_rel=1e-10, polish=True)
PLUGINS = [p for p in qp_casadi.PLUGINS if ca.has_conic(p)]


@pytest.mark.parametrize("plugin", PLUGINS)
@pytest.mark.parametrize("dq_max", [0.02, 10.0])    # bounds active / never active
def test_each_step_agrees_with_qp_osqp(paper_arm, plugin, dq_max):
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=0.04, stop_test="after_step",
                              max_iter=25)
    params = dict(h=0.2, damping=1e-3, dq_max=dq_max, **TIGHT)
    ref = methods.get("qp-osqp", **params).solve(problem, methods.make_system(paper_arm))
    res = methods.get("qp-casadi", plugin=plugin, **params).solve(
        problem, methods.make_system(paper_arm))
    assert len(res.trace_q) == len(ref.trace_q) > 5
    # the same step from the same iterate: compare step k of both, not only the orbits
    for k in range(1, len(ref.trace_q)):
        G = paper_arm.jacobian(ref.trace_q[k - 1])
        f = PAPER_TARGET - ref.trace_r[k - 1]
        lo, hi = np.full(4, -dq_max), np.full(4, dq_max)
        box = qp_casadi.CasadiBoxQP(4, methods.Counts(), plugin, **{
            "eps_abs": 1e-10, "eps_rel": 1e-10, "polish": True})
        P = G.T @ G + 1e-3 * np.eye(4)
        dq = box.solve(P, -0.2 * G.T @ f, lo, hi)
        np.testing.assert_allclose(dq, ref.trace_q[k] - ref.trace_q[k - 1], atol=1e-6)
    np.testing.assert_allclose(res.trace_q, ref.trace_q, atol=1e-6)
    if dq_max < 1:
        assert np.isclose(np.abs(np.diff(ref.trace_q, axis=0)), dq_max).any()  # bound active


@pytest.mark.parametrize("plugin", PLUGINS)
def test_unconstrained_step_is_the_closed_form(paper_arm, plugin):
    h, lam = 0.5, 1e-2
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-6, max_iter=1)
    res = methods.get("qp-casadi", plugin=plugin, h=h, damping=lam, dq_max=10.0, **TIGHT).solve(
        problem, methods.make_system(paper_arm))
    G = paper_arm.jacobian(PAPER_Q0)
    f = PAPER_TARGET - paper_arm.fk(PAPER_Q0)
    closed = np.linalg.solve(G.T @ G + lam * np.eye(4), G.T @ (h * f))
    np.testing.assert_allclose(res.trace_q[1] - res.trace_q[0], closed, atol=1e-8)
    assert res.counts.solver_calls == 1


def test_counts_and_unknown_system(paper_arm, paper_problem):
    res = methods.get("qp-casadi").solve(paper_problem, methods.make_system(paper_arm, "unknown"))
    assert res.converged
    c = res.counts
    assert c.solver_calls == c.joint_updates == c.jacobian_updates
    assert c.solver_iterations >= 1          # qpOASES reports its iterations
    assert c.observations == 1 + c.joint_updates + 4 * c.jacobian_updates


def test_unknown_plugin_is_an_invalid_parameter():
    with pytest.raises(methods.InvalidParameter, match="plugin='gurobi'"):
        methods.get("qp-casadi", plugin="gurobi")


def test_missing_plugin_names_it(monkeypatch):
    monkeypatch.setattr(qp_casadi.ca, "has_conic", lambda name: name != "qpoases")
    with pytest.raises(methods.MethodUnavailable, match="plugin 'qpoases' is not available"):
        methods.get("qp-casadi", plugin="qpoases")


def test_plugin_failure_is_a_status_naming_the_plugin(paper_arm, paper_problem):
    res = methods.get("qp-casadi", plugin="osqp", solver_max_iter=1, eps_abs=1e-12,
                      eps_rel=1e-12).solve(paper_problem, methods.make_system(paper_arm))
    assert res.status is methods.Status.SOLVER_FAILED
    assert "'osqp'" in res.message and "maximum iterations" in res.message
