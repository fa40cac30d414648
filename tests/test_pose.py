"""The pose task: the every-step-Jacobian methods (newton-const, dls, lm, the QP steps) and
the peers solve it on the known system; every other method says it cannot (UnsupportedTask);
the sweep judges the orientation too."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import methods
import models
from study.sweep import run_sweep


@pytest.fixture(scope="module")
def panda():
    return models.load_arm("panda")


def _pose_problem(arm, seed=3, near=None, **kw):
    """A reachable pose (FK of a random configuration); the start is random, or within
    ``near`` [rad] of the target configuration (a single local solve must then succeed)."""
    rng = np.random.default_rng(seed)
    q_t = arm.random_configuration(rng)
    T = arm.placement(q_t)
    q0 = arm.random_configuration(rng) if near is None else np.clip(
        q_t + rng.uniform(-near, near, arm.dof), arm.lower, arm.upper)
    return methods.Problem(q0, T.translation, target_rotation=T.rotation, **kw), T


POSE_METHODS = {"newton-const": {"h": 1.0}, "dls": {"damping": 0.05}, "lm": {"w": 0.1},
                "qp-osqp": {"h": 1.0, "dq_max": 0.5}, "qp-casadi": {"h": 1.0, "dq_max": 0.5}}
#: the redundancy formulations (methods.redundant): without a secondary objective, the task loop
POSE_METHODS.update({"nullspace": {"damping": 1e-5}, "task-priority": {}, "qp-posture": {}, "hqp": {},
                     "sns": {}, "qp-posture-casadi": {}})
if methods.kernel.AVAILABLE:   # the compiled every-step-Jacobian rules
    POSE_METHODS.update({"kernel-lm": {"w": 0.1}, "kernel-newton": {"h": 1.0}, "kernel-nullspace": {}})


def test_pose_capable_methods_are_the_every_step_ones():
    own = {m for m in methods.available() if not methods.entry(m).external}
    assert {m for m in own if "pose" in methods.entry(m).tasks} == set(POSE_METHODS)


@pytest.mark.parametrize("name", sorted(POSE_METHODS))
def test_pose(panda, name):
    problem, T = _pose_problem(panda, near=0.4, max_iter=300, enforce_limits=True)
    res = methods.get(name, **POSE_METHODS[name]).solve(problem, methods.make_system(panda), "pose")
    assert res.converged, res.message
    P = models.load_arm("panda").placement(res.q)
    assert np.linalg.norm(P.translation - T.translation) < 1e-4
    assert np.linalg.norm(pin.log3(T.rotation @ P.rotation.T)) < 1e-3
    assert res.counts.jacobian_updates == res.counts.joint_updates


def test_pose_jacobian_is_counted(panda):
    system = methods.make_system(panda)
    q = 0.5 * (panda.lower + panda.upper)
    assert system.pose_jacobian(q).shape == (6, 7)
    p, R = system.observe_pose(q)
    assert system.counts.jacobian_updates == 1 and system.counts.observations == 1
    np.testing.assert_allclose(p, panda.fk(q))


def test_position_only_plant_refuses_pose(panda):
    """The unknown system observes poses when its plant can; one that observes
    positions only refuses the pose task."""
    class PositionOnly:
        def __init__(self, arm):
            self._plant = models.Plant(arm)
            self.name, self.dof, self.lower, self.upper = arm.name, arm.dof, arm.lower, arm.upper

        def observe(self, q):
            return self._plant.observe(q)

    problem, _ = _pose_problem(panda)
    with pytest.raises(methods.UnsupportedTask, match="position only"):
        methods.get("newton-const").solve(problem, methods.UnknownSystem(PositionOnly(panda)), "pose")


@pytest.mark.parametrize("name", [m for m in methods.available()
                                  if "pose" not in methods.entry(m).tasks])
def test_other_methods_refuse_pose(panda, name):
    problem, _ = _pose_problem(panda)
    with pytest.raises(methods.UnsupportedTask, match="pose"):
        methods.get(name).solve(problem, methods.make_system(panda), "pose")


def test_position_task_ignores_a_given_rotation(panda):
    problem, _ = _pose_problem(panda, max_iter=200)
    res = methods.get("newton-const", h=1.0).solve(problem, methods.make_system(panda))
    assert res.converged and res.counts.jacobian_updates == res.counts.joint_updates


def test_pose_sweep_judges_orientation(tmp_path):
    rows = run_sweep("panda", "pose", 2, 0, ["newton-const:h=1.0"], tmp_path, restarts=1,
                     max_iter=300, jobs=1, figures=False)
    ok = rows[rows["success"]]
    assert len(ok) >= 1 and (ok["rot_error"] < 1e-3).all() and (ok["pos_error"] < 1e-4).all()
