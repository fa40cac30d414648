"""dls: one step is Wampler's damped least-squares closed form, in both of its forms."""

from __future__ import annotations

import numpy as np
import pytest

import methods
from methods.dls import damped_step

from .conftest import PAPER_Q0, PAPER_TARGET


def test_one_step_is_the_closed_form(paper_arm):
    lam, alpha = 0.3, 0.7
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-6, max_iter=1)
    res = methods.get("dls", damping=lam, alpha=alpha).solve(problem, methods.make_system(paper_arm))
    G = paper_arm.jacobian(PAPER_Q0)
    f = PAPER_TARGET - paper_arm.fk(PAPER_Q0)
    joint_space = np.linalg.solve(G.T @ G + lam**2 * np.eye(4), G.T @ f)   # n x n form
    np.testing.assert_allclose(res.trace_q[1] - PAPER_Q0, alpha * joint_space, atol=1e-12)


def test_small_damping_tends_to_the_pseudo_inverse(paper_arm):
    G = paper_arm.jacobian(PAPER_Q0)
    f = PAPER_TARGET - paper_arm.fk(PAPER_Q0)
    gaps = [np.max(np.abs(damped_step(G, f, lam**2) - methods.pinv_step(G, f)))
            for lam in (1e-1, 1e-2, 1e-3)]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 1e-5


def test_damping_bounds_the_step_at_a_singularity(paper_arm):
    q = np.zeros(4)                      # arm stretched along x: G G^T singular
    G = paper_arm.jacobian(q)
    with pytest.raises(Exception, match="singular"):
        methods.pinv_step(G, np.array([1.0, 0.0, 0.0]))
    dq = damped_step(G, np.array([1.0, 0.0, 0.0]), 0.1**2)
    assert np.all(np.isfinite(dq)) and np.linalg.norm(dq) < 1.0 / (2 * 0.1)  # ||dq|| <= |f|/(2 lam)


@pytest.mark.parametrize("kind", ["known", "unknown"])
def test_converges_and_counts(paper_arm, paper_problem, kind):
    res = methods.get("dls").solve(paper_problem, methods.make_system(paper_arm, kind))
    assert res.converged
    c = res.counts
    assert c.jacobian_updates == c.joint_updates
    assert c.observations == 1 + c.joint_updates + (4 * c.jacobian_updates if kind == "unknown" else 0)


@pytest.mark.parametrize("params", [{"damping": 0.0}, {"alpha": -1.0}, {"damping": "x"}])
def test_invalid_parameters(params):
    with pytest.raises(methods.InvalidParameter, match=next(iter(params))):
        methods.get("dls", **params)
