"""The pose task: newton-const and the peers solve it on the known system; every other
method says it cannot (UnsupportedTask); the sweep judges the orientation too."""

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


def _pose_problem(arm, seed=3, **kw):
    rng = np.random.default_rng(seed)
    T = arm.placement(arm.random_configuration(rng))
    q0 = arm.random_configuration(rng)
    return methods.Problem(q0, T.translation, target_rotation=T.rotation, **kw), T


def test_newton_const_pose(panda):
    problem, T = _pose_problem(panda, max_iter=200)
    res = methods.get("newton-const", h=1.0).solve(problem, methods.make_system(panda), "pose")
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


def test_unknown_system_refuses_pose(panda):
    problem, _ = _pose_problem(panda)
    with pytest.raises(methods.UnsupportedTask, match="position only"):
        methods.get("newton-const").solve(problem, methods.make_system(panda, "unknown"), "pose")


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
