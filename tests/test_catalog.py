"""Every catalog arm loads and its Pinocchio Jacobian matches finite differences of its FK;
bad input to :func:`models.load_arm` is a clear error naming what was wrong."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from models import (
    CATALOG, Arm, FrameNotFound, JointNotFound, UnknownArm, UrdfError, load_arm,
)

ARMS = sorted(CATALOG)


def central_difference(arm: Arm, q: np.ndarray, d: float = 1e-6) -> np.ndarray:
    G = np.empty((3, arm.dof))
    for i in range(arm.dof):
        e = np.zeros(arm.dof)
        e[i] = d
        G[:, i] = (arm.fk(q + e) - arm.fk(q - e)) / (2 * d)
    return G


@pytest.mark.parametrize("name", ARMS)
def test_catalog_arm_loads(name: str) -> None:
    arm = load_arm(name)
    assert arm.dof == len(arm.joint_names) >= 4
    assert arm.end_frame == CATALOG[name].end_frame
    assert arm.lower.shape == arm.upper.shape == (arm.dof,)
    assert np.all(arm.lower < arm.upper)
    assert arm.fk(0.5 * (arm.lower + arm.upper)).shape == (3,)


@pytest.mark.parametrize("name", ARMS)
def test_jacobian_matches_central_differences(name: str) -> None:
    arm = load_arm(name)
    rng = np.random.default_rng(20240604)
    for _ in range(5):
        q = arm.random_configuration(rng)
        assert arm.within_limits(q)
        np.testing.assert_allclose(arm.jacobian(q), central_difference(arm, q), atol=1e-6)


@pytest.mark.parametrize("name", ARMS)
def test_frame_jacobian_angular_rows_match_rotation_differences(name: str) -> None:
    """Angular rows (world-aligned): log(R(q + d e_i) R(q)^T) / d -> column i."""
    import pinocchio as pin

    arm = load_arm(name)
    q = arm.random_configuration(np.random.default_rng(7))
    J = arm.frame_jacobian(q)
    d = 1e-6
    R0 = arm.placement(q).rotation
    for i in range(arm.dof):
        e = np.zeros(arm.dof)
        e[i] = d
        w = pin.log3(arm.placement(q + e).rotation @ R0.T) / d
        np.testing.assert_allclose(J[3:, i], w, atol=1e-5)


def test_placement_is_a_copy() -> None:
    arm = load_arm("panda")
    rng = np.random.default_rng(0)
    q1, q2 = arm.random_configuration(rng), arm.random_configuration(rng)
    p1 = arm.placement(q1)
    t1 = p1.translation.copy()
    arm.placement(q2)
    np.testing.assert_array_equal(p1.translation, t1)


def test_paper_arm_keeps_paper_joint_order() -> None:
    from models import paper_closed_form

    arm = load_arm("paper")
    q = np.radians([30.0, 45.0, 30.0, 15.0])
    np.testing.assert_allclose(arm.fk(q), paper_closed_form(q), atol=1e-12)
    np.testing.assert_allclose(arm.fk(q), [2.59, 3.14, 4.10], atol=0.01)


def test_urdf_by_path_with_end_frame() -> None:
    named = load_arm("ur5")
    by_path = load_arm(named.source, end_frame="tool0")
    q = named.random_configuration(np.random.default_rng(3))
    np.testing.assert_allclose(by_path.fk(q), named.fk(q))



@pytest.mark.parametrize("by_path", [False, True])
def test_urdf_is_parsed_once(monkeypatch, by_path: bool) -> None:
    import models.catalog as catalog

    source = load_arm("ur5").source
    parsed = []
    real = catalog._load_urdf
    monkeypatch.setattr(catalog, "_load_urdf", lambda path: parsed.append(path) or real(path))
    arm = load_arm(source, end_frame="tool0") if by_path else load_arm("ur5")
    assert arm.dof == 6 and parsed == [Path(source)]


# ---------------------------------------------------------------------- bad input
def test_unknown_arm_lists_catalog() -> None:
    with pytest.raises(UnknownArm) as info:
        load_arm("no-such-arm")
    for name in ARMS:
        assert name in str(info.value)


def test_missing_end_frame_lists_frames() -> None:
    source = load_arm("ur5").source
    with pytest.raises(FrameNotFound) as info:
        load_arm(source, end_frame="no_such_frame")
    assert "no_such_frame" in str(info.value)
    assert "tool0" in str(info.value) and "wrist_3_link" in str(info.value)


def test_bare_urdf_without_end_frame_lists_frames() -> None:
    source = load_arm("ur5").source
    with pytest.raises(FrameNotFound, match="tool0"):
        load_arm(source)


def test_catalog_arm_with_wrong_end_frame() -> None:
    with pytest.raises(FrameNotFound, match="panda_hand"):
        load_arm("panda", end_frame="panda_nothing")


def test_locking_unknown_joint_lists_joints() -> None:
    with pytest.raises(JointNotFound) as info:
        load_arm("panda", locked_joints=["panda_joint99"])
    assert "panda_joint99" in str(info.value) and "panda_joint1" in str(info.value)


def test_locking_a_joint_removes_it() -> None:
    arm = load_arm("panda", locked_joints=["panda_finger_joint1", "panda_finger_joint2",
                                           "panda_joint7"])
    assert arm.dof == 6 and "panda_joint7" not in arm.joint_names


def test_missing_urdf(tmp_path) -> None:
    with pytest.raises(UrdfError, match="not found"):
        load_arm(tmp_path / "missing.urdf", end_frame="tip")


@pytest.mark.parametrize("text", ["", "<robot name='x'><link name='a'/><joint", "hello"])
def test_malformed_urdf(tmp_path, text: str) -> None:
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(UrdfError, match="cannot parse"):
        load_arm(path, end_frame="tip")
