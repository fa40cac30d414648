"""The paper's arm as URDF in Pinocchio against the paper's closed form, and the Plant."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import models
from models import paper_closed_form

from .conftest import PAPER_Q0


def test_start_point_matches_paper(paper_arm):
    # Section 4 states r = [2.59, 3.14, 4.10] at Theta0 (printed to 2 decimals)
    assert np.allclose(paper_arm.fk(PAPER_Q0), [2.59, 3.14, 4.10], atol=0.005)


def test_printed_z_equation_would_not_give_the_start_point():
    t1, t2, t3, _ = PAPER_Q0
    z_printed = 3.0 * np.sin(t1) + 3.0 * np.sin(t1 + t2)   # sin(theta1 + theta2) as printed
    assert abs(z_printed - 4.10) > 0.25   # 4.40, not 4.10
    assert abs(paper_closed_form(PAPER_Q0)[2] - 4.10) < 0.005


def test_fk_equals_closed_form_at_1000_configurations(paper_arm):
    rng = np.random.default_rng(0)
    qs = rng.uniform(-np.pi, np.pi, size=(1000, 4))
    err = max(np.abs(paper_arm.fk(q) - paper_closed_form(q)).max() for q in qs)
    assert err < 1e-12


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-np.pi, np.pi), min_size=4, max_size=4))
def test_jacobian_equals_finite_differences(paper_arm, q):
    q = np.array(q)
    eps = 1e-6
    fd = np.column_stack([
        (paper_arm.fk(q + eps * e) - paper_arm.fk(q - eps * e)) / (2 * eps) for e in np.eye(4)
    ])
    assert np.allclose(paper_arm.jacobian(q), fd, atol=1e-7)


def test_q_is_in_the_papers_order(paper_arm):
    # theta2 alone is the azimuth of the whole arm: rotating it turns r about z
    q = PAPER_Q0.copy()
    r0 = paper_arm.fk(q)
    q[1] += 0.3
    r1 = paper_arm.fk(q)
    assert np.isclose(r0[2], r1[2]) and np.isclose(np.hypot(*r0[:2]), np.hypot(*r1[:2]))
    assert paper_arm.joint_names == ["el1", "az1", "el2", "az2"]
    assert paper_arm.dof == 4


def test_plant_counts_observations_and_hides_the_jacobian(paper_arm):
    plant = models.Plant(paper_arm)
    for k in range(5):
        assert np.allclose(plant.observe(PAPER_Q0), paper_arm.fk(PAPER_Q0))
        assert plant.observations == k + 1
    assert not hasattr(plant, "jacobian") and not hasattr(plant, "fk")


def test_missing_urdf_is_named(tmp_path):
    path = tmp_path / "nope.urdf"
    with pytest.raises(models.UrdfError, match="nope.urdf"):
        models.load_arm(path, end_frame="tip")


def test_malformed_urdf_is_named(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(models.UrdfError, match="broken.urdf"):
        models.load_arm(path, end_frame="a")


def test_unknown_end_frame_lists_frames():
    with pytest.raises(models.FrameNotFound, match="frames are: .*tip"):
        models.load_arm(models.PAPER_URDF, end_frame="hand")


def test_configuration_shape_and_nan_are_errors(paper_arm):
    with pytest.raises(models.ConfigurationError, match="shape"):
        paper_arm.fk(np.zeros(3))
    with pytest.raises(models.ConfigurationError, match="non-finite"):
        paper_arm.fk(np.array([0, np.nan, 0, 0]))


def test_a_multi_dof_joint_is_named(tmp_path):
    path = tmp_path / "planar.urdf"
    path.write_text("""<robot name="p"><link name="a"/><link name="b"/>
      <joint name="slide" type="planar"><parent link="a"/><child link="b"/></joint></robot>""")
    with pytest.raises(models.ModelError, match="joint 'slide'.*3 degrees of freedom"):
        models.load_arm(path, end_frame="b")
