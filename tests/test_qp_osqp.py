"""qp-osqp: closed form without active bounds, KKT with active bounds, set up once, honest
failures."""

from __future__ import annotations

import numpy as np
import osqp
import pytest

import methods
from methods.base import StepFailed
from methods.qp_osqp import OsqpQP

from .conftest import PAPER_Q0, PAPER_TARGET

TIGHT = dict(eps_abs=1e-10, eps_rel=1e-10, polish=True)


def first_step(arm, **params):
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-6, max_iter=1)
    res = methods.get("qp-osqp", **params).solve(problem, methods.make_system(arm))
    return res, res.trace_q[1] - res.trace_q[0]


def test_unconstrained_step_is_the_damped_closed_form(paper_arm):
    h, lam, w = 0.3, 1e-2, 2.0
    res, dq = first_step(paper_arm, h=h, damping=lam, weight=w, dq_max=10.0, **TIGHT)
    G = paper_arm.jacobian(PAPER_Q0)
    f = PAPER_TARGET - paper_arm.fk(PAPER_Q0)
    expected = np.linalg.solve(w * G.T @ G + lam * np.eye(4), w * G.T @ (h * f))
    assert np.max(np.abs(expected)) < 10.0  # no bound active
    np.testing.assert_allclose(dq, expected, atol=1e-8)
    # and lambda -> 0 tends to the paper's step h G^+ f (eq. 13), error O(lambda)
    pinv = h * methods.pinv_step(G, f)
    gaps = [np.max(np.abs(first_step(paper_arm, h=h, damping=lam, dq_max=10.0, **TIGHT)[1] - pinv))
            for lam in (1e-3, 1e-4, 1e-5)]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-4


def test_active_bounds_satisfy_the_kkt_conditions(paper_arm):
    h, lam, dq_max = 1.0, 1e-3, 0.05
    res, dq = first_step(paper_arm, h=h, damping=lam, dq_max=dq_max, **TIGHT)
    G = paper_arm.jacobian(PAPER_Q0)
    f = PAPER_TARGET - paper_arm.fk(PAPER_Q0)
    grad = (G.T @ G + lam * np.eye(4)) @ dq - G.T @ (h * f)
    at_upper, at_lower = np.isclose(dq, dq_max, atol=1e-8), np.isclose(dq, -dq_max, atol=1e-8)
    free = ~(at_upper | at_lower)
    assert at_upper.any() or at_lower.any()   # the bound is active: not the closed form
    assert np.all(np.abs(dq) <= dq_max + 1e-9)
    np.testing.assert_allclose(grad[free], 0.0, atol=1e-7)
    assert np.all(grad[at_upper] <= 1e-7) and np.all(grad[at_lower] >= -1e-7)


def test_joint_limits_are_kept(paper_arm, paper_problem):
    system = methods.make_system(paper_arm)
    system.upper = PAPER_Q0 + 0.05          # a tight box around the start
    system.lower = PAPER_Q0 - 0.05
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=0.04, max_iter=50, enforce_limits=True)
    res = methods.get("qp-osqp").solve(problem, system)
    # the target needs more than the box allows: q ends pinned at the box, the step cut to zero
    assert res.status is methods.Status.STALLED and res.counts.joint_updates < problem.max_iter
    assert np.all(res.trace_q <= system.upper + 1e-9) and np.all(res.trace_q >= system.lower - 1e-9)
    assert np.isclose(res.trace_q[1:], system.upper).any() or np.isclose(res.trace_q[1:], system.lower).any()


def test_set_up_once_and_updated_in_place(paper_arm, paper_problem, monkeypatch):
    calls = {"setup": 0, "update": 0}
    setup, update = osqp.OSQP.setup, osqp.OSQP.update

    def counting_setup(self, *a, **k):
        calls["setup"] += 1
        return setup(self, *a, **k)

    def counting_update(self, *a, **k):
        calls["update"] += 1
        return update(self, *a, **k)

    monkeypatch.setattr(osqp.OSQP, "setup", counting_setup)
    monkeypatch.setattr(osqp.OSQP, "update", counting_update)
    res = methods.get("qp-osqp").solve(paper_problem, methods.make_system(paper_arm))
    assert res.converged
    assert calls["setup"] == 1 and calls["update"] == res.counts.joint_updates - 1
    assert res.counts.solver_calls == res.counts.joint_updates
    assert res.counts.solver_iterations >= res.counts.solver_calls
    assert res.counts.jacobian_updates == res.counts.joint_updates


def test_unknown_system_costs_n_probes_per_step(paper_arm, paper_problem):
    res = methods.get("qp-osqp").solve(paper_problem, methods.make_system(paper_arm, "unknown"))
    assert res.converged
    c = res.counts
    assert c.observations == 1 + c.joint_updates + 4 * c.jacobian_updates


def test_solver_failure_is_a_status_with_osqp_text(paper_arm, paper_problem):
    res = methods.get("qp-osqp", solver_max_iter=1, eps_abs=1e-12, eps_rel=1e-12).solve(
        paper_problem, methods.make_system(paper_arm))
    assert res.status is methods.Status.SOLVER_FAILED
    assert "OSQP: maximum iterations reached" in res.message


def test_primal_infeasible_qp_is_infeasible():
    counts = methods.Counts()
    qp = OsqpQP(1, np.ones((2, 1), bool), counts)
    with pytest.raises(StepFailed, match="OSQP: primal infeasible") as info:
        # x >= 1 and x <= 0
        qp.solve(np.eye(1), np.zeros(1), np.array([[1.0], [1.0]]), np.array([1.0, -np.inf]),
                 np.array([np.inf, 0.0]))
    assert info.value.status is methods.Status.INFEASIBLE and counts.solver_calls == 1
    with pytest.raises(StepFailed, match=r"l > u at row\(s\) \[0\]"):
        qp.solve(np.eye(1), np.zeros(1), np.ones((2, 1)), np.array([2.0, 0.0]), np.array([1.0, 1.0]))


def test_start_outside_limits_is_an_error(paper_arm):
    problem = methods.Problem(np.radians([30, 45, 30, 200]), PAPER_TARGET, enforce_limits=True)
    with pytest.raises(methods.InvalidProblem, match="outside the joint limits"):
        methods.get("qp-osqp").solve(problem, methods.make_system(paper_arm))


@pytest.mark.parametrize("params,match", [
    ({"h": 0.0}, "h"), ({"dq_max": -1.0}, "dq_max"), ({"damping": -1e-3}, "damping"),
    ({"weight": float("nan")}, "weight"), ({"solver_max_iter": 0}, "solver_max_iter"),
])
def test_invalid_parameters(params, match):
    with pytest.raises(methods.InvalidParameter, match=match):
        methods.get("qp-osqp", **params)
