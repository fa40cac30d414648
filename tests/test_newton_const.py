"""newton-const: eq. 12-13 against an independent closed form, Table 1, singular status."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import methods
from models import paper_closed_form

from .conftest import PAPER_Q0, PAPER_TARGET


def closed_form_jacobian(q, eps=1e-7):
    return np.column_stack([
        (paper_closed_form(q + eps * e) - paper_closed_form(q - eps * e)) / (2 * eps)
        for e in np.eye(4)
    ])


def test_first_step_is_eq13_with_the_closed_form(paper_arm):
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-6, max_iter=1)
    res = methods.get("newton-const", h=0.005).solve(problem, methods.make_system(paper_arm))
    G = closed_form_jacobian(PAPER_Q0)
    f = PAPER_TARGET - paper_closed_form(PAPER_Q0)
    expected = PAPER_Q0 + 0.005 * G.T @ np.linalg.solve(G @ G.T, f)   # -h J^+ f, J = -G
    assert np.allclose(res.trace_q[1], expected, atol=1e-9)
    assert res.status is methods.Status.MAX_ITER


def test_error_contracts_by_one_minus_h_each_step(paper_arm):
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-6, max_iter=50)
    res = methods.get("newton-const", h=0.005).solve(problem, methods.make_system(paper_arm))
    e = np.linalg.norm(PAPER_TARGET - res.trace_r, axis=1)
    ratio = e[1:] / e[:-1]
    assert np.allclose(ratio, 0.995, atol=2e-4)


def test_table1_known_row(paper_arm, paper_problem):
    res = methods.get("newton-const", h=0.005).solve(paper_problem, methods.make_system(paper_arm))
    assert (res.counts.joint_updates, res.counts.jacobian_updates) == (823, 823)


def test_before_step_counts_one_less(paper_arm, paper_problem):
    problem = dataclasses.replace(paper_problem, stop_test="before_step")
    res = methods.get("newton-const", h=0.005).solve(problem, methods.make_system(paper_arm))
    assert res.counts.joint_updates == 822


def test_unknown_system_observations(paper_arm, paper_problem):
    res = methods.get("newton-const").solve(paper_problem, methods.make_system(paper_arm, "unknown"))
    n, k = paper_arm.dof, res.counts.joint_updates
    # one observation per iterate (start included) + n probes per Jacobian (eq. 15-16)
    assert res.counts.observations == (k + 1) + n * res.counts.jacobian_updates
    assert 815 <= k <= 823


def test_singular_configuration_reports_singular(paper_arm):
    # fully stretched along x: both elevations and azimuths give only y and z motion
    problem = methods.Problem(np.zeros(4), [2.0, 2.0, 2.0], tol=1e-3)
    res = methods.get("newton-const").solve(problem, methods.make_system(paper_arm))
    assert res.status is methods.Status.SINGULAR
    assert np.all(np.isfinite(res.q)) and "singular" in res.message


@pytest.mark.parametrize("h", [0.0, -0.1, float("nan")])
def test_bad_h_is_named(h):
    with pytest.raises(methods.InvalidParameter, match="h must be"):
        methods.get("newton-const", h=h)
