"""Contract test over every registered (non-external) method.

Each method converges on the paper scenario on every system it supports, its counts equal
what its trace shows, its final error equals an independent FK check, and it reports an
honest non-converged status (never NaN) on an unreachable target.
"""

from __future__ import annotations

import numpy as np
import pytest

import methods
import models

from .conftest import PAPER_Q0, PAPER_TARGET

OWN_METHODS = [m for m in methods.available() if not methods.entry(m).external]
CASES = [(m, s) for m in OWN_METHODS for s in methods.entry(m).systems]


@pytest.mark.parametrize("name,kind", CASES)
def test_converges_on_paper_scenario(paper_arm, paper_problem, name, kind):
    res = methods.get(name).solve(paper_problem, methods.make_system(paper_arm, kind))
    assert res.status is methods.Status.CONVERGED, res.message
    independent = np.linalg.norm(PAPER_TARGET - models.load_arm("paper").fk(res.q))
    assert np.isclose(res.error, independent, rtol=1e-9, atol=1e-12)
    assert res.error < paper_problem.tol


@pytest.mark.parametrize("name,kind", CASES)
def test_counts_equal_the_trace(paper_arm, paper_problem, name, kind):
    res = methods.get(name).solve(paper_problem, methods.make_system(paper_arm, kind))
    moves = int(np.sum(np.any(np.diff(res.trace_q, axis=0) != 0, axis=1)))
    assert res.counts.joint_updates == len(res.trace_q) - 1 == moves
    assert res.counts.jacobian_updates == int(res.trace_renewed.sum())
    assert res.counts.secant_updates == int(res.trace_secant.sum())
    assert len(res.trace_r) == len(res.trace_h) == len(res.trace_renewed) == len(res.trace_q)
    assert np.allclose(res.trace_r[-1], res.r) and np.allclose(res.trace_q[-1], res.q)
    c, n = res.counts, paper_arm.dof
    assert c.observations >= 1 + c.joint_updates      # every iterate is observed
    if kind != "known":                                # + the n forward-difference probes
        assert c.observations >= 1 + c.joint_updates + n * c.jacobian_updates
    elif name != "corridor-line":                      # corridor-line: secant by design
        assert c.secant_updates == 0


@pytest.mark.parametrize("name", OWN_METHODS)
def test_honest_status_on_unreachable_target(paper_arm, name):
    problem = methods.Problem(PAPER_Q0, [20.0, 0.0, 0.0], tol=1e-4, max_iter=300)
    res = methods.get(name).solve(problem, methods.make_system(paper_arm, "known"))
    assert res.status is not methods.Status.CONVERGED
    assert np.all(np.isfinite(res.q)) and np.isfinite(res.error)
    assert res.error > 13.9  # the arm reaches 6 m at most: the target is 14 m beyond it
    assert res.counts.joint_updates <= problem.max_iter


def test_nan_target_is_an_error():
    with pytest.raises(methods.InvalidProblem, match="target"):
        methods.Problem(PAPER_Q0, [np.nan, 0, 0])


@pytest.mark.parametrize("name", OWN_METHODS)
def test_honest_status_when_the_limits_stop_the_arm(paper_arm, name):
    system = methods.make_system(paper_arm, "known")
    system.lower, system.upper = PAPER_Q0 - 0.02, PAPER_Q0 + 0.02   # a box the target is outside
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-3, max_iter=200, enforce_limits=True)
    res = methods.get(name).solve(problem, system)
    assert res.status is not methods.Status.CONVERGED
    assert np.all(np.isfinite(res.q)) and res.error > 1.0
    assert np.all(res.trace_q >= system.lower - 1e-9) and np.all(res.trace_q <= system.upper + 1e-9)
    moves = int(np.sum(np.any(np.diff(res.trace_q, axis=0) != 0, axis=1)))
    assert res.counts.joint_updates == moves


def test_unknown_method_lists_the_registered_names():
    with pytest.raises(methods.UnknownMethod) as info:
        methods.get("newton-magic")
    for name in methods.available():
        assert name in str(info.value)


def test_unknown_parameter_lists_the_valid_ones():
    with pytest.raises(methods.UnknownParameter, match="valid parameters are: h"):
        methods.get("newton-const", step=0.1)


def test_register_a_new_method(paper_arm, paper_problem):
    from dataclasses import dataclass

    from methods.base import Method, pinv_step

    @methods.register("test-full-newton", description="h = 1 Newton, for the registry test")
    @dataclass
    class FullNewton(Method):
        def _solve(self, problem, system, rec):
            q, r = rec.q[-1], rec.r[-1]
            for _ in range(problem.max_iter):
                f = problem.target - r
                if problem.error_norm(f) < problem.tol:
                    return methods.Status.CONVERGED, ""
                q = q + pinv_step(system.jacobian(q, r), f)
                rec.mark_renewed()
                r = system.observe(q)
                rec.step(q, r, 1.0)
            return methods.Status.MAX_ITER, ""

    try:
        assert "test-full-newton" in methods.available()
        res = methods.get("test-full-newton").solve(paper_problem, methods.make_system(paper_arm))
        assert res.converged and res.counts.joint_updates < 10
    finally:
        from methods import registry
        registry._REGISTRY.pop("test-full-newton")


def test_unavailable_method_says_why():
    methods.register_unavailable("test-missing", "needs package foo: pip install foo")
    try:
        assert "test-missing" not in methods.available()
        with pytest.raises(methods.MethodUnavailable, match="pip install foo"):
            methods.get("test-missing")
    finally:
        from methods import registry
        registry._REGISTRY.pop("test-missing")


def test_a_name_cannot_be_registered_twice():
    from dataclasses import dataclass

    with pytest.raises(ValueError, match="already registered"):
        @methods.register("newton-const")
        @dataclass
        class Impostor(methods.Method):
            pass
