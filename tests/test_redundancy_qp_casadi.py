"""``qp-posture-casadi``: the weighted QP of ``qp-posture`` in CasADi (qpoases / osqp plugin)."""

from __future__ import annotations

import numpy as np
import pytest

import methods
import models
from methods.secondary import Secondary, posture_distance


@pytest.fixture(scope="module")
def panda() -> models.Arm:
    return models.load_arm("panda")


@pytest.mark.parametrize("plugin", ["qpoases", "osqp"])
def test_the_same_qp_as_qp_posture_gives_the_same_run(panda, plugin):
    """Two solvers of the same QP (OSQP direct; CasADi's conic plugin): the same first step to
    the solvers' accuracy, and where both converge the same posture distance."""
    rng = np.random.default_rng(31)
    agreed = 0
    for _ in range(4):
        q0, q1, q_ref = (panda.random_configuration(rng) for _ in range(3))
        kw = dict(q0=q0, target=panda.fk(q1), tol=1e-3, enforce_limits=True,
                  secondary=Secondary("posture", q_ref=q_ref))
        one = methods.Problem(**kw, max_iter=1)
        a = methods.get("qp-posture").solve(one, methods.KnownSystem(panda))
        b = methods.get("qp-posture-casadi", plugin=plugin).solve(one, methods.KnownSystem(panda))
        if a.counts.joint_updates and b.counts.joint_updates:
            assert np.allclose(a.trace_q[1], b.trace_q[1], atol=1e-5)
        full = methods.Problem(**kw, max_iter=400)
        a = methods.get("qp-posture").solve(full, methods.KnownSystem(panda))
        b = methods.get("qp-posture-casadi", plugin=plugin).solve(full, methods.KnownSystem(panda))
        if a.converged and b.converged:
            assert posture_distance(a.q, q_ref) == pytest.approx(posture_distance(b.q, q_ref), abs=1e-3)
            agreed += 1
        if b.converged:
            assert np.linalg.norm(panda.fk(b.q) - kw["target"]) < 1e-3
            assert all(panda.within_limits(x, 1e-9) for x in b.trace_q)
    assert agreed >= 2
    assert b.counts.solver_calls >= b.counts.joint_updates


def test_bad_parameters_are_named_errors():
    with pytest.raises(methods.InvalidParameter, match="plugin"):
        methods.get("qp-posture-casadi", plugin="gurobi")
    with pytest.raises(methods.InvalidParameter, match="secondary_weight"):
        methods.get("qp-posture-casadi", secondary_weight=0.0)
    with pytest.raises(methods.InvalidParameter, match="gain"):
        methods.get("qp-posture-casadi", gain=-1.0)
