"""corridor-line: counting, limits, the step rules, no endless loops; corridor-qp under OSQP's
iteration cap."""

from __future__ import annotations

import numpy as np
import pytest

import methods
from methods.corridor_line import RULES, clamped_step, damped_step
from methods.path import path_deviation

from .conftest import PAPER_TARGET


def test_paper_scenario_straight_and_cheap(paper_arm, paper_problem):
    ref = methods.get("newton-adaptive").solve(paper_problem, methods.make_system(paper_arm))
    res = methods.get("corridor-line").solve(paper_problem, methods.make_system(paper_arm))
    assert res.converged
    c = res.counts
    assert c.joint_updates <= 48 and c.jacobian_updates <= 10
    dev = path_deviation(paper_arm.fk, res.trace_q, res.trace_r[0], PAPER_TARGET, samples=32)[0]
    ref_dev = path_deviation(paper_arm.fk, ref.trace_q, ref.trace_r[0], PAPER_TARGET, samples=4)[0]
    assert dev <= ref_dev
    assert len(res.step_rules) == c.joint_updates and set(res.step_rules) <= set(RULES)
    # secant updates are recorded where the trace says, Jacobian updates likewise
    assert c.secant_updates == int(res.trace_secant.sum()) > 0
    assert c.jacobian_updates == int(res.trace_renewed.sum())


def test_unknown_system_costs(paper_arm, paper_problem):
    res = methods.get("corridor-line").solve(paper_problem, methods.make_system(paper_arm, "unknown"))
    assert res.converged
    c = res.counts
    assert c.observations == 1 + c.joint_updates + 4 * c.jacobian_updates


def test_damped_and_clamped_steps_against_lstsq():
    rng = np.random.default_rng(1)
    G, dr = rng.normal(size=(3, 7)), rng.normal(size=3)
    # lam = 0: the minimum-norm solution (numpy's lstsq, independently)
    assert np.allclose(damped_step(G, dr, 0.0), np.linalg.lstsq(G, dr, rcond=None)[0])
    lo, hi = np.full(7, -0.1), np.full(7, 0.1)
    dq, clamped = clamped_step(G, dr, 0.0, lo, hi)
    assert np.all(dq >= lo) and np.all(dq <= hi)
    free = (np.abs(dq) < 0.1 - 1e-12)
    if clamped and free.sum() >= 3:  # the free joints solve what the clamped ones leave
        assert np.allclose(G @ dq, dr, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_limits_honoured_on_panda(seed):
    from study.scenario import arm_named

    panda = arm_named("panda")
    rng = np.random.default_rng(seed)
    q0, q1 = panda.random_configuration(rng), panda.random_configuration(rng)
    p = methods.Problem(q0=q0, target=panda.fk(q1), tol=1e-3, enforce_limits=True)
    res = methods.get("corridor-line").solve(p, methods.make_system(panda))
    assert np.all(res.trace_q >= panda.lower - 1e-12) and np.all(res.trace_q <= panda.upper + 1e-12)
    assert res.status in (methods.Status.CONVERGED, methods.Status.NO_PROGRESS,
                          methods.Status.STALLED)


def test_no_endless_loop_on_an_unreachable_target(paper_arm):
    p = methods.Problem(q0=np.radians([30, 45, 30, 15]), target=np.array([9.0, 0.0, 0.0]),
                        tol=1e-3, max_iter=5000)
    res = methods.get("corridor-line").solve(p, methods.make_system(paper_arm))
    assert res.status in (methods.Status.NO_PROGRESS, methods.Status.STALLED)
    assert res.counts.joint_updates < 1000


def test_corridor_qp_under_the_iteration_cap_still_steps(paper_arm, paper_problem):
    res = methods.get("corridor-qp", solver_max_iter=1).solve(paper_problem,
                                                              methods.make_system(paper_arm))
    assert res.status is not methods.Status.SOLVER_FAILED
    assert res.counts.joint_updates > 0 and res.converged
    assert len(res.step_rules) == res.counts.joint_updates
    assert "fallback" in res.step_rules or "qp-reset" in res.step_rules


def test_corridor_qp_limits_honoured_under_the_cap():
    from study.scenario import arm_named

    panda = arm_named("panda")
    rng = np.random.default_rng(5)
    q0, q1 = panda.random_configuration(rng), panda.random_configuration(rng)
    p = methods.Problem(q0=q0, target=panda.fk(q1), tol=1e-3, enforce_limits=True, max_iter=300)
    res = methods.get("corridor-qp", solver_max_iter=1).solve(p, methods.make_system(panda))
    assert res.status is not methods.Status.SOLVER_FAILED
    assert np.all(res.trace_q >= panda.lower - 1e-12) and np.all(res.trace_q <= panda.upper + 1e-12)
