"""Scenario suites: seeded generators, disjoint splits, summaries recomputed from the runs,
a non-dominated Pareto front."""

from __future__ import annotations

import copy

import numpy as np
import pandas as pd
import pytest

from study.suites import report as suite_report, suite
from study.config import load_config
from study.scenario import arm_named


@pytest.fixture(scope="module")
def cfg():
    c = load_config()
    c = copy.deepcopy(c)
    c["suite"].update(tuning=3, evaluation=4, arms=["paper"],
                      methods=["newton-adaptive", "corridor-line"], bootstrap=200,
                      pareto_methods=["corridor-line"])
    c["suite"]["arm"]["paper"]["systems"] = ["known", "unknown"]
    return c


def test_generator_reproducible_from_its_seed(cfg):
    band = (1.0, 5.0)
    a = suite.draw_scenario("paper", 2003, band, 1000)
    b = suite.draw_scenario("paper", 2003, band, 1000)
    c = suite.draw_scenario("paper", 2004, band, 1000)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    # a scenario depends on its seed only, not on the split's size
    big = copy.deepcopy(cfg)
    big["suite"]["evaluation"] = 6
    assert suite.scenarios(big, "paper", "evaluation")[:4] == suite.scenarios(cfg, "paper", "evaluation")


def test_scenarios_meet_their_band_and_arm(cfg):
    arm = arm_named("paper")
    for sc in suite.scenarios(cfg, "paper", "evaluation"):
        L = np.linalg.norm(np.array(sc.target) - arm.fk(np.array(sc.q0)))
        assert 1.0 <= L <= 5.0
        assert np.all(np.abs(sc.q0) <= np.pi)
        assert sc.tol == 0.04 and not sc.enforce_limits
    for sc in suite.scenarios(cfg, "panda", "tuning"):
        panda = arm_named("panda")
        assert panda.within_limits(np.array(sc.q0)) and sc.enforce_limits and sc.tol == 1e-3
        L = np.linalg.norm(np.array(sc.target) - panda.fk(np.array(sc.q0)))
        reach = suite.arm_reach("panda")
        assert 0.1 * reach <= L <= 0.6 * reach


def test_splits_disjoint_and_overlap_is_an_error(cfg):
    t = {s.seed for s in suite.scenarios(cfg, "paper", "tuning")}
    e = {s.seed for s in suite.scenarios(cfg, "paper", "evaluation")}
    assert t and e and not t & e
    bad = copy.deepcopy(cfg)
    bad["suite"]["evaluation_seed"] = bad["suite"]["tuning_seed"] + 1
    with pytest.raises(suite.SuiteError, match="overlap"):
        suite.scenarios(bad, "paper", "evaluation")


def test_empty_band_is_an_error_naming_it(cfg):
    bad = copy.deepcopy(cfg)
    bad["suite"]["arm"]["paper"]["band_m"] = [20.0, 30.0]   # the arm reaches 6 m
    bad["suite"]["max_draws"] = 50
    with pytest.raises(suite.SuiteError, match=r"suite.paper.*\[20, 30\]"):
        suite.scenarios(bad, "paper", "evaluation")


def test_paper_scenario_is_a_named_member(cfg):
    (sc,) = suite.scenarios(cfg, "paper", "paper")
    assert sc.split == "paper" and np.allclose(np.degrees(sc.q0), [30, 45, 30, 15])


@pytest.fixture(scope="module")
def runs(cfg, tmp_path_factory):
    out = tmp_path_factory.mktemp("suite")
    files, text, tables = suite_report.write_suite(cfg, out)
    return out, text, tables


