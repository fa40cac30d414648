"""BroydenSystem: finite differences once, then rank-one secant updates at no observation."""

from __future__ import annotations

import numpy as np
import pytest

import methods
import models
from methods.broyden import BroydenSystem

from .conftest import PAPER_Q0


def test_first_call_is_finite_differences_then_secant(paper_arm):
    system = methods.make_system(paper_arm, "broyden")
    assert isinstance(system, BroydenSystem) and system.kind == "broyden"
    r0 = system.observe(PAPER_Q0)
    G0 = system.jacobian(PAPER_Q0, r0)
    np.testing.assert_allclose(G0, paper_arm.jacobian(PAPER_Q0), atol=1e-5)
    assert (system.counts.jacobian_updates, system.counts.observations) == (1, 1 + 4)
    dq = np.array([0.02, -0.01, 0.03, 0.01])
    r1 = system.observe(PAPER_Q0 + dq)
    G1 = system.jacobian(PAPER_Q0 + dq, r1)
    c = system.counts
    assert (c.jacobian_updates, c.secant_updates, c.observations) == (1, 1, 6)
    # Broyden's formula, and its secant condition G1 dq = dr
    expected = G0 + np.outer((r1 - r0) - G0 @ dq, dq) / (dq @ dq)
    np.testing.assert_allclose(G1, expected, atol=1e-12)
    np.testing.assert_allclose(G1 @ dq, r1 - r0, atol=1e-12)
    # closer to the true Jacobian at q1 than the held one, along dq
    G_true = paper_arm.jacobian(PAPER_Q0 + dq)
    assert np.linalg.norm((G1 - G_true) @ dq) < np.linalg.norm((G0 - G_true) @ dq)


def test_refresh_every_k_calls(paper_arm):
    system = BroydenSystem(models.Plant(paper_arm), refresh=3)
    q = PAPER_Q0.copy()
    for _ in range(7):
        system.jacobian(q, system.observe(q))
        q = q + 0.01
    assert (system.counts.jacobian_updates, system.counts.secant_updates) == (3, 4)  # 1, 4, 7


def test_reset_forgets_the_estimate(paper_arm):
    system = methods.make_system(paper_arm, "broyden")
    system.jacobian(PAPER_Q0)
    system.reset_counts()
    system.jacobian(PAPER_Q0)
    assert system.counts.jacobian_updates == 1 and system.counts.secant_updates == 0


def test_newton_const_on_broyden(paper_arm, paper_problem):
    res = methods.get("newton-const").solve(paper_problem, methods.make_system(paper_arm, "broyden"))
    assert res.converged
    c = res.counts
    assert c.jacobian_updates == 1 and c.secant_updates == c.joint_updates - 1
    assert c.observations == 1 + c.joint_updates + 4    # the n probes of the one FD estimate
    assert res.trace_renewed.sum() == c.jacobian_updates and res.trace_renewed[0]
    assert res.trace_secant.sum() == c.secant_updates and not res.trace_secant[0]


def test_bad_parameters(paper_arm):
    with pytest.raises(methods.InvalidParameter, match="refresh"):
        methods.make_system(paper_arm, "broyden", refresh=0)
    with pytest.raises(methods.InvalidParameter, match="valid parameters"):
        methods.make_system(paper_arm, "broyden", step=1.0)
    with pytest.raises(methods.InvalidParameter, match="broyden"):
        methods.make_system(paper_arm, "magic")


def test_pose_secant_updates_are_traced_as_secant():
    """On the Broyden system the pose loop marks its secant updates as secant, not renewals:
    the trace's flags add up to the counts."""
    arm = models.load_arm("panda")
    q0 = np.full(7, 0.3)
    T = arm.placement(q0 + 0.08)
    problem = methods.Problem(q0, T.translation, target_rotation=T.rotation, max_iter=200)
    res = methods.get("lm").solve(problem, methods.make_system(arm, "broyden"))
    assert res.counts.secant_updates > 0
    assert int(res.trace_renewed.sum()) == res.counts.jacobian_updates
    assert int(res.trace_secant.sum()) == res.counts.secant_updates
