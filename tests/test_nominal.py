"""The nominal system: observations from the true plant, the Jacobian of the nominal model;
every Jacobian method runs on it; a model with other joints is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

import methods
import models

from .conftest import PAPER_Q0


@pytest.fixture(scope="module")
def true_paper():
    return models.perturbed_arm("paper", 2e-3, math.radians(0.5), seed=3)


def test_jacobian_is_the_models_observations_the_plants(paper_arm, true_paper):
    system = methods.make_system(true_paper, "nominal", model=paper_arm)
    assert isinstance(system, methods.NominalSystem) and system.kind == "nominal"
    q = PAPER_Q0
    np.testing.assert_array_equal(system.observe(q), true_paper.fk(q))
    G = system.jacobian(q)
    np.testing.assert_array_equal(G, paper_arm.jacobian(q))
    assert np.abs(G - true_paper.jacobian(q)).max() > 1e-3     # not the plant's
    np.testing.assert_array_equal(system.pose_jacobian(q), paper_arm.frame_jacobian(q))
    p, R = system.observe_pose(q)
    np.testing.assert_array_equal(p, true_paper.fk(q))
    c = system.counts
    assert (c.observations, c.jacobian_updates) == (2, 2)      # a Jacobian costs no observation


def test_noise_on_the_nominal_system(paper_arm, true_paper):
    a = methods.make_system(true_paper, "nominal", model=paper_arm, noise=1e-3, seed=1)
    b = methods.make_system(true_paper, "nominal", model=paper_arm, noise=1e-3, seed=1)
    ra, rb = a.observe(PAPER_Q0), b.observe(PAPER_Q0)
    np.testing.assert_array_equal(ra, rb)
    assert 0 < np.linalg.norm(ra - true_paper.fk(PAPER_Q0)) < 1e-2


JACOBIAN_METHODS = sorted(m for m in methods.available()
                          if not methods.entry(m).external and "unknown" in methods.entry(m).systems)


@pytest.mark.parametrize("name", JACOBIAN_METHODS)
def test_every_jacobian_method_runs_on_it(paper_arm, true_paper, paper_problem, name):
    system = methods.make_system(true_paper, "nominal", model=paper_arm)
    res = methods.get(name).solve(paper_problem, system)
    assert res.system == "nominal"
    assert res.converged, (name, res.status, res.message)
    # judged on the true arm, without noise
    assert np.linalg.norm(true_paper.fk(res.q) - paper_problem.target) < paper_problem.tol
    assert res.counts.observations >= res.counts.joint_updates + 1


def test_pose_on_the_nominal_system():
    panda = models.load_arm("panda")
    true = models.perturbed_arm("panda", 1e-3, math.radians(0.2), seed=1)
    rng = np.random.default_rng(3)
    q_t = panda.random_configuration(rng)
    T = true.placement(q_t)
    q0 = np.clip(q_t + rng.uniform(-0.3, 0.3, 7), panda.lower, panda.upper)
    problem = methods.Problem(q0, T.translation, target_rotation=T.rotation, tol=1e-4,
                              max_iter=200, enforce_limits=True)
    res = methods.get("dls", damping=0.05).solve(
        problem, methods.make_system(true, "nominal", model=panda), "pose")
    assert res.converged, res.message
    assert np.linalg.norm(true.fk(res.q) - T.translation) < 1e-4


def test_model_with_other_joints_is_refused(paper_arm):
    panda = models.load_arm("panda")
    with pytest.raises(methods.InvalidParameter, match="same joints in the same order"):
        methods.make_system(panda, "nominal", model=models.load_arm("xarm7"))
    reordered = models.Arm("paper", paper_arm.model, "tip", ["az1", "el1", "el2", "az2"],
                           source=paper_arm.source)
    with pytest.raises(methods.InvalidParameter, match="same joints"):
        methods.make_system(paper_arm, "nominal", model=reordered)
    with pytest.raises(methods.InvalidParameter, match="needs model="):
        methods.make_system(paper_arm, "nominal")
    with pytest.raises(methods.InvalidParameter, match="nominal system only"):
        methods.make_system(paper_arm, "unknown", model=paper_arm)
    with pytest.raises(methods.InvalidParameter, match="models.Arm"):
        methods.make_system(paper_arm, "nominal", model="paper")
    with pytest.raises(methods.InvalidParameter, match="valid parameters"):
        methods.make_system(paper_arm, "nominal", model=paper_arm, probe=1e-3)
