"""The perturbed ("true") arm: it differs from the nominal URDF by exactly the drawn amounts,
is a valid Pinocchio model (FK matches its own finite-difference Jacobian), keeps mimic
joints valid, and bad perturbations are named errors."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import models
import models.perturbed as perturbed


def _numbers(el, key, default):
    text = el.get(key) if el is not None else None
    return np.array([float(x) for x in (text or default).split()])


def _origins(text):
    out = {}
    for j in ET.fromstring(text).findall("joint"):
        o = j.find("origin")
        xyz, rpy = _numbers(o, "xyz", "0 0 0"), _numbers(o, "rpy", "0 0 0")
        axis = _numbers(j.find("axis"), "xyz", "1 0 0")
        m = j.find("mimic")
        mimic = None if m is None else (m.get("joint"), float(m.get("multiplier", 1)))
        out[j.get("name")] = (xyz, pin.rpy.rpyToMatrix(rpy), axis / (np.linalg.norm(axis) or 1), mimic)
    return out


@pytest.mark.parametrize("name", ["paper", "panda"])
def test_differs_by_the_drawn_amounts(name):
    nominal = models.load_arm(name)
    true = models.perturbed_arm(name, length_sigma=1e-3, offset_sigma=math.radians(0.2), seed=4)
    d = true.perturbation
    before, after = _origins(Path(nominal.source).read_text()), _origins(d.urdf)
    assert set(d.origin_shift) <= set(before)
    for j, shift in d.origin_shift.items():
        xyz0, R0, axis, mimic = before[j]
        xyz1, R1, _, _ = after[j]
        np.testing.assert_allclose(xyz1 - xyz0, shift, atol=1e-12)
        delta = d.zero_offset.get(j, 0.0) if mimic is None else (
            mimic[1] * d.zero_offset.get(mimic[0], 0.0))
        np.testing.assert_allclose(R1, R0 @ pin.exp3(delta * axis), atol=1e-12)
    for j in set(before) - set(d.origin_shift):   # joints off the chain are left alone
        np.testing.assert_array_equal(after[j][0], before[j][0])
    # the draws have the stated scale (std of N(0, sigma^2) draws, loosely)
    shifts = np.concatenate(list(d.origin_shift.values()))
    assert 0.3e-3 < shifts.std() < 3e-3
    assert set(d.zero_offset) == set(nominal.joint_names)


@pytest.mark.parametrize("name", ["paper", "panda"])
def test_joint_zero_offsets_are_joint_shifts(name):
    """Offsets only: the true arm at q is the nominal arm at q + delta (mimic joints follow)."""
    nominal = models.load_arm(name)
    true = models.perturbed_arm(name, 0.0, math.radians(0.5), seed=2)
    delta = true.perturbation.offsets(nominal.joint_names)
    assert np.all(delta != 0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = nominal.random_configuration(rng)
        np.testing.assert_allclose(true.fk(q), nominal.fk(q + delta), atol=1e-12)
        assert np.linalg.norm(true.fk(q) - nominal.fk(q)) > 1e-4


def test_paper_arm_lengths_match_the_closed_form():
    """Only the two link-length joints moved along x: the closed form with L1', L2'."""
    nominal = models.load_arm("paper")
    text = Path(nominal.source).read_text()
    d = perturbed.perturb_urdf(text, "tip", 1e-2, 0.0, seed=1)
    L1 = 3.0 + float(d.origin_shift["unelevate"][0])
    L2 = 3.0 + float(d.origin_shift["tip_fixed"][0])
    # keep only the x-components of those two joints: rebuild with the other shifts zeroed
    root = ET.fromstring(text)
    for j in root.findall("joint"):
        if j.get("name") == "unelevate":
            j.find("origin").set("xyz", f"{L1!r} 0 0")
        if j.get("name") == "tip_fixed":
            j.find("origin").set("xyz", f"{L2!r} 0 0")
    model = pin.buildModelFromXML(ET.tostring(root, encoding="unicode"), mimic=True)
    arm = models.Arm("p", model, "tip", ["el1", "az1", "el2", "az2"])
    q = np.radians([30.0, 45.0, 30.0, 15.0])
    np.testing.assert_allclose(arm.fk(q), models.paper_closed_form(q, L1, L2), atol=1e-12)


@pytest.mark.parametrize("name", ["paper", "panda", "ur5"])
def test_true_arm_is_a_valid_model(name):
    true = models.perturbed_arm(name, 2e-3, math.radians(0.3), seed=5)
    assert isinstance(true, models.Arm) and true.joint_names == models.load_arm(name).joint_names
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(3):
        q = true.random_configuration(rng)
        G = np.column_stack([(true.fk(q + h * e) - true.fk(q - h * e)) / (2 * h)
                             for e in np.eye(true.dof)])
        np.testing.assert_allclose(G, true.jacobian(q), atol=1e-7)


def test_seeded_and_zero_sigma():
    nominal = models.load_arm("panda")
    q = 0.5 * (nominal.lower + nominal.upper) + 0.2
    a = models.perturbed_arm("panda", 1e-3, 1e-3, seed=9)
    b = models.perturbed_arm(nominal, 1e-3, 1e-3, seed=9)
    c = models.perturbed_arm("panda", 1e-3, 1e-3, seed=10)
    np.testing.assert_array_equal(a.fk(q), b.fk(q))
    assert not np.array_equal(a.fk(q), c.fk(q))
    z = models.perturbed_arm("panda", 0.0, 0.0, seed=9)
    np.testing.assert_array_equal(z.fk(q), nominal.fk(q))


@pytest.mark.parametrize("kw,match", [
    ({"length_sigma": -1e-3}, "length_sigma"), ({"length_sigma": float("nan")}, "length_sigma"),
    ({"offset_sigma": float("inf")}, "offset_sigma"), ({"offset_sigma": "0.1"}, "offset_sigma"),
])
def test_bad_sigma(kw, match):
    with pytest.raises(models.PerturbationError, match=match):
        models.perturbed_arm("paper", **kw)


def test_a_perturbation_that_breaks_the_urdf(monkeypatch):
    # a draw that overflows gives non-finite origin values: refused, naming the joint
    with pytest.raises(models.PerturbationError, match="joint '.*' origin.*non-finite"):
        models.perturbed_arm("paper", 1e308, 0.0, seed=0)
    # an edited URDF that Pinocchio cannot load
    real = perturbed.perturb_urdf

    def broken(*a, **k):
        d = real(*a, **k)
        d.urdf = d.urdf.replace('type="revolute"', 'type="warp"', 1)
        return d

    monkeypatch.setattr(perturbed, "perturb_urdf", broken)
    with pytest.raises(models.PerturbationError, match="Pinocchio cannot load|joints differ"):
        models.perturbed_arm("paper", 1e-3, 1e-3)


def test_bad_sources(tmp_path):
    arm = models.load_arm("paper")
    bare = models.Arm("bare", arm.model, "tip", arm.joint_names, source="")
    with pytest.raises(models.PerturbationError, match="no URDF file"):
        models.perturbed_arm(bare, 1e-3)
    with pytest.raises(models.PerturbationError, match="end frame 'nowhere'"):
        perturbed.perturb_urdf(Path(models.PAPER_URDF).read_text(), "nowhere", 1e-3, 0.0)
    with pytest.raises(models.PerturbationError, match="not valid XML"):
        perturbed.perturb_urdf("<robot", "tip", 1e-3, 0.0)
