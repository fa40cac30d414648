"""Rounding sensitivity: the nudged start moves each joint by eps toward the middle of its
range; the sensitivity rule flags changed outcomes, not rounding; a stable run stays stable."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from study.suites import sensitivity, suite
from study.config import load_config
from study.scenario import arm_named


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.mark.parametrize("arm", ["paper", "panda"])
def test_nudge_is_eps_toward_the_middle(cfg, arm):
    a = arm_named(arm)
    for sc in suite.scenarios(cfg, arm, "evaluation")[:3]:
        moved = sensitivity.nudged(sc, 1e-6)
        q0, q1 = np.array(sc.q0), np.array(moved.q0)
        np.testing.assert_allclose(np.abs(q1 - q0), 1e-6, rtol=1e-6)
        mid = 0.5 * (a.lower + a.upper)
        assert np.all(np.abs(q1 - mid) <= np.abs(q0 - mid))
        assert moved.target == sc.target and moved.seed == sc.seed


def _row(status="converged", success=True, joints=100, dev=0.01):
    return {"status": status, "success": success, "joint_updates": joints, "deviation_m": dev}


@pytest.mark.parametrize("rerun,expected", [
    (_row(), False),
    (_row(joints=102, dev=0.0104), False),       # within the slack: rounding
    (_row(status="no_progress"), True),
    (_row(success=False), True),
    (_row(joints=110), True),
    (_row(dev=0.0106), True),
])
def test_sensitive_rule(rerun, expected):
    assert sensitivity.is_sensitive(_row(), rerun) is expected


def test_rerun_of_stable_runs_and_summary(cfg):
    scs = suite.scenarios(cfg, "paper", "evaluation")[:2]
    unknown, samples = dict(cfg["unknown"]), int(cfg["suite"]["deviation_samples"])
    rows = []
    for sc in scs:
        row = suite.run_one(sc, "corridor-line", {}, "known", unknown, samples)
        row["parameter"], row["value"] = "", ""
        rows.append(row)
    runs = pd.DataFrame(rows)
    sens = sensitivity.rerun(cfg, runs)
    assert len(sens) == 2 and not sens.sensitive.any()
    assert (sens.joint_updates == sens.joint_updates_rerun).all()
    s = sensitivity.summarize(sens)
    assert s.loc[0, "runs"] == 2 and s.loc[0, "sensitive"] == 0 and s.loc[0, "success_flips"] == 0
    # a rerun from the same start is the run itself: the nudge is what moves it
    same = sensitivity.rerun(cfg, runs, eps=0.0)
    assert (same.deviation_m == same.deviation_m_rerun).all()
