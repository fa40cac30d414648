"""The robustness section: reproducible rows, the summary's columns, the stop rule and the
probes it derives, and the files it writes."""

from __future__ import annotations

import copy
import math

import numpy as np
import pandas as pd
import pytest

import methods
import models
from study import robustness
from study.config import ConfigError, load_config


@pytest.fixture(scope="module")
def small_cfg():
    cfg = copy.deepcopy(load_config())
    cfg["robustness"].update(arms=["panda"], targets=3, noise_mm=[0.0, 0.5],
                             model_errors_mm_deg=[[1.0, 0.2]], paper_break_noise_m=[1e-6],
                             goal_methods=["corridor-qp:rho=0.5:rho_min=0.1:delta=0.05"])
    return cfg


@pytest.fixture(scope="module")
def small_run(small_cfg, tmp_path_factory):
    return robustness.run_robustness(small_cfg, tmp_path_factory.mktemp("rob"))


def test_summary_columns_and_files(small_run):
    s = small_run["summary"]
    required = ["arm", "system", "method", "noise_m", "model_error", "success_rate",
                "observations_median", "final_error_true_median_m"]
    assert set(required) <= set(s.columns)
    names = {p.name for p in small_run["written"]}
    assert {"summary.csv", "summary.md", "runs.csv", "accuracy_vs_observations.png"} <= names
    csv = pd.read_csv([p for p in small_run["written"] if p.name == "summary.csv"][0])
    assert list(csv.columns) == robustness.SUMMARY_COLUMNS
    # every Jacobian source for lm at the goal cell; corridor-qp only at the goal and exact cells
    goal = s[(s.noise_m == 5e-4) & (s.length_sigma_m == 1e-3)]
    assert set(goal[goal.method == "lm"].jacobian) == set(robustness.SOURCE_MARKERS)
    qp = s[s.method.str.startswith("corridor-qp")]
    assert set(zip(qp.noise_m, qp.length_sigma_m)) == {(0.0, 0.0), (5e-4, 1e-3)}
    line = s[s.method.str.startswith("corridor-line")]   # goal_methods_every_arm: the same cells
    assert set(zip(line.noise_m, line.length_sigma_m)) == {(0.0, 0.0), (5e-4, 1e-3)}
    assert (line.max_iter == 500).all() and (qp.max_iter == 50).all()


def test_rows_are_reproducible(small_cfg, small_run):
    spec = robustness.Spec.from_config(small_cfg)
    again = robustness.run_rows(spec)
    cols = [c for c in again.columns if c != "wall_time_s"]
    pd.testing.assert_frame_equal(again[cols], small_run["rows"][cols])


def test_success_is_judged_on_the_true_arm(small_cfg, small_run):
    rows = small_run["rows"]
    spec = robustness.Spec.from_config(small_cfg)
    assert (rows.success <= (rows.final_error_true_m < spec.accuracy_m)).all()
    assert rows.success.any()
    # the paper's probe fails under 0.5 mm of noise, the optimal forward probe does not
    s = small_run["summary"]
    at = s[(s.noise_m == 5e-4) & (s.method == "lm")].set_index("jacobian")
    assert at.loc["fd-paper", "success_rate"] == 0.0
    assert at.loc["fd-forward-opt", "success_rate"] > 0.5


def test_verdict_and_section_are_computed(small_run):
    text = robustness.verdict(small_run["summary"], small_run["spec"])
    assert "panda" in text and "paper's scheme" in text
    sec = robustness.index_section({"robustness": small_run})
    assert sec.startswith("## Robustness") and "accuracy_vs_observations.png" in sec
    assert robustness.index_section({}) == ""


def test_stop_rule_respects_the_noise_floor():
    spec = robustness.Spec.from_config(load_config())
    for sigma in (0.0, 1e-4, 5e-4, 2e-3):
        tol, repeats = robustness.stop_rule(sigma, spec)
        floor = methods.system.NOISE_FLOOR_K * sigma / math.sqrt(repeats)
        assert tol >= floor and (repeats == 1 or tol < floor * math.sqrt(repeats / (repeats - 1)))


def test_probes_minimise_their_error_bounds():
    sigma, M = 5e-4, 1.3
    d_f, d_c = robustness.optimal_probes(sigma, M)
    d = np.linspace(0.2, 5, 2000)
    fwd = M * d * d_f / 2 + 2 * sigma / (d * d_f)
    cen = M * (d * d_c) ** 2 / 6 + sigma / (d * d_c)
    assert abs(d[np.argmin(fwd)] - 1) < 0.01 and abs(d[np.argmin(cen)] - 1) < 0.01


