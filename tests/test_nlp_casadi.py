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


def test_start_meeting_the_stop_rule_computes_no_jacobian(paper_arm):
    # "before_step" with the start already within tol: IPOPT is not called, no gradient exists
    problem = methods.Problem(PAPER_Q0, paper_arm.fk(PAPER_Q0), tol=1e-6, stop_test="before_step")
    res = methods.get("nlp-casadi").solve(problem, methods.make_system(paper_arm))
    assert res.converged
    c = res.counts
    assert c.solver_calls == 0 and c.joint_updates == 0
    assert c.jacobian_updates == 0 == res.trace_renewed.sum()


def test_solver_is_built_once_per_arm_and_options(monkeypatch):
    import casadi

    import models

    arm = models.load_arm("paper")  # a fresh model object: not in the cache yet
    built = []
    real = casadi.nlpsol
    monkeypatch.setattr(casadi, "nlpsol", lambda *a, **k: built.append(a[0]) or real(*a, **k))
    system = methods.make_system(arm)
    solver = methods.get("nlp-casadi")
    rng = np.random.default_rng(0)
    results = []
    for _ in range(3):  # q0 and the target change: they are NLP parameters, not rebuilt
        q0, qt = arm.random_configuration(rng), arm.random_configuration(rng)
        problem = methods.Problem(q0, arm.fk(qt), tol=1e-6, max_iter=200)
        res = solver.solve(problem, system)
        results.append(res)
        assert res.converged, res.message
        assert np.linalg.norm(arm.fk(res.q) - problem.target) < 1e-6
        assert res.counts.jacobian_updates == res.trace_renewed.sum() == res.counts.joint_updates + 1
    assert len(built) == 1
    methods.get("nlp-casadi", weight=0.01).solve(problem, system)   # other options: new build
    methods.get("nlp-casadi", hessian="limited-memory").solve(problem, system)
    assert len(built) == 3
    # the cached solver gives the numbers a fresh build gives
    from methods import nlp_casadi

    nlp_casadi._CACHE.clear()
    again = solver.solve(problem, system)
    np.testing.assert_array_equal(again.trace_q, results[-1].trace_q)
    assert again.counts == results[-1].counts


def test_cache_does_not_leak_between_arms():
    import models

    # two arms from the same URDF, same end frame and joint order, different link lengths
    short = models.load_arm("paper")
    long_ = models.load_arm("paper")
    j = long_.model.getJointId("el2")
    M = long_.model.jointPlacements[j]
    M.translation = 2.0 * M.translation
    long_.model.jointPlacements[j] = M
    q0 = PAPER_Q0
    q_target = PAPER_Q0 + 0.2
    for arm in (short, long_, short, long_):
        target = arm.fk(q_target)
        res = methods.get("nlp-casadi").solve(methods.Problem(q0, target, tol=1e-6, max_iter=200),
                                              methods.make_system(arm))
        assert res.converged, res.message
        assert np.linalg.norm(arm.fk(res.q) - target) < 1e-6
        np.testing.assert_allclose(res.trace_r, [arm.fk(q) for q in res.trace_q], atol=1e-9)
