"""corridor-line: counting, limits, the step rules, no endless loops; corridor-qp under OSQP's
iteration cap."""

from __future__ import annotations

import numpy as np
import pytest

import methods
from methods.corridor_line import RULES, clamped_step, damped_step
from methods.path import arm_batch_fk, path_deviation, path_metrics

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


#: two scenarios on which the line step, uncapped, carried the end point metres past the target
OVERSHOOT_CASES = {
    "paper": ([0.03500727924, -2.184641248816, 2.480391684214, 0.149635695911],
              [-0.100283413248, 1.23414727124, 0.255758965095], 1e-3, False, "after_step"),
    "kinova": ([-2.324293333855, 1.077445647856, 4.14758538172, -1.483546697107, 2.349820667415,
                1.059733411243], [-0.163708179695, -0.14475507824, -0.262098222541], 1e-4, True,
               "before_step"),
}


@pytest.mark.parametrize("arm_name", sorted(OVERSHOOT_CASES))
def test_never_passes_the_target(arm_name):
    from study.scenario import arm_named

    arm = arm_named(arm_name)
    q0, target, tol, limits, stop = OVERSHOOT_CASES[arm_name]
    p = methods.Problem(q0=np.array(q0), target=np.array(target), tol=tol, stop_test=stop,
                        max_iter=5000, enforce_limits=limits)
    res = methods.get("corridor-line").solve(p, methods.make_system(arm))
    assert res.converged
    m = path_metrics(arm_batch_fk(arm), res.trace_q, res.trace_r[0], p.target, samples=32)
    assert m.overshoot <= tol
    # and it went the straight way: path length within 5 % of the line's
    assert m.length_ratio <= 1.05
    assert m.segment_deviation == pytest.approx(m.line_deviation, abs=tol)


def test_broyden_renewal_is_a_fresh_estimate(paper_arm):
    """Every Jacobian update corridor-line makes on the Broyden system is a finite-difference
    estimate (n probe observations each), and what it renews to is the Jacobian at q."""
    q0, target, tol, _, stop = OVERSHOOT_CASES["paper"]
    p = methods.Problem(q0=np.array(q0), target=np.array(target), tol=tol, stop_test=stop)
    sys_b = methods.make_system(paper_arm, "broyden")
    res = methods.get("corridor-line").solve(p, sys_b)
    assert res.converged
    c = res.counts
    assert c.jacobian_updates >= 2     # the start and at least one renewal
    assert c.observations == 1 + c.joint_updates + 4 * c.jacobian_updates
    assert c.jacobian_updates == int(res.trace_renewed.sum())
    q = res.trace_q[len(res.trace_q) // 2]
    sys_b.jacobian(q)                   # a held estimate exists; then corrected by a secant step
    sys_b.jacobian(q + 0.3)
    before = sys_b.counts.jacobian_updates
    G = sys_b.renew_jacobian(q + 0.3)
    assert sys_b.counts.jacobian_updates == before + 1 and sys_b.last_jacobian == "jacobian"
    assert np.allclose(G, paper_arm.jacobian(q + 0.3), atol=1e-4)
