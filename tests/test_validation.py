"""A named error for every bad input at the boundary (issue items 6-8, and the task rule).

models: load_arm refuses 0-DoF arms, inverted or non-finite limits, duplicate or half-locked
mimic joints.  methods: Problem and method parameters refuse wrong types.  study: the whole
config is validated (types against the embedded default) before the first file is written.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

import methods
import models

from .conftest import PAPER_Q0, PAPER_TARGET

URDF = """<?xml version="1.0"?>
<robot name="tiny">
  <link name="base"/>
  <link name="l1"/>
  <link name="tip"/>
  <joint name="j1" type="{kind}">
    <parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    {limit}
  </joint>
  <joint name="fixed_tip" type="fixed">
    <parent link="l1"/><child link="tip"/><origin xyz="1 0 0"/>
  </joint>
</robot>
"""


def _urdf(tmp_path: Path, kind: str = "revolute",
          limit: str = '<limit lower="-1" upper="1" effort="1" velocity="1"/>') -> Path:
    p = tmp_path / "tiny.urdf"
    p.write_text(URDF.format(kind=kind, limit=limit))
    return p


# ------------------------------------------------------------------ item 6: bad models
def test_a_good_tiny_urdf_loads(tmp_path):
    arm = models.load_arm(_urdf(tmp_path), end_frame="tip")
    assert arm.dof == 1 and np.allclose(arm.fk([0.0]), [1, 0, 0])


def test_inverted_limits_are_refused_naming_the_joint(tmp_path):
    path = _urdf(tmp_path, limit='<limit lower="1" upper="-1" effort="1" velocity="1"/>')
    with pytest.raises(models.ModelError, match=r"joint 'j1' has inverted limits"):
        models.load_arm(path, end_frame="tip")


def test_a_0_dof_arm_is_refused(tmp_path):
    with pytest.raises(models.ModelError, match="no movable joint"):
        models.load_arm(_urdf(tmp_path, kind="fixed", limit=""), end_frame="tip")
    with pytest.raises(models.ModelError, match="no movable joint"):
        models.load_arm(_urdf(tmp_path), end_frame="tip", locked_joints=["j1"])


def test_a_joint_locked_twice_is_refused():
    with pytest.raises(models.ModelError, match="'az1' is listed twice"):
        models.load_arm("paper", locked_joints=["az1", "az1"])


@pytest.mark.parametrize("locked", [["el1"], ["unelevate"]])
def test_half_a_mimic_relation_cannot_be_locked(locked):
    with pytest.raises(models.ModelError, match="mimicked by joint 'unelevate'"):
        models.load_arm("paper", locked_joints=locked)


def test_locking_a_mimic_with_its_joint_still_works():
    assert models.load_arm("panda").dof == 7   # both panda fingers (one mimics the other)


# ------------------------------------------------------------------ item 7: wrong types
@pytest.mark.parametrize("kw", [
    dict(q0="abcd"), dict(q0=["a", "b", "c", "d"]), dict(q0=PAPER_Q0 + 1j), dict(target="abc"),
    dict(target=[1.0, 2.0]), dict(q0=[[0.1, 0.2], [0.3]]), dict(tol=True), dict(tol="0.1"),
    dict(max_iter=True), dict(max_iter=2.7), dict(max_iter=10.0), dict(rot_tol=False),
    dict(norm=2), dict(stop_test=True), dict(enforce_limits="no"), dict(time_limit=True),
    dict(time_limit=-1.0), dict(progress_window=0), dict(progress_window=True),
    dict(progress_ratio=1.5), dict(progress_ratio=0.0),
])
def test_problem_refuses_wrong_types(kw):
    args = dict(q0=PAPER_Q0, target=PAPER_TARGET)
    args.update(kw)
    with pytest.raises(methods.InvalidProblem, match=next(iter(kw))):
        methods.Problem(**args)


def test_problem_accepts_numpy_scalars_and_integers():
    p = methods.Problem(np.zeros(4, np.float32), [2, 2, 2], tol=np.float64(0.01),
                        max_iter=np.int64(10), enforce_limits=np.bool_(True))
    assert p.max_iter == 10 and type(p.max_iter) is int and p.enforce_limits is True


@pytest.mark.parametrize("name,kw", [
    ("newton-const", dict(h=True)), ("newton-const", dict(h="0.1")), ("dls", dict(damping=True)),
    ("qp-osqp", dict(polish="yes")), ("qp-osqp", dict(solver_max_iter=2.7)),
    ("qp-osqp", dict(solver_max_iter=True)), ("corridor-qp", dict(secant="no")),
    ("nlp-casadi", dict(follow_stop_rule="no")), ("newton-adaptive", dict(h_increment="x")),
    ("newton-adaptive", dict(h_growth=1)), ("qp-casadi", dict(plugin=3)),
])
def test_method_parameters_refuse_wrong_types(name, kw):
    with pytest.raises(methods.InvalidParameter, match=next(iter(kw))):
        methods.get(name, **kw)


def test_a_bool_probe_is_refused(paper_arm):
    with pytest.raises(methods.InvalidParameter, match="probe"):
        methods.make_system(paper_arm, "unknown", probe=True)


def test_a_plant_of_the_wrong_shape_is_named(paper_arm):
    class Flat(models.Plant):
        def observe(self, q):
            return np.zeros(2)

    with pytest.raises(methods.InvalidProblem, match=r"shape \(2,\)"):
        methods.get("newton-const").solve(methods.Problem(PAPER_Q0, PAPER_TARGET),
                                          methods.UnknownSystem(Flat(paper_arm)))


# ------------------------------------------------------------------ the task rule
def test_the_task_follows_the_target_rotation():
    panda = models.load_arm("panda")
    q0 = np.zeros(7) + 0.3
    T = panda.placement(q0 + 0.05)
    problem = methods.Problem(q0, T.translation, target_rotation=T.rotation, max_iter=200)
    res = methods.get("dls").solve(problem, methods.make_system(panda))   # task None -> pose
    assert res.converged
    w = np.linalg.norm(models.load_arm("panda").placement(res.q).rotation - T.rotation)
    assert w < 1e-2
    with pytest.raises(methods.InvalidProblem, match="target_rotation"):
        methods.get("dls").solve(problem, methods.make_system(panda), "position")
    with pytest.raises(methods.UnsupportedTask, match="pose"):
        methods.get("newton-adaptive").solve(problem, methods.make_system(panda))


# ------------------------------------------------------------------ item 8: the config
BAD_CONFIGS = [
    ('[scenario]\ntol = "abc"', "scenario.tol must be a number"),
    ('[scenario]\nmax_iter = "x"', "scenario.max_iter must be an integer"),
    ("[scenario]\nmax_iter = 2.7", "scenario.max_iter must be an integer, got a number: 2.7"),
    ("[scenario]\nmax_iter = 0", "scenario.max_iter must be an integer >= 1"),
    ("[scenario]\ntol = -0.1", "scenario.tol must be a positive number"),
    ("[scenario]\ntol = true", "scenario.tol must be a number, got a boolean"),
    ('[scenario]\ntarget = "abc"', "scenario.target must be a list"),
    ('[scenario]\nq0_deg = "abc"', "scenario.q0_deg must be a list"),
    ("[scenario]\nq0_deg = [1, 2]", "scenario.q0_deg must have 4 entries"),
    ('[scenario]\ntarget = [1, "a", 2]', r"scenario.target\[1\] must be a number"),
    ("scenario = 5", "scenario must be a table"),
    ('[comparison]\nmethods = "dls"',
     r"comparison.methods must be a list, got a string: 'dls' \(write \['dls'\]\)"),
    ("[comparison.sweeps.dls]\ndamping = 0.5", "comparison.sweeps.dls.damping must be a list"),
    ('[comparison.sweeps.dls]\ndamping = ["x"]',
     "comparison.sweeps.dls.damping.*parameter damping must be a number"),
    ('[comparison.params.qp-osqp]\npolish = "yes"',
     "comparison.params.qp-osqp.*polish must be true or false"),
    ('[arms]\nnames = ["nope"]', "arms.names has 'nope'"),
    ('[arms]\nmethods = ["dls:damping=x"]', "arms.methods has 'dls:damping=x'"),
    ("[arms]\ntargets = 2.5", "arms.targets must be an integer"),
    ("[calibration]\nprobes = [0.0]", "calibration.probes must hold non-zero numbers"),
    ('[calibration]\nstop_tols = "0.04"', "calibration.stop_tols must be a list"),
    ("[unknown]\nprobe = true", r"unknown.probe must be a number"),
    ('[paper.constant]\nmethod = "newton-const"\nh = "big"', "paper.constant.*parameter h must be a number"),
]


@pytest.mark.parametrize("text,message", BAD_CONFIGS)
def test_bad_config_values_are_named(tmp_path, text, message):
    from study.config import ConfigError, load_config

    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    with pytest.raises((ConfigError, methods.MethodError), match=message):
        load_config(path)


def test_a_config_that_is_not_utf8_is_named(tmp_path):
    from study.config import ConfigError, load_config

    path = tmp_path / "latin1.toml"
    path.write_bytes("# caf\xe9\n[scenario]\ntol = 0.04\n".encode("latin-1"))
    with pytest.raises(ConfigError, match="not a UTF-8"):
        load_config(path)


def test_the_type_check_covers_a_new_section(tmp_path, monkeypatch):
    """A section another stage adds to default.toml is type-checked with no new code."""
    from study import config

    default = tmp_path / "default.toml"
    default.write_text(config.DEFAULT_CONFIG.read_text() + "\n[newstage]\nnoise = [0.0, 1e-3]\nseed = 0\n")
    monkeypatch.setattr(config, "DEFAULT_CONFIG", default)
    bad = tmp_path / "bad.toml"
    bad.write_text('[newstage]\nseed = "zero"\n')
    with pytest.raises(config.ConfigError, match="newstage.seed must be an integer"):
        config.load_config(bad)
    bad.write_text("[newstage]\nnoise = [0.0, true]\n")
    with pytest.raises(config.ConfigError, match=r"newstage.noise\[1\] must be a number"):
        config.load_config(bad)


def test_a_bad_arms_section_writes_nothing(tmp_path):
    from study.run import main

    cfg = tmp_path / "bad.toml"
    cfg.write_text('[arms]\nmethods = ["lm:w=true"]\n')
    out = tmp_path / "out"
    args = argparse.Namespace(config=str(cfg), methods=None, out=str(out), no_calibration=True,
                              no_arms=False)
    assert main(args) == 2
    assert not out.exists() or not any(out.iterdir())


# ------------------------------------------------------------------ zero axis, reach
@pytest.mark.parametrize("kind", ["revolute", "prismatic"])
def test_a_zero_joint_axis_is_refused_at_load(tmp_path, kind):
    path = _urdf(tmp_path, kind=kind)
    path.write_text(path.read_text().replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>'))
    with pytest.raises(models.ModelError, match=r"joint 'j1' has a zero axis"):
        models.load_arm(path, end_frame="tip")


def test_reach_of_a_tiny_arm_in_closed_form(tmp_path):
    """Revolute about z with the tip 1 m out: every q puts the tip 1 m from the joint, so the
    reach is 1; prismatic along z in [-1, 1] with the tip 1 m out: at most sqrt(2) <= 1 + 1."""
    rev = models.load_arm(_urdf(tmp_path), end_frame="tip")
    assert rev.reach == pytest.approx(1.0) and np.allclose(rev.reach_center, 0.0)
    with pytest.raises(methods.errors.OutOfReach, match="reach"):
        methods.solve(rev, [1.5, 0.0, 0.0])
    assert not methods.solve(rev, [0.5, 0.0, 0.0], restarts=1).converged   # inside: tried, not refused
    pri = models.load_arm(_urdf(tmp_path, kind="prismatic"), end_frame="tip")
    assert pri.reach == pytest.approx(2.0)
    assert methods.solve(pri, [1.0, 0.0, 0.7]).converged
