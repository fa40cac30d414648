"""Shifted scenario families: each family's draws meet its conditions, the table is recomputed
from the rows, the goal table reads it."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from study.suites import report as suite_report, shifted, suite
from study.config import load_config
from study.scenario import arm_named


@pytest.fixture(scope="module")
def cfg():
    c = copy.deepcopy(load_config())
    c["shifted"].update(evaluation=3, arms=["paper"], methods=["newton-adaptive", "corridor-line"])
    c["shifted"]["arm"]["paper"]["systems"] = ["known"]
    return c


@pytest.mark.parametrize("family", ["short", "long", "boundary", "stretched", "rank-deficient",
                                    "tight"])
def test_family_draws_meet_their_conditions(cfg, family):
    arm = arm_named("paper")
    spec = shifted.family_spec(cfg, "paper", family)
    R, base = suite.arm_reach("paper"), shifted._base("paper")
    scs = shifted.family_scenarios(cfg, "paper", family)
    assert len(scs) == 3 and len({s.seed for s in scs}) == 3
    for sc in scs:
        q0, t = np.array(sc.q0), np.array(sc.target)
        L = np.linalg.norm(t - arm.fk(q0))
        assert spec["band_m"][0] <= L <= spec["band_m"][1]
        assert sc.tol == (spec["tol"] or cfg["suite"]["arm"]["paper"]["tol"])
        if spec["target_reach"]:
            assert np.linalg.norm(t - base) >= spec["target_reach"][0] * R
        if spec["start_reach"]:
            assert np.linalg.norm(arm.fk(q0) - base) >= spec["start_reach"][0] * R
        if spec["start_rcond_max"]:
            s = np.linalg.svd(arm.jacobian(q0), compute_uv=False)
            assert s[-1] <= spec["start_rcond_max"] * s[0]
    # reproducible from (arm, family, seed); another family draws other scenarios
    assert shifted.family_scenarios(cfg, "paper", family) == scs
    other = "long" if family != "long" else "short"
    assert shifted.family_scenarios(cfg, "paper", other)[0].q0 != scs[0].q0


def test_an_impossible_family_is_an_error_naming_it(cfg):
    bad = copy.deepcopy(cfg)
    bad["shifted"]["families"]["paper"]["long"]["band_m"] = [20.0, 30.0]
    bad["shifted"]["max_draws"] = 5
    with pytest.raises(suite.SuiteError, match=r"shifted.paper.long.*\[20, 30\]"):
        shifted.family_scenarios(bad, "paper", "long")
    with pytest.raises(suite.SuiteError, match="family 'wide'"):
        shifted.family_spec(cfg, "paper", "wide")


def test_table_recomputed_from_rows_and_read_by_the_goal(cfg):
    c = copy.deepcopy(cfg)
    c["shifted"]["arm"]["paper"]["families"] = ["short", "tight"]
    runs = shifted.run_shifted(c)
    assert len(runs) == 2 * 3 * 2 and set(runs.family) == {"short", "tight"}
    tab = shifted.shifted_table(runs)
    for r in tab.itertuples():
        d = runs[(runs.family == r.family) & (runs.label == r.label)]
        ref = runs[(runs.family == r.family) & (runs.label == "newton-adaptive")]
        assert r.success_rate == d.success.mean()
        assert r.deviation_median_m == pytest.approx(np.median(d.deviation_m))
        assert r.ref_deviation_p90_m == pytest.approx(np.quantile(ref.deviation_m, 0.9))
        assert r.converged_overshooting == int((d.success & (d.overshoot_m > d.tol_m)).sum())
        assert r.tol_m == (1e-3 if r.family == "tight" else 0.04)
    summary = suite_report.summarize(runs.assign(split="evaluation"), 50, 0)
    goal = suite_report.goal_table(summary, "corridor-line", shifted=tab)
    crit = set(goal.criterion)
    assert {"paper short: success >= reference's", "paper tight: median deviation <= reference's [m]",
            "shifted: converged runs past the target by more than tol"} <= crit
    row = goal[goal.criterion == "paper tight: success >= reference's"].iloc[0]
    t = tab[(tab.family == "tight") & (tab.label == "corridor-line")].iloc[0]
    assert row.value == t.success_rate and row.met == (t.success_rate >= t.ref_success_rate)
