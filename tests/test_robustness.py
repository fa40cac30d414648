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
