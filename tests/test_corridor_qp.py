"""corridor-qp: the goal on the paper scenario, corridor geometry, honest failures."""

from __future__ import annotations

import numpy as np
import pytest

import methods
from methods.corridor_qp import plane_directions
from methods.path import line_distances, path_deviation
from methods.system import KnownSystem

from .conftest import PAPER_Q0, PAPER_TARGET


def deviation(arm, res):
    return path_deviation(arm.fk, res.trace_q, res.trace_r[0], PAPER_TARGET, samples=32)


def test_goal_of_issue_3(paper_arm, paper_problem):
    # <= 48 joint updates, <= 5 Jacobian updates, path no worse than newton-adaptive's default
    ref = methods.get("newton-adaptive").solve(paper_problem, methods.make_system(paper_arm))
    res = methods.get("corridor-qp").solve(paper_problem, methods.make_system(paper_arm))
    assert res.converged
    assert res.counts.joint_updates <= 48 and res.counts.jacobian_updates <= 5
    assert res.counts.secant_updates == 0
    along, _ = deviation(paper_arm, res)
    assert along <= deviation(paper_arm, ref)[0]
    # stable to 1 % in the sampling
    assert abs(path_deviation(paper_arm.fk, res.trace_q, res.trace_r[0], PAPER_TARGET, 128)[0]
               - along) <= 0.01 * along


def test_unknown_system_costs(paper_arm, paper_problem):
    res = methods.get("corridor-qp").solve(paper_problem, methods.make_system(paper_arm, "unknown"))
    assert res.converged
    c = res.counts
    assert c.observations == 1 + c.joint_updates + 4 * c.jacobian_updates
    assert c.solver_calls == c.joint_updates


def test_predicted_end_points_stay_in_the_corridor(paper_arm, paper_problem):
    # where G was renewed at q_k, the step's prediction r_k + G(q_k) dq (G from Pinocchio,
    # independently) lies within delta of the line
    m = methods.get("corridor-qp", aim=None, delta=0.004, pred_tol=0.005)
    res = m.solve(paper_problem, methods.make_system(paper_arm))
    assert res.converged
    fresh = [k for k in np.flatnonzero(res.trace_renewed) if k + 1 < len(res.trace_q)]
    assert len(fresh) >= 3
    for k in fresh:
        pred = res.trace_r[k] + paper_arm.jacobian(res.trace_q[k]) @ (res.trace_q[k + 1] - res.trace_q[k])
        assert line_distances(pred, res.trace_r[0], PAPER_TARGET)[0] <= m.delta + 1e-6
    # progress along the line never passes the target
    u = (PAPER_TARGET - res.trace_r[0]) / np.linalg.norm(PAPER_TARGET - res.trace_r[0])
    assert np.all((res.trace_r - res.trace_r[0]) @ u <= np.linalg.norm(PAPER_TARGET - res.trace_r[0]) + 0.02)


def test_secant_option_keeps_fewer_jacobians(paper_arm, paper_problem):
    res = methods.get("corridor-qp", secant=True).solve(paper_problem, methods.make_system(paper_arm))
    assert res.converged and res.counts.jacobian_updates <= 2 and res.counts.secant_updates > 0


def test_plane_directions_are_orthogonal_unit_vectors():
    u = np.array([1.0, 2.0, -2.0]) / 3.0
    N = plane_directions(u, 4)
    np.testing.assert_allclose(N @ u, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0)
    np.testing.assert_allclose(N[0] @ N[2], 0.0, atol=1e-12)   # 0 and 90 degrees


def test_line_distances():
    d = line_distances(np.array([[0.0, 1.0, 0.0], [5.0, 0.0, 2.0]]), np.zeros(3), np.array([1.0, 0, 0]))
    np.testing.assert_allclose(d, [1.0, 2.0])


class JumpySystem(KnownSystem):
    """Known system whose end point jumps 0.2 m sideways after the first step."""

    def _forward(self, q):
        r = self.arm.fk(q)
        if not np.allclose(q, PAPER_Q0):
            r = r + np.array([0.2, -0.2, 0.0])
        return r


def test_infeasible_corridor_falls_back_to_the_closed_form(paper_arm, paper_problem):
    # the corridor cannot be regained within the trust region: the closed-form step takes over
    # (an OSQP failure never ends the run) and the rule is recorded
    res = methods.get("corridor-qp", rho=0.001, rho_min=0.0).solve(paper_problem, JumpySystem(paper_arm))
    assert res.status is not methods.Status.INFEASIBLE
    assert "fallback" in res.step_rules and len(res.step_rules) == res.counts.joint_updates


@pytest.mark.parametrize("params,match", [({"delta": 0.0}, "delta"), ({"aim": 1.5}, "aim"),
                                          ({"rho_min": 1.0}, "rho_min"), ({"sides": 1}, "sides"),
                                          ({"pred_test": "x"}, "pred_test"), ({"mu": -1.0}, "mu")])
def test_invalid_parameters(params, match):
    with pytest.raises(methods.InvalidParameter, match=match):
        methods.get("corridor-qp", **params)
