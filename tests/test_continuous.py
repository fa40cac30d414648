"""Continuous joints are angles, not walls: the flags against the URDFs, the wrap helpers in
closed form, the step boxes, the path measure across +-pi, and corridor-line crossing +-pi."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import methods
from methods.base import Method, apply_limits, joint_step, step_limits, wrap_angles
from methods.broyden import BroydenSystem
from methods.corridor_line import CorridorLine
from methods.path import path_deviation, path_metrics
from methods.problem import Problem
from methods.qp_osqp import step_bounds
from methods.system import KnownSystem
from models import CATALOG, Plant, load_arm
from models.catalog import example_robot_data_dir
from study.suites.suite import limits_met

PI = np.pi


def urdf_types(name: str) -> dict[str, str]:
    """Joint name -> URDF joint type, read from the file itself (not through Pinocchio)."""
    path = Path(CATALOG[name].urdf)
    if not path.is_absolute():
        path = example_robot_data_dir() / path
    return {j.get("name"): j.get("type") for j in ET.parse(path).getroot().findall("joint")}


@pytest.mark.parametrize("name", ["paper", "panda", "xarm7", "ur5", "kinova"])
def test_continuous_flags_match_the_urdf(name):
    arm = load_arm(name)
    types = urdf_types(name)
    expected = np.array([types[j] == "continuous" for j in arm.joint_names])
    assert arm.continuous.dtype == bool and arm.continuous.shape == (arm.dof,)
    assert np.array_equal(arm.continuous, expected)
    # a continuous joint is exposed as an angle in [-pi, pi]; the others keep their limits
    assert np.allclose(arm.lower[arm.continuous], -PI) and np.allclose(arm.upper[arm.continuous], PI)
    if name == "kinova":
        assert arm.continuous.any()     # the Jaco2 has continuous joints
    if name in ("panda", "ur5", "xarm7"):
        assert not arm.continuous.any()  # ur5 / xarm7: revolute with +-2 pi limits, not continuous


def test_wrap_helpers_closed_form():
    c = np.array([True, True, True, False, False])
    lo, hi = np.full(5, -PI), np.full(5, PI)
    q = np.array([PI + 0.1, -PI - 0.3, 7.0, PI + 0.1, -4.0])
    w = wrap_angles(q, c)
    assert w[0] == pytest.approx(-PI + 0.1) and w[1] == pytest.approx(PI - 0.3)
    assert w[2] == pytest.approx(7.0 - 2 * PI)
    assert np.array_equal(w[3:], q[3:])                 # bounded joints untouched by the wrap
    assert np.all((w[:3] >= -PI) & (w[:3] < PI))
    # an angle inside [-pi, pi] (pi itself included) is kept bit for bit: a zero step keeps q
    inside = np.array([PI, -PI, 0.5, 1.0, 2.0])
    assert np.array_equal(wrap_angles(inside, c), inside)
    # limits: continuous joints wrapped, bounded ones clipped (a +-2 pi range stays a wall)
    a = apply_limits(q, lo, hi, c)
    assert np.allclose(a, [-PI + 0.1, PI - 0.3, 7.0 - 2 * PI, PI, -PI])
    two = apply_limits(np.array([7.0]), np.array([-2 * PI]), np.array([2 * PI]), np.array([False]))
    assert two[0] == 2 * PI
    # the step taken: the short way round at a continuous joint, the plain difference elsewhere
    d = joint_step(np.array([PI - 0.05, PI - 0.05]), np.array([-PI + 0.05, -PI + 0.05]),
                   np.array([True, False]))
    assert d[0] == pytest.approx(0.1) and d[1] == pytest.approx(-2 * PI + 0.1)
    # the step box: unbounded at a continuous joint
    blo, bhi = step_limits(np.array([3.0, 3.0]), np.full(2, -PI), np.full(2, PI), np.array([True, False]))
    assert blo[0] == -np.inf and bhi[0] == np.inf
    assert blo[1] == pytest.approx(-PI - 3.0) and bhi[1] == pytest.approx(PI - 3.0)


def kinova_problem(q0, target, **kw):
    return Problem(q0=q0, target=target, tol=kw.pop("tol", 1e-4), enforce_limits=True,
                   stop_test="before_step", **kw)


def test_clip_and_boxes_do_not_stop_a_continuous_joint_at_pi():
    arm = load_arm("kinova")
    i = int(np.flatnonzero(arm.continuous)[0])
    q = np.clip(np.zeros(arm.dof), arm.lower, arm.upper)
    q[i] = PI - 0.05
    system = KnownSystem(arm)
    problem = kinova_problem(q, arm.fk(q))
    step = np.zeros(arm.dof)
    step[i] = 0.1
    q_new = Method.clip(problem, system, q + step)
    assert q_new[i] == pytest.approx(-PI + 0.05)
    # the same configuration as the unwrapped angle: the end point does not jump
    assert np.allclose(arm.fk(q_new), arm.fk(q + step), atol=1e-12)
    # the boxes of corridor-line and qp-osqp let the joint step past pi
    lo, hi = CorridorLine()._box(problem, system, q, 0.1)
    assert hi[i] == np.inf and lo[i] == -np.inf
    blo, bhi = step_bounds(problem, system, q, 0.5)
    assert blo[i] == -0.5 and bhi[i] == 0.5
    # a bounded joint at its limit is still held there
    j = int(np.flatnonzero(~arm.continuous)[0])
    q2 = q.copy()
    q2[j] = arm.upper[j]
    assert Method.clip(problem, system, q2 + 0.3 * np.eye(arm.dof)[j])[j] == arm.upper[j]
    # a plant exposes the flags, and the unknown systems carry them
    assert np.array_equal(methods.make_system(arm, "unknown").continuous, arm.continuous)
    assert np.array_equal(Plant(arm).continuous, arm.continuous)


def unit_circle(Q: np.ndarray) -> np.ndarray:
    """One continuous joint: g(phi) = (cos phi, sin phi, 0)."""
    phi = np.atleast_2d(Q)[:, 0]
    return np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)


def test_path_across_pi_is_the_short_arc():
    # iterates pi - 0.25 -> -pi + 0.25 (the angle wrapped across pi): the arm turned +0.5 rad
    # through phi = pi.  The chord from a = g(pi - 0.25) to b = g(pi + 0.25) is the segment
    # x = -cos 0.25; the short arc bulges 1 - cos 0.25 off it (at (-1, 0)), overshoot 0,
    # length ratio 0.5 / (2 sin 0.25).  The long way round passes (1, 0), 1 + cos 0.25 off.
    th = 0.25
    trace = np.array([[PI - th], [-PI + th]])
    a, b = unit_circle(trace[:1])[0], unit_circle(trace[1:])[0]
    m = path_metrics(unit_circle, trace, a, b, samples=2001, continuous=np.array([True]))
    assert m.segment_deviation == pytest.approx(1 - np.cos(th), rel=1e-6)
    assert m.overshoot == pytest.approx(0.0, abs=1e-12)
    assert m.length_ratio == pytest.approx(2 * th / (2 * np.sin(th)), rel=1e-6)
    long_way = path_metrics(unit_circle, trace, a, b, samples=2001)
    assert long_way.segment_deviation == pytest.approx(1 + np.cos(th), rel=1e-6)
    fk = lambda q: unit_circle(q)[0]   # noqa: E731
    dev, at_it = path_deviation(fk, trace, a, b, samples=2001, continuous=np.array([True]))
    assert dev == pytest.approx(1 - np.cos(th), rel=1e-6) and at_it == pytest.approx(0.0, abs=1e-12)
    assert path_deviation(fk, trace, a, b, continuous=np.array([True]))[0] == pytest.approx(
        1 - np.cos(th), rel=0.02)


def crossing_case():
    """Kinova with its first continuous joint near +pi and a target that needs it past +pi."""
    arm = load_arm("kinova")
    i = int(np.flatnonzero(arm.continuous)[0])
    q0 = np.array([PI - 0.2, 5.0, 4.7, -1.7, 2.1, 2.35])   # reaching out: 0.3 m to the target
    assert arm.within_limits(q0)
    q1 = q0.copy()
    q1[i] = PI + 0.3   # = -pi + 0.3 - 2 pi: the same configuration, beyond the old "wall"
    return arm, i, q0, arm.fk(q1)


def test_corridor_line_crosses_pi_on_a_continuous_joint():
    arm, i, q0, target = crossing_case()
    problem = kinova_problem(q0, target)
    res = methods.get("corridor-line").solve(problem, KnownSystem(arm))
    assert res.converged, res.message
    assert np.linalg.norm(arm.fk(res.q) - target) < 1e-4
    # the joint went past +pi (wrapped to about -pi + 0.3), within [-pi, pi) at every iterate
    assert res.q[i] < 0 and np.any(res.trace_q[:, i] > 2.5)
    assert np.all(np.abs(res.trace_q[:, i]) <= PI)
    # measured the short way the path stays near the segment; the long way round it does not
    L = np.linalg.norm(target - res.trace_r[0])
    dev = path_deviation(arm.fk, res.trace_q, res.trace_r[0], target, samples=9,
                         continuous=arm.continuous)[0]
    long_way = path_deviation(arm.fk, res.trace_q, res.trace_r[0], target, samples=9)[0]
    assert dev < 0.05 * L and long_way > 5 * dev
    # the suite's limit check accepts the wrapped angle, and an unwrapped one (a peer's answer)
    assert limits_met(arm, res.q) and limits_met(arm, res.q + 2 * PI * np.eye(arm.dof)[i])
    bad = res.q.copy()
    j = int(np.flatnonzero(~arm.continuous)[0])
    bad[j] = arm.upper[j] + 0.1
    assert not limits_met(arm, bad)


def test_broyden_secant_uses_the_step_taken():
    # the secant from q to its wrapped neighbour equals the one to the unwrapped angle: the
    # correction sees the 0.1 rad the joint turned, not -2 pi + 0.1
    arm, i, q0, _ = crossing_case()
    q0[i] = PI - 0.05
    q1 = q0.copy()
    q1[i] = PI + 0.05
    q1w = wrap_angles(q1, arm.continuous)
    Gs = []
    for qn in (q1, q1w):
        s = BroydenSystem(Plant(arm))
        s.jacobian(q0)
        Gs.append(s.jacobian(qn, arm.fk(q1)))
    assert np.allclose(Gs[0], Gs[1], atol=1e-12)
