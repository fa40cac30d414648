"""The redundancy section end to end on a tiny config, and methods.solve's secondary routing."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import methods
import models
from methods.secondary import Secondary, posture_distance
from study.redundancy import render
from study.redundancy.__main__ import main
from study.redundancy.run import jobs, load
from study.redundancy.tables import goal_table, summary_table

TINY = """
scenarios = 1
arms = ["panda"]
pose_arms = []
objectives = ["posture", "limits"]
baseline = "lm"
peer = "pink-posture"
max_iter = 300
q_ref_fraction = 0.5

[formulations]
task-priority = {}
hqp = {}

[goal]
success_min = 0.99
posture_ratio_max = 0.5
margin_ratio_min = 2.0
manipulability_ratio_min = 1.5
peer_speedup_min = 5.0
"""


def test_tiny_section_runs_and_renders(tmp_path):
    cfg_path = tmp_path / "tiny.toml"
    cfg_path.write_text(TINY)
    cfg = load(cfg_path)
    peer = 2 if "pink-posture" in methods.available() else 0   # the peers extra
    assert len(jobs(cfg)) == 1 + 2 * 3 + peer   # lm; 2 formulations x (none, 2 objectives); peer x 2
    out = tmp_path / "out"
    assert main(["--config", str(cfg_path), "--out", str(out)]) == 0
    runs = pd.read_csv(out / "runs.csv")
    assert (runs.violations == 0).all()
    summary = pd.read_csv(out / "summary.csv")
    # the summary is recomputed from the rows, and the goal from the summary
    again = summary_table(runs)
    assert np.allclose(again.success, summary.success)
    assert list(goal_table(summary, cfg).met) == list(pd.read_csv(out / "goal.csv").met)
    # the ratio is the paired median over the baseline's
    r = summary[(summary.method == "hqp") & (summary.objective == "posture")].iloc[0]
    lm = runs[(runs.method == "lm")].posture_rad.median()
    mine = runs[(runs.method == "hqp") & (runs.objective == "posture")].posture_rad.median()
    assert r.ratio == pytest.approx(mine / lm)
    text = render(out)
    assert "redundancy/goal.md" in text and "improvement.png" in text
    assert (out / "improvement.png").stat().st_size > 0
    assert render(tmp_path / "absent") is None


def test_solve_with_a_posture_uses_the_free_joints():
    arm = models.load_arm("panda")
    q_ref = (arm.lower + arm.upper) / 2
    target = [0.4, 0.2, 0.5]
    plain = methods.solve("panda", target)
    res = methods.solve("panda", target, posture=q_ref, max_iter=300)
    assert res.converged and plain.converged
    assert np.linalg.norm(arm.fk(res.q) - target) < 1e-4
    assert posture_distance(res.q, q_ref) < posture_distance(plain.q, q_ref)
    same = methods.solve("panda", target, secondary=Secondary("posture", q_ref=q_ref), max_iter=300)
    assert np.array_equal(same.q, res.q)
    m = methods.solve("panda", target, secondary="limits", method="hqp", max_iter=300)
    assert m.converged and m.method == "hqp"


def test_solve_secondary_errors_are_named():
    q_ref = np.zeros(7)
    with pytest.raises(methods.InvalidProblem, match="takes no secondary objective"):
        methods.solve("panda", [0.4, 0.2, 0.5], posture=q_ref, method="lm")
    with pytest.raises(methods.InvalidProblem, match="q_ref has 3 entries"):
        methods.solve("panda", [0.4, 0.2, 0.5], posture=[0.0, 0.0, 0.0])
    with pytest.raises(methods.InvalidProblem, match="needs posture=q_ref"):
        methods.solve("panda", [0.4, 0.2, 0.5], secondary="posture")
    with pytest.raises(methods.InvalidProblem, match="one of"):
        methods.solve("panda", [0.4, 0.2, 0.5], secondary="comfort")
    with pytest.raises(methods.InvalidProblem, match="one objective at a time"):
        methods.solve("panda", [0.4, 0.2, 0.5], secondary="limits", posture=q_ref)
    with pytest.raises(methods.InvalidProblem, match="outside the joint limits"):
        methods.solve("panda", [0.4, 0.2, 0.5], posture=np.full(7, 4.0))


def test_the_tuning_split_gives_other_scenarios():
    """``--split tuning`` (the held-out check of the defaults) draws from the suite's tuning
    seeds: no scenario of it is one of the committed section's (evaluation) scenarios."""
    cfg = load()
    cfg.update(scenarios=5, arms=["panda"], pose_arms=["panda"], formulations={}, objectives=[], peer=None)
    ev = {(c.task, c.seed) for c, *_ in jobs(cfg)}
    cfg["split"] = "tuning"
    tu = {(c.task, c.seed) for c, *_ in jobs(cfg)}
    assert len(ev) == len(tu) == 10 and not ev & tu