def test_summary_recomputed_from_runs_csv(runs, cfg):
    out, _, _ = runs
    rows = pd.read_csv(out / "runs.csv")
    summ = pd.read_csv(out / "summary.csv")
    for col in suite_report.LEAD:
        assert col in summ.columns
    n_boot, seed = cfg["suite"]["bootstrap"], cfg["suite"]["bootstrap_seed"]
    checked = 0
    for g, (key, d) in enumerate(rows.groupby(suite_report.GROUP, sort=True)):
        s = summ[(summ.arm == key[0]) & (summ.split == key[1]) & (summ.system == key[2])
                 & (summ.label == key[3])]
        assert len(s) == 1
        s = s.iloc[0]
        d = d.sort_values("scenario")
        assert s.scenarios == len(d)
        assert s.success_rate == pytest.approx(d.success.mean())
        for col, stem, unit in suite_report.METRICS:
            v = d[col].to_numpy(float)
            assert s[f"{stem}_median{unit}"] == pytest.approx(np.median(v), rel=1e-9, abs=1e-15)
            # numpy's linear p90, by hand: sorted values interpolated at 0.9 (n - 1)
            x = np.sort(v)
            pos = 0.9 * (len(x) - 1)
            lo = int(np.floor(pos))
            p90 = x[lo] + (pos - lo) * (x[min(lo + 1, len(x) - 1)] - x[lo])
            assert s[f"{stem}_p90{unit}"] == pytest.approx(p90, rel=1e-9, abs=1e-15)
        # the bootstrap, redrawn as documented
        rng = np.random.default_rng([seed, g])
        succ = d.success.to_numpy(float)
        idx = rng.integers(0, len(d), size=(n_boot, len(d)))
        assert s.success_ci_low == pytest.approx(np.percentile(succ[idx].mean(1), 2.5))
        for col in suite_report.CI_METRICS:
            stem, unit = suite_report._stem(col)
            v = d[col].to_numpy(float)
            idx = rng.integers(0, len(d), size=(n_boot, len(d)))
            med = np.median(v[idx], axis=1)
            assert s[f"{stem}_median_ci_low{unit}"] == pytest.approx(np.percentile(med, 2.5))
            assert s[f"{stem}_median_ci_high{unit}"] == pytest.approx(np.percentile(med, 97.5))
        checked += 1
    assert checked == len(summ)


def test_runs_cover_every_scenario_system_method(runs, cfg):
    out, text, _ = runs
    rows = pd.read_csv(out / "runs.csv")
    ev = rows[rows.split == "evaluation"]
    assert len(ev) == 4 * 2 * 2
    assert set(rows.split) == {"evaluation", "paper"}
    assert text.startswith("## Results over scenario suites (evaluation split)")


def test_head_to_head_counts_wins_by_hand(runs):
    out, _, tables = runs
    rows = tables["suite_runs"]
    h = tables["suite_head_to_head"]
    r = h[(h.split == "evaluation") & (h.system == "known") & (h.label == "corridor-line")].iloc[0]
    a = rows[(rows.split == "evaluation") & (rows.system == "known")]
    m = a[a.label == "corridor-line"].set_index("scenario")
    ref = a[a.label == "newton-adaptive"].set_index("scenario")
    wins = [bool(m.success[i] and ref.success[i] and m.deviation_m[i] <= ref.deviation_m[i]
                 and 10 * m.joint_updates[i] <= ref.joint_updates[i]
                 and 20 * m.jacobian_updates[i] <= ref.jacobian_updates[i]) for i in m.index]
    assert r.fraction_straighter_and_cheaper == pytest.approx(np.mean(wins))
    assert r.joint_ratio_median == pytest.approx(np.median(m.joint_updates / ref.joint_updates))


def test_drawn_front_is_non_dominated():
    rng = np.random.default_rng(3)
    x, y = rng.uniform(size=40), rng.uniform(size=40)
    front = suite_report.non_dominated(x, y)
    for i in front:     # nobody dominates a front point
        assert not np.any((x <= x[i]) & (y <= y[i]) & ((x < x[i]) | (y < y[i])))
    for j in set(range(40)) - set(front):   # every other point is dominated by someone
        assert np.any((x <= x[j]) & (y <= y[j]) & ((x < x[j]) | (y < y[j])))
    assert np.all(np.diff(x[front]) >= 0) and np.all(np.diff(y[front]) <= 0)


def test_pareto_points_and_figure(runs):
    out, _, tables = runs
    pts = tables["suite_pareto"]
    assert (out / "pareto.png").is_file()
    assert set(pts.method) == {"corridor-line"}
    assert pts["default"].any()
