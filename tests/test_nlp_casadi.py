"""nlp-casadi: IPOPT on the symbolic g(q); optimality checked with Pinocchio's Jacobian."""

from __future__ import annotations

import numpy as np
import pytest

import methods
from methods.nlp_casadi import UnsupportedSystem

from .conftest import PAPER_Q0, PAPER_TARGET


def test_follows_the_stop_rule_and_counts_ipopt(paper_arm, paper_problem):
    res = methods.get("nlp-casadi").solve(paper_problem, methods.make_system(paper_arm))
    assert res.converged, res.message
    e = np.linalg.norm(PAPER_TARGET - np.array([paper_arm.fk(q) for q in res.trace_q]), axis=1)
    assert e[-2] < paper_problem.tol <= e[-3]       # "after_step": one iterate past tol
    c = res.counts
    assert c.solver_calls == 1 and c.solver_iterations >= c.joint_updates - 1
    assert c.jacobian_updates == res.trace_renewed.sum() == c.joint_updates + 1
    assert c.observations >= c.joint_updates + 1


@pytest.mark.parametrize("hessian", ["exact", "limited-memory"])
def test_ipopt_optimum_is_stationary(paper_arm, hessian):
    # with the stop rule off IPOPT converges: grad = -2 G'f + 2 w (q - q0) = 0 (G by Pinocchio)
    w = 0.05
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-9)
    res = methods.get("nlp-casadi", weight=w, hessian=hessian, follow_stop_rule=False).solve(
        problem, methods.make_system(paper_arm))
    G = paper_arm.jacobian(res.q)
    grad = -2 * G.T @ (PAPER_TARGET - paper_arm.fk(res.q)) + 2 * w * (res.q - PAPER_Q0)
    assert np.max(np.abs(grad)) < 1e-6
    assert res.status is methods.Status.INFEASIBLE   # regularised minimum misses the target
    assert res.error > 1e-9


def test_reaches_the_target_exactly_without_the_stop_rule(paper_arm):
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-6)
    res = methods.get("nlp-casadi", follow_stop_rule=False).solve(problem, methods.make_system(paper_arm))
    assert res.converged and np.linalg.norm(PAPER_TARGET - paper_arm.fk(res.q)) < 1e-6


def test_joint_limits_bind(paper_arm):
    system = methods.make_system(paper_arm)
    system.lower, system.upper = PAPER_Q0 - 0.1, PAPER_Q0 + 0.1
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-6, enforce_limits=True)
    res = methods.get("nlp-casadi").solve(problem, system)
    assert np.all(res.trace_q >= system.lower - 1e-8) and np.all(res.trace_q <= system.upper + 1e-8)
    assert res.status is methods.Status.INFEASIBLE and "local minimum" in res.message
    # KKT: a free joint has zero gradient, a joint at a bound pushes outward
    grad = -2 * paper_arm.jacobian(res.q).T @ (PAPER_TARGET - paper_arm.fk(res.q))
    up, lo = np.isclose(res.q, system.upper, atol=1e-6), np.isclose(res.q, system.lower, atol=1e-6)
    assert (up | lo).any()
    assert np.all(np.abs(grad[~(up | lo)]) < 1e-5)
    assert np.all(grad[up] <= 1e-6) and np.all(grad[lo] >= -1e-6)


def test_unreachable_target_is_not_converged(paper_arm):
    problem = methods.Problem(PAPER_Q0, [20.0, 0.0, 0.0], tol=1e-4, max_iter=300)
    res = methods.get("nlp-casadi").solve(problem, methods.make_system(paper_arm))
    assert res.status is methods.Status.INFEASIBLE and "target not reached" in res.message
    assert abs(res.error - 14.0) < 1e-6              # the arm stretched toward the target


def test_iteration_cap_is_max_iter(paper_arm):
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-9, max_iter=2)
    res = methods.get("nlp-casadi").solve(problem, methods.make_system(paper_arm))
    assert res.status is methods.Status.MAX_ITER and res.counts.joint_updates <= 2


def test_needs_the_known_system(paper_arm, paper_problem):
    assert methods.entry("nlp-casadi").systems == ("known",)
    with pytest.raises(UnsupportedSystem, match="known system"):
        methods.get("nlp-casadi").solve(paper_problem, methods.make_system(paper_arm, "unknown"))


@pytest.mark.parametrize("params,match", [({"weight": -1.0}, "weight"),
                                          ({"hessian": "bfgs"}, "hessian"),
                                          ({"ipopt_tol": 0.0}, "ipopt_tol")])
def test_invalid_parameters(params, match):
    with pytest.raises(methods.InvalidParameter, match=match):
        methods.get("nlp-casadi", **params)
