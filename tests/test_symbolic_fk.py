"""The CasADi forward kinematics built from the Pinocchio model equals Pinocchio's."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import models
from methods.symbolic_fk import SymbolicModelError, symbolic_fk, symbolic_jacobian


@pytest.fixture(scope="module", params=sorted(models.CATALOG))
def arm_and_functions(request):
    arm = models.load_arm(request.param)
    fk = symbolic_fk(arm)
    return arm, fk, symbolic_jacobian(arm, fk)


def test_fk_and_jacobian_equal_pinocchio_at_random_configurations(arm_and_functions):
    arm, fk, jac = arm_and_functions
    rng = np.random.default_rng(7)
    for _ in range(25):
        q = arm.random_configuration(rng)
        np.testing.assert_allclose(np.asarray(fk(q)).ravel(), arm.fk(q), rtol=0, atol=1e-10)
        np.testing.assert_allclose(np.asarray(jac(q)), arm.jacobian(q), rtol=0, atol=1e-8)


def test_fk_outside_the_limits_too(arm_and_functions):
    # continuous joints and angle wrapping: the expression must hold for any angle
    arm, fk, _ = arm_and_functions
    rng = np.random.default_rng(8)
    for _ in range(10):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, arm.dof)
        np.testing.assert_allclose(np.asarray(fk(q)).ravel(), arm.fk(q), rtol=0, atol=1e-10)


def test_paper_arm_equals_the_closed_form_in_user_order():
    # mimic joints and the permuted joint order against the paper's (corrected) eq.
    arm = models.load_arm("paper")
    fk = symbolic_fk(arm)
    rng = np.random.default_rng(9)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 4)
        np.testing.assert_allclose(np.asarray(fk(q)).ravel(), models.paper_closed_form(q),
                                   atol=1e-10)
    r0 = np.asarray(fk(np.radians([30, 45, 30, 15]))).ravel()
    np.testing.assert_allclose(r0, [2.59, 3.14, 4.10], atol=0.01)


def _two_joint_arm(joint_model) -> models.Arm:
    """joint_model, then a revolute x joint 0.3 m further, then a tip; user order reversed."""
    model = pin.Model()
    j = model.addJoint(0, joint_model, pin.SE3.Identity(), "j")
    k = model.addJoint(j, pin.JointModelRX(), pin.SE3(np.eye(3), np.array([0.0, 0.3, 0.0])), "k")
    model.addFrame(pin.Frame("tip", k, 0, pin.SE3(np.eye(3), np.array([0.5, 0.2, 0.1])),
                             pin.FrameType.OP_FRAME))
    return models.Arm("two", model, "tip", ["k", "j"])


def test_prismatic_and_unaligned_joints():
    rng = np.random.default_rng(3)
    for jm in (pin.JointModelPX(), pin.JointModelPrismaticUnaligned(np.array([0.6, 0.0, 0.8])),
               pin.JointModelRevoluteUnaligned(np.array([0.0, 0.6, 0.8])), pin.JointModelRUBY()):
        arm = _two_joint_arm(jm)
        fk, jac = symbolic_fk(arm), symbolic_jacobian(arm)
        for q in rng.uniform(-1, 1, (5, 2)):
            np.testing.assert_allclose(np.asarray(fk(q)).ravel(), arm.fk(q), atol=1e-12)
            np.testing.assert_allclose(np.asarray(jac(q)), arm.jacobian(q), atol=1e-10)


def test_unsupported_joint_type_names_the_joint():
    arm = _two_joint_arm(pin.JointModelHX(0.01))           # helical: 1 DoF, not supported here
    with pytest.raises(SymbolicModelError, match=r"joint 'j' has type JointModelH"):
        symbolic_fk(arm)
