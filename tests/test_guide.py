"""index.md's "Which formulation when" and the real-arms verdict: every claim is read from the
tables of the run (change a number, the claim follows), and the real arms include the method
``methods.solve`` runs by default (the one ``python -m study bench`` times)."""

from __future__ import annotations

import copy
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest

from methods.solve import DEFAULT_METHOD
from study import guide, robustness
from study.config import load_config
from study.arms import arms_overall as _arms_overall
from study.sweep import ONE_CALL, MethodSpec


def _arm_folder(tmp: Path, arm: str, times_ms: dict[str, float], success: dict[str, float]) -> Path:
    folder = tmp / arm
    folder.mkdir(parents=True)
    pd.DataFrame([{"method": m, "targets": 30, "success_rate": success.get(m, 1.0),
                   "joint_updates_median": 8, "jacobian_updates_median": 8,
                   "wall_time_s_median": t * 1e-3, "wall_time_s_max": 3 * t * 1e-3,
                   "wall_time_s_p95": 2 * t * 1e-3, "limit_violations": 0}
                  for m, t in times_ms.items()]).to_csv(folder / "summary.csv", index=False)
    return folder


def _ctx(tables: dict) -> SimpleNamespace:
    return SimpleNamespace(tables=tables)


def test_the_real_arms_run_what_methods_solve_runs_by_default():
    specs = load_config()["arms"]["methods"]
    assert specs[0] == DEFAULT_METHOD + ONE_CALL and DEFAULT_METHOD in specs


def test_a_one_call_row_calls_methods_solve_and_agrees_with_the_registered_method():
    """The ``/solve`` row is methods.solve's call: the same q as methods.solve itself, and a
    converged answer within tol (checked by an independent forward kinematics)."""
    import numpy as np

    import methods
    import models
    from study.sweep import target_configuration

    arm, judge_arm = models.load_arm("panda"), models.load_arm("panda")
    spec = MethodSpec.parse(DEFAULT_METHOD + ONE_CALL)
    assert spec.one_call and spec.name == "kernel-lm" and dict(spec.params)["w"] == 0.1
    solver = spec.make()
    solver.check_arm(arm)
    q0 = 0.5 * (arm.lower + arm.upper)
    target = arm.fk(target_configuration(arm, 0, 3))
    problem = methods.Problem(q0, target, tol=1e-4, max_iter=30, enforce_limits=True)
    res = solver.solve(problem, methods.make_system(arm, "known"))
    direct = methods.solve(arm, target, q0=q0, tol=1e-4, max_iter=30, restarts=0)
    np.testing.assert_array_equal(res.q, direct.q)
    if res.converged:
        assert np.linalg.norm(judge_arm.fk(res.q) - target) < 1e-4
    with pytest.raises(methods.MethodError):
        MethodSpec.parse("kernel-lm:w=-1" + ONE_CALL).make()


def test_speed_line_and_arms_verdict_follow_the_times(tmp_path):
    times = {DEFAULT_METHOD: 0.05, "rtb-lm:slimit=100": 0.1, "lm": 0.3}
    folders = {a: _arm_folder(tmp_path / "x", a, times, {}) for a in ("panda", "ur5")}
    ctx = _ctx({"arms": folders})
    line = guide.speed_line(ctx)
    assert f"`{DEFAULT_METHOD}`" in line and "2 of 2 arms" in line and "0.50x the next" in line
    assert f"`{DEFAULT_METHOD}` on 2 of 2" in _arms_overall(
        SimpleNamespace(tables={"arms": folders}))[0]
    # slower than the peer, or failing a target: the claim moves to the peer
    slow = {a: _arm_folder(tmp_path / "y", a, {**times, DEFAULT_METHOD: 0.2}, {})
            for a in ("panda", "ur5")}
    assert "`rtb-lm:slimit=100`" in guide.speed_line(_ctx({"arms": slow}))
    failing = {a: _arm_folder(tmp_path / "z", a, times, {DEFAULT_METHOD: 29 / 30})
               for a in ("panda", "ur5")}
    assert "`rtb-lm:slimit=100`" in guide.speed_line(_ctx({"arms": failing}))


def _suite_row(arm, system, method, rate, obs, p90):
    return dict(arm=arm, system=system, method=method, label=method, split="evaluation",
                scenarios=50, success_rate=rate, success_ci_low=rate - 0.05,
                success_ci_high=min(1.0, rate + 0.05), observations_median=obs,
                deviation_p90_m=p90)


def test_suite_lines_pick_among_methods_as_successful_as_the_reference():
    s = pd.DataFrame([
        _suite_row("paper", "known", "newton-adaptive", 1.0, 800, 0.0156),
        _suite_row("paper", "known", "corridor-line", 1.0, 46, 0.0144),
        _suite_row("paper", "known", "corridor-qp", 0.9, 36, 0.0010),   # straighter, less successful
        _suite_row("paper", "unknown", "newton-adaptive", 1.0, 2522, 0.0156),
        _suite_row("paper", "unknown", "corridor-line", 1.0, 75.5, 0.0144),
        _suite_row("paper", "unknown", "corridor-qp", 1.0, 85.5, 0.024),
    ])
    lines = guide.suite_lines(_ctx({"suite_summary": s}))
    known = next(x for x in lines if "straight path" in x)
    assert "`corridor-line` 14.4 mm" in known and "corridor-qp" not in known
    unknown = next(x for x in lines if "finite differences" in x)
    assert "`corridor-line`, median 75.5 observations" in unknown
    s.loc[(s.system == "unknown") & (s.method == "corridor-qp"), "observations_median"] = 50
    unknown = next(x for x in guide.suite_lines(_ctx({"suite_summary": s}))
                   if "finite differences" in x)
    assert "`corridor-qp`, median 50 observations" in unknown


def test_noisy_line_names_only_an_interval_supported_cell():
    cfg = copy.deepcopy(load_config())
    cfg["robustness"].update(arms=["panda"], goal_arms=["panda"])
    spec = robustness.Spec.from_config(cfg)

    def cell(method, k, n, obs):
        lo, hi = robustness.wilson_interval(k, n)
        return dict(arm="panda", jacobian="fd-forward-opt", method=method, noise_m=5e-4,
                    length_sigma_m=1e-3, offset_sigma_deg=0.2, targets=n, successes=k,
                    success_rate=k / n, success_low=lo, success_high=hi,
                    observations_median=obs, observations_vs_exact=1.2)

    small = pd.DataFrame([cell("lm", 10, 10, 70), cell("corridor-line", 9, 10, 60)])
    line = guide.noisy_line(_ctx({"robustness": {"summary": small, "spec": spec}}))
    assert "no combination proven (10 targets)" in line
    big = pd.DataFrame([cell("lm", 100, 100, 70), cell("corridor-line", 99, 100, 60)])
    ev = {"summary": big, "spec": spec}
    line = guide.noisy_line(_ctx({"robustness": {"summary": small, "spec": spec, "evidence": ev}}))
    # 99 / 100 is [94.6 %, 99.8 %]: not proven above 95 %, so the dearer 100 / 100 is named
    assert "`lm` on `fd-forward-opt`, 100/100" in line and "corridor-line" not in line
    big.loc[1, ["successes", "success_rate", "success_low", "success_high"]] = [
        100, 1.0, *robustness.wilson_interval(100, 100)]
    line = guide.noisy_line(_ctx({"robustness": {"summary": small, "spec": spec, "evidence": ev}}))
    assert "`corridor-line` on `fd-forward-opt`, 100/100" in line