def test_curvature_bound_is_the_reach_on_the_paper_arm(paper_arm):
    """For the paper arm ||d^2 g / dq_i^2|| <= L1 + L2 = 6 m; at theta = 0 (arm stretched
    along x) turning the azimuth theta2 moves the tip on a circle of radius 6."""
    M = robustness.curvature_bound(paper_arm, [np.zeros(4), np.radians([30, 45, 30, 15])])
    assert 6.0 - 1e-3 < M < 6.0 + 1e-3


def test_bad_config():
    cfg = copy.deepcopy(load_config())
    cfg["robustness"]["tuning_seed"] = cfg["robustness"]["seed"]
    with pytest.raises(ConfigError, match="tuning_seed"):
        robustness.Spec.from_config(cfg)
    cfg = copy.deepcopy(load_config())
    cfg["robustness"]["methods"] = ["no-such-method"]
    with pytest.raises(methods.UnknownMethod):
        robustness.Spec.from_config(cfg)


def test_draw_scenarios_within_limits():
    panda = models.load_arm("panda")
    scen = robustness.draw_scenarios(panda, 5, 1)
    assert len(scen) == 5
    for q0, qt in scen:
        assert panda.within_limits(q0) and panda.within_limits(qt)
    np.testing.assert_array_equal(scen[2][1], robustness.draw_scenarios(panda, 3, 1)[2][1])


def _wilson_by_hand(k: int, n: int) -> tuple[float, float]:
    """The Wilson score interval from its definition: the p with |k/n - p| = z sqrt(p (1-p) / n),
    the two roots of (1 + z^2/n) p^2 - (2 k/n + z^2/n) p + (k/n)^2 = 0."""
    z = 1.959963984540054
    ph = k / n
    a, b, c = 1 + z * z / n, -(2 * ph + z * z / n), ph * ph
    disc = math.sqrt(max(b * b - 4 * a * c, 0.0))
    return (-b - disc) / (2 * a), (-b + disc) / (2 * a)


def test_wilson_interval_is_the_score_interval():
    for k, n in [(0, 10), (10, 10), (9, 10), (19, 40), (50, 50), (97, 100), (1, 3)]:
        lo, hi = robustness.wilson_interval(k, n)
        ref = _wilson_by_hand(k, n)
        assert lo == pytest.approx(ref[0], abs=1e-12) and hi == pytest.approx(ref[1], abs=1e-12)
        assert lo <= k / n <= hi
    assert robustness.wilson_interval(10, 10)[1] == 1.0 and robustness.wilson_interval(0, 10)[0] == 0.0
    # the figure: 10 / 10 reaches down to 72 %, 100 / 100 stays above 95 %
    assert 0.72 < robustness.wilson_interval(10, 10)[0] < 0.73
    assert robustness.wilson_interval(100, 100)[0] > 0.95
    with pytest.raises(ValueError):
        robustness.wilson_interval(3, 2)


def test_every_interval_in_the_summary_is_recomputed_from_its_rows(small_run):
    """The summary's count, rate and interval per cell, recomputed from runs.csv alone."""
    rows = pd.read_csv([p for p in small_run["written"] if p.name == "runs.csv"][0])
    summary = pd.read_csv([p for p in small_run["written"] if p.name == "summary.csv"][0])
    keys = ["arm", "jacobian", "method", "noise_m", "length_sigma_m", "offset_sigma_deg"]
    assert not summary.duplicated(keys).any()
    for r in summary.itertuples():
        sel = rows
        for k in keys:
            sel = sel[sel[k] == getattr(r, k)]
        k, n = int(sel.success.sum()), len(sel)
        assert (r.successes, r.targets) == (k, n)
        lo, hi = _wilson_by_hand(k, n)
        assert r.success_low == pytest.approx(lo, abs=1e-9)
        assert r.success_high == pytest.approx(hi, abs=1e-9)
        assert r.success_rate == pytest.approx(k / n)
    assert len(summary) and summary.targets.sum() == len(rows)


def test_budgets_apply_per_method_family(small_cfg):
    cfg = copy.deepcopy(small_cfg)
    cfg["robustness"]["budgets"] = {"corridor-line": {"max_iter": 7, "attempts": 2}}
    spec = robustness.Spec.from_config(cfg)
    assert spec.budget("corridor-line:corridor=0.02") == (7, 2)
    assert spec.budget("lm") == (spec.max_iter, spec.attempts)
    cfg["robustness"]["goal_methods"] = ["corridor-line"]
    cfg["robustness"]["noise_mm"], cfg["robustness"]["model_errors_mm_deg"] = [0.0], []
    cfg["robustness"]["paper_break_noise_m"] = []
    rows = robustness.run_rows(robustness.Spec.from_config(cfg))
    cl = rows[rows.method == "corridor-line"]
    assert len(cl) and (cl.max_iter == 7).all() and (cl.attempts_allowed == 2).all()
    assert (cl.attempts <= 2).all() and (cl.joint_updates <= 14).all()
    for bad in ({"corridor-line": {"max_iter": 0, "attempts": 1}},
                {"corridor-line": {"max_iter": 5}}, {"no-such-method": {"max_iter": 5, "attempts": 1}}):
        cfg["robustness"]["budgets"] = bad
        with pytest.raises((ConfigError, methods.UnknownMethod)):
            robustness.Spec.from_config(cfg)


def _cell(k: int, n: int, obs_ratio: float = 1.0, **kw) -> dict:
    lo, hi = robustness.wilson_interval(k, n)
    return dict(arm="panda", system="unknown", jacobian="fd-forward-opt", method="lm",
                noise_m=5e-4, model_error="1 mm / 0.2 deg", length_sigma_m=1e-3,
                offset_sigma_deg=0.2, targets=n, successes=k, success_rate=k / n,
                success_low=lo, success_high=hi, observations_median=50.0,
                observations_vs_exact=obs_ratio, final_error_true_median_m=5e-4, **kw)


def test_verdict_speaks_only_where_the_interval_supports_it(small_cfg):
    spec = robustness.Spec.from_config(small_cfg)
    met = robustness.verdict(pd.DataFrame([_cell(100, 100)]), spec)
    assert "goal met" in met
    undecided = robustness.verdict(pd.DataFrame([_cell(10, 10)]), spec)   # [72 %, 100 %]
    assert "undecided at 10 targets" in undecided and "goal met" not in undecided
    assert "NOT met" not in robustness.verdict(pd.DataFrame([_cell(9, 10)]), spec)
    assert "NOT met" in robustness.verdict(pd.DataFrame([_cell(60, 100)]), spec)
    assert robustness.decide(0.96, 1.0, 0.95) == "met"
    assert robustness.decide(0.7, 0.94, 0.95) == "not met"
    assert robustness.decide(0.9, 1.0, 0.95) == "undecided"


def test_evidence_is_used_only_when_made_by_this_code_and_config(small_cfg, small_run, tmp_path,
                                                                  monkeypatch):
    cfg = copy.deepcopy(small_cfg)
    cfg["robustness"]["evidence"] = "large"
    monkeypatch.setattr(robustness, "PROJECT_ROOT", tmp_path)
    assert robustness.load_evidence(cfg, tmp_path)["summary"] is None     # missing
    big = tmp_path / "large"
    big.mkdir()
    small_run["summary"].to_csv(big / "summary.csv", index=False)
    record = robustness._spec_record(cfg)
    import json

    (big / "spec.json").write_text(json.dumps(dict(record, targets=3)))
    ev = robustness.load_evidence(cfg, tmp_path / "out")
    assert ev["summary"] is not None and ev["spec"].targets == 3 and ev["rel"] == "../large"
    sec = robustness.markdown(small_run["summary"], small_run["spec"], evidence=ev)
    assert "committed larger run" in sec
    (big / "spec.json").write_text(json.dumps(dict(record, code_version="0+other")))
    assert "code version" in robustness.load_evidence(cfg, tmp_path)["why"]
    other = dict(record, robustness=dict(record["robustness"], accuracy_m=2e-3))
    (big / "spec.json").write_text(json.dumps(other))
    why = robustness.load_evidence(cfg, tmp_path)["why"]
    assert "accuracy_m" in why
    sec = robustness.markdown(small_run["summary"], small_run["spec"],
                             evidence=robustness.load_evidence(cfg, tmp_path))
    assert "No usable larger run" in sec


def test_arms_in_parallel_give_the_serial_rows():
    cfg = copy.deepcopy(load_config())
    cfg["robustness"].update(arms=["panda", "paper"], targets=2, noise_mm=[0.5],
                             model_errors_mm_deg=[], paper_break_noise_m=[], goal_methods=[],
                             goal_methods_every_arm=[])
    spec = robustness.Spec.from_config(cfg)
    serial = robustness.run_rows(spec)
    parallel = robustness.run_rows_parallel(spec, jobs=2)
    cols = [c for c in serial.columns if c != "wall_time_s"]
    pd.testing.assert_frame_equal(parallel[cols], serial[cols])
    assert list(parallel.arm.unique()) == ["panda", "paper"]
